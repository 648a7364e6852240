"""The tactile fingertip as a rig engineer sees it: what happens between the skin and the
board's numbers (docs/sensing.md, "The fingertip model").

For each frame, from the true per-taxel forces ``F`` (the traction integrated over each
taxel's cell, :class:`~catchctl.sensing.sensor_model.SensorModel`):

1. **skin creep**: ``S = (1 − β) F + β y``, ``y`` a first-order lag of ``F`` with time
   constant ``τ`` (the elastomer's own creep; loading and unloading lag, a hysteresis
   loop under cyclic load, no error at steady state);
2. **crosstalk**: each Delaunay neighbour reads a fraction ``c`` of a taxel's force and
   the taxel loses as much (the sum is conserved);
3. **raw reading**: ``R = S_x + o + d(t) + n``, a per-taxel baseline ``o`` drawn at
   power-up, its random-walk drift ``d`` and white noise ``n``; then rounded to the
   resolution and clipped to ``[0, saturation]`` (a board reports counts ≥ 0);
4. **tare**: the baseline measured at stage (:mod:`catchctl.sensing.tare`, the code the
   hardware driver uses) is subtracted; the result is signed.

The frame clock, latency, jitter and drops are the station's (the simulator applies
them from the same parameters). Pure numerics: state advances only through calls, and
all randomness comes from the passed ``numpy.random.Generator``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse

from catchctl.core.layouts import TaxelLayout
from catchctl.errors import InputError
from catchctl.sensing.contact_area import TaxelTriangulation
from catchctl.sensing.presets import FingertipParams
from catchctl.sensing.tare import apply_tare, tare_offsets

__all__ = ["Fingertip", "crosstalk_matrix"]


def crosstalk_matrix(edges: np.ndarray, n: int, fraction: float) -> sparse.csr_array:
    """``C`` with ``(C F)_i = (1 − c·deg_i) F_i + c Σ_{j ∈ N(i)} F_j`` (columns sum to 1)."""
    e = np.asarray(edges, dtype=int)
    deg = np.bincount(e.ravel(), minlength=n).astype(float)
    rows = np.concatenate([e[:, 0], e[:, 1], np.arange(n)])
    cols = np.concatenate([e[:, 1], e[:, 0], np.arange(n)])
    vals = np.concatenate([np.full(2 * e.shape[0], fraction), 1.0 - fraction * deg])
    return sparse.csr_array(sparse.coo_array((vals, (rows, cols)), shape=(n, n)))


class Fingertip:
    """The stateful fingertip model of one run.

    Parameters
    ----------
    params : FingertipParams
    layout : TaxelLayout
    """

    def __init__(self, params: FingertipParams, layout: TaxelLayout) -> None:
        self.params = params
        self.layout = layout
        n = layout.count
        self.triangulation = TaxelTriangulation.of(layout.positions_mm)
        self._crosstalk = (
            crosstalk_matrix(self.triangulation.edges, n, params.crosstalk)
            if params.crosstalk > 0
            else None
        )
        self._baseline = np.zeros(n)
        self._drift = np.zeros(n)
        self._lag = np.zeros(n)
        self.tare = np.zeros(n)
        self._powered = False

    @property
    def tared(self) -> bool:
        """Whether :meth:`power_up_and_tare` has run."""
        return self._powered

    def _raw(self, forces: np.ndarray, dt_s: float, rng: np.random.Generator | None) -> np.ndarray:
        p = self.params
        f = np.asarray(forces, dtype=float)
        if f.shape != (self.layout.count,):
            raise InputError(f"taxel forces must have shape ({self.layout.count},), got {f.shape}")
        if p.creep_fraction > 0:
            # exact update of the lag for an input held over the step
            a = 1.0 - math.exp(-max(dt_s, 0.0) / p.creep_tau_s)
            self._lag = self._lag + a * (f - self._lag)
            f = (1.0 - p.creep_fraction) * f + p.creep_fraction * self._lag
        if self._crosstalk is not None:
            f = self._crosstalk @ f
        noisy = p.noise_n > 0 or p.drift_n_per_sqrt_s > 0
        if noisy and rng is None:
            raise InputError("a noisy fingertip needs a numpy random Generator (rng)")
        if p.drift_n_per_sqrt_s > 0 and dt_s > 0:
            self._drift = self._drift + rng.normal(
                0.0, p.drift_n_per_sqrt_s * math.sqrt(dt_s), f.shape
            )
        raw = f + self._baseline + self._drift
        if p.noise_n > 0:
            raw = raw + rng.normal(0.0, p.noise_n, f.shape)
        if p.quantum_n > 0:
            raw = np.rint(raw / p.quantum_n) * p.quantum_n
        return np.clip(
            raw, 0.0 if p.offset_mean_n > 0 or p.offset_sd_n > 0 else -np.inf, p.saturation_n
        )

    def power_up_and_tare(self, rng: np.random.Generator | None) -> None:
        """New baselines (a power-up), then the stage tare: ``tare_frames`` frames at no
        contact, one frame period apart, averaged by the driver's code."""
        p = self.params
        n = self.layout.count
        self._baseline = np.full(n, p.offset_mean_n)
        if p.offset_sd_n > 0:
            if rng is None:
                raise InputError("a fingertip with baseline spread needs a numpy random Generator")
            self._baseline = self._baseline + rng.normal(0.0, p.offset_sd_n, n)
        self._drift = np.zeros(n)
        self._lag = np.zeros(n)
        dt = 1.0 / p.rate_hz
        frames = [self._raw(np.zeros(n), dt, rng) for _ in range(p.tare_frames)]
        self.tare = tare_offsets(frames)
        self._powered = True

    def read(
        self, forces: np.ndarray, dt_s: float, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Tared taxel readings (N, signed) for true taxel forces ``forces`` (N).

        ``dt_s`` is the time since the previous reading (or the tare), s: it drives the
        skin's creep and the baseline drift.
        """
        if not self._powered:
            raise InputError("fingertip read before power_up_and_tare()")
        return apply_tare(self._raw(forces, dt_s, rng), self.tare)

    def displacement(
        self, disp_mm: np.ndarray, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Per-taxel displacement with the preset's noise, mm."""
        d = np.asarray(disp_mm, dtype=float)
        if self.params.displacement_noise_mm > 0:
            if rng is None:
                raise InputError("displacement noise needs a numpy random Generator (rng)")
            d = d + rng.normal(0.0, self.params.displacement_noise_mm, d.shape)
        return d
