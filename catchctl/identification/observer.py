"""The paper's adaptive observer on stacked rows of current and replayed runs.

Paper section "Observer-Based Parameter Identification", eqs. (regressor1), (Psi),
(theta); model.md §3. With ``Ψ ∈ R^{4×m}`` the regressor of ``m`` stacked rows (every row
of every run, current and historical, at the same instant),

    ψ_t = −L′ψ + Ψ,                                   (regressor1)
    φ̂_t = Ψᵀθ̂ + L(φ − φ̂),   L = L′ + ψᵀKψ,            (Psi)
    θ̂_t = Kψ(φ − φ̂).                                  (theta)

Exact solution of the observer
    With ``F`` the filter ``1/(s + L′)`` let ``y = F[φ_t] = φ − e^{−L′τ}φ(t0) − L′F[φ]``
    (filters.py: no derivative is taken) and ``χ = φ − y``. Then ``ν = φ̂ − χ − ψᵀθ̂``
    obeys ``ν_t = −L′ν`` for *any* gain ``K(t)``, so

        φ̂(t) = χ(t) + ψ(t)ᵀθ̂(t) + e^{−L′τ}(φ̂(t0) − φ(t0)),
        φ − φ̂ = y − ψᵀθ̂ − ν,                θ̂_t = Kψ(y − ψᵀθ̂ − ν).

    The observer state is therefore not integrated step by step (that would put an
    integrator's error into ``φ − φ̂`` and from there into θ̂); it is evaluated in closed
    form from the FOH-exact filter states. ``ν`` is the paper's ``η = φ̃ − ψᵀθ̃``
    (``η_t = −L′η``). The test suite integrates the paper's equations as written with a
    stiff ODE solver and compares.

Pre-filter (``order = 2``, the default)
    The observer runs on the pre-filtered measurement ``x = F[φ]``, for which
    ``x_t = F[Ψ]ᵀθ + e^{−L′τ}φ(t0)``: the same equations with ``Ψ → F[Ψ]`` (and a known
    input), so the regressor becomes ``ψ = F²[Ψ]``. Why: the ``f_t`` column of the
    first-order filter is ``F[f_t] = f − L′F[f]``, which passes the force sensor's white
    noise unattenuated into the regressor; with the pre-filter it is
    ``F[f] − L′F²[f]``, whose noise variance is ~``T/(4L′)`` of the raw one (1/500 at
    60 Hz, ``L′ = 2``). ``order = 1`` is the paper's filter as written.

The gain K (the paper leaves ``K > 0`` free)
    ``"least-squares"`` (default): ``K = P = Ω⁻¹``, ``Ω_t = −βΩ + ψWψᵀ`` — the
    least-squares gain with forgetting ``β`` (0 by default: θ is constant during a
    calibration), rows weighted by their group's inverse noise variance ``W``. In
    information form ``d(Ωθ̂)/dt = −βΩθ̂ + ψW(y − ν)``; over a sample interval with the
    regressor held at its exact sample value this integrates exactly to
    ``Ω⁺ = e^{−βT}Ω + T ψWψᵀ``, ``ω⁺ = e^{−βT}ω + T ψW(y − ν)``, ``θ̂ = Ω⁻¹ω``, started
    from an equivariant ridge ``ρ diag Ω`` (no units, no prior guess). It converges at
    the rate of the data whatever the conditioning of ``∫ψψᵀ``.
    ``"gradient"``: the paper's constant gain, normalised,
    ``K = k0 S²/(1 + tr(SψψᵀS))`` with ``S`` the running inverse column RMS, integrated
    exactly over each interval with the regressor held
    (``θ̂⁺ = θ̂ + S V diag((1 − e^{−μT})/μ) Vᵀ S k (r − Rθ̂)``: unconditionally stable). Its
    error decays like ``exp(−k0 μ_min t / tr)``: slow for an ill-conditioned regressor,
    which is why least squares is the default (bench/bench_observer.py measures both).

Errors in variables
    When the force comes from noisy taxels, the noise sits in the regressor columns
    ``f``, ``f_t`` and least squares is biased towards 0 (attenuation: ``E[ΣψψᵀΔt] =
    ∫ψ₀ψ₀ᵀ + N``). Given the force noise variance per sample and row (the regressor's
    noise model), the expected noise Gramian ``N`` is propagated exactly through the
    FOH filter (one small covariance recursion per block: the rows share the filter, so
    their covariances add) and subtracted — the method-of-moments correction of errors in
    variables (Fuller 1987). ``∫ψψᵀ − N`` estimates the Gramian of the noise-free
    regressor, which is also what the persistence-of-excitation figures are computed on,
    so a column that carries only noise is not mistaken for excitation.

Cost per frame: one sparse Laplacian and two small Gram products per block; the
``m × m`` matrix ``ψᵀKψ`` is never formed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from catchctl.core.defaults import FILTER_RATE_PER_S
from catchctl.identification.filters import (
    FohFilter,
    foh_discretise,
    initial_condition_weight,
)
from catchctl.identification.regressor import FieldRegressor, RegressorSample

__all__ = [
    "DEFAULT_FILTER_ORDER",
    "DEFAULT_FILTER_RATE",
    "GAINS",
    "AdaptiveObserver",
    "BlockStep",
    "ObserverHistory",
    "RowBlock",
    "corrected_gramian",
    "group_weights",
    "live_columns",
    "solve_normal",
]

DEFAULT_FILTER_RATE = FILTER_RATE_PER_S
"""Default filter pole L′, 1/s (docs/calibration.md: the errors-in-variables trade-off)."""
DEFAULT_FILTER_ORDER = 2
"""Default filter chain length: the paper's filter after a first-order pre-filter."""

