"""The full field under the face-traction reading: the adaptive observer and batch LS.

Every grid node is a row of the linear regression ``φ_t = εΔφ + a1 f + a2 f_t + λφ``
(paper eqs. regressor1, Psi, theta; regressor.py); the observer (observer.py) runs over
the stacked runs and batch least squares on the same rows (batch.py) is the reference
whose intervals are reported. Pure numerics: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from catchctl.core.frames import SensorFrame
from catchctl.identification.batch import (
    BatchResult,
    batch_least_squares,
    combine_discretisation,
    discretisation_error,
)
from catchctl.identification.observer import AdaptiveObserver, live_columns
from catchctl.identification.persistence import pe_report
from catchctl.identification.regressor import FieldRegressor
from catchctl.identification.result import Identification
from catchctl.identification.run_data import RunData
from catchctl.sensing.sensor_model import SensorModel

__all__ = ["field_notes", "field_regressor", "field_samples", "identify_field", "window_duration"]


def window_duration(runs: Sequence[RunData]) -> float:
    """The longest identification window of the runs, s."""
    return max(r.window_frames()[-1].t - r.window_frames()[0].t for r in runs)


def field_regressor(
    runs: Sequence[RunData], force_source: str, noise_var: float, gate_n: float | None
) -> FieldRegressor:
    """The full field's rows on the runs' grid, the force from ``force_source``."""
    grid = runs[0].grid
    weights = (
        SensorModel(runs[0].layout, grid).force_weights() if force_source == "taxels" else None
    )
    return FieldRegressor(
        grid,
        force_source,  # type: ignore[arg-type]
        weights,
        force_noise_var=noise_var if force_source == "taxels" and noise_var > 0 else None,
        gate_n=gate_n,
    )


def field_samples(
    runs: Sequence[RunData], reg: FieldRegressor, every: int
) -> tuple[list[list[SensorFrame]], list[list[Any]]]:
    """Each run's window frames (every ``every``-th) and the regressor's sample of each."""
    windows = [r.window_frames(every) for r in runs]
    samples = [[reg.sample(f) for f in w] for w in windows]
    for r, s in zip(runs, samples, strict=True):
        if r.window_start_s == 0.0:
            # A run starts at rest: the force there is 0, whatever the taxels' noise reads.
            # (Its noisy reading would enter ψ₃'s initial-condition term, which weighs it
            # by τe^{−L′τ} for seconds.)
            first = s[0]
            s[0] = type(first)(
                first.phi,
                np.zeros_like(first.force),
                None if first.noise_var is None else np.zeros_like(first.force),
            )
    return windows, samples


def observe(
    runs: Sequence[RunData],
    force_source: str,
    filter_rate: float,
    block_s: float,
    every: int,
    noise_var: float,
    gate_n: float | None = None,
) -> tuple[AdaptiveObserver, BatchResult]:
    """The observer over the stacked runs (every ``every``-th frame) and batch LS on its rows.

    ``gate_n``: read a taxel at or below this force as unloaded (default: the frames'
    activation flags).
    """
    reg = field_regressor(runs, force_source, noise_var, gate_n)
    obs = AdaptiveObserver(reg, rate=filter_rate)
    windows, samples = field_samples(runs, reg, every)
    for w, s in zip(windows, samples, strict=True):
        obs.add_block(s[0], w[0].t)
    k_max = max(len(w) for w in windows)
    for k in range(1, k_max):
        obs.step([(b, w[k].t, samples[b][k]) for b, w in enumerate(windows) if k < len(w)])
    return obs, batch_least_squares(obs.steps, block_s=block_s)


def identify_field(
    runs: Sequence[RunData],
    force_source: str,
    filter_rate: float,
    block_s: float,
    noise_var: float,
) -> Identification:
    """θ̂ from every grid node's row under the face-traction reading (module docstring).

    The 95 % intervals are batch LS's block sandwich plus the sampling term (the fit on
    every other frame) and, with taxel forces, the gate term (the fit gated at twice the
    taxels' threshold).
    """
    obs, res = observe(runs, force_source, filter_rate, block_s, 1, noise_var)
    # the same on every other frame: the O(T²) sampling bias (batch.py)
    _, half = observe(runs, force_source, filter_rate, block_s, 2, noise_var)
    statistical = res.halfwidth.copy()
    systematic = discretisation_error(res.theta, half.theta)
    if force_source == "taxels":
        # the gate reads a taxel below its threshold as 0: a fit with twice the threshold
        # shows what the truncation of small forces (and the quantisation near it) costs
        gate = 2.0 * max(r.threshold_n for r in runs)
        _, gated = observe(runs, force_source, filter_rate, block_s, 1, noise_var, gate)
        systematic = systematic + np.abs(res.theta - gated.theta)
    combine_discretisation(res, systematic)
    noise_gram = np.tensordot(res.weights, obs.noise_sums, axes=1)
    pe = pe_report(
        res.gramian,
        noise_gram,
        duration_s=window_duration(runs),
        alive=live_columns(obs.raw_gramians),
    )
    t, th, err = obs.history.arrays()
    src = "taxels" if force_source == "taxels" else "field"
    identifiability = (
        "all four parameters (every grid node is a row: ε, λ from all of them, a1, a2 from "
        "the contact-face rows where the force acts)"
    )
    notes = field_notes(
        src, noise_var, "the regressor's", res.n_blocks, block_s, res.dof, "|θ̂(T) − θ̂(2T)|/3"
    )
    return Identification(
        channel="field",
        force_source=src,
        theta_online=obs.theta_hat.copy(),
        theta=res.theta.copy(),
        halfwidth=res.halfwidth.copy(),
        statistical_halfwidth=statistical,
        systematic=res.discretisation.copy(),
        pe=pe,
        history_t=t,
        history_theta=th,
        history_error=err,
        identified=res.excited.copy(),
        identifiability=identifiability,
        notes=notes,
        batch=res,
        noise_var=noise_var,
    )


def field_notes(
    src: str,
    noise_var: float,
    gramian: str,
    n_blocks: int,
    block_s: float,
    dof: int,
    sampling: str,
) -> list[str]:
    """The full field's notes on the force noise and on what its intervals contain."""
    notes = []
    if src == "taxels":
        notes.append(
            f"force noise from the data: σ = {math.sqrt(noise_var):.3g} N per taxel "
            f"(removed from {gramian} Gramian: errors-in-variables correction)"
            if noise_var > 0
            else "force noise from the data: none detected"
        )
    gate = " and the taxel-gate term |θ̂(gate) − θ̂(2·gate)|" if src == "taxels" else ""
    notes.append(
        f"95 % intervals: block-sandwich covariance over {n_blocks} blocks of {block_s:g} s "
        f"(t, {dof} dof) plus the sampling term {sampling}{gate}"
    )
    return notes
