"""Batch least squares on the stacked regression, and a covariance that holds for it.

The reference estimate beside the online one (model.md §3): the same rows, the same
filter, the same weights — the minimiser of

    Σ_g w_g ∫ Σ_{rows in g} (y − ψᵀθ)² dt,     g ∈ {rows without force, force rows},

computed from the per-step sums the observer accumulates (:class:`BlockStep`), with the
group weights ``w_g = 1/σ̂²_g`` iterated to a fixed point (feasible weighted least
squares).

Why not ``σ̂²(ΨᵀΨ)⁻¹``
    Rows are not independent: neighbouring nodes share a frame, consecutive frames share
    the filter's memory (``1/L′`` s), and the force noise enters the regressor itself.
    The covariance is therefore a *sandwich* with a block structure over time (a HAC
    estimator with non-overlapping blocks, as in the block bootstrap):

        Cov θ̂ = A⁻¹ (c Σ_b s_b s_bᵀ) A⁻¹,   A = Σ_g w_g ∫ψψᵀ,   s_b = Σ_{t∈b} Σ_g w_g ψ(y − ψᵀθ̂),

    with blocks ``b`` of ``block_s`` seconds within each run (longer than the
    residuals' correlation time), ``c = B/(B − p)`` the small-sample factor for ``B``
    blocks and ``p = 4`` parameters, and intervals from Student's ``t`` with ``B − p``
    degrees of freedom. Correlation across rows and within a block is left free; only
    blocks are taken as independent. ``docs/calibration.md`` reports the measured
    coverage.

Discretisation term
    The filter is exact for piecewise-linear signals; for smooth signals sampled at a
    frame period ``T`` the estimate carries an ``O(T²)`` interpolation bias that noise
    statistics cannot see. :func:`discretisation_error` estimates it from the fit on
    every other frame (period ``2T``): ``(θ̂_T − θ̂_{2T})/3`` is the Richardson estimate of
    the bias; its magnitude is added to the interval half-widths (conservatively, in
    full, not in quadrature).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from catchctl.core.defaults import BLOCK_S
from catchctl.identification.observer import (
    BlockStep,
    corrected_gramian,
    group_weights,
    live_columns,
    solve_normal,
)

__all__ = [
    "DEFAULT_BLOCK_S",
    "BatchResult",
    "batch_least_squares",
    "combine_discretisation",
    "discretisation_error",
    "sampling_error",
]

DEFAULT_BLOCK_S = BLOCK_S
"""Default length of the covariance's time blocks, s."""

_P = 4
_MAX_WEIGHT_ITERATIONS = 30


@dataclass
class BatchResult:
    """Batch least squares with its covariance.

    Attributes
    ----------
    theta : ndarray, shape (4,)
        θ̂ = (ε, a1, a2, λ).
    covariance : ndarray, shape (4, 4)
        Block-sandwich covariance of θ̂.
    naive_covariance : ndarray, shape (4, 4)
        ``σ̂² A⁻¹`` as if the rows were independent (kept to show how wrong it is).
    halfwidth : ndarray, shape (4,)
        Half-width of the 95 % intervals (statistical part, plus the discretisation
        term once :func:`combine_discretisation` has been applied).
    dof : int
        Degrees of freedom of the ``t`` quantile (blocks − parameters).
    n_blocks : int
        Time blocks.
    weights : ndarray, shape (2,)
        Group weights ``w_g`` (normalised).
    gramian : ndarray, shape (4, 4)
        ``A = Σ_g w_g (∫ψψᵀ − N_g)``: the noise-corrected information (PSD).
    residual_rms : ndarray, shape (2,)
        RMS residual per group at θ̂.
    excited : ndarray of bool, shape (4,)
        Parameters with any excitation at all (the others are held at 0).
    discretisation : ndarray, shape (4,)
        The discretisation term (0 until :func:`combine_discretisation`).
    """

    theta: np.ndarray
    covariance: np.ndarray
    naive_covariance: np.ndarray
    halfwidth: np.ndarray
    dof: int
    n_blocks: int
    weights: np.ndarray
    gramian: np.ndarray
    residual_rms: np.ndarray
    excited: np.ndarray
    discretisation: np.ndarray

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors (block sandwich)."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    @property
    def interval(self) -> np.ndarray:
        """95 % intervals, shape (4, 2)."""
        return np.stack([self.theta - self.halfwidth, self.theta + self.halfwidth], axis=1)


