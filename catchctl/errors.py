"""One exception family for every error a user can cause or fix.

The command line turns any :class:`CatchctlError` into a single line on stderr and a
non-zero exit code; everything else is a bug and keeps its traceback. Every exit code
catchctl returns is defined here: the ``exit_code`` of each error class and the
``EXIT_*`` constants of the outcomes that are not errors (a failed batch run, an
interrupt, a signal).
"""

import signal

__all__ = [
    "EXIT_FAILED_RUNS",
    "EXIT_INTERRUPTED",
    "CalibrationError",
    "CatchctlError",
    "DeviceError",
    "GainError",
    "InputError",
    "LogFormatError",
    "MaterialError",
    "OutputError",
    "SafetyStop",
    "Terminated",
    "signal_exit_code",
]

EXIT_FAILED_RUNS = 1
"""A batch finished but some of its runs failed or could not run."""
EXIT_INTERRUPTED = 130
"""Ctrl-C (SIGINT): 128 + 2, the shell's convention."""


class CatchctlError(Exception):
    """Base of every user-facing error. ``exit_code`` is what the CLI returns."""

    exit_code = 1


class InputError(CatchctlError):
    """A bad argument, option or file content."""

    exit_code = 2


class OutputError(InputError):
    """An output folder or file that cannot be created or written (checked before any work)."""


class MaterialError(InputError):
    """An unknown material or invalid material parameters."""


class GainError(InputError):
    """Controller gains that violate passivity or the inner-loop reduction."""


class LogFormatError(CatchctlError):
    """A file that is not a readable catchctl log (missing, truncated, wrong schema)."""

    exit_code = 3


class CalibrationError(CatchctlError):
    """Identification could not produce a trustworthy estimate."""

    exit_code = 4


class DeviceError(CatchctlError):
    """A device could not be reached, or reported a fault."""

    exit_code = 5


class SafetyStop(CatchctlError):
    """A safety limit ended a run. ``reason`` is recorded in the run's log."""

    exit_code = 6

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread so that it unwinds as Ctrl-C does.

    A subclass of :class:`KeyboardInterrupt`, so every place that retracts and records a
    Ctrl-C does the same for it; ``signum`` gives the exit code (:func:`signal_exit_code`).
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def name(self) -> str:
        """``SIGTERM``, ``SIGHUP``, ..."""
        return signal.Signals(self.signum).name


def signal_exit_code(signum: int) -> int:
    """The exit code of a run ended by signal ``signum``: 128 + signum (SIGTERM 143, SIGHUP 129)."""
    return 128 + int(signum)
