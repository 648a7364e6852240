"""What ``calibrate`` returns: the runs, the identification, the verdict and the files.

:class:`CalibrationResult` is plain data: :meth:`~CalibrationResult.to_dict` is the
``--json`` summary (and the θ̂ log's ``catchctl.calibration`` metadata),
:meth:`~CalibrationResult.to_pandas` the estimate as a table. The terminal report is
catchctl/commands/calibrate_output.py's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from catchctl.identification.result import Identification
from catchctl.identification.run_data import RunData
from catchctl.model.material import Material, Theta

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["CalibrationResult"]


def _named(values: np.ndarray | None) -> dict[str, float] | None:
    return None if values is None else Theta.named(values)


def _path(p: Path | None) -> str | None:
    return None if p is None else str(p)


@dataclass
class CalibrationResult:
    """The outcome of ``calibrate``.

    Attributes
    ----------
    material : Material
    runs : list of RunData
        The recorded runs, then the replayed ones.
    ident : Identification
    trustworthy : bool
    verdict : list of str
        Why not trustworthy (empty when it is).
    true_theta : ndarray or None
        The simulator's θ (reporting only), in θ's order.
    calibration_path : Path or None
        Where the calibration file is (or would have been) written.
    calibration_written : bool
    log_path, figure_path : Path or None
        The θ̂ log and ``report.png``.
    timings : dict
        Wall times of the stages, s.
    """

    material: Material
    runs: list[RunData]
    ident: Identification
    trustworthy: bool
    verdict: list[str]
    true_theta: np.ndarray | None
    calibration_path: Path | None
    calibration_written: bool
    log_path: Path | None
    figure_path: Path | None
    timings: dict[str, float]
    previous_calibration: Path | None = None
    """Where the calibration that was at :attr:`calibration_path` before is kept."""

    @property
    def true_layer_mm(self) -> float | None:
        """The simulated sample's contact layer (reporting only), mm, when a run knows it."""
        return next((r.true_layer_mm for r in self.runs if r.true_layer_mm), None)

    def to_dict(self) -> dict[str, Any]:
        """Plain data: the ``--json`` summary."""
        ident = self.ident
        return {
            "material": self.material.name,
            "channel": ident.channel,
            "force_source": ident.force_source,
            "theta": Theta.named(ident.theta),
            "halfwidth_95": Theta.named(ident.halfwidth),
            "theta_online": _named(ident.theta_online),
            "true_theta": _named(self.true_theta),
            "pe": None if ident.pe is None else ident.pe.to_dict(),
            "identifiability": ident.identifiability,
            "identified": [bool(v) for v in ident.identified],
            "contact_layer_mm": ident.layer_mm,
            "contact_layer_halfwidth_95": None if ident.layer_mm is None else ident.layer_halfwidth,
            "trustworthy": self.trustworthy,
            "verdict": self.verdict,
            "runs": [r.describe() for r in self.runs],
            "calibration_file": str(self.calibration_path) if self.calibration_written else None,
            "previous_calibration": _path(self.previous_calibration),
            "log": _path(self.log_path),
            "figure": _path(self.figure_path),
        }

    def to_pandas(self) -> pd.DataFrame:
        """θ̂ as a table indexed by θ's names (``epsilon``, ``a1``, ``a2``, ``lambda``).

        Columns: ``estimate``, ``halfwidth_95``, ``relative_halfwidth``
        (``halfwidth_95 / |estimate|``), ``online`` (the online θ̂, NaN without one),
        ``true`` (the simulator's θ, NaN otherwise), ``error`` (``(estimate − true) /
        |true|``, NaN without a truth) and ``identified``.
        """
        import pandas as pd

        ident = self.ident
        nan = np.full(len(Theta.NAMES), np.nan)
        true = nan if self.true_theta is None else np.asarray(self.true_theta, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = ident.halfwidth / np.abs(ident.theta)
            error = (ident.theta - true) / np.abs(true)
        return pd.DataFrame(
            {
                "estimate": ident.theta,
                "halfwidth_95": ident.halfwidth,
                "relative_halfwidth": rel,
                "online": nan if ident.theta_online is None else ident.theta_online,
                "true": true,
                "error": error,
                "identified": np.asarray(ident.identified, dtype=bool),
            },
            index=pd.Index(Theta.NAMES, name="parameter"),
        )

    @property
    def failure(self) -> str:
        """One line for the exit when the estimate is not trustworthy."""
        if not self.verdict:
            return "estimate not trustworthy"
        return " ".join(s.strip() for s in self.verdict)
