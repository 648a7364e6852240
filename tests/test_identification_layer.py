"""Full-field identification under the contact-layer reading (layer_fit.py).

The references are independent of the fit: the simulator's true θ and layer ``h`` (the
plant integrates the reading's PDE with BDF2; the fit sees only its sampled frames), a
finite-difference Jacobian, and the face-traction row the layer's row must reduce to.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
from catchctl.identification.excitation import make_program
from catchctl.identification.layer_fit import face_coefficients
from catchctl.identification.orchestrate import identify
from catchctl.identification.run_data import RunData
from catchctl.materials import load_catalogue
from catchctl.runtime.calibrate import run_excitation

COARSE = {"lateral_spacing_mm": 4.0, "depth_cells": 6}
LAYERED = load_catalogue(reading="contact-layer")


def _run_data(i, program, frames, station, mat):
    return RunData(
        f"run-{i}",
        None,  # type: ignore[arg-type]
        program.describe(),
        False,
        frames,
        program.window_start_s,
        station.grid,
        station.info.taxels,
        tuple(station.info.channels),
        mat.theta.to_dict(),
        true_layer_mm=mat.contact_layer_mm,
    )


def _simulated_runs(mat, cfg, kinds, duration, rate):
    station = SimulatedStation(mat, cfg)
    out = []
    for i, kind in enumerate(kinds):
        program = make_program(kind, mat, duration, rate, seed=i)
        out.append(_run_data(i, program, run_excitation(station, program), station, mat))
    return out


@functools.cache
def _runs(name: str, kinds: tuple[str, ...], duration: float, rate: float):
    mat = LAYERED.get(name)
    cfg = SimulatorConfig(field_channel=True, frame_rate_hz=rate, quantum_n=0.0, **COARSE)
    return mat, _simulated_runs(mat, cfg, kinds, duration, rate)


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


def test_taxel_forces_foam_within_5_percent_and_intervals_cover():
    """The fingertip's noisy, gated taxel forces instead of the field's traction."""
    mat, runs = _runs("nano-foam", ("multisine",), 8.0, 60.0)
    ident = identify(runs, mat, "field", "taxels")
    true = mat.theta.to_array()
    err = ident.theta / true - 1
    assert np.all(np.abs(err) < 0.05), err
    assert np.all(np.abs(ident.theta - true) <= ident.halfwidth)
    assert abs(ident.layer_mm - mat.contact_layer_mm) <= ident.layer_halfwidth
    assert ident.noise_var > 0


# -- the contact face alone -------------------------------------------------------------


def _plant_face(mat, grid, dt, patch, amplitude):
    from catchctl.model.plant import ViscoelasticPlant

    plant = ViscoelasticPlant(grid, mat.theta, dt=dt, contact_layer_mm=mat.contact_layer_mm)
    out = [plant.face_phi.copy()]
    for a in amplitude[1:]:
        plant.step_traction(a * patch)
        out.append(plant.face_phi.copy())
    return np.array(out)


def test_layered_pde_copy_converges_to_the_plant():
    """The copy integrates the reading's semi-discrete PDE exactly (FOH traction); the
    plant's BDF2 trajectory must approach it as its step shrinks."""
    from catchctl.identification.face_only import LayerModalPlant

    mat = LAYERED.get("nano-foam")
    grid = mat.sample.grid(**{"lateral_spacing_mm": 4.0, "depth_cells": 6})
    y, z = grid.face_coordinates()
    patch = np.exp(-(y**2 + z**2) / 8.0)
    copy = LayerModalPlant(grid)
    theta = np.r_[mat.theta.to_array(), mat.contact_layer_mm]
    errors = []
    for dt in (1e-3, 2.5e-4):
        times = np.arange(round(0.6 / dt) + 1) * dt
        amplitude = 0.01 * (1 - np.cos(2 * np.pi * times / 0.5)) * np.minimum(times / 0.1, 1)
        face = _plant_face(mat, grid, dt, patch, amplitude)
        modes = copy.face_response(theta, times, copy.to_modes(amplitude[:, None, None] * patch))
        errors.append(np.abs(copy.from_modes(modes) - face).max() / np.abs(face).max())
    assert errors[0] < 2e-4, errors
    assert errors[1] < errors[0] / 2.5, errors


def test_compact_traction_recovers_a_compact_contact_exactly():
    """A traction of the family, seen through the taxel cells, is given back exactly."""
    from catchctl.identification.face_only import compact_traction
    from catchctl.sensing.sensor_model import SensorModel

    mat = LAYERED.get("nano-foam")
    station = SimulatedStation(mat, SimulatorConfig())
    grid = station.grid
    weights = SensorModel(station.info.taxels, grid).force_weights()
    y, z = grid.face_coordinates()
    radii = np.array([3.0, 4.5, 6.0])
    true = np.array(
        [0.05 * np.clip(1 - (y**2 + z**2) / a**2, 0, None) ** m for a, m in ((4.5, 0.75), (6, 1))]
    )
    forces = (weights @ true.reshape(2, -1).T).T
    got = compact_traction(forces, weights, grid, radii_mm=radii, centre_yz=(0.0, 0.0))
    np.testing.assert_allclose(got, true, rtol=1e-9, atol=1e-12)
    # with the centre estimated from the forces (the taxel array is not symmetric)
    est = compact_traction(forces, weights, grid)
    assert np.abs(est - true).max() < 0.05 * true.max()
    assert not compact_traction(np.zeros_like(forces), weights, grid).any()


