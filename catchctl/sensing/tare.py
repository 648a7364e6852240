"""The tare and the resultant: one piece of code for the rig's driver and the simulator.

At stage the driver averages a number of frames at no contact, per taxel, and subtracts
that baseline from every later reading (:func:`tare_offsets`, :func:`apply_tare`). The
tared readings are signed: noise about an unloaded taxel's zero goes both ways, and the
resultant the controller uses is their plain sum (:func:`taxel_resultant`). Clipping each
taxel at zero before summing, as catchctl's simulator once did, biases the resultant by
``n · σ/√(2π)`` (+0.22 N for 127 taxels at σ = 0.005 N with 0.01 N rounding) with
nothing touching; the signed sum is unbiased at zero load and under load, its sd is
``√n · σ_taxel``. Pure numerics.
"""

from __future__ import annotations

import numpy as np

from catchctl.errors import InputError

__all__ = ["activation", "apply_tare", "tare_offsets", "taxel_resultant"]


def tare_offsets(frames: np.ndarray | list[np.ndarray]) -> np.ndarray:
    """Per-taxel baseline: the mean of raw readings taken at no contact.

    Parameters
    ----------
    frames : array_like, shape (k, n)
        ``k ≥ 1`` raw frames of ``n`` taxels (N or board counts).

    Returns
    -------
    ndarray, shape (n,)
    """
    a = np.asarray(frames, dtype=float)
    if a.ndim != 2 or a.shape[0] < 1:
        raise InputError(
            f"the tare needs at least one frame of taxel readings, got shape {a.shape}"
        )
    return a.mean(axis=0)


def apply_tare(raw: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Tared readings ``raw − offsets`` (signed; the same unit as ``raw``)."""
    return np.asarray(raw, dtype=float) - np.asarray(offsets, dtype=float)


def taxel_resultant(tared: np.ndarray) -> float:
    """Resultant normal force of tared taxel readings: their signed sum, N."""
    return float(np.sum(tared))


def activation(tared: np.ndarray, threshold_n: float) -> np.ndarray:
    """Taxels whose tared reading is strictly above the activation threshold."""
    return np.asarray(tared, dtype=float) > threshold_n
