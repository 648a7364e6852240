"""What ``catchctl batch`` is asked to do: the one place its options are defined.

:class:`BatchConfig`'s fields' :func:`~catchctl.core.options.option` metadata builds the
command's typer parameters (``catchctl batch --help``) and its range checks. Imports
nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from catchctl.core.options import option

__all__ = ["MAX_JOBS", "BatchConfig"]

MAX_JOBS = 256
"""Most local worker processes."""


@dataclass(frozen=True)
class BatchConfig:
    """A protocol to run and how; the CLI builds one from its argument and options."""

    protocol: Path = option(
        argument=True,
        help="Protocol file (TOML), e.g. protocols/table2.toml.",
        show_default=False,
        metavar="PROTOCOL",
    )
    dry_run: bool = option(
        False,
        help="Validate and list every run (seed, duration, folder) with a wall-time "
        "estimate measured on this machine; run nothing.",
    )
    jobs: int | None = option(
        None,
        short="-j",
        help="Local worker processes, 1 to 256.",
        show_default="the CPUs",
        metavar="N",
        lo=1,
        hi=MAX_JOBS,
    )
    scheduler: str | None = option(
        None,
        help="Dask scheduler address, e.g. tcp://127.0.0.1:8786 (extra 'dask').",
        metavar="ADDRESS",
    )
    resume: bool = option(
        False,
        help="Continue a batch: skip complete runs, redo incomplete ones (moved aside first).",
    )
    out: Path | None = option(
        None, help="Output folder.", show_default="the protocol's out", metavar="DIR"
    )
