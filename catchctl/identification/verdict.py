"""Whether an identification is trustworthy, and what to do when it is not.

:func:`verdict` judges an :class:`~catchctl.identification.result.Identification`: the
full field's noise share, persistent excitation, the intervals against the tolerance,
and what the contact face leaves unidentified. :func:`unmodelled_sensor_effects` names
the fingertip's effects whose cost is not in the intervals. Pure numerics: no I/O, no
clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from catchctl.core.names import PARAM_NAMES
from catchctl.identification.field_noise import FIELD_NOISE_SHARE_MAX
from catchctl.identification.persistence import diagnose
from catchctl.identification.result import Identification
from catchctl.identification.run_data import RunData
from catchctl.sensing.presets import FingertipParams

__all__ = ["unmodelled_sensor_effects", "verdict"]


_MEASURED_DRIFT_N_PER_SQRT_S = 0.001
"""The largest baseline drift whose cost the coverage studies measured inside the
intervals (px6ax-realistic's; docs/calibration.md §10)."""


def unmodelled_sensor_effects(tip: FingertipParams, runs: Sequence[RunData] = ()) -> list[str]:
    """The fingertip's effects that the estimators do not model and whose cost no study
    has measured inside the intervals.

    Modelled: skin creep and crosstalk are inverted (fingertip_inverse.py); latency,
    jitter and dropped frames are uneven sample times, taken from the frames' stamps;
    the offsets are tared; noise and quantisation are the regressors' noise model. Not
    modelled: the baseline's drift (measured to cost nothing beyond the intervals up to
    :data:`_MEASURED_DRIFT_N_PER_SQRT_S`) and saturation, which no linear operation
    undoes (named when a reading of these runs comes within a baseline of full scale).
    """
    out = []
    if tip.drift_n_per_sqrt_s > _MEASURED_DRIFT_N_PER_SQRT_S:
        out.append(
            f"baseline drift ({tip.drift_n_per_sqrt_s:g} N/√s, beyond the "
            f"{_MEASURED_DRIFT_N_PER_SQRT_S:g} N/√s whose cost was measured)"
        )
    peak = max(
        (float(np.max(f.taxel_force)) for r in runs if not r.replayed for f in r.frames),
        default=-math.inf,
    )
    if peak + tip.offset_mean_n + 3.0 * tip.offset_sd_n >= tip.saturation_n:
        out.append(
            f"saturation (a taxel read {peak:.3g} N, within its baseline of the "
            f"{tip.saturation_n:g} N full scale)"
        )
    return out


def verdict(ident: Identification, rel_tol: float) -> tuple[bool, list[str]]:
    """Whether ``ident`` is trustworthy at the relative tolerance ``rel_tol`` of the 95 %
    intervals, and the lines that say why not (empty when it is)."""
    lines: list[str] = []
    ok = True
    if ident.field_noise_share > FIELD_NOISE_SHARE_MAX:
        ok = False
        lines.append(
            f"the full field is too noisy: its declared noise makes up "
            f"{ident.field_noise_share:.0%} of a row's energy (at most "
            f"{FIELD_NOISE_SHARE_MAX:.0%}), so the errors-in-variables correction dominates "
            "the fit and its intervals; record a stiller field, larger deformations or "
            "longer runs"
        )
    if ident.pe is not None and not ident.pe.persistent:
        ok = False
        lines.append("the data are NOT persistently exciting:")
        lines.extend("  " + s for s in diagnose(ident.pe, ident.theta))
    rel = np.where(
        ident.theta != 0, ident.halfwidth / np.maximum(np.abs(ident.theta), 1e-300), np.inf
    )
    wide = [PARAM_NAMES[i] for i in range(4) if not rel[i] <= rel_tol]
    blocks = (
        ident.layer.n_blocks
        if ident.layer is not None
        else ident.batch.n_blocks
        if ident.batch is not None
        else None
    )
    if ok and blocks is not None and not np.all(np.isfinite(ident.halfwidth)):
        ok = False
        n_par = 5 if ident.layer is not None else 4
        lines.append(
            f"no 95 % interval: the block-sandwich covariance needs more time blocks than "
            f"parameters ({blocks} blocks for {n_par}); record longer or more runs"
        )
    elif wide and ok:
        ok = False
        lines.append(
            f"θ̂ is not determined to {rel_tol:.0%}: the 95 % interval of "
            + ", ".join(wide)
            + " is wider"
        )
        if ident.pe is not None:
            weak = _weakest_relative(ident)
            lines.extend("  " + s for s in diagnose(ident.pe, ident.theta, weak))
    if ident.channel == "face" and not ident.identified.all():
        ok = False
        lines.append("the contact face does not identify every parameter: " + ident.identifiability)
    return ok, lines


def _weakest_relative(ident: Identification) -> np.ndarray | None:
    """Least determined direction of the relative covariance, in normalised units."""
    b = ident.batch
    if b is None or ident.pe is None or not np.all(np.isfinite(b.covariance)):
        return None
    d = np.maximum(np.abs(ident.theta), 1e-300)
    rel_cov = b.covariance / np.outer(d, d)
    _, v = np.linalg.eigh(0.5 * (rel_cov + rel_cov.T))
    w = v[:, -1] / d * np.maximum(ident.pe.column_rms, 1e-300)  # to normalised units
    return w
