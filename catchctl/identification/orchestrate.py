"""Estimate θ from stacked runs: check them, undo the fingertip, choose the estimator.

:func:`identify` is the one entry point: it checks that the runs can be stacked, inverts
the fingertip preset's linear dynamics on the taxel forces, estimates the taxels' noise
and hands the runs to the estimator of the channel and reading — the full field under
the face-traction reading (full_field.py) or the contact-layer reading
(full_field_layer.py), or the contact face alone (contact_face.py). The runs are
recorded and replayed by catchctl/runtime/calibrate.py. Pure numerics: no I/O, no clock.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from catchctl.errors import CalibrationError, InputError
from catchctl.identification.batch import DEFAULT_BLOCK_S
from catchctl.identification.contact_face import identify_face
from catchctl.identification.field_noise import field_noise_variance
from catchctl.identification.fingertip_inverse import FingertipInverse
from catchctl.identification.full_field import identify_field
from catchctl.identification.full_field_layer import identify_field_layer
from catchctl.identification.observer import DEFAULT_FILTER_RATE
from catchctl.identification.regressor import estimate_taxel_noise
from catchctl.identification.result import Identification
from catchctl.identification.run_data import RunData, same_grid
from catchctl.model.material import Material
from catchctl.sensing.presets import FingertipParams

__all__ = ["identify"]


def identify(
    runs: Sequence[RunData],
    material: Material,
    channel: str = "auto",
    force_source: str = "taxels",
    filter_rate: float = DEFAULT_FILTER_RATE,
    block_s: float = DEFAULT_BLOCK_S,
    fingertip: FingertipParams | None = None,
) -> Identification:
    """Estimate θ from stacked runs (no I/O).

    ``channel``: ``"field"``, ``"face"`` or ``"auto"`` (the full field when every run
    has it). ``fingertip``: the preset the runs were recorded with; its linear dynamics
    (skin creep, crosstalk) are inverted on the taxel forces before anything else
    (identification/fingertip_inverse.py).

    Raises
    ------
    CalibrationError
        Runs on different grids, a field channel asked of runs without it, too little data.
    InputError
        A noisy full field (declared ``field_noise_mm`` > 0) under the face-traction
        reading, whose linear observer has no correction for it.
    """
    channel = _checked_channel(runs, material, channel)
    noise_var = _taxel_noise_variance(runs)
    gate_n = None
    if fingertip is not None:
        runs, noise_var = _invert_fingertip(runs, fingertip, noise_var)
        gate_n = _identification_gate(noise_var, fingertip)
    if channel == "field" and material.contact_layer_mm is not None:
        ident = identify_field_layer(runs, force_source, filter_rate, block_s, noise_var, gate_n)
    elif channel == "field":
        ident = identify_field(runs, force_source, filter_rate, block_s, noise_var)
    else:
        ident = identify_face(runs, material, noise_var, block_s)
    if fingertip is not None:
        ident.notes.append(_fingertip_note(fingertip))
    return ident


def _checked_channel(runs: Sequence[RunData], material: Material, channel: str) -> str:
    """The channel the runs are identified on (``"auto"`` resolved), after checking that
    they can be stacked and that the channel and reading can take them."""
    if not runs:
        raise CalibrationError("no runs to identify from")
    grid = runs[0].grid
    for r in runs[1:]:
        if not same_grid(r.grid, grid):
            raise CalibrationError(
                f"{r.path}: recorded on the grid {r.grid.describe()}, the other runs on "
                f"{grid.describe()}; stacking needs one grid"
            )
    has_field = all(r.has_field for r in runs)
    if channel == "auto":
        channel = "field" if has_field else "face"
    if channel == "field" and not has_field:
        missing = next(r for r in runs if not r.has_field)
        raise CalibrationError(
            f"{missing.path}: no full-field channel in this run; use --channel face"
        )
    if channel == "field" and material.contact_layer_mm is None and field_noise_variance(runs) > 0:
        # the linear observer's rows have no errors-in-variables term for a noisy field;
        # uncorrected, 1 µm makes θ̂ ~90 % low (docs/calibration.md §10)
        raise InputError(
            "a noisy full field (field noise > 0) needs the contact-layer reading: the "
            "face-traction reading's observer has no field-noise correction"
        )
    return channel


def _taxel_noise_variance(runs: Sequence[RunData]) -> float:
    """The taxels' reading noise, N², from the identification windows of all runs.

    Raises
    ------
    CalibrationError
        A run with fewer than 10 frames in its window.
    """
    forces = [np.array([f.taxel_force for f in r.window_frames()]) for r in runs]
    active = [np.array([f.activated for f in r.window_frames()]) for r in runs]
    if any(f.shape[0] < 10 for f in forces):
        raise CalibrationError("a run has fewer than 10 frames in its identification window")
    return estimate_taxel_noise(np.concatenate(forces), np.concatenate(active))


def _fingertip_note(tip: FingertipParams) -> str:
    """What the estimator did with the fingertip's dynamics (docs/calibration.md §10)."""
    inverted = []
    if tip.creep_fraction > 0:
        inverted.append(f"skin creep ({tip.creep_fraction:.0%} over {tip.creep_tau_s:g} s)")
    if tip.crosstalk > 0:
        inverted.append(f"crosstalk ({tip.crosstalk:.0%} per neighbour)")
    done = " and ".join(inverted) + " inverted on the taxel forces; " if inverted else ""
    return (
        f"fingertip {tip.name}: {done}latency, jitter and dropped frames taken from the "
        "frames' sampling stamps; offsets tared"
        + (
            f"; drift ({tip.drift_n_per_sqrt_s:g} N/√s) not modelled"
            if tip.drift_n_per_sqrt_s
            else ""
        )
    )


_GATE_SIGMAS = 4.0


def _identification_gate(noise_var: float, fingertip: FingertipParams) -> float:
    """Where the full field's rows read a tared taxel as unloaded, N: four standard
    deviations of its reading noise (an unloaded taxel passes that in 6·10⁻⁵ of its
    frames), or the fingertip's activation threshold when that is lower.

    The activation threshold is a contact-detection setting (0.05 N on px6ax-realistic);
    gating the rows there truncates the contact's rim, which cost a2 its interval
    (±21 % against ±8 % at 0.02 N, docs/calibration.md §10). Tared readings are signed,
    so a lower gate adds no clipped-noise bias; no gate at all lets the drift of the
    unloaded taxels into the rows as uncorrected errors in variables (measured: a1
    −1.0 % against ±0.3 %).
    """
    return min(fingertip.threshold_n, _GATE_SIGMAS * math.sqrt(max(noise_var, 0.0)))


def _invert_fingertip(
    runs: Sequence[RunData], fingertip: FingertipParams, noise_var: float
) -> tuple[list[RunData], float]:
    """The runs with the fingertip's creep and crosstalk undone on every frame, and the
    reading noise's variance after that (measured on the readings themselves, where it
    is white; the unmixing's gain applied, the creep's inverse has unit gain where the
    regression filters work)."""
    inverse = FingertipInverse(fingertip, runs[0].layout)
    if not inverse.active:
        return list(runs), noise_var
    # replayed runs are taken as they were recorded: their log's fingertip may not be
    # this one (docs/calibration.md §10)
    out = [
        r if r.replayed else dataclasses.replace(r, frames=inverse.correct(r.frames)) for r in runs
    ]
    return out, noise_var * inverse.noise_gain()