_KEYS = ("gram", "score", "yy", "rows", "noise")


def _sums(steps: Sequence[BlockStep]) -> dict[str, np.ndarray]:
    out = {
        "gram": np.zeros((2, _P, _P)),
        "score": np.zeros((2, _P)),
        "yy": np.zeros(2),
        "rows": np.zeros(2),
        "noise": np.zeros((2, _P, _P)),
    }
    for s in steps:
        for k in _KEYS:
            out[k] += s.rows * s.dt if k == "rows" else getattr(s, k)
    return out


def batch_least_squares(
    steps: Sequence[BlockStep],
    block_s: float = DEFAULT_BLOCK_S,
    weighting: bool = True,
    ridge: float = 0.0,
    level: float = 0.95,
) -> BatchResult:
    """Weighted least squares on the stacked data, corrected for errors in variables.

    Parameters
    ----------
    steps : sequence of BlockStep
        Every block's per-step sums (``AdaptiveObserver.steps``), all runs.
    block_s : float
        Length of the time blocks of the covariance, s.
    weighting : bool
        Iterate the group weights to a fixed point (else equal weights).
    ridge : float
        Relative ridge (0: plain least squares).
    level : float
        Confidence level of the intervals.
    """
    if not steps:
        raise ValueError("no data: the runs gave no regression rows")
    if not (np.isfinite(block_s) and block_s > 0):
        raise ValueError(f"covariance block length must be > 0 s, got {block_s!r}")
    acc = _sums(steps)
    live = live_columns(acc["gram"])
    theta, w = _weighted_solution(acc, live, weighting, ridge)
    _, rms = group_weights(theta, acc["gram"], acc["score"], acc["yy"], acc["rows"])
    a_raw = np.tensordot(w, acc["gram"] - acc["noise"], axes=1)
    a = corrected_gramian(w, acc["gram"], acc["noise"])
    excited = live & (np.abs(np.diag(a_raw)) > 0)
    sb = _block_scores(steps, w, theta, block_s)
    cov, naive, dof = _covariances(sb, np.flatnonzero(excited), a_raw, steps, rms)
    quantile = float(stats.t.ppf(0.5 + level / 2, dof))
    half = quantile * np.sqrt(np.maximum(np.diag(cov), 0.0))
    return BatchResult(
        theta=theta,
        covariance=cov,
        naive_covariance=naive,
        halfwidth=half,
        dof=dof,
        n_blocks=sb.shape[0],
        weights=w,
        gramian=a,
        residual_rms=rms,
        excited=excited,
        discretisation=np.zeros(_P),
    )


def _weighted_solution(
    acc: dict[str, np.ndarray], live: np.ndarray, weighting: bool, ridge: float
) -> tuple[np.ndarray, np.ndarray]:
    """θ̂ and the group weights, iterated to a fixed point when ``weighting`` (feasible
    weighted least squares on the noise-corrected Gramians)."""
    w = np.where(acc["rows"] > 0, 1.0, 0.0)
    w = w / w.sum()
    theta = np.zeros(_P)

    def solve(weights: np.ndarray) -> np.ndarray:
        a = np.tensordot(weights, acc["gram"] - acc["noise"], axes=1)
        return solve_normal(a, weights @ acc["score"], np.zeros(_P), ridge, live)

    for _ in range(_MAX_WEIGHT_ITERATIONS if weighting else 1):
        new = solve(w)
        done = np.allclose(new, theta, rtol=1e-12, atol=0.0)
        theta = new
        if not weighting:
            break
        w, _ = group_weights(theta, acc["gram"], acc["score"], acc["yy"], acc["rows"])
        if done:
            break
    return solve(w), w


