"""Excitation programs: force programs ``F(t)`` (N) inside a material's safe range.

Every program starts from rest with a smooth raised-cosine fade-in (so ``f`` and ``f_t``
are continuous and bounded, and the first frame is the sample at rest), stays between
``floor_fraction`` and ``ceiling_fraction`` of the material's ``max_force_n`` (≤ 70 %
by default), and is C¹ everywhere: steps are smoothed over ``smooth_s ≥ 50 ms`` and the
ramps' corners are rounded, so a 60 Hz first-order hold stays accurate (filters.py).

Kinds
    ``constant``  fade in to one level, then hold. Its identification window starts once
                  the level is reached, so inside the window ``f_t ≡ 0``: a creep test,
                  which leaves ``a2`` (the force-rate gain) unexcited.
    ``step``      a staircase of seeded random levels, transitions smoothed.
    ``ramp``      a triangle wave between two levels with rounded corners.
    ``multisine`` a sum of cosines, log-spaced over the band, Schroeder phases.
    ``chirp``     a logarithmic sweep over the band (scipy.signal.chirp).

Pure numerics: programs are plain functions of time.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import chirp

from catchctl.core.names import DEFAULT_EXCITATION_SEQUENCE, EXCITATION_KINDS
from catchctl.errors import InputError
from catchctl.model.material import Material

__all__ = [
    "DEFAULT_SEQUENCE",
    "KINDS",
    "ExcitationProgram",
    "default_band",
    "make_program",
    "program_sequence",
]

KINDS: tuple[str, ...] = EXCITATION_KINDS
DEFAULT_SEQUENCE: tuple[str, ...] = DEFAULT_EXCITATION_SEQUENCE
"""Kinds used, in turn, by ``calibrate --runs N``."""

_MIN_SMOOTH_S = 0.05
_N_SINES = 8


def _multisine(t: np.ndarray, lo: float, hi: float) -> np.ndarray:
    freqs = np.geomspace(lo, hi, _N_SINES)
    k = np.arange(1, _N_SINES + 1)
    phases = -np.pi * k * (k - 1) / _N_SINES  # Schroeder phases: a low crest factor
    return np.cos(2 * np.pi * freqs[:, None] * t[None, :] + phases[:, None]).sum(0)


@functools.lru_cache(maxsize=64)
def _multisine_peak(lo: float, hi: float, duration_s: float) -> float:
    return float(np.max(np.abs(_multisine(np.linspace(0.0, duration_s, 20001), lo, hi))))


def _fade(t: np.ndarray, ramp_s: float) -> np.ndarray:
    """0 → 1 raised cosine over ``[0, ramp_s]``, C¹."""
    u = np.clip(t / ramp_s, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * u))


@dataclass(frozen=True)
class ExcitationProgram:
    """A force program and its identification window.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    duration_s : float
        Length of the run, s.
    low_n, high_n : float
        The range the program moves in after its fade-in, N.
    band_hz : tuple of float
        (lowest, highest) frequency of the multisine / chirp, or the rate of the steps
        and ramps (``1/high`` is the shortest hold), Hz.
    ramp_s : float
        Fade-in time, s.
    smooth_s : float
        Transition time of steps, s.
    seed : int
        Seed of the step levels.
    """

    kind: str
    duration_s: float
    low_n: float
    high_n: float
    band_hz: tuple[float, float]
    ramp_s: float = 0.5
    smooth_s: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"unknown excitation {self.kind!r}; use one of {', '.join(KINDS)}")
        if not (math.isfinite(self.duration_s) and self.duration_s > self.ramp_s > 0):
            raise InputError("an excitation needs duration > fade-in time > 0")
        if not (0 <= self.low_n <= self.high_n) or not math.isfinite(self.high_n):
            raise InputError(
                f"excitation range must satisfy 0 <= low <= high, got "
                f"{self.low_n!r}..{self.high_n!r}"
            )
        lo, hi = self.band_hz
        if not (0 < lo <= hi):
            raise InputError(f"excitation band must satisfy 0 < low <= high, got {self.band_hz}")
        if self.smooth_s < _MIN_SMOOTH_S:
            raise InputError(f"step smoothing must be >= {_MIN_SMOOTH_S} s")

    @property
    def window_start_s(self) -> float:
        """Start of the identification window: after the fade-in for ``constant``, else 0."""
        return self.ramp_s if self.kind == "constant" else 0.0

    def describe(self) -> dict[str, object]:
        """Plain data for logs."""
        d = asdict(self)
        d["band_hz"] = list(self.band_hz)
        d["window_start_s"] = self.window_start_s
        return d

    def _shape(self, t: np.ndarray) -> np.ndarray:
        """The program's variation in [0, 1] before scaling to [low, high]."""
        lo, hi = self.band_hz
        if self.kind == "constant":
            return np.ones_like(t)
        if self.kind == "multisine":
            return 0.5 * (1 + _multisine(t, lo, hi) / _multisine_peak(lo, hi, self.duration_s))
        if self.kind == "chirp":
            s = chirp(t, f0=lo, t1=self.duration_s, f1=hi, method="logarithmic", phi=-90)
            return 0.5 * (1 + s)
        if self.kind == "ramp":
            period = 1.0 / lo
            rounding = 0.05
            return 0.5 + np.arcsin((1 - rounding) * np.sin(2 * np.pi * t / period)) / (
                2 * math.asin(1 - rounding)
            )
        # step: seeded random levels, held 1/hi .. 1/lo s, raised-cosine transitions
        rng = np.random.default_rng(self.seed)
        edges = [0.0]
        while edges[-1] < self.duration_s:
            edges.append(edges[-1] + rng.uniform(1.0 / hi, 1.0 / lo))
        levels = rng.uniform(0.0, 1.0, len(edges))
        levels[0] = 1.0
        out = np.full_like(t, levels[0])
        for e, a, b in zip(edges[1:], levels[:-1], levels[1:], strict=False):
            out += (b - a) * _fade(t - e, self.smooth_s)
        return out

    def force(self, t: float | np.ndarray) -> np.ndarray | float:
        """The commanded force at time(s) ``t``, N."""
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        value = self.low_n + (self.high_n - self.low_n) * np.clip(self._shape(tt), 0.0, 1.0)
        if self.kind == "constant":
            value = np.full_like(tt, self.high_n)
        out = _fade(tt, self.ramp_s) * value
        out = np.where(tt < 0, 0.0, out)
        return float(out[0]) if scalar else out


