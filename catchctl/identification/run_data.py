"""One run's frames and what it was: the input of every estimator in identification/.

Built by catchctl/runtime/calibrate.py from a run it recorded or a log it replays; read
here only. Pure data: no I/O, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from catchctl.core.frames import SensorFrame
from catchctl.core.layouts import TaxelLayout
from catchctl.model.grid import Grid

__all__ = ["RunData", "same_grid"]


@dataclass
class RunData:
    """One run's frames and what it was.

    Attributes
    ----------
    run_id : str
    path : Path
        Its log.
    program : dict
        The excitation (``ExcitationProgram.describe()``), or what the log says.
    replayed : bool
        Read back from a log given with ``--replay``.
    frames : list of SensorFrame
    window_start_s : float
        Start of the identification window, s.
    grid : Grid
    layout : TaxelLayout
    channels : tuple of str
    true_theta : dict or None
        Ground truth of a simulated sample (reporting only, never the estimator).
    threshold_n : float
        The taxels' activation threshold, N.
    """

    run_id: str
    path: Path
    program: dict[str, Any]
    replayed: bool
    frames: list[SensorFrame]
    window_start_s: float
    grid: Grid
    layout: TaxelLayout
    channels: tuple[str, ...]
    true_theta: dict[str, float] | None
    threshold_n: float = 0.02
    true_layer_mm: float | None = None
    """The simulated sample's contact layer (reporting only), mm."""
    field_noise_mm: float = 0.0
    """The full field's noise as the station declares it (its camera's), mm."""

    @property
    def has_field(self) -> bool:
        """The frames carry the full-field channel."""
        return bool(self.frames) and self.frames[0].field_phi is not None

    def window_frames(self, every: int = 1) -> list[SensorFrame]:
        """The frames of the identification window (every ``every``-th)."""
        t0 = self.frames[0].t + self.window_start_s - 1e-9
        inside = [f for f in self.frames if f.t >= t0]
        return inside[::every]

    def describe(self) -> dict[str, Any]:
        """For the calibration file."""
        return {
            "run_id": self.run_id,
            "path": str(self.path),
            "program": str(self.program.get("kind", "?")),
            "replayed": self.replayed,
            "frames": len(self.frames),
            "window_start_s": self.window_start_s,
        }


def same_grid(a: Grid, b: Grid) -> bool:
    """The two grids are the same (stacking needs one)."""
    return a.describe() == b.describe()
