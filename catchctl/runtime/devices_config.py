"""What ``catchctl devices check`` is asked to do: the one place its options are defined.

:class:`DevicesCheckConfig`'s fields' :func:`~catchctl.core.options.option` metadata
builds the command's typer options and its range checks. Imports nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from catchctl.core.options import option

__all__ = ["MAX_FRAMES", "DevicesCheckConfig"]

MAX_FRAMES = 100_000
"""Most tactile frames one check reads."""


@dataclass(frozen=True)
class DevicesCheckConfig:
    """A station to check and how far; the CLI builds one from its options."""

    station: Path = option(
        help="Station file (ports, arm address, limits); see docs/station.example.toml.",
        metavar="FILE",
        show_default=False,
    )
    frames: int = option(
        60, help="Tactile frames to read (1 to 100000).", metavar="N", lo=1, hi=MAX_FRAMES
    )
    move: bool = option(False, help="Also move the arm (a short approach and retract).")
