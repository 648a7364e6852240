"""The adaptive observer: the paper's equations as written vs the closed-form implementation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from catchctl.identification.observer import AdaptiveObserver, RowBlock, solve_normal
from catchctl.identification.regressor import FieldRegressor, RegressorSample
from catchctl.model.grid import rectangle_grid
from catchctl.model.laplacian import face_source_scale, laplacian

RATE = 1.7
K_GAIN = 3.0


def _signals(rng: np.random.Generator, n: int, m: int):
    """Smooth arbitrary node fields φ(t) and face forces f(t) (the identity needs no model)."""
    amp = rng.normal(size=(n, 3))
    freq = rng.uniform(0.5, 3.0, size=(n, 3))
    ph = rng.uniform(0, 2 * np.pi, size=(n, 3))
    famp = rng.uniform(0.5, 1.0, size=(m, 2))
    ffreq = rng.uniform(0.3, 2.0, size=(m, 2))

    def phi(t):
        return (amp * np.sin(freq * t + ph)).sum(axis=1)

    def force(t):
        return (famp * (1 + np.sin(ffreq * t))).sum(axis=1)

    return phi, force


def _paper_observer(grid, times, phis, forces, theta_hat0, phi_hat0):
    """Integrate ψ_t = −L′ψ + Ψ, φ̂_t = Ψᵀθ̂ + L(φ − φ̂), θ̂_t = Kψ(φ − φ̂) (paper eqs.
    regressor1, Psi, theta) with L = L′ + Kψᵀψ, for FOH inputs, by a stiff ODE solver."""
    lap = laplacian(grid).toarray()
    n, m = grid.n_nodes, grid.n_face
    scale = face_source_scale(grid)

    def unpack(z):
        psi = z[: 4 * n].reshape(n, 4)
        return psi, z[4 * n : 5 * n], z[5 * n :]

    states = []
    z = np.concatenate([np.zeros(4 * n), phi_hat0, theta_hat0])
    states.append(unpack(z))
    for k in range(len(times) - 1):
        t0, t1 = times[k], times[k + 1]
        dphi = (phis[k + 1] - phis[k]) / (t1 - t0)
        df = (forces[k + 1] - forces[k]) * scale / (t1 - t0)

        def rhs(t, z, k=k, t0=t0, dphi=dphi, df=df):
            psi, phat, th = unpack(z)
            phi = phis[k] + dphi * (t - t0)
            f = np.zeros(n)
            ft = np.zeros(n)
            f[-m:] = forces[k] * scale + df * (t - t0)
            ft[-m:] = df
            big_psi = np.column_stack([lap @ phi, f, ft, phi])
            e = phi - phat
            g = psi.T @ e  # Σ_rows ψ_i e_i
            dpsi = -RATE * psi + big_psi
            dphat = big_psi @ th + RATE * e + psi @ (K_GAIN * g)
            dth = K_GAIN * g
            return np.concatenate([dpsi.ravel(), dphat, dth])

        sol = solve_ivp(rhs, (t0, t1), z, method="LSODA", rtol=1e-11, atol=1e-13)
        z = sol.y[:, -1]
        states.append(unpack(z))
    return states


def test_closed_form_observer_is_the_papers_observer(rng):
    """Exactly, for any gain: φ̂ = χ + ψᵀθ̂ + e^{−L′τ}(φ̂0 − φ0), and ψ is the exact filter."""
    grid = rectangle_grid(6.0, 6.0, 6.0, 3, 2, 2)
    n, m = grid.n_nodes, grid.n_face
    phi_f, force_f = _signals(rng, n, m)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.01, 0.03, 40))])
    phis = np.array([phi_f(t) for t in times])
    forces = np.array([force_f(t) for t in times])
    theta_hat0 = np.array([0.3, 0.2, -0.1, -0.4])
    phi_hat0 = phis[0] + rng.normal(scale=0.2, size=n)
    ode = _paper_observer(grid, times, phis, forces, theta_hat0, phi_hat0)

    reg = FieldRegressor(grid, "field")
    scale = face_source_scale(grid)
    samples = [RegressorSample(p, scale * f) for p, f in zip(phis, forces, strict=True)]
    block = RowBlock(reg, RATE, 1, samples[0], 0.0, phi_hat0)
    for k in range(1, len(times)):
        block.advance(times[k], samples[k])
        psi_ode, phat_ode, th_ode = ode[k]
        np.testing.assert_allclose(block.psi(), psi_ode, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(block.phi_hat(th_ode), phat_ode, rtol=1e-7, atol=1e-8)


def test_gradient_gain_follows_the_paper_law(rng):
    """With the regressor held over each interval, the discrete gradient update tracks the
    continuous law θ̂_t = Kψ(φ − φ̂) to the sampling accuracy."""
    grid = rectangle_grid(6.0, 6.0, 6.0, 3, 2, 2)
    n, m = grid.n_nodes, grid.n_face
    phi_f, force_f = _signals(rng, n, m)
    times = np.linspace(0.0, 1.0, 201)
    phis = np.array([phi_f(t) for t in times])
    forces = np.array([force_f(t) for t in times])
    ode = _paper_observer(grid, times, phis, forces, np.zeros(4), phis[0])
    # the observer's gradient mode normalises its gain; compare the unnormalised step here
    reg = FieldRegressor(grid, "field")
    scale = face_source_scale(grid)
    samples = [RegressorSample(p, scale * f) for p, f in zip(phis, forces, strict=True)]
    block = RowBlock(reg, RATE, 1, samples[0], 0.0)
    th = np.zeros(4)
    for k in range(1, len(times)):
        c = block.advance(times[k], samples[k])
        dt = c.dt
        r, g = c.gram.sum(0) / dt, c.score.sum(0) / dt
        mu, v = np.linalg.eigh(K_GAIN * r)
        phi = np.where(mu * dt > 1e-12, -np.expm1(-mu * dt) / np.maximum(mu, 1e-300), dt)
        th = th + v @ (phi * (v.T @ (K_GAIN * (g - r @ th))))
    th_ode = ode[-1][2]
    assert np.linalg.norm(th - th_ode) <= 0.02 * np.linalg.norm(th_ode)


def _plant_frames(theta_vec, grid, times, traction):
    """Noise-free field frames of the plant (BDF2, 1 ms) driven by a traction program."""
    from catchctl.core.frames import SensorFrame
    from catchctl.model.material import Theta
    from catchctl.model.plant import ViscoelasticPlant

    plant = ViscoelasticPlant(grid, Theta.from_array(theta_vec), 1e-3)
    frames = []
    every = round((times[1] - times[0]) / 1e-3)
    k_end = round(times[-1] / 1e-3)
    for k in range(k_end + 1):
        if k % every == 0:
            frames.append(
                SensorFrame(
                    k * 1e-3,
                    len(frames),
                    np.zeros(1),
                    np.zeros(1),
                    np.zeros(1, bool),
                    0.0,
                    0.0,
                    plant.phi.copy(),
                    plant.traction.copy(),
                )
            )
        plant.step_traction(traction((k + 1) * 1e-3))
    return frames


@pytest.fixture(scope="module")
def plant_data():
    grid = rectangle_grid(10.0, 12.0, 12.0, 5, 5, 5)
    y, z = grid.face_coordinates()
    patch = np.exp(-(y**2 + z**2) / 8.0)
    theta = np.array([40.0, 5.0, 2.0, -3.0])

    def traction(t):
        s = 0.5 * (1 - np.cos(np.pi * min(t / 0.3, 1.0)))
        return (
            0.05
            * s
            * (1.2 + np.sin(2 * np.pi * 0.7 * t) + 0.5 * np.sin(2 * np.pi * 2.3 * t))
            * patch
        )

    times = np.arange(0, 3.0 + 1e-9, 0.01)
    return grid, theta, _plant_frames(theta, grid, times, traction)


def test_observer_converges_on_plant_data_and_matches_batch(plant_data):
    from catchctl.identification.batch import batch_least_squares

    grid, theta, frames = plant_data
    reg = FieldRegressor(grid, "field")
    obs = AdaptiveObserver(reg)
    samples = [reg.sample(f) for f in frames]
    obs.add_block(samples[0], frames[0].t)
    for f, s in zip(frames[1:], samples[1:], strict=True):
        obs.step([(0, f.t, s)])
    batch = batch_least_squares(obs.steps)
    # the plant is BDF2 at 1 ms, the estimator continuous-time: agreement to ~1e-4
    np.testing.assert_allclose(obs.theta_hat, theta, rtol=2e-3)
    np.testing.assert_allclose(batch.theta, obs.theta_hat, rtol=1e-6)
    _, hist, err = obs.history.arrays()
    # it converged: the last second's estimates move by less than their error
    last = hist[-100:]
    assert np.all(np.ptp(last, axis=0) / np.abs(theta) < 2e-3)
    assert np.all(err[-1] < 1e-2)


def test_gradient_gain_is_a_contraction_but_slower(plant_data):
    """The paper's constant (normalised) gain: ``|S⁻¹(θ̂ − θ)|`` never grows — its Lyapunov
    function, exactly so for the held-regressor update — but its weak directions decay
    like ``exp(−k0 μ_min t / tr)``, far slower than least squares."""
    grid, theta, frames = plant_data
    reg = FieldRegressor(grid, "field")
    obs = AdaptiveObserver(reg, gain="gradient", gradient_gain=100.0, weighting=False)
    samples = [reg.sample(f) for f in frames]
    obs.add_block(samples[0], frames[0].t)
    for f, s in zip(frames[1:], samples[1:], strict=True):
        before = obs.theta_hat.copy()
        obs.step([(0, f.t, s)])
        d = np.diag(np.tensordot(obs.weights, obs.acc["gram"], axes=1))
        scale = np.sqrt(d / obs.blocks[0].elapsed)
        e0 = np.linalg.norm((before - theta) * scale)
        e1 = np.linalg.norm((obs.theta_hat - theta) * scale)
        assert e1 <= e0 * (1 + 1e-9) + 1e-12
    assert e1 < 0.9 * np.linalg.norm(theta * scale)  # from θ̂ = 0, in the final scaling
    ls = AdaptiveObserver(reg)
    ls.add_block(samples[0], frames[0].t)
    for f, s in zip(frames[1:], samples[1:], strict=True):
        ls.step([(0, f.t, s)])
    assert np.linalg.norm(ls.theta_hat / theta - 1) < 0.01 * np.linalg.norm(
        obs.theta_hat / theta - 1
    )


def test_solve_normal_holds_unexcited_parameters():
    a = np.diag([2.0, 3.0, 0.0, 4.0])
    b = np.array([2.0, 6.0, 0.0, -4.0])
    th = solve_normal(a, b, np.array([0.0, 0.0, 7.0, 0.0]), 0.0)
    np.testing.assert_allclose(th, [1.0, 2.0, 7.0, -1.0])
