"""The contact face alone: θ̂ from an output-error fit of the PDE copy (face_only.py).

What a real fingertip gives: taxel forces and compressions, no field below the face.
The traction below the taxel scale must be assumed, so two reconstructions of it are
each fitted and bias-corrected, and their difference is a model-discrepancy term of the
intervals (docs/calibration.md §5, §6). Pure numerics: no I/O, no clock.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from catchctl.identification.face_only import (
    FaceFit,
    LayerModalPlant,
    ModalPlant,
    compact_traction,
    face_data,
    fit_face,
    reconstruction_bias,
    traction_inverse,
)
from catchctl.identification.result import Identification
from catchctl.identification.run_data import RunData
from catchctl.model.grid import Grid
from catchctl.model.material import Material
from catchctl.sensing.sensor_model import SensorModel

__all__ = ["identify_face"]

_FACE_START_FACTORS = np.array([2.0, 0.5, 2.0, 0.5])
_FACE_START_LAYER = 0.5
# relative Tikhonov weights of the two traction reconstructions (face_only.traction_inverse)
_FACE_SMOOTHING = (1e-4, 1e-2)


def identify_face(
    runs: Sequence[RunData],
    material: Material,
    noise_var: float,
    block_s: float,
) -> Identification:
    """θ̂ (and ``h`` under the contact-layer reading) from the contact face alone.

    ``material``: its θ (scaled off by :data:`_FACE_START_FACTORS`) starts the fit, and
    its reading (``contact_layer_mm`` set or not) chooses the plant copy.
    """
    grid = runs[0].grid
    layered = material.contact_layer_mm is not None
    plant = LayerModalPlant(grid) if layered else ModalPlant(grid)
    start = material.theta.to_array() * _FACE_START_FACTORS
    if layered:
        start = np.append(start, material.contact_layer_mm * _FACE_START_LAYER)
    sensor = SensorModel(runs[0].layout, grid)
    reconstructions = _reconstructions(sensor.force_weights(), grid, layered)
    fits, corrected, biases = _fit_each_reconstruction(
        runs, plant, sensor, reconstructions, start, noise_var, block_s
    )
    main = fits[0]
    theta = corrected[0] if layered else 0.5 * (corrected[0] + corrected[1])
    discrepancy = np.abs(corrected[0] - corrected[1])
    statistical = np.maximum(fits[0].halfwidth, fits[1].halfwidth)
    systematic = np.maximum(biases[0], biases[1]) + discrepancy
    halfwidth = statistical + systematic
    identifiability, identified = _identifiability(main, layered, theta.size)
    return Identification(
        channel="face",
        force_source="taxels",
        theta_online=None,
        theta=theta[:4],
        halfwidth=halfwidth[:4],
        statistical_halfwidth=statistical[:4],
        systematic=systematic[:4],
        pe=None,
        history_t=np.array([0.0]),
        history_theta=theta[None, :4],
        history_error=np.array([[main.residual_rms]]),
        identified=identified[:4],
        identifiability=identifiability,
        notes=_notes(noise_var, layered),
        face=main,
        noise_var=noise_var,
        layer_mm=float(theta[4]) if layered else None,
        layer_halfwidth=float(halfwidth[4]) if layered else math.nan,
    )


def _reconstructions(weights: Any, grid: Grid, layered: bool) -> list[Any]:
    """The two traction reconstructions whose fits are compared.

    Face-traction reading: Tikhonov smoothings a factor 100 apart, θ̂ their mean.
    Contact-layer reading, where the face answers the traction locally: a compact
    contact pressure (θ̂) and the smooth inverse (docs/model.md §8).
    """
    if layered:
        return [
            functools.partial(compact_traction, force_weights=weights, grid=grid),
            traction_inverse(weights, grid, alpha=_FACE_SMOOTHING[1]),
        ]
    return [traction_inverse(weights, grid, alpha=a) for a in _FACE_SMOOTHING]


def _fit_each_reconstruction(
    runs: Sequence[RunData],
    plant: ModalPlant,
    sensor: SensorModel,
    reconstructions: Sequence[Any],
    start: np.ndarray,
    noise_var: float,
    block_s: float,
) -> tuple[list[FaceFit], list[np.ndarray], list[np.ndarray]]:
    """Each reconstruction's fit, its bias-corrected θ̂ and the bias's size."""
    dw = sensor.displacement_weights().toarray()
    taxels = np.flatnonzero(np.abs(dw).sum(axis=1) > 0)
    weights = sensor.force_weights()
    gate = max(r.threshold_n for r in runs)
    fits, corrected, biases = [], [], []
    for inverse in reconstructions:
        data = [
            face_data(r.frames, plant, inverse, taxels, r.window_start_s, noise_var) for r in runs
        ]
        fit = fit_face(plant, dw[taxels], data, start, block_s=block_s)
        # a parametric bootstrap of the taxel round trip estimates the bias it causes
        bias = reconstruction_bias(
            plant, dw[taxels], data, fit.theta, weights, inverse, gate, block_s
        )
        fits.append(fit)
        biases.append(np.abs(bias))
        corrected.append(fit.theta - bias)
    return fits, corrected, biases


def _identifiability(main: FaceFit, layered: bool, size: int) -> tuple[str, np.ndarray]:
    """What the face identifies, in words, and which parameters (a flag each)."""
    identified = np.ones(size, dtype=bool)
    if main.all_identified:
        text = (
            "all four parameters"
            + (" and the contact layer h" if layered else "")
            + ", from the lateral shape and the dynamics of the face response (smallest "
            "singular value "
            f"{main.singular_values[-1] / main.singular_values[0]:.2g} of the largest)"
        )
        return text, identified
    good = main.identified_combinations()
    bad = main.unidentified_combinations()
    text = "only combinations: identified " + ", ".join(good) + "; not identified " + ", ".join(bad)
    # a parameter is identified when it has no weight in an unidentified direction
    for v, ok in zip(main.directions, main.identified, strict=True):
        if not ok:
            identified &= np.abs(v) < 0.1
    return text, identified


def _notes(noise_var: float, layered: bool) -> list[str]:
    """What the face fit did and what its intervals contain."""
    notes = [
        "contact face only: θ̂ from an output-error fit of the observer's PDE copy (its "
        "modes, driven by the taxel forces) to the taxel compressions; the layer below the "
        "face comes from the copy",
        f"force noise from the data: σ = {math.sqrt(noise_var):.3g} N per taxel "
        "(forces projected on their signal subspace before use)",
    ]
    if layered:
        notes.append(
            "contact-layer reading: the PDE copy carries the layer (its thickness h fitted "
            "beside θ); θ̂ from the traction of a compact contact p0(1 − r²/a²)^m fitted "
            f"to the taxel forces, beside a smooth reconstruction (α = {_FACE_SMOOTHING[1]:g}),"
            " each corrected for its reconstruction bias (a parametric bootstrap of the "
            "taxel round trip); 95 % intervals: block-sandwich covariance of the fit plus "
            "that bias plus the traction-model term |θ̂(compact) − θ̂(smooth)|"
        )
    else:
        notes.append(
            "θ̂: mean of two fits with differently smoothed traction reconstructions "
            f"(α = {_FACE_SMOOTHING[0]:g}, {_FACE_SMOOTHING[1]:g}), each corrected for its "
            "reconstruction bias (a parametric bootstrap of the taxel round trip); 95 % "
            "intervals: block-sandwich covariance of the fit plus that bias plus the "
            "traction-model term |θ̂(α₁) − θ̂(α₂)|"
        )
    return notes
