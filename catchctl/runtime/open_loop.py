"""Open-loop programs on any station: the ramp-and-hold press of ``catchctl simulate``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from catchctl.analysis.metrics import hull_area
from catchctl.core.commands import DepthCommand, ForceCommand
from catchctl.core.defaults import CONTROL_DT_S
from catchctl.core.frames import SensorFrame
from catchctl.core.progress import Progress
from catchctl.devices.protocol import Station
from catchctl.runtime.engine import FrameList, run_plan
from catchctl.runtime.plans import open_loop_plan
from catchctl.sensing.contact_area import TaxelTriangulation, subtaxel_area

__all__ = ["OpenLoopRun", "ramp_hold", "run_open_loop"]


def ramp_hold(t: float, level: float, ramp_s: float) -> float:
    """``level · min(t / ramp_s, 1)``: a linear ramp to ``level`` then a hold."""
    if ramp_s <= 0:
        return level
    return level * min(max(t, 0.0) / ramp_s, 1.0)


@dataclass
class OpenLoopRun:
    """Frames of an open-loop run and the taxel areas to measure contact with."""

    frames: list[SensorFrame]
    taxel_areas_mm2: np.ndarray
    meta: dict[str, object] = field(default_factory=dict)
    taxel_yz_mm: np.ndarray | None = None
    threshold_n: float = 0.02
    crosstalk: float = 0.0

    def to_pandas(self) -> pd.DataFrame:
        """One row per frame: time, depth, measured resultant force, the contact areas
        (``hull_area_mm2``, the paper's; ``subtaxel_area_mm2``), peak compression, and the
        plant's ``true_force_n`` and ``true_area_mm2`` where the frames carry the truth."""
        yz = self.taxel_yz_mm
        tri = None if yz is None else TaxelTriangulation.of(yz)
        sub = np.zeros(len(self.frames))
        if tri is not None and self.frames:
            forces = np.array([f.taxel_force for f in self.frames])
            sub = np.atleast_1d(
                subtaxel_area(tri, forces, self.taxel_areas_mm2, self.threshold_n, self.crosstalk)
            )
        rows = []
        for k, f in enumerate(self.frames):
            row: dict[str, float] = {
                "t_s": f.t,
                "depth_mm": f.ee_depth,
                "force_n": f.resultant_force,
            }
            if yz is not None and tri is not None:
                row["hull_area_mm2"] = hull_area(yz[f.activated])
                row["subtaxel_area_mm2"] = float(sub[k])
            row["max_compression_mm"] = float(np.max(f.taxel_displacement, initial=0.0))
            if f.truth is not None:
                row["true_force_n"] = f.truth.resultant_force
                row["true_area_mm2"] = f.truth.contact_area
            rows.append(row)
        return pd.DataFrame(rows)


def run_open_loop(
    station: Station,
    program: Callable[[float], DepthCommand | ForceCommand],
    duration_s: float,
    control_dt_s: float = CONTROL_DT_S,
    progress: Progress | None = None,
) -> OpenLoopRun:
    """Run ``program(t)`` on ``station`` for ``duration_s``, commanding every ``control_dt_s``.

    The plan is :func:`~catchctl.runtime.plans.open_loop_plan`, run by the engine like
    every run: the station is staged, driven, stopped and unstaged there, and a safety
    stop, a device fault or an interrupt propagates after the station has stopped.

    Raises
    ------
    InputError
        A duration that is not a finite number > 0 (nothing was started).
    """
    plan = open_loop_plan(program, duration_s, control_dt_s)
    frames: list[SensorFrame] = []
    outcome = run_plan(plan, station, subscribers=[FrameList(frames)], progress=progress)
    outcome.raise_error()
    from catchctl.runtime.stations import activation_threshold, crosstalk_fraction

    return OpenLoopRun(
        frames,
        np.asarray(station.info.taxels.areas_mm2),
        taxel_yz_mm=np.asarray(station.info.taxels.positions_mm, dtype=float),
        threshold_n=activation_threshold(station),
        crosstalk=crosstalk_fraction(station),
    )