GAINS: tuple[str, ...] = ("least-squares", "gradient")
Gain = Literal["least-squares", "gradient"]

_RELATIVE_NOISE_FLOOR = 1e-14
_MAX_WEIGHT_RATIO_INV = 1e-8
_DEAD_COLUMN = 1e-20
_FORCE_COLUMNS = np.ix_([1, 2], [1, 2])


@dataclass
class BlockStep:
    """What one block (one run's rows) contributed over one sample interval.

    The rows fall in two groups — ``0``: rows without force (the layers below the
    face), ``1``: the force rows — because their noise differs by orders of magnitude.
    Every sum is multiplied by the interval ``dt`` (a rectangle rule on the exact
    samples), so that ``Σ gram ≈ ∫ψψᵀ dt``.

    Attributes
    ----------
    gram : ndarray, shape (2, 4, 4)
        ``Σ ψψᵀ dt`` per group.
    score : ndarray, shape (2, 4)
        ``Σ ψ(y − ν) dt``.
    yy : ndarray, shape (2,)
        ``Σ (y − ν)² dt``.
    rows : ndarray, shape (2,)
        Rows per group.
    noise : ndarray, shape (2, 4, 4)
        Expected contribution of the force noise to ``gram`` (errors in variables).
    """

    block: int
    t: float
    dt: float
    gram: np.ndarray
    score: np.ndarray
    yy: np.ndarray
    rows: np.ndarray
    noise: np.ndarray