@pytest.mark.parametrize("order", [1.0, 1.5, 2.0])
def test_sampling_error_recovers_a_power_law_bias(order):
    """θ̂(T) = θ + C T^p at T, 2T, 3T: the estimate is the bias C T^p itself."""
    from catchctl.identification.batch import sampling_error

    c = np.array([3e-5, -2e-3])
    fits = [1.0 + c * k**order for k in (1, 2, 3)]
    np.testing.assert_allclose(sampling_error(*fits), np.abs(c), rtol=1e-9)


def test_sampling_error_without_an_order_takes_the_first_order_bound():
    """Not monotone in T (no asymptotic regime): the widest pair's first-order bound."""
    from catchctl.identification.batch import sampling_error

    got = sampling_error(np.array([-2.4e-5]), np.array([-2.5e-5]), np.array([1.35e-4]))
    np.testing.assert_allclose(got, [(1.35e-4 + 2.4e-5) / 2])


def test_field_noise_gramian_matches_monte_carlo():
    """A field of pure white noise through the rows: the propagated expected Gramian
    (filter chain × spatial factors) against the Gramian actually accumulated."""
    from catchctl.identification.field_noise import field_noise_share
    from catchctl.identification.layer_fit import LayerRowBlock
    from catchctl.identification.regressor import FieldRegressor, RegressorSample

    mat = LAYERED.get("nano-foam")
    grid = mat.sample.grid(**{"lateral_spacing_mm": 4.0, "depth_cells": 6})
    reg = FieldRegressor(grid, "field")
    rng = np.random.default_rng(7)
    sigma = 0.01
    nf = grid.n_face

    def sample():
        return RegressorSample(rng.normal(0.0, sigma, grid.n_nodes), np.zeros(nf))

    steps = []
    for _ in range(32):  # realisations: the first sample's term is one draw per node
        block = LayerRowBlock(reg, 1.0, sample(), field_noise_var=sigma**2)
        steps += [block.advance(k / 60.0, sample()) for k in range(1, 241)]
    got_inner = sum(s.inner for s in steps)
    want_inner = sum(s.inner_noise for s in steps)
    got_face = sum(s.face for s in steps)[2:, 2:]
    want_face = sum(s.face_noise for s in steps)[2:, 2:]
    for got, want in ((got_inner, want_inner), (got_face, want_face)):
        np.testing.assert_allclose(np.diag(got), np.diag(want), rtol=0.1)
        scale = np.sqrt(np.outer(np.diag(want), np.diag(want)))
        assert np.abs(got - want).max() < 0.1 * scale.max()
    # rows of pure noise are all noise: the declared share of their energy is ~1
    assert field_noise_share(steps) == pytest.approx(1.0, abs=0.1)
    assert field_noise_share([dataclasses.replace(s, inner_noise=0 * s.inner_noise,
                                                  face_noise=0 * s.face_noise)
                              for s in steps]) == 0.0  # fmt: skip


def test_a_noisy_full_field_is_corrected_and_its_intervals_cover():
    """1 µm of camera noise per node and frame: uncorrected, the Laplacian's 1/h² makes
    θ̂ 90 % low (measured); with the errors-in-variables correction every interval covers."""
    from catchctl.identification.field_noise import field_noise_variance, measured_field_noise
    from catchctl.identification.verdict import verdict

    mat = LAYERED.get("nano-foam")
    cfg = SimulatorConfig(field_channel=True, field_noise_mm=0.001, quantum_n=0.0, **COARSE)
    runs = _simulated_runs(mat, cfg, ("multisine", "chirp", "step"), 3.0, 60.0)
    runs = [dataclasses.replace(r, field_noise_mm=0.001) for r in runs]  # as declared
    assert np.sqrt(field_noise_variance(runs)) == pytest.approx(0.001)
    assert measured_field_noise(runs) == pytest.approx(0.001, rel=0.05)  # the data agree
    ident = identify(runs, mat, "field", "taxels")
    true = mat.theta.to_array()
    assert np.all(np.abs(ident.theta - true) <= ident.halfwidth), ident.theta / true - 1
    assert np.all(np.abs(ident.theta[:3] / true[:3] - 1) < 0.15)
    assert 0.0 < ident.field_noise_share < 1.0
    # a field whose declared noise dominates the rows is never trustworthy, and the
    # verdict says so first, whatever the intervals say
    ok, lines = verdict(dataclasses.replace(ident, field_noise_share=0.9), 10.0)
    assert not ok and lines[0].startswith("the full field is too noisy: its declared noise")
    ok, lines = verdict(dataclasses.replace(ident, field_noise_share=0.1), 10.0)
    assert not any("too noisy" in line for line in lines)


def test_a_noisy_full_field_is_refused_under_the_face_traction_reading():
    """The traction reading's linear observer has no field-noise correction: a run that
    declares camera noise is bad input (one line), not a silently 90 % low θ̂."""
    from catchctl.errors import InputError

    mat = load_catalogue(reading="traction").get("nano-foam")
    cfg = SimulatorConfig(field_channel=True, quantum_n=0.0, **COARSE)
    runs = _simulated_runs(mat, cfg, ("multisine",), 1.0, 60.0)
    runs = [dataclasses.replace(r, field_noise_mm=0.001) for r in runs]
    with pytest.raises(InputError, match="needs the contact-layer reading"):
        identify(runs, mat, "field", "taxels")
