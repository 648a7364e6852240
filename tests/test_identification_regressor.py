"""Regression rows of the full-field channel, and the taxel noise estimate."""

from __future__ import annotations

import numpy as np
import pytest

from catchctl.core.frames import SensorFrame
from catchctl.errors import CalibrationError
from catchctl.identification.regressor import FieldRegressor, estimate_taxel_noise
from catchctl.model.laplacian import face_source_scale, laplacian, pack
from catchctl.sensing.layout import load_m2826_layout
from catchctl.sensing.sensor_model import SensorModel


def _frame(phi, traction, taxel_force=None, activated=None):
    n = 127
    return SensorFrame(
        0.0,
        0,
        np.zeros(n) if taxel_force is None else taxel_force,
        np.zeros(n),
        np.ones(n, bool) if activated is None else activated,
        0.0,
        0.0,
        phi,
        traction,
    )


def test_field_rows_are_nodes_and_face_force_density(catalogue, rng):
    grid = catalogue.get("nano-foam").sample.grid(4.0, 6)
    reg = FieldRegressor(grid, "field")
    phi = rng.normal(size=grid.shape)
    q = rng.uniform(size=grid.shape[1:])
    s = reg.sample(_frame(phi, q))
    np.testing.assert_allclose(s.phi, pack(grid, phi))
    np.testing.assert_allclose(reg.laplacian(s.phi), laplacian(grid) @ pack(grid, phi))
    np.testing.assert_allclose(s.force, face_source_scale(grid) * q[grid.mask])
    assert reg.n_rows == grid.n_nodes and reg.n_force_rows == grid.n_face


def test_taxel_rows_are_exact_combinations_of_the_node_equations(catalogue, rng):
    """Σ_k W̄_ik (2/hx) t_k equals the taxel row's force (2/hx) F_i / A_i when F = W t."""
    grid = catalogue.get("nano-foam").sample.grid(4.0, 6)
    sensor = SensorModel(load_m2826_layout(), grid, quantum_n=0.0)
    reg_f = FieldRegressor(grid, "field")
    reg_t = FieldRegressor(grid, "taxels", sensor.force_weights(), gate_inactive=False)
    phi = rng.normal(size=grid.shape)
    q = rng.uniform(size=grid.shape[1:])
    frame = _frame(phi, q, sensor.taxel_forces(q))
    nodal_f = np.zeros(grid.n_nodes)
    nodal_f[-grid.n_face :] = reg_f.sample(frame).force  # f = 2t/hx on the face nodes
    node_rows = reg_t.rows(nodal_f)  # the taxels' combinations of the node equations
    taxel = reg_t.sample(frame)
    np.testing.assert_allclose(node_rows[-reg_t.n_force_rows :], taxel.force, rtol=1e-10)
    assert reg_t.n_rows == grid.n_nodes - grid.n_face + reg_t.n_force_rows


def test_inactive_taxels_read_zero_and_their_noise_vanishes(catalogue):
    grid = catalogue.get("nano-foam").sample.grid(4.0, 6)
    sensor = SensorModel(load_m2826_layout(), grid)
    reg = FieldRegressor(grid, "taxels", sensor.force_weights(), force_noise_var=1e-4)
    force = np.full(127, 0.05)
    active = np.zeros(127, bool)
    active[:10] = True
    s = reg.sample(_frame(np.zeros(grid.shape), None, force, active))
    used = reg.taxels_used
    assert np.all((s.force != 0) == active[used])
    assert np.all((s.noise_var > 0) == active[used])


def test_frames_without_the_field_are_refused(catalogue):
    grid = catalogue.get("nano-foam").sample.grid(4.0, 6)
    reg = FieldRegressor(grid, "field")
    with pytest.raises(CalibrationError, match="full-field"):
        reg.sample(_frame(None, None))


@pytest.mark.parametrize("sigma", [0.003, 0.01, 0.05])
def test_noise_estimate_from_fourth_differences(rng, sigma):
    """Smooth forces (a 2 Hz sine at 60 Hz) plus white noise: σ̂ within 5 % of σ."""
    t = np.arange(0, 8, 1 / 60)
    signal = 0.5 + 0.3 * np.sin(2 * np.pi * 2.0 * t)[:, None] * rng.uniform(0.5, 1, (1, 40))
    noisy = signal + sigma * rng.normal(size=signal.shape)
    assert np.sqrt(estimate_taxel_noise(noisy)) == pytest.approx(sigma, rel=0.05)


def test_noise_estimate_is_zero_for_a_cubic_and_ignores_inactive_windows(rng):
    t = np.linspace(0, 1, 50)[:, None]
    assert estimate_taxel_noise(1 + t - 2 * t**2 + t**3 + 0 * t) == pytest.approx(0.0, abs=1e-20)
    x = rng.normal(size=(50, 3))
    active = np.zeros((50, 3), bool)
    assert estimate_taxel_noise(x, active) == 0.0