def _block_scores(
    steps: Sequence[BlockStep], w: np.ndarray, theta: np.ndarray, block_s: float
) -> np.ndarray:
    """Block scores ``s_b = Σ_g w_g (score_g − (gram_g − N_g) θ)`` over each run's time
    blocks, one row a block."""
    blocks: dict[tuple[int, int], np.ndarray] = {}
    start: dict[int, float] = {}
    for s in steps:
        t0 = start.setdefault(s.block, s.t - s.dt)
        key = (s.block, int((s.t - t0 - 0.5 * s.dt) // block_s))
        contrib = w @ (s.score - (s.gram - s.noise) @ theta)
        acc_b = blocks.get(key)
        blocks[key] = contrib if acc_b is None else acc_b + contrib
    return np.array(list(blocks.values()))


def _covariances(
    sb: np.ndarray,
    idx: np.ndarray,
    a_raw: np.ndarray,
    steps: Sequence[BlockStep],
    rms: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int]:
    """The block-sandwich and the naive (independent rows) covariance of the excited
    columns ``idx`` (∞ elsewhere), and the sandwich's degrees of freedom."""
    n_blocks = sb.shape[0]
    p = idx.size
    dof = max(n_blocks - p, 1)
    cov = np.full((_P, _P), np.inf)
    naive = np.full((_P, _P), np.inf)
    if p:
        meat = sb[:, idx].T @ sb[:, idx] * (n_blocks / dof)
        ainv = np.linalg.pinv(a_raw[np.ix_(idx, idx)])
        cov[np.ix_(idx, idx)] = ainv @ meat @ ainv.T
        # rows as independent samples of variance σ̂²_g: Cov = dt̄ c A⁻¹
        mean_dt = float(np.mean([s.dt for s in steps]))
        live = rms > 0
        c = 1.0 / float(np.sum(1.0 / rms[live] ** 2)) if live.any() else np.inf
        naive[np.ix_(idx, idx)] = mean_dt * c * ainv
    return cov, naive, dof


def discretisation_error(theta_full: np.ndarray, theta_half_rate: np.ndarray) -> np.ndarray:
    """Richardson estimate of the ``O(T²)`` sampling bias: ``|θ̂_T − θ̂_{2T}| / 3``."""
    return np.abs(np.asarray(theta_full) - np.asarray(theta_half_rate)) / 3.0


def sampling_error(
    theta_full: np.ndarray, theta_half_rate: np.ndarray, theta_third_rate: np.ndarray
) -> np.ndarray:
    """The sampling bias when its order is not known to be two.

    :func:`discretisation_error` assumes the ``O(T²)`` regime. A mode faster than the
    frame rate (the contact layer's, docs/model.md §8) leaves the fit outside it, and the
    Richardson estimate with ``p = 2`` is then too small. Here the order is read off three
    rates, per parameter: ``(θ̂_{2T} − θ̂_{3T})/(θ̂_T − θ̂_{2T}) = (3^p − 2^p)/(2^p − 1)``
    (5/3 for ``p = 2``, 1 for ``p = 1``). A ratio in that range gives
    ``|θ̂_T − θ̂_{2T}|/(2^p − 1)``; a ratio that no order in [1, 2] explains (the estimates
    not monotone in ``T``: no asymptotic regime yet) gives the first-order bound of the
    widest pair, ``max(|θ̂_T − θ̂_{2T}|, |θ̂_T − θ̂_{3T}|/2)``.
    """
    t1, t2, t3 = (
        np.asarray(v, dtype=float) for v in (theta_full, theta_half_rate, theta_third_rate)
    )
    d12, d23 = t1 - t2, t2 - t3
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(d12 != 0, d23 / d12, np.nan)
    orders = np.linspace(1.0, 2.0, 101)
    model = (3.0**orders - 2.0**orders) / (2.0**orders - 1.0)
    slack = 1e-9  # the end points themselves (p = 1, 2) up to round-off
    regular = (
        np.isfinite(ratio) & (ratio >= model[0] * (1 - slack)) & (ratio <= model[-1] * (1 + slack))
    )
    p = np.interp(np.where(regular, ratio, 1.0), model, orders)
    richardson = np.abs(d12) / (2.0**p - 1.0)
    first_order = np.maximum(np.abs(d12), np.abs(t1 - t3) / 2.0)
    return np.where(regular, richardson, first_order)


def combine_discretisation(result: BatchResult, term: np.ndarray) -> BatchResult:
    """Add the discretisation term to the interval half-widths (in full)."""
    term = np.where(np.isfinite(term), np.abs(term), 0.0)
    result.discretisation = term
    result.halfwidth = result.halfwidth + term
    return result
