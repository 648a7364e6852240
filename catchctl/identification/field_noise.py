"""The full field's declared noise: its level, its share of the rows, and when it swamps them.

A camera's or DIC's noise on φ enters the contact-layer reading's rows as errors in
variables (layer_fit.py corrects the Gramians for it); the numbers here say how large
that correction is and refuse a fit the noise dominates (docs/calibration.md §10).
Pure numerics: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from catchctl.errors import CalibrationError
from catchctl.identification.layer_fit import LayerStep
from catchctl.identification.regressor import estimate_taxel_noise
from catchctl.identification.run_data import RunData

__all__ = [
    "FIELD_NOISE_SHARE_MAX",
    "field_noise_share",
    "field_noise_variance",
    "measured_field_noise",
    "raise_if_noise_swamps",
]


FIELD_NOISE_SHARE_MAX = 0.5
"""Largest share of a row's energy the declared full-field noise may make up.

Beyond it the errors-in-variables correction subtracts more than it leaves, and the
coverage studies of docs/calibration.md §10 found intervals that miss the truth by
far (silicone-60a at 1 µm: −98 % ± 1 %); at 0.1 µm the share was 0.01 (nano-foam) to
0.20 (silicone-60a) and every interval covered."""


def field_noise_variance(runs: Sequence[RunData]) -> float:
    """Variance of the full field's noise per node and frame, mm², as the stations declare
    it (a camera's or DIC's specification; the simulator's ``--field-noise``).

    Declared, not estimated: the fourth difference in time (:func:`measured_field_noise`)
    of a noise-free field at 60 Hz is not zero (a 2 Hz multisine of 0.5 mm leaves
    ``(ωT)⁴A`` ≈ 1 µm), and subtracting that as noise would bias the fit.
    """
    return max((r.field_noise_mm**2 for r in runs), default=0.0)


def measured_field_noise(runs: Sequence[RunData]) -> float:
    """The field noise's standard deviation read off the data, mm: the fourth difference
    in time of every node's φ (regressor.estimate_taxel_noise), pooled over nodes and
    runs — a check of the declared level, reported beside it."""
    series = [
        np.array([np.asarray(f.field_phi, dtype=float).ravel() for f in r.window_frames()])
        for r in runs
    ]
    pooled = [estimate_taxel_noise(x) for x in series if x.shape[0] >= 5]
    return math.sqrt(float(np.mean(pooled))) if pooled else 0.0


def field_noise_share(steps: Sequence[LayerStep]) -> float:
    """The largest share of a row's energy that the declared full-field noise makes up.

    For each diagonal entry of the accumulated interior and face Gramians (the rows'
    signals ``Y, D, P`` and the face's), the expected noise part (``inner_noise``,
    ``face_noise``, errors in variables) over the raw sum. Near 0 the correction is a
    small adjustment; near 1 the rows are mostly noise and the corrected Gramian is a
    difference of two nearly equal numbers, so the fit and its intervals are not to be
    trusted (:data:`FIELD_NOISE_SHARE_MAX`).
    """
    if not steps:
        return 0.0
    shares = []
    for raw, noise in (
        (sum(s.inner for s in steps), sum(s.inner_noise for s in steps)),
        (sum(s.face for s in steps), sum(s.face_noise for s in steps)),
    ):
        d_raw, d_noise = np.diag(raw), np.diag(noise)
        ok = d_raw > 0
        if ok.any():
            shares.append(float(np.max(d_noise[ok] / d_raw[ok])))
    return max(shares, default=0.0)


def raise_if_noise_swamps(runs: Sequence[RunData], when: str, exc: CalibrationError) -> None:
    """Name the declared full-field noise as the cause when it left no rows to fit."""
    declared = math.sqrt(field_noise_variance(runs))
    if declared > 0:
        raise CalibrationError(
            f"{when} the declared full-field noise (σ = {declared:.3g} mm) swamps the "
            f"interior rows ({exc}); record a stiller field, larger deformations, longer "
            "runs or a faster camera"
        ) from None
