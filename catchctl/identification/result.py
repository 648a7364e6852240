"""What an estimator found: θ̂, its intervals, the PE figures and the notes behind them.

Returned by :func:`~catchctl.identification.orchestrate.identify` for either channel;
judged by :mod:`~catchctl.identification.verdict`. Pure data: no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from catchctl.identification.batch import BatchResult
from catchctl.identification.face_only import FaceFit
from catchctl.identification.layer_fit import LayerFit
from catchctl.identification.persistence import PEReport

__all__ = ["Identification"]


@dataclass
class Identification:
    """What the estimator found (full field or contact face).

    ``theta``, ``halfwidth`` and the other 4-arrays are in θ's order
    (:attr:`~catchctl.model.material.Theta.NAMES`); ``history_*`` are θ̂(t) and the
    estimator's error over the identification window.
    """

    channel: str
    force_source: str
    theta_online: np.ndarray | None
    theta: np.ndarray
    halfwidth: np.ndarray
    statistical_halfwidth: np.ndarray
    systematic: np.ndarray
    pe: PEReport | None
    history_t: np.ndarray
    history_theta: np.ndarray
    history_error: np.ndarray
    identified: np.ndarray
    identifiability: str
    notes: list[str]
    batch: BatchResult | None = None
    face: FaceFit | None = None
    noise_var: float = 0.0
    layer_mm: float | None = None
    """The contact layer's thickness ``h`` (contact-layer reading), mm; None otherwise."""
    layer_halfwidth: float = math.nan
    layer: LayerFit | None = None
    field_noise_share: float = 0.0
    """The largest share of a row's energy that the full field's declared noise makes up
    (errors in variables, :func:`~catchctl.identification.field_noise.field_noise_share`);
    0 for a noise-free field."""
