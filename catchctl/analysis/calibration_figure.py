"""``calibrate``'s report figure (``report.png``) as PNG bytes, drawn off-screen.

Built on :class:`matplotlib.figure.Figure` without pyplot (no GUI backend, no global
figure state). The numbers come from the identification; nothing here computes an
estimate. catchctl/runtime/calibrate.py writes the bytes and attaches them to the θ̂ log.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from catchctl.identification.result import Identification

__all__ = ["calibration_figure"]

_LABELS = ("ε", "a1", "a2", "λ")
_ERROR_NAMES = ("rows below the face", "force rows (taxel noise)")


def calibration_figure(
    ident: Identification,
    reference: np.ndarray,
    title: str,
    reference_layer: float | None = None,
) -> bytes:
    """The report figure as PNG bytes.

    Full field: θ̂(t) converging and the estimator's error over time. Contact face (one
    estimate, no history): θ̂ against the reference with its 95 % intervals, and the
    singular values that say what the face identifies.

    Parameters
    ----------
    ident : Identification
    reference : ndarray
        θ to compare with, in θ's order (the simulator's truth, or the final θ̂).
    title : str
    reference_layer : float, optional
        The contact layer ``h`` to compare with, mm (default: the estimate's own).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 6.0), dpi=100)
    FigureCanvasAgg(fig)
    if ident.history_theta.shape[0] > 1:
        _draw_history(fig, ident, reference)
    else:
        _draw_estimate(fig, ident, reference, reference_layer)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _draw_history(fig: Any, ident: Identification, reference: np.ndarray) -> None:
    """θ̂(t) relative to the reference (top) and the estimator's error (bottom)."""
    t, th, err = ident.history_t, ident.history_theta, ident.history_error
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    rel = np.abs(th / np.asarray(reference)[None, :] - 1.0)
    for i in range(4):
        ax1.semilogy(t, np.maximum(rel[:, i], 1e-6), label=_LABELS[i])
    ax1.axhline(0.01, color="k", lw=0.6, ls="--")
    ax1.set_ylabel("|θ̂(t)/θ_ref − 1|")
    ax1.legend(loc="upper right", ncol=4, fontsize=8)
    err = np.atleast_2d(err.T).T
    for j in range(err.shape[1]):
        ax2.semilogy(t, np.maximum(err[:, j], 1e-12), label=_ERROR_NAMES[j] if j < 2 else None)
    ax2.set_ylabel(
        "fit residual RMS / signal RMS"
        if ident.layer is not None
        else "observer error RMS / signal RMS"
    )
    ax2.legend(loc="lower right", fontsize=8)
    ax2.set_xlabel("time in the window, s")


def _draw_estimate(
    fig: Any, ident: Identification, reference: np.ndarray, reference_layer: float | None
) -> None:
    """θ̂ (and h) against the reference with 95 % intervals (top); the face fit's
    singular values (bottom), or nothing there without a face fit."""
    labels = list(_LABELS)
    theta, half, ref = list(ident.theta), list(ident.halfwidth), list(reference)
    if ident.layer_mm is not None:
        labels.append("h")
        theta.append(ident.layer_mm)
        half.append(ident.layer_halfwidth)
        ref.append(reference_layer if reference_layer else ident.layer_mm)
    ax1, ax2 = fig.subplots(2, 1)
    x = np.arange(len(labels))
    rel = np.asarray(theta) / np.asarray(ref) - 1.0
    rel_half = np.asarray(half) / np.abs(np.asarray(ref))
    ax1.errorbar(x, rel, yerr=rel_half, fmt="o", capsize=4)
    ax1.axhline(0.0, color="k", lw=0.6)
    ax1.set_xticks(x, labels)
    ax1.set_ylabel("θ̂/θ_ref − 1, 95 % interval")
    ax1.set_xlabel("parameter")
    if ident.face is None:
        ax2.set_axis_off()
        fig.delaxes(ax2)
        return
    sv = ident.face.singular_values / ident.face.singular_values[0]
    ax2.bar(np.arange(sv.size), np.maximum(sv, 1e-12))
    ax2.set_yscale("log")
    ax2.axhline(1e-3, color="k", lw=0.6, ls="--")
    ax2.set_xticks(np.arange(sv.size), [f"s{i + 1}" for i in range(sv.size)])
    ax2.set_ylabel("singular value / largest")
    ax2.set_xlabel(
        "directions of the output-error Jacobian in log θ (below the dashed line: not identified)",
        fontsize=8,
    )