class _NoisePropagator:
    """Covariance of the force noise through the FOH filter chain, summed over rows.

    The chain state ``s`` of a row, its last sample ``x`` and its first sample ``x0``
    (which enters ψ₃'s initial-condition term) move as
    ``(s, x, x0)⁺ = Ã (s, x, x0) + b̃ n⁺`` with ``Ã = [[A_d, b₀, 0], [0, 0, 0], [0, 0, 1]]``,
    ``b̃ = (b₁, 1, 0)``. All rows share ``Ã``, so their summed covariance obeys
    ``P⁺ = Ã P Ãᵀ + v⁺ b̃b̃ᵀ`` with ``v`` the summed per-row variance of the new sample;
    the noise of ``(ψ₂, ψ₃) = (Fⁿf, F^{n−1}f − w(τ) f(t0) − L′Fⁿf)`` is ``C(τ)ᵀPC(τ)``.
    """

    def __init__(self, rate: float, order: int, v0: float) -> None:
        self.rate, self.order = rate, order
        n = order
        self.p = np.zeros((n + 2, n + 2))
        self.p[n:, n:] = v0  # x = x0 = the first sample
        c = np.zeros((n + 2, 2))
        c[n - 1, 0] = 1.0
        if n > 1:
            c[n - 2, 1] = 1.0
        else:
            c[n, 1] = 1.0
        c[n - 1, 1] -= rate
        self.c = c
        self.elapsed = 0.0
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _matrices(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        key = round(float(dt) * 1e12)
        hit = self._cache.get(key)
        if hit is None:
            n = self.order
            a_d, b0, b1 = foh_discretise(self.rate, n, dt)
            a = np.zeros((n + 2, n + 2))
            a[:n, :n] = a_d
            a[:n, n] = b0
            a[n + 1, n + 1] = 1.0
            b = np.zeros(n + 2)
            b[:n] = b1
            b[n] = 1.0
            hit = self._cache[key] = (a, np.outer(b, b))
        return hit

    def step(self, dt: float, v_new: float) -> np.ndarray:
        a, bb = self._matrices(dt)
        self.p = a @ self.p @ a.T + v_new * bb
        self.elapsed += dt
        c = self.c
        c[self.order + 1, 1] = -initial_condition_weight(self.rate, self.order, self.elapsed)
        return c.T @ self.p @ c


class RowBlock:
    """Filter states of one run's rows (a block of columns of the stacked ``Ψ``).

    Parameters
    ----------
    regressor : FieldRegressor
        Maps node fields to rows and gives the Laplacian.
    rate : float
        Filter pole ``L′``.
    order : int
        Filter chain length (1: the paper's filter; 2: with the pre-filter).
    first : RegressorSample
        The data at the window start ``t0``: the filters start at rest there, and
        ``φ(t0)``, ``f(t0)`` enter through the initial-condition terms.
    t0 : float
        Window start, s.
    phi_hat0 : ndarray, optional
        The observer's initial state on the rows; default its exact value (``ν ≡ 0``).
    """

    def __init__(
        self,
        regressor: FieldRegressor,
        rate: float,
        order: int,
        first: RegressorSample,
        t0: float,
        phi_hat0: np.ndarray | None = None,
    ) -> None:
        self.regressor = regressor
        self.rate = float(rate)
        self.order = int(order)
        self.t0 = float(t0)
        self.t = float(t0)
        self._phi = FohFilter(rate, first.phi, order)
        self._f = FohFilter(rate, first.force, order)
        n, nf = regressor.n_rows, first.force.size
        self.n_rows, self.n_force = n, nf
        self._face = slice(n - nf, n)
        self._noise = None
        if first.noise_var is not None:
            self._noise = _NoisePropagator(self.rate, self.order, float(np.sum(first.noise_var)))
        self.nu0 = None
        if phi_hat0 is not None:
            self.nu0 = np.asarray(phi_hat0, float) - regressor.rows(first.phi)
        self._rows = np.array([n - nf, nf], dtype=float)
        self._n_inner = n - nf
        zeros = np.zeros(n - nf)
        self._inner = (zeros, zeros, zeros)
        self._facebuf = np.zeros((5, nf))  # ψ1, ψ2, ψ3, ψ4, y − ν on the force rows

    @property
    def elapsed(self) -> float:
        """Time since the window start, s."""
        return self.t - self.t0

    @property
    def psi1(self) -> np.ndarray:
        """``Fⁿ[Δφ]`` on the rows."""
        return np.concatenate([self._inner[0], self._facebuf[0]])

    @property
    def psi4(self) -> np.ndarray:
        """``Fⁿ[φ]`` on the rows."""
        return np.concatenate([self._inner[1], self._facebuf[3]])

    @property
    def y(self) -> np.ndarray:
        """``y − ν``: the regression's left side on the rows."""
        return np.concatenate([self._inner[2], self._facebuf[4]])

    @property
    def psi2(self) -> np.ndarray:
        """``Fⁿ[f]`` on the force rows."""
        return self._facebuf[1]

    @property
    def psi3(self) -> np.ndarray:
        """``Fⁿ[f_t]`` on the force rows."""
        return self._facebuf[2]

    def advance(self, t: float, s: RegressorSample) -> BlockStep:
        """Move the filters to the sample ``s`` at time ``t`` and return its contribution."""
        dt = t - self.t
        if not dt > 0:
            raise ValueError(f"samples must move forward in time (dt = {dt!r})")
        self._phi.step(dt, s.phi)
        self._f.step(dt, s.force)
        self.t = float(t)
        reg = self.regressor
        top = self._phi.top
        fb = self._facebuf
        # y = Fⁿ[φ_t] = F^{n−1}φ − w φ(t0) − L′Fⁿφ (the chain's derivative row); the rows
        # without force are views of the node fields, the force rows are built apart
        y_in, fb[4] = reg.split(self._phi.derivative())
        if self.nu0 is not None:
            decay = math.exp(-self.rate * self.elapsed)  # y − ν
            y_in = y_in - decay * self.nu0[: self._n_inner]
            fb[4] -= decay * self.nu0[self._n_inner :]
        p1_in, fb[0] = reg.split(reg.laplacian(top))  # Fⁿ[Δφ] = Δ Fⁿ[φ]: Δ time-invariant
        p4_in, fb[3] = reg.split(top)
        self._inner = (p1_in, p4_in, y_in)
        fb[1] = self._f.top
        fb[2] = self._f.derivative()
        noise = np.zeros((2, 4, 4))
        if self._noise is not None:
            v = 0.0 if s.noise_var is None else float(np.sum(s.noise_var))
            noise[1][_FORCE_COLUMNS] = self._noise.step(dt, v) * dt
        return self._contribution(dt, noise)

    def _contribution(self, dt: float, noise: np.ndarray) -> BlockStep:
        fb = self._facebuf
        # rows without force: (ψ1, ψ4, y) by six dot products (BLAS's 3×n Gram is slower)
        p1, p4, y = self._inner
        gram = np.zeros((2, 4, 4))
        g0 = gram[0]
        g0[0, 0] = p1 @ p1
        g0[0, 3] = g0[3, 0] = p1 @ p4
        g0[3, 3] = p4 @ p4
        score = np.zeros((2, 4))
        score[0, 0] = p1 @ y
        score[0, 3] = p4 @ y
        yy0 = float(y @ y)
        gface = fb @ fb.T  # (ψ1, ψ2, ψ3, ψ4, y) over the force rows
        gram[1] = gface[:4, :4]
        score[1] = gface[:4, 4]
        gram *= dt
        score *= dt
        yy = np.array([yy0 * dt, gface[4, 4] * dt])
        return BlockStep(0, self.t, dt, gram, score, yy, self._rows, noise)

    def psi(self) -> np.ndarray:
        """The filtered regressor ``ψ`` at the last sample, shape (n_rows, 4)."""
        out = np.zeros((self.n_rows, 4))
        out[:, 0] = self.psi1
        out[self._face, 1] = self.psi2
        out[self._face, 2] = self.psi3
        out[:, 3] = self.psi4
        return out

    def observed(self) -> np.ndarray:
        """The signal the observer tracks on the rows: ``F^{n−1}[φ]`` (φ for order 1)."""
        return self.regressor.rows(self._phi.lower)

    def phi_hat(self, theta_hat: np.ndarray) -> np.ndarray:
        """The observer state ``φ̂ = χ + ψᵀθ̂ + ν`` at the last sample (closed form).

        ``χ = x − y`` with ``x`` the observed signal (:meth:`observed`), so that
        ``x − φ̂ = y − ν − ψᵀθ̂`` is the observer error.
        """
        return self.observed() - self.y + self.psi() @ np.asarray(theta_hat, float)


@dataclass
class ObserverHistory:
    """θ̂(t) and the observer error of every step.

    Attributes
    ----------
    t : list of float
        Step times (time since the window start of the longest-running block), s.
    theta : list of ndarray
        θ̂ after each step.
    error_rms : list of ndarray
        RMS of the observer error ``x − x̂`` per row group (rows without force, force
        rows) at each step, mm.
    signal_rms : list of ndarray
        RMS of the regression's left side ``y`` per row group (the error's scale), mm.
    """

    t: list[float] = field(default_factory=list)
    theta: list[np.ndarray] = field(default_factory=list)
    error_rms: list[np.ndarray] = field(default_factory=list)
    signal_rms: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, θ̂ of shape (K, 4), error RMS over signal RMS of shape (K, 2))."""
        th = np.array(self.theta) if self.theta else np.empty((0, 4))
        err = np.array(self.error_rms) if self.error_rms else np.empty((0, 2))
        sig = np.array(self.signal_rms) if self.signal_rms else np.empty((0, 2))
        rel = np.where(sig > 0, err / np.where(sig > 0, sig, 1.0), 0.0)
        return np.asarray(self.t), th, rel


def group_weights(
    theta: np.ndarray,
    gram: np.ndarray,
    score: np.ndarray,
    yy: np.ndarray,
    rows: np.ndarray,
    noise: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Group weights ``1/σ̂²_g`` (normalised to sum 1) and the groups' RMS residuals.

    ``σ̂²_g`` is the mean squared residual of group ``g`` at ``theta``, from accumulated
    sums (``rows`` already multiplied by time). The regressor noise counts as residual
    (it is what the measured regressor does not explain), so ``noise`` is not
    subtracted here.
    """
    rss = yy - 2 * (score @ theta) + (gram @ theta) @ theta
    if rows[0] > 0 and rows[1] > 0:
        m0 = max(rss[0] / rows[0], _RELATIVE_NOISE_FLOOR * yy[0] / rows[0], 1e-300)
        m1 = max(rss[1] / rows[1], _RELATIVE_NOISE_FLOOR * yy[1] / rows[1], 1e-300)
        top = max(m0, m1) * _MAX_WEIGHT_RATIO_INV  # weights beyond 1e8 : 1 add only round-off
        m0, m1 = max(m0, top), max(m1, top)
        w0, w1 = 1.0 / m0, 1.0 / m1
        total = w0 + w1
        return np.array([w0 / total, w1 / total]), np.sqrt(np.array([m0, m1]))
    live = rows > 0
    safe = np.where(live, rows, 1.0)
    ms = np.where(live, np.maximum(rss, 0.0) / safe, 0.0)
    scale = np.where(live, yy / safe, 0.0)
    ms = np.maximum(ms, _RELATIVE_NOISE_FLOOR * np.maximum(scale, 1e-300))
    w = np.zeros_like(ms)
    if live.any():
        ms[live] = np.maximum(ms[live], _MAX_WEIGHT_RATIO_INV * ms[live].max())
        w[live] = 1.0 / ms[live]
    total = w.sum()
    return (w / total if total > 0 else w), np.where(live, np.sqrt(ms), 0.0)