def default_band(material: Material, frame_rate_hz: float) -> tuple[float, float]:
    """A frequency band that excites the material's dynamics and that the frames resolve.

    The top is five times the material's creep corner ``1/(2π τ_c)``, at least 2 Hz, and
    at most a fifteenth of the frame rate (so the first-order hold resolves it); the
    bottom is a thirtieth of the top, at least 0.1 Hz. ``τ_c`` is the time of the
    material's viscous path: the contact layer's ``γ = a2/a1`` under the contact-layer
    reading, ``−1/λ`` under the face-traction reading (docs/model.md §1).
    """
    th = material.theta
    tau_c = th.a2 / th.a1 if material.contact_layer_mm is not None else -1.0 / th.lam
    corner = 1.0 / (2 * math.pi * tau_c)
    top = min(frame_rate_hz / 15.0, max(2.0, 5.0 * corner))
    return (max(0.1, top / 30.0), top)


def make_program(
    kind: str,
    material: Material,
    duration_s: float,
    frame_rate_hz: float,
    *,
    seed: int = 0,
    ceiling_fraction: float = 0.7,
    floor_fraction: float = 0.1,
    band_hz: tuple[float, float] | None = None,
) -> ExcitationProgram:
    """A program of ``kind`` scaled to ``material``'s safe range.

    Raises
    ------
    InputError
        A ceiling above 70 % of the material's maximum force, or an empty range.
    """
    if not 0 < ceiling_fraction <= 0.7:
        raise InputError(
            f"excitation ceiling must be in (0, 0.7] of max force, got {ceiling_fraction!r}"
        )
    if not 0 <= floor_fraction < ceiling_fraction:
        raise InputError("excitation floor must be >= 0 and below the ceiling")
    fmax = material.limits.max_force_n
    high = ceiling_fraction * fmax
    low = floor_fraction * fmax
    if kind == "constant":
        low = high = 0.5 * (low + high)
    band = band_hz or default_band(material, frame_rate_hz)
    ramp = min(0.5, 0.25 * duration_s)
    return ExcitationProgram(kind, duration_s, low, high, band, ramp_s=ramp, seed=seed)


def program_sequence(
    n: int, material: Material, duration_s: float, frame_rate_hz: float, seed: int = 0
) -> list[ExcitationProgram]:
    """``n`` different programs: multisine, chirp, step, ramp, then again with new seeds."""
    if n < 1:
        raise InputError(f"--runs must be >= 1, got {n}")
    out = []
    for i in range(n):
        kind = DEFAULT_SEQUENCE[i % len(DEFAULT_SEQUENCE)]
        out.append(make_program(kind, material, duration_s, frame_rate_hz, seed=seed + i))
    return out
