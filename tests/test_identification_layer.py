"""Full-field identification under the contact-layer reading (layer_fit.py).

The references are independent of the fit: the simulator's true θ and layer ``h`` (the
plant integrates the reading's PDE with BDF2; the fit sees only its sampled frames), a
finite-difference Jacobian, and the face-traction row the layer's row must reduce to.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
from catchctl.identification.excitation import make_program
from catchctl.identification.layer_fit import face_coefficients
from catchctl.materials import load_catalogue
from catchctl.runtime.calibrate import RunData, identify, run_excitation

COARSE = {"lateral_spacing_mm": 4.0, "depth_cells": 6}
LAYERED = load_catalogue(reading="contact-layer")


@functools.cache
def _runs(name: str, kinds: tuple[str, ...], duration: float, rate: float):
    mat = LAYERED.get(name)
    cfg = SimulatorConfig(field_channel=True, frame_rate_hz=rate, quantum_n=0.0, **COARSE)
    station = SimulatedStation(mat, cfg)
    runs = []
    for i, kind in enumerate(kinds):
        program = make_program(kind, mat, duration, rate, seed=i)
        frames = run_excitation(station, program)
        runs.append(
            RunData(
                f"run-{i}",
                None,  # type: ignore[arg-type]
                program.describe(),
                False,
                frames,
                program.window_start_s,
                station.grid,
                station.info.taxels,
                tuple(station.info.channels),
                mat.theta.as_dict(),
                true_layer_mm=mat.contact_layer_mm,
            )
        )
    return mat, runs


def test_face_coefficients_jacobian_matches_finite_differences():
    theta = np.array([1353.6, 5198.0, 3465.3, -0.012, 2.8])
    hx = 1.25
    _, jac = face_coefficients(theta, hx)
    for k in range(5):
        step = 1e-6 * abs(theta[k])
        up, down = theta.copy(), theta.copy()
        up[k] += step
        down[k] -= step
        numeric = (face_coefficients(up, hx)[0] - face_coefficients(down, hx)[0]) / (2 * step)
        np.testing.assert_allclose(jac[:, k], numeric, rtol=1e-6, atol=1e-9 * np.abs(jac).max())


def test_face_row_without_layer_is_the_face_traction_row():
    """h → 0, γ → 0: φ_t = εΔφ + a1 f + λφ (the superseded reading's face row)."""
    eps, a1, lam = 1353.6, 5198.0, -0.012
    c, _ = face_coefficients(np.array([eps, a1, 0.0, lam, 0.0]), 1.25)
    # basis (f, f_t, φ_t, Δφ, φ, φ_tt, Δφ_t); residual cᵀb = a1 f − φ_t + εΔφ + λφ
    np.testing.assert_allclose(c, [a1, 0.0, -1.0, eps, lam, 0.0, 0.0])


@pytest.mark.parametrize("name", LAYERED.names())
def test_noise_free_full_field_recovers_theta_and_layer_within_one_percent(name):
    """As the traction reading's requirement: PE excitation, the field's own traction,
    sampled at 1 kHz (a 60 Hz camera cannot follow the metals' 2 ms creep)."""
    mat, runs = _runs(name, ("multisine", "chirp"), 1.5, 1000.0)
    ident = identify(runs, mat, "field", "field")
    err = ident.theta / mat.theta.as_array() - 1
    assert np.all(np.abs(err) < 0.01), err
    assert abs(ident.layer_mm / mat.contact_layer_mm - 1) < 0.01
    assert ident.pe.persistent


def test_taxel_forces_foam_within_5_percent_and_intervals_cover():
    """The fingertip's noisy, gated taxel forces instead of the field's traction."""
    mat, runs = _runs("nano-foam", ("multisine",), 8.0, 60.0)
    ident = identify(runs, mat, "field", "taxels")
    true = mat.theta.as_array()
    err = ident.theta / true - 1
    assert np.all(np.abs(err) < 0.05), err
    assert np.all(np.abs(ident.theta - true) <= ident.halfwidth)
    assert abs(ident.layer_mm - mat.contact_layer_mm) <= ident.layer_halfwidth
    assert ident.noise_var > 0
