"""The run loop: owns station time, runs the controller at 1 kHz, hands samples to subscribers.

Multi-rate: every control step reads the newest sensor frame if one arrived (60 Hz on
the fingertip), lets the controller compute a command, sends it, and advances the
station to the next step (the simulator integrates its plant there, a real rig sleeps).
Subscribers — recorder, trace, progress — see every frame and every control step, in
the manner of py-pde's trackers. A safety stop or Ctrl-C ends the loop with a recorded
reason after the station has retracted; subscribers are always told how it ended.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from catchctl.control.press_controller import ControlOutput, PressController
from catchctl.core.commands import DepthCommand
from catchctl.core.defaults import CONTROL_DT_S
from catchctl.core.frames import SensorFrame
from catchctl.devices.protocol import Station
from catchctl.errors import CatchctlError, InputError, SafetyStop

__all__ = ["ProgressBar", "ProgressLines", "RunOutcome", "Subscriber", "run_press_loop", "stamp"]

RETRACT_RECORD_S = 0.25
"""Station time recorded after a stop, so the log shows the retract."""


class Subscriber(Protocol):
    """Something that watches a run: every hook is optional."""

    def on_frame(self, frame: SensorFrame) -> None:
        """A new sensor frame."""

    def on_control(self, output: ControlOutput) -> None:
        """A control step's output (the command that was sent)."""

    def on_end(self, outcome: RunOutcome) -> None:
        """The run ended (always called)."""


@dataclass(frozen=True)
class RunOutcome:
    """How a run ended.

    Attributes
    ----------
    completed : bool
        The full duration ran.
    stop_reason : str or None
        Why it stopped early (safety limit, interrupt, device fault), else None.
    interrupted : bool
        Ended by Ctrl-C, SIGTERM or SIGHUP.
    duration_s : float
        Station time reached, s.
    signal : int or None
        The signal that interrupted it (SIGTERM, SIGHUP); None for Ctrl-C or no interrupt.
    error_exit_code : int or None
        The exit code of the error that stopped it (errors.py: 6 a safety stop, 5 a
        device fault), None when it completed or was interrupted.
    """

    completed: bool
    stop_reason: str | None
    interrupted: bool
    duration_s: float
    signal: int | None = None
    error_exit_code: int | None = None


def _call(subscribers: Sequence[Any], hook: str, arg: Any) -> None:
    for s in subscribers:
        fn = getattr(s, hook, None)
        if fn is not None:
            fn(arg)


def run_press_loop(
    station: Station,
    controller: PressController,
    duration_s: float,
    subscribers: Sequence[Any] = (),
    control_dt_s: float = CONTROL_DT_S,
) -> RunOutcome:
    """Run ``controller`` on ``station`` for ``duration_s`` of station time.

    The station is staged here and always stopped (retract) and unstaged, whatever
    happens; a :class:`SafetyStop`, a device error or Ctrl-C becomes the outcome's
    ``stop_reason`` instead of propagating, after a short stretch of frames has been
    recorded. Errors that are bugs propagate after the station is stopped.
    """
    if not math.isfinite(duration_s) or duration_s <= 0:
        raise InputError(f"duration must be > 0 s, got {duration_s!r}")
    steps = round(duration_s / control_dt_s)
    reason: str | None = None
    interrupted = False
    signum: int | None = None
    error_code: int | None = None
    t = 0.0
    station.stage()
    controller.reset()
    try:
        try:
            for k in range(steps):
                frame = station.read_frame()
                if frame is not None:
                    controller.on_frame(frame.t, frame.resultant_force, frame.ee_depth)
                    _call(subscribers, "on_frame", frame)
                t_next = (k + 1) * control_dt_s
                out = controller.step(t_next)
                station.command(DepthCommand(out.command_depth_mm))
                _call(subscribers, "on_control", out)
                station.wait_until(t_next)
                t = t_next
            frame = station.read_frame()
            if frame is not None:
                _call(subscribers, "on_frame", frame)
        except SafetyStop as stop:
            reason, error_code = f"safety stop: {stop.reason}", stop.exit_code
        except KeyboardInterrupt as exc:
            signum = getattr(exc, "signum", None)
            name = getattr(exc, "name", "Ctrl-C")
            reason, interrupted = f"interrupted ({name}): retracted and stopped", True
        except CatchctlError as err:
            reason, error_code = f"device error: {err}", err.exit_code
        station.stop()
        if reason is not None:
            _record_retract(station, subscribers, t)
    finally:
        station.stop()
        station.unstage()
    outcome = RunOutcome(reason is None, reason, interrupted, t, signum, error_code)
    _call(subscribers, "on_end", outcome)
    return outcome


def _record_retract(station: Station, subscribers: Sequence[Any], t: float) -> None:
    """Record the frames of the retract after a stop; never raise from here."""
    try:
        end = t + RETRACT_RECORD_S
        while station.now() < end - 1e-9:
            station.wait_until(min(end, station.now() + 1e-3))
            frame = station.read_frame()
            if frame is not None:
                _call(subscribers, "on_frame", frame)
    except (CatchctlError, KeyboardInterrupt):
        pass


def stamp() -> str:
    """The UTC time of a progress line, ``2026-12-16T15:04:05Z``."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class ProgressLines:
    """Progress as plain timestamped lines, for a stderr that is not a terminal.

    A line at the start, then at most one every ``every_s`` of wall time, and one at the
    end: a batch log or CI sees the run advance without a live display's control codes.
    """

    def __init__(
        self,
        label: str,
        total: float,
        unit: str = "s of station time",
        every_s: float = 5.0,
        echo: Callable[[str], None] | None = None,
    ) -> None:
        self.label, self.total, self.unit, self.every_s = label, total, unit, every_s
        self._echo = echo or (lambda line: print(line, file=sys.stderr, flush=True))
        self._t0 = time.monotonic()
        self._last = -math.inf

    def line(self, text: str) -> None:
        """One timestamped line."""
        self._echo(f"{stamp()} {self.label}: {text}")

    def update(self, done: float, force: bool = False) -> None:
        """Report ``done`` of the total if ``every_s`` has passed since the last line."""
        now = time.monotonic()
        if force or now - self._last >= self.every_s:
            self._last = now
            self.line(f"{done:.4g} of {self.total:.4g} {self.unit} ({now - self._t0:.1f} s wall)")


class ProgressBar:
    """Progress of a press on stderr: a rich bar on a terminal, else timestamped lines."""

    def __init__(self, duration_s: float, label: str) -> None:
        self._bar = None
        self._lines: ProgressLines | None = None
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import Progress

            self._bar = Progress(console=Console(stderr=True), transient=True)
            self._task = self._bar.add_task(label, total=duration_s)
            self._bar.start()
        else:
            self._lines = ProgressLines(label, duration_s)
            self._lines.update(0.0, force=True)
        self._last = 0.0

    def on_control(self, output: ControlOutput) -> None:
        """Advance every 50 ms of station time."""
        if output.t - self._last < 0.05:
            return
        self._last = output.t
        if self._bar is not None:
            self._bar.update(self._task, completed=output.t)
        elif self._lines is not None:
            self._lines.update(output.t)

    def on_end(self, outcome: RunOutcome) -> None:
        """Close the bar (or write the last line)."""
        if self._bar is not None:
            self._bar.stop()
        elif self._lines is not None:
            self._lines.line(
                f"ended at {outcome.duration_s:.4g} s of station time"
                + (f" ({outcome.stop_reason})" if outcome.stop_reason else "")
            )
