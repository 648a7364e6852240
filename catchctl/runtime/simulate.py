"""``catchctl simulate``: an open-loop ramp-and-hold press on the built-in plant."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from catchctl.analysis.ramp_hold import RampHoldFit, fit_ramp_hold
from catchctl.core.commands import DepthCommand, ForceCommand
from catchctl.core.progress import Progress
from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
from catchctl.errors import InputError
from catchctl.materials import resolve_material
from catchctl.model.material import DEFAULT_READING, Material
from catchctl.model.templates import parse_template
from catchctl.runtime.blas import single_blas_thread
from catchctl.runtime.checks import check_float
from catchctl.runtime.open_loop import OpenLoopRun, ramp_hold, run_open_loop
from catchctl.runtime.plausible import check_material
from catchctl.runtime.simulate_config import SimulateConfig, check_simulate_config
from catchctl.sensing.presets import load_fingertip
from catchctl.units import UNITS

__all__ = ["SimulationResult", "ramp_hold_program", "simulate"]


@dataclass
class SimulationResult:
    """An open-loop simulation and how it was set up."""

    material: Material
    mode: str
    level: float
    run: OpenLoopRun
    template: str
    fingertip: str = "custom"
    ramp_s: float = 1.0

    def fit(self) -> RampHoldFit | None:
        """The SLS fitted to the held part (force under a held depth, depth under a held
        force; the plant's true force where the frames carry it); None if too short."""
        df = self.run.to_pandas()
        if self.mode == "indent":
            column = "true_force_n" if "true_force_n" in df else "force_n"
        else:
            column = "depth_mm"
        try:
            return fit_ramp_hold(df["t_s"].to_numpy(), df[column].to_numpy(), self.ramp_s)
        except ValueError:
            return None

    def table(self, every_s: float) -> pd.DataFrame:
        """Frames decimated to one row every ``every_s`` seconds."""
        if not math.isfinite(every_s) or every_s <= 0:
            raise InputError(f"--every must be > 0 s, got {every_s!r}")
        df = self.run.to_pandas()
        times = df["t_s"].to_numpy()
        marks = np.arange(0.0, times[-1] + 1e-9, every_s)
        rows = np.unique(np.searchsorted(times, marks - 1e-9))
        return df.iloc[rows[rows < len(df)]].reset_index(drop=True)

    def to_json(self, every_s: float) -> dict[str, object]:
        """The decimated table and the setup as plain data."""
        return {
            "material": self.material.name,
            "mode": self.mode,
            "level": self.level,
            "template": self.template,
            "fingertip": self.fingertip,
            "reading": self.material.reading,
            "fit": None if (fit := self.fit()) is None else {**fit.__dict__, "ratio": fit.ratio},
            "units": UNITS,
            "rows": self.table(every_s).to_dict(orient="records"),
        }


def ramp_hold_program(
    mode: str, level: float, ramp_s: float
) -> Callable[[float], DepthCommand | ForceCommand]:
    """The open-loop program of ``simulate``: a depth (``indent``) or a force (``force``)
    ramped to ``level`` in ``ramp_s`` and held."""

    def program(t: float) -> DepthCommand | ForceCommand:
        value = ramp_hold(t, level, ramp_s)
        return DepthCommand(value) if mode == "indent" else ForceCommand(value)

    return program


def _mode_and_level(
    mat: Material, indent_mm: float | None, force_n: float | None
) -> tuple[str, float]:
    """``("indent", depth)`` or ``("force", force)``, within the material's safe range."""
    if indent_mm is not None:
        check_float(
            "--indent-mm",
            indent_mm,
            0.0,
            mat.limits.max_depth_mm,
            lo_open=True,
            unit="mm",
            why=f"the safe depth of {mat.name}",
        )
        return "indent", indent_mm
    assert force_n is not None
    check_float(
        "--force-n",
        force_n,
        0.0,
        mat.limits.max_force_n,
        lo_open=True,
        unit="N",
        why=f"the maximum force of {mat.name}",
    )
    return "force", force_n


@single_blas_thread
def simulate(
    material: str,
    duration_s: float,
    indent_mm: float | None = None,
    force_n: float | None = None,
    ramp_s: float = 1.0,
    template: str = "sphere:13",
    seed: int = 0,
    noise_n: float | None = None,
    material_files: Iterable[str | Path] = (),
    progress: bool = False,
    reading: str = DEFAULT_READING,
    fingertip: str | None = None,
) -> SimulationResult:
    """Run the open-loop press and return its frames.

    Raises
    ------
    InputError
        Neither or both of ``indent_mm`` and ``force_n``, a level beyond the material's
        safe range, or a non-positive duration.
    """
    mat = resolve_material(material, material_files, reading)
    check_material(mat)
    if (indent_mm is None) == (force_n is None):
        raise InputError("give exactly one of --indent-mm or --force-n")
    # the ranges SimulateConfig declares (the CLI has checked them already; a caller
    # from Python has not)
    check_simulate_config(
        SimulateConfig(
            material=material, duration_s=duration_s, ramp_s=ramp_s, seed=seed, noise_n=noise_n
        )
    )
    # without --fingertip the former sensor: noise-free unless --noise-n, 0.01 N rounding
    tip = None if fingertip is None else load_fingertip(fingertip)
    if tip is not None and noise_n is not None:
        tip = tip.with_noise(noise_n)
    mode, level = _mode_and_level(mat, indent_mm, force_n)
    shape = parse_template(template)
    station = SimulatedStation(
        mat,
        SimulatorConfig(template=shape, seed=seed, noise_n=noise_n or 0.0, fingertip=tip),
    )

    bar = Progress(f"simulate {mat.name}", duration_s) if progress else None
    try:
        run = run_open_loop(
            station, ramp_hold_program(mode, level, ramp_s), duration_s, progress=bar
        )
    finally:
        if bar is not None:
            bar.close()
    return SimulationResult(
        mat, mode, level, run, shape.describe(), "custom" if tip is None else tip.name, ramp_s
    )
