"""What ``catchctl simulate`` is asked to do: the one place its options are defined.

:class:`SimulateConfig`'s fields' :func:`~catchctl.core.options.option` metadata builds
the command's typer options (``catchctl simulate --help``) and the range checks
(:func:`check_simulate_config`). Imports nothing heavy, so that ``--help`` and a bad
option are answered before the numerics are imported.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from catchctl.core.defaults import DEFAULT_READING
from catchctl.core.options import option
from catchctl.runtime.checks import SEED_MAX
from catchctl.runtime.config_checks import check_ranges

__all__ = ["SimulateConfig", "check_simulate_config"]

_MAX_S = 3600.0
"""Longest simulated press (and ramp), s."""


@dataclass(frozen=True)
class SimulateConfig:
    """An open-loop ramp-and-hold press on the built-in plant; the CLI builds one."""

    material: str = option(help="Material name, alias or TOML file.")
    duration_s: float = option(
        10.0, cli="--duration", help="Duration, s.", unit="s", lo=0.0, lo_open=True, hi=_MAX_S
    )
    indent_mm: float | None = option(None, help="Ramp-and-hold indentation depth, mm.")
    force_n: float | None = option(None, help="Ramp-and-hold force instead of a depth (creep), N.")
    ramp_s: float = option(1.0, help="Ramp time, s.", unit="s", lo=0.0, hi=_MAX_S)
    template: str = option("sphere:13", help="Fingertip: sphere:R, flat[:R] or cylinder:R (mm).")
    every_s: float = option(
        0.5,
        cli="--every",
        help="Print a row every this many s.",
        unit="s",
        lo=0.0,
        lo_open=True,
        hi=_MAX_S,
    )
    seed: int = option(0, help="Seed of the sensor noise.", lo=0, hi=SEED_MAX)
    noise_n: float | None = option(
        None, help="Taxel force noise sd, N.", show_default="0", unit="N", lo=0.0, hi=10.0
    )
    fingertip: str | None = option(
        None, help="Fingertip preset (ideal, white-noise, px6ax-realistic, …) or file."
    )
    material_files: tuple[Path, ...] = option(
        (),
        cli="--material-file",
        help="Extra material TOML file(s); their materials join the library.",
        metavar="FILE",
    )
    reading: str = option(
        DEFAULT_READING,
        help="How the contact force enters the PDE: contact-layer (docs/model.md §1) or "
        "traction (the superseded face-traction reading).",
    )
    progress: bool = False

    def simulate_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of :func:`catchctl.runtime.simulate.simulate`."""
        kwargs = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del kwargs["every_s"]  # how the result is printed, not what is simulated
        return kwargs


def check_simulate_config(cfg: SimulateConfig) -> None:
    """The range checks of a simulation, before the numerics are imported.

    Raises
    ------
    InputError
        One line naming the option, what is allowed and the value.
    """
    check_ranges(cfg)
