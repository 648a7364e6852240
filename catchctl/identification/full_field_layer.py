"""The full field under the contact-layer reading: θ and the layer ``h`` (layer_fit.py).

The interior rows give ε, λ; the face rows, bilinear in θ, give a1, a2 and ``h``
(Gauss–Newton on the rows' Gramians, docs/model.md §8). θ̂(t) is refitted online every
:data:`_ONLINE_EVERY_S` of data. Pure numerics: no I/O, no clock.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import numpy as np

from catchctl.errors import CalibrationError
from catchctl.identification.batch import sampling_error
from catchctl.identification.field_noise import (
    field_noise_share,
    field_noise_variance,
    measured_field_noise,
    raise_if_noise_swamps,
)
from catchctl.identification.full_field import (
    field_notes,
    field_regressor,
    field_samples,
    window_duration,
)
from catchctl.identification.layer_fit import (
    LayerFit,
    LayerRowBlock,
    LayerStep,
    fit_layer,
    fit_layer_sums,
)
from catchctl.identification.persistence import PEReport, pe_report
from catchctl.identification.result import Identification
from catchctl.identification.run_data import RunData

__all__ = ["identify_field_layer", "layer_full_field"]


_ONLINE_EVERY_S = 0.05


_LAYER_MIN_T2 = 9.0


def _add_steps(a: LayerStep, b: LayerStep) -> LayerStep:
    """The two steps' sums as one (θ̂(t) is refitted on the running total)."""
    return LayerStep(
        a.block,
        b.t,
        a.dt + b.dt,
        a.inner + b.inner,
        a.face + b.face,
        a.noise + b.noise,
        a.rows + b.rows,
        a.inner_noise + b.inner_noise,
        a.face_noise + b.face_noise,
    )


def layer_full_field(
    runs: Sequence[RunData],
    force_source: str,
    filter_rate: float,
    block_s: float,
    every: int,
    noise_var: float,
    gate_n: float | None = None,
    online: bool = False,
) -> tuple[LayerFit, list[LayerStep], tuple[np.ndarray, np.ndarray]]:
    """The contact-layer reading's fit (layer_fit.py), with θ̂(t) when ``online``."""
    grid = runs[0].grid
    reg = field_regressor(runs, force_source, noise_var, gate_n)
    windows, samples = field_samples(runs, reg, every)
    field_var = field_noise_variance(runs)
    blocks = [
        LayerRowBlock(reg, filter_rate, s[0], b, field_noise_var=field_var)
        for b, s in enumerate(samples)
    ]
    steps: list[LayerStep] = []
    hist_t: list[float] = []
    hist: list[np.ndarray] = []
    theta: np.ndarray | None = None
    total: LayerStep | None = None
    next_t = _ONLINE_EVERY_S
    k_max = max(len(w) for w in windows)
    for k in range(1, k_max):
        for b, w in enumerate(windows):
            if k < len(w):
                step = blocks[b].advance(w[k].t - w[0].t, samples[b][k])
                steps.append(step)
                if online:
                    total = step if total is None else _add_steps(total, step)
        now = max(blk.elapsed for blk in blocks)
        if online and total is not None and now >= next_t - 1e-9:
            next_t += _ONLINE_EVERY_S
            try:
                theta = fit_layer_sums(total, grid.hx, theta)
            except (CalibrationError, np.linalg.LinAlgError, ValueError):
                continue  # not excited yet
            hist_t.append(now)
            hist.append(theta.copy())
    fit = fit_layer(steps, grid.hx, block_s)
    return fit, steps, (np.asarray(hist_t), np.array(hist).reshape(-1, 5))


def identify_field_layer(
    runs: Sequence[RunData],
    force_source: str,
    filter_rate: float,
    block_s: float,
    noise_var: float,
    gate_n: float | None = None,
) -> Identification:
    """Full field under the contact-layer reading: θ and the layer ``h`` (layer_fit.py).

    ``gate_n``: read a taxel at or below this force as unloaded (default: the frames'
    activation flags); the intervals' gate term compares with twice the gate.

    Raises
    ------
    CalibrationError
        Too little data for the fit, or (named as such) a declared full-field noise that
        swamps the interior rows.
    """
    fit_at = functools.partial(layer_full_field, runs, force_source, filter_rate, block_s)
    try:
        fit, steps, (hist_t, hist) = fit_at(1, noise_var, gate_n, online=True)
    except CalibrationError as exc:
        raise_if_noise_swamps(runs, "at the frame rate", exc)
        raise
    statistical = fit.halfwidth.copy()
    systematic = _systematic(fit, runs, fit_at, force_source, noise_var, gate_n)
    halfwidth = statistical + systematic
    src = "taxels" if force_source == "taxels" else "field"
    err = np.tile(fit.residual_rms, (max(hist_t.size, 1), 1))
    return Identification(
        channel="field",
        force_source=src,
        theta_online=hist[-1, :4].copy() if hist.size else None,
        theta=fit.theta[:4].copy(),
        halfwidth=halfwidth[:4],
        statistical_halfwidth=statistical[:4],
        systematic=systematic[:4],
        pe=_persistence(fit, runs, filter_rate),
        history_t=hist_t if hist_t.size else np.array([0.0]),
        history_theta=hist[:, :4] if hist.size else fit.theta[None, :4],
        history_error=err,
        identified=np.ones(4, dtype=bool),
        identifiability=(
            "all four parameters and the contact layer h (ε, λ from every node below the "
            "face, a1, a2, h from the contact-face rows where the force acts)"
        ),
        notes=_notes(runs, src, noise_var, block_s, fit, gate_n),
        noise_var=noise_var,
        layer_mm=float(fit.theta[4]),
        layer_halfwidth=float(halfwidth[4]),
        layer=fit,
        field_noise_share=field_noise_share(steps),
    )