def corrected_gramian(weights: np.ndarray, gram: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """``Σ_g w_g (∫ψψᵀ − N_g)``: the weighted Gramian of the noise-free regressor.

    The subtraction is clipped so the result stays positive semi-definite (a sampling
    fluctuation must not create negative excitation).
    """
    a = np.tensordot(weights, gram - noise, axes=1)
    a = 0.5 * (a + a.T)
    mu, v = np.linalg.eigh(a)
    if mu.min(initial=0.0) < 0:
        a = (v * np.maximum(mu, 0.0)) @ v.T
    return a


def live_columns(gram: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
    """Parameters whose regressor column is not identically zero, group by group.

    A column is compared with the largest column *of the same group of rows* (same rows,
    no weights), so that weighting and the parameters' units do not matter; round-off
    leaves an exactly unexcited column ~1e-30 below, excitation is far above 1e-20.
    """
    g = np.asarray(gram, float)
    if noise is not None:
        g = g - np.asarray(noise, float)
    out = np.zeros(g.shape[-1], dtype=bool)
    for gg in g.reshape(-1, g.shape[-1], g.shape[-1]):
        d = np.diag(gg)
        top = d.max(initial=0.0)
        if top > 0:
            out |= d > _DEAD_COLUMN * top
    return out


def solve_normal(
    matrix: np.ndarray,
    vector: np.ndarray,
    theta0: np.ndarray,
    ridge: float,
    live: np.ndarray | None = None,
) -> np.ndarray:
    """``θ = (A + ρD)⁻¹(b + ρDθ0)``, ``D = diag A``; unexcited parameters stay at θ0.

    The system is Jacobi-scaled by ``diag A``, which makes the ridge equivariant (a
    parameter's units do not matter) and the solve well conditioned across the
    parameters' magnitudes. Parameters outside ``live`` (default: a positive diagonal)
    are held at θ0.
    """
    ref = np.abs(np.diag(matrix))
    out = np.asarray(theta0, float).copy()
    live = (ref > 0) if live is None else (np.asarray(live, bool) & (ref > 0))
    if not live.any():
        return out
    if live.all():  # the common case, without fancy indexing
        sc = 1.0 / np.sqrt(ref)
        a = matrix * (sc[:, None] * sc[None, :])
        b = vector * sc
        if ridge > 0:
            a.flat[:: ref.size + 1] += ridge
            b = b + ridge * out / sc
        _, x, info = _dposv(a, b)  # Cholesky: the scaled normal matrix is SPD when PE
        if info == 0:
            return x * sc
        try:
            return np.linalg.solve(a, b) * sc
        except np.linalg.LinAlgError:
            return np.linalg.lstsq(a, b, rcond=None)[0] * sc
    idx = np.flatnonzero(live)
    dead = np.flatnonzero(~live)
    sc = 1.0 / np.sqrt(ref[idx])
    a = matrix[np.ix_(idx, idx)] * sc[:, None] * sc[None, :]
    b = (vector[idx] - matrix[np.ix_(idx, dead)] @ out[dead]) * sc
    if ridge > 0:
        a = a + ridge * np.eye(idx.size)
        b = b + ridge * out[idx] / sc
    try:
        sol = np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        sol = np.linalg.lstsq(a, b, rcond=None)[0]
    out[idx] = sol * sc
    return out


class _StepSums(NamedTuple):
    """One observer step's sums over its blocks, per row group."""

    gram: np.ndarray
    score: np.ndarray
    noise: np.ndarray
    yy: np.ndarray
    rows: np.ndarray
    """Rows × dt."""


class AdaptiveObserver:
    """The adaptive observer with stacked rows (module docstring for the equations).

    Parameters
    ----------
    regressor : FieldRegressor
        The rows (node-to-row map and Laplacian).
    rate : float
        Filter pole ``L′`` (1/s).
    order : int
        Filter chain length ``n``: 1 is the paper's filter as written; 2 (default) adds
        the pre-filter (module docstring).
    gain : {"least-squares", "gradient"}
        Choice of ``K``.
    forgetting : float
        ``β`` of the least-squares gain, 1/s (0: none).
    ridge : float
        Relative ridge ``ρ`` of the least-squares start.
    gradient_gain : float
        ``k0`` of the normalised gradient gain, 1/s.
    theta0 : array_like, optional
        Initial θ̂ (default zeros: no prior guess).
    weighting : bool
        Weight the two row groups by the inverse of their residual mean square
        (feasible weighted least squares, re-estimated every step from the accumulated
        sums). The force rows carry the force sensor's noise; unweighted, that noise
        would also move ``ε, λ``, which the other rows fix.
    keep_steps : bool
        Keep every block's per-step sums (for batch least squares and its covariance on
        the same data).
    """

    def __init__(
        self,
        regressor: FieldRegressor,
        rate: float = DEFAULT_FILTER_RATE,
        order: int = DEFAULT_FILTER_ORDER,
        gain: Gain = "least-squares",
        forgetting: float = 0.0,
        ridge: float = 1e-9,
        gradient_gain: float = 50.0,
        theta0: Sequence[float] | None = None,
        weighting: bool = True,
        keep_steps: bool = True,
    ) -> None:
        if gain not in GAINS:
            raise ValueError(f"gain must be one of {GAINS}, got {gain!r}")
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"filter rate L' must be > 0, got {rate!r}")
        if forgetting < 0 or ridge < 0 or gradient_gain <= 0:
            raise ValueError("forgetting and ridge must be >= 0 and the gradient gain > 0")
        self.regressor = regressor
        self.rate = float(rate)
        self.order = int(order)
        self.gain = gain
        self.forgetting = float(forgetting)
        self.ridge = float(ridge)
        self.gradient_gain = float(gradient_gain)
        self.weighting = bool(weighting)
        self.theta0 = np.zeros(4) if theta0 is None else np.asarray(theta0, float).copy()
        self.theta_hat = self.theta0.copy()
        self.acc = {
            "gram": np.zeros((2, 4, 4)),
            "score": np.zeros((2, 4)),
            "yy": np.zeros(2),
            "rows": np.zeros(2),
            "noise": np.zeros((2, 4, 4)),
        }
        self.weights = np.array([0.5, 0.5])
        self._live = np.zeros(4, dtype=bool)
        self._all_live = False
        self.blocks: list[RowBlock] = []
        self.steps: list[BlockStep] = []
        self.history = ObserverHistory()
        self.keep_steps = keep_steps

    def add_block(
        self, first: RegressorSample, t0: float, phi_hat0: np.ndarray | None = None
    ) -> int:
        """Add one run's rows (a block of columns of ``Ψ``); returns its index."""
        self.blocks.append(RowBlock(self.regressor, self.rate, self.order, first, t0, phi_hat0))
        return len(self.blocks) - 1

    @property
    def raw_gramians(self) -> np.ndarray:
        """``∫ψψᵀ`` so far per row group, shape (2, 4, 4): measured, no noise removed."""
        return self.acc["gram"]

    @property
    def noise_sums(self) -> np.ndarray:
        """The rows' expected noise part ``N_g`` so far per row group, shape (2, 4, 4)."""
        return self.acc["noise"]

    @property
    def gramian(self) -> np.ndarray:
        """``Σ_g w_g (∫ψψᵀ − N_g)`` so far: the information the estimate uses."""
        return corrected_gramian(self.weights, self.acc["gram"], self.acc["noise"])

    def step(self, updates: Sequence[tuple[int, float, RegressorSample]]) -> np.ndarray:
        """One step of the stacked observer: every listed block moves to its next sample.

        Parameters
        ----------
        updates : sequence of (block, t, sample)
            The blocks that have a sample at this step (a replayed run that has ended
            simply drops out), with the sample's time (the block's own clock) and data.

        Returns
        -------
        ndarray
            θ̂ after the step.
        """
        if not updates:
            return self.theta_hat
        contribs, dt_max, elapsed = self._advance(updates)
        if self.forgetting > 0:
            keep = math.exp(-self.forgetting * dt_max)
            for v in self.acc.values():
                v *= keep
        new = self._accumulate(contribs)
        if self.keep_steps:
            self.steps.extend(contribs)
        self._update_estimate(new, dt_max, elapsed)
        self._record(new, elapsed)
        return self.theta_hat

    def _advance(
        self, updates: Sequence[tuple[int, float, RegressorSample]]
    ) -> tuple[list[BlockStep], float, float]:
        """Every listed block's step; the longest step and the latest block clock, s."""
        dt_max = 0.0
        elapsed = 0.0
        contribs = []
        for b, t, sample in updates:
            block = self.blocks[b]
            c = block.advance(t, sample)
            c.block = b
            contribs.append(c)
            dt_max = max(dt_max, c.dt)
            elapsed = max(elapsed, block.elapsed)
        return contribs, dt_max, elapsed

    def _accumulate(self, contribs: list[BlockStep]) -> _StepSums:
        """Add the step's sums to the accumulated ones; return the step's."""
        if len(contribs) == 1:
            c = contribs[0]
            new = _StepSums(c.gram, c.score, c.noise, c.yy, c.rows * c.dt)
        else:
            new = _StepSums(
                sum(c.gram for c in contribs),
                sum(c.score for c in contribs),
                sum(c.noise for c in contribs),
                sum(c.yy for c in contribs),
                sum(c.rows * c.dt for c in contribs),
            )
        acc = self.acc
        acc["gram"] += new.gram
        acc["score"] += new.score
        acc["noise"] += new.noise
        acc["yy"] += new.yy
        acc["rows"] += new.rows
        return new

    def _update_estimate(self, new: _StepSums, dt_max: float, elapsed: float) -> None:
        """θ̂ from the accumulated sums (least squares) or the step's (gradient)."""
        acc = self.acc
        if self.weighting and self.theta_hat.any():
            self.weights, _ = group_weights(
                self.theta_hat, acc["gram"], acc["score"], acc["yy"], acc["rows"]
            )
        w = self.weights
        if self.gain == "least-squares":
            # once a column is excited it stays so (without forgetting): check until then
            if not self._all_live or self.forgetting > 0:
                self._live = live_columns(acc["gram"])
                self._all_live = bool(self._live.all())
            g, n = acc["gram"], acc["noise"]
            a = w[0] * (g[0] - n[0]) + w[1] * (g[1] - n[1])
            self.theta_hat = solve_normal(
                a, w @ acc["score"], self.theta0, self.ridge, None if self._all_live else self._live
            )
        else:
            # the paper's law as written: the measured regressor, no noise correction
            self._gradient(w[0] * new.gram[0] + w[1] * new.gram[1], w @ new.score, dt_max, elapsed)

    def _record(self, new: _StepSums, elapsed: float) -> None:
        """θ̂ and the step's error and signal RMS per row group, into :attr:`history`."""
        th = self.theta_hat
        # ||y − ν − ψᵀθ̂||² per row group from the step's sums: no pass over the rows
        sq = new.yy - 2 * (new.score @ th) + (new.gram @ th) @ th
        n = np.where(new.rows > 0, new.rows, np.inf)
        h = self.history
        h.t.append(elapsed)
        h.theta.append(th.copy())
        h.error_rms.append(np.sqrt(np.maximum(sq, 0.0) / n))
        h.signal_rms.append(np.sqrt(np.maximum(new.yy, 0.0) / n))

    def _gradient(self, gram: np.ndarray, score: np.ndarray, dt: float, elapsed: float) -> None:
        d = np.diag(np.tensordot(self.weights, self.acc["gram"], axes=1))
        excited = d > 0
        if not excited.any():
            return
        s = np.zeros(4)
        s[excited] = 1.0 / np.sqrt(d[excited] / max(elapsed, dt))  # inverse column RMS
        r_inst, g_inst = gram / dt, score / dt
        a = s[:, None] * r_inst * s[None, :]
        a = 0.5 * (a + a.T)
        k = self.gradient_gain / (1.0 + np.trace(a))
        mu, v = np.linalg.eigh(k * a)
        mu = np.maximum(mu, 0.0)
        phi = np.where(mu * dt > 1e-12, -np.expm1(-mu * dt) / np.where(mu > 0, mu, 1.0), dt)
        step = s * (v @ (phi * (v.T @ (k * s * (g_inst - r_inst @ self.theta_hat)))))
        self.theta_hat = self.theta_hat + step
