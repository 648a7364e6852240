"""The fingertip's linear dynamics, inverted on the taxel forces before identification.

The fingertip model (catchctl/sensing/fingertip.py, docs/sensing.md) reads the true
taxel forces ``F`` through two linear, time-invariant operators before its nonlinear
stage (noise, rounding, clipping):

1. the skin's creep, per taxel, ``S_k = (1 − β) F_k + β y_k`` with the lag
   ``y_k = y_{k−1} + a_k (F_k − y_{k−1})``, ``a_k = 1 − exp(−Δt_k/τ)`` (the exact update
   for a force held over the step, as the simulator integrates it);
2. crosstalk, ``R = C S`` with ``C`` the force-conserving neighbour mixing of
   :func:`~catchctl.sensing.fingertip.crosstalk_matrix` on the layout's Delaunay edges.

Both are known from the preset, so both are inverted exactly: ``S = C⁻¹ R`` (``C`` is
strictly diagonally dominant for ``c·deg < ½``, the preset's check ``c ≤ 0.1`` with at most
six neighbours in the M2826 layout gives ``c·deg ≤ 0.12``), then the creep recursion is
solved for ``F_k`` frame by frame. The creep's inverse ``(1 + τs)/(1 + (1 − β)τs)`` is
stable and proper (the creep is minimum phase): it raises white noise by at most
``1/(1 − β)`` (5 % for the realistic preset) at the frame rate and not at all at low
frequency, where the regression filters work.

Inverting instead of filtering the model side (applying the same ``H`` to the
predicted compressions, which commutes with the PDE copy) is a choice: both are exact
for noise-free data; inverting keeps every estimator unchanged (both channels, the
reconstruction, the bootstrap), and the noise it colours is small (above).

The offset and its drift are additive: the tare at stage removes the offset; the drift
(a random walk) is not modelled and is left to the intervals (docs/calibration.md §10,
where its cost is measured). Latency does not enter: a frame is stamped with its
sampling instant (``SensorFrame.t``), and the estimators use the stamps, so jitter and
dropped frames are uneven sample spacing, which the exact first-order-hold filters take
as given. A dropped frame's force is taken on the straight line between its neighbours
inside the creep recursion (an ``O(Δt²)`` error in a term weighed by ``βa ≈ 0.002``).

Pure numerics: no I/O, no clock, no randomness.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from catchctl.core.frames import SensorFrame
from catchctl.core.layouts import TaxelLayout
from catchctl.sensing.contact_area import TaxelTriangulation
from catchctl.sensing.fingertip import crosstalk_matrix
from catchctl.sensing.presets import FingertipParams
from catchctl.sensing.tare import activation, taxel_resultant

__all__ = ["FingertipInverse"]


class FingertipInverse:
    """Undo a fingertip preset's creep and crosstalk on recorded taxel forces.

    Parameters
    ----------
    params : FingertipParams
        The preset the runs were recorded with.
    layout : TaxelLayout
        The taxel array (its Delaunay edges carry the crosstalk).
    """

    def __init__(self, params: FingertipParams, layout: TaxelLayout) -> None:
        self.params = params
        self.layout = layout
        self._unmix: np.ndarray | None = None
        if params.crosstalk > 0:
            edges = TaxelTriangulation.of(layout.positions_mm).edges
            c = crosstalk_matrix(edges, layout.count, params.crosstalk).toarray()
            self._unmix = np.linalg.inv(c)

    @property
    def active(self) -> bool:
        """Whether the preset has any linear dynamics to invert."""
        return self._unmix is not None or self.params.creep_fraction > 0

    def noise_gain(self) -> float:
        """Factor of a white reading noise's variance at low frequency after the inverse:
        the mean of ``diag(C⁻¹C⁻ᵀ)`` (the creep's inverse has unit gain at DC)."""
        if self._unmix is None:
            return 1.0
        return float(np.mean(np.sum(self._unmix**2, axis=1)))

    def unmix(self, readings: np.ndarray) -> np.ndarray:
        """``C⁻¹ R`` for readings of shape ``(K, n)``, N."""
        r = np.asarray(readings, dtype=float)
        return r if self._unmix is None else r @ self._unmix.T

    def decreep(self, times: np.ndarray, skin: np.ndarray) -> np.ndarray:
        """Solve the skin's creep recursion for the true forces, frame by frame.

        Parameters
        ----------
        times : ndarray, shape (K,)
            Sampling instants, s; the run starts at rest (the lag is 0 at ``times[0]``,
            as after the tare at stage).
        skin : ndarray, shape (K, n)
            The skin's output ``S`` (crosstalk already undone), N.

        Returns
        -------
        ndarray, shape (K, n)
            ``F``, N.
        """
        beta, tau = self.params.creep_fraction, self.params.creep_tau_s
        s = np.asarray(skin, dtype=float)
        if beta <= 0 or s.shape[0] == 0:
            return s.copy()
        period = 1.0 / self.params.rate_hz
        out = np.empty_like(s)
        lag = np.zeros(s.shape[1])
        f_prev = np.zeros(s.shape[1])
        dts = np.diff(np.asarray(times, dtype=float), prepend=float(times[0]))
        for k, dt in enumerate(dts):
            # Samples lost between frames k−1 and k still stepped the skin's lag: take
            # their force on the line from F_{k−1} to F_k; then y = A + B·F_k.
            m = max(round(dt / period), 1) if dt > 0 else 1
            a_sub = 1.0 - math.exp(-dt / m / tau) if dt > 0 else 0.0
            aff, slope = lag, 0.0
            for j in range(1, m + 1):
                w = j / m
                aff = aff + a_sub * ((1 - w) * f_prev - aff)
                slope = slope + a_sub * (w - slope)
            f = (s[k] - beta * aff) / ((1.0 - beta) + beta * slope)
            lag = aff + slope * f
            out[k] = f
            f_prev = f
        return out

    def forces(self, times: np.ndarray, readings: np.ndarray) -> np.ndarray:
        """The true taxel forces, N, from tared readings ``(K, n)`` at ``times``."""
        return self.decreep(times, self.unmix(readings))

    def correct(self, frames: Sequence[SensorFrame]) -> list[SensorFrame]:
        """The frames with their taxel forces corrected, activation (the preset's
        threshold on the corrected force) and resultant recomputed; the rest unchanged."""
        if not self.active or not frames:
            return list(frames)
        t = np.array([f.t for f in frames])
        f = self.forces(t, np.array([fr.taxel_force for fr in frames], dtype=float))
        thr = self.params.threshold_n
        return [
            replace(
                fr,
                taxel_force=f[k],
                activated=activation(f[k], thr),
                resultant_force=taxel_resultant(f[k]),
            )
            for k, fr in enumerate(frames)
        ]