def _systematic(
    fit: LayerFit,
    runs: Sequence[RunData],
    fit_at: Callable[..., tuple[LayerFit, list[LayerStep], tuple[np.ndarray, np.ndarray]]],
    force_source: str,
    noise_var: float,
    gate_n: float | None,
) -> np.ndarray:
    """The intervals' systematic part of θ and h: the sampling term, and the gate term
    with taxel forces."""
    try:
        half, _, _ = fit_at(2, noise_var, gate_n)
        third, _, _ = fit_at(3, noise_var, gate_n)
    except CalibrationError as exc:
        # with fewer frames the noise's share of the interior Gramian grows until the
        # corrected Gramian is no longer positive: the sampling term cannot be read
        raise_if_noise_swamps(runs, "no sampling term: at a half or a third of the frame rate", exc)
        raise
    # the layer's mode is faster than a 60 Hz frame rate: the sampling bias's order is
    # read off three rates instead of assumed to be two (batch.sampling_error)
    systematic = sampling_error(fit.theta, half.theta, third.theta)
    if force_source == "taxels":
        gate = 2.0 * (max(r.threshold_n for r in runs) if gate_n is None else gate_n)
        gated, _, _ = fit_at(1, noise_var, gate)
        systematic = systematic + np.abs(fit.theta - gated.theta)
    return systematic


def _persistence(fit: LayerFit, runs: Sequence[RunData], filter_rate: float) -> PEReport:
    """PE of θ with h fitted beside it: the Schur complement of h in the information."""
    info = fit.information
    schur = info[:4, :4] - np.outer(info[:4, 4], info[4, :4]) / max(info[4, 4], 1e-300)
    duration = window_duration(runs)
    # a parameter counts as excited when the data tell it from zero: its t-statistic
    # squared (θ̂/se)² plays the column SNR of the linear rows, at least 3² (an estimate
    # within three standard errors of 0 carries nothing but noise; how well the excited
    # ones are determined is the intervals' verdict); se from the block sandwich, or per
    # sample interval when there are too few blocks
    var = np.diag(fit.covariance)[:4]
    # per-interval blocks ignore the filter's memory (~order/L′ s): inflate by the
    # intervals in one memory length, the effective count of correlated samples
    frames_per_s = max(len(r.window_frames()) for r in runs) / max(duration, 1e-9)
    memory = max(2.0 / filter_rate * frames_per_s, 1.0)
    var = np.where(np.isfinite(var), var, memory * np.diag(fit.step_covariance)[:4])
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = np.where(var > 0, fit.theta[:4] ** 2 / var, np.inf)
    snr = np.where(np.isfinite(snr) | (var > 0), snr, 0.0)
    noise_gram = np.diag(np.diag(schur) / np.where(snr > 0, snr, 1e-300))
    return pe_report(
        schur,
        noise_gram,
        min_snr=_LAYER_MIN_T2,
        duration_s=duration,
        alive=np.ones(4, dtype=bool),
    )


def _notes(
    runs: Sequence[RunData],
    src: str,
    noise_var: float,
    block_s: float,
    fit: LayerFit,
    gate_n: float | None,
) -> list[str]:
    """What the contact-layer reading did: noise, intervals, gate, field noise, rows."""
    notes = field_notes(
        src,
        noise_var,
        "the face rows'",
        fit.n_blocks,
        block_s,
        fit.dof,
        "|θ̂(T) − θ̂(2T)|/(2^p − 1), its order p read off the rates T, 2T, 3T",
    )
    if gate_n is not None and src == "taxels":
        notes.append(
            f"taxels gated at {gate_n:.3g} N (four standard deviations of the tared "
            "reading noise), not at the fingertip's activation threshold, a contact-"
            "detection setting that would truncate the contact's rim"
        )
    declared = math.sqrt(field_noise_variance(runs))
    if declared > 0:
        notes.append(
            f"full-field noise: σ = {declared:.3g} mm per node and frame as declared "
            f"(the data's fourth differences read {measured_field_noise(runs):.3g} mm), "
            "removed from the rows' Gramians: errors-in-variables correction"
        )
    notes.append(
        "contact-layer reading: the interior rows give ε, λ; the face rows, bilinear in "
        "θ, give a1, a2 and the layer h (Gauss–Newton on the rows' Gramians, "
        "docs/model.md §8)"
    )
    return notes
