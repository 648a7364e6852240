"""Backstepping inner loop: kernel, quadrature, closed-loop decay; fingertip depth helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.signal import lfilter
from scipy.sparse.linalg import splu

from catchctl.control.backstepping import (
    BoundaryController,
    RateLimiter,
    face_depth_fit,
    kernel,
    limit_depth,
)
from catchctl.control.gains import AdmittanceGains, inner_loop_coefficients
from catchctl.errors import InputError
from catchctl.model.grid import rectangle_grid

# --------------------------------------------------------------------------- kernel


def goursat_kernel(c: float, x_end: float, m: int) -> tuple[np.ndarray, np.ndarray]:
    """k(x_end, ξ) from a finite-difference solution of the Goursat problem.

    ``k_xx − k_ξξ = c k``, ``k(x, 0) = 0``, ``k(x, x) = −c x/2`` becomes, in the
    characteristic variables α = x + ξ, β = x − ξ, ``G_αβ = (c/4) G`` with
    ``G(α, α) = 0`` and ``G(α, 0) = −c α/4``. The box scheme (four-corner average of G
    on each characteristic cell) is second order; each column β_{j+1} is a first-order
    linear recurrence in α, solved with lfilter. Independent of the closed form.
    """
    h = 2 * x_end / m
    q = c * h * h / 16
    r = (1 + q) / (1 - q)
    jmax = m // 2
    g = np.zeros((m + 1, jmax + 1))
    g[:, 0] = -c * h * np.arange(m + 1) / 4
    for j in range(jmax):
        # cell (i−1, j)–(i, j+1) for i = j+2..m; G(j+1, j+1) = 0 starts the recurrence
        a = ((1 + q) * g[j + 2 :, j] - (1 - q) * g[j + 1 : -1, j]) / (1 - q)
        g[j + 2 :, j + 1] = lfilter([1.0], [1.0, -r], a)
    i = np.arange(jmax, m + 1)  # α + β = 2 x_end
    j = m - i
    xi = (i - j) * h / 2
    return xi, g[i, j]


@pytest.mark.parametrize("eps_star,lam_star", [(1.0, 10.0), (2.0, 2.0), (1.0, -10.0), (0.5, -20.0)])
def test_closed_form_kernel_solves_the_goursat_problem(eps_star, lam_star):
    c = lam_star / eps_star
    x_end = 1.0
    ms = [50, 100, 200, 400]
    errs = []
    for m in ms:
        xi, k_num = goursat_kernel(c, x_end, m)
        k_closed = kernel(x_end, xi, eps_star, lam_star)
        errs.append(abs(k_num - k_closed).max() / abs(k_closed).max())
    rate = -np.polyfit(np.log(ms), np.log(errs), 1)[0]
    assert rate == pytest.approx(2.0, abs=0.1)
    assert errs[-1] < 1e-4


def test_the_opposite_sign_does_not_solve_it():
    # Guards the sign convention: the kernel built with −λ* fails the Goursat problem.
    xi, k_num = goursat_kernel(10.0, 1.0, 200)
    assert abs(kernel(1.0, xi, 1.0, -10.0) - k_num).max() > 1.0


@pytest.mark.parametrize("lam_star", [7.0, -7.0, 0.0])
def test_kernel_boundary_values_and_removable_singularity(lam_star):
    eps_star = 1.7
    x = np.linspace(0.1, 3.0, 7)
    np.testing.assert_allclose(kernel(x, 0.0, eps_star, lam_star), 0.0, atol=0)
    np.testing.assert_allclose(
        kernel(x, x, eps_star, lam_star), -lam_star * x / (2 * eps_star), rtol=1e-15, atol=0
    )
    # Either side of the switch from the series to I1/J1 (|√q| = 1e-3): continuous.
    c = lam_star / eps_star
    if c:
        for z in (0.999e-3, 1.001e-3):
            xi = math.sqrt(1.0 - z * z / abs(c))
            k = kernel(1.0, xi, eps_star, lam_star)
            series = -c * xi * (0.5 + math.copysign(z * z, c) / 16)
            assert k == pytest.approx(series, rel=1e-13)


# ----------------------------------------------------------------------- quadrature


def consistent_profile(eps_star, lam_star, delta):
    """A smooth φ whose face value equals ∫₀^δ k(δ, ξ) φ(ξ) dξ (as in closed loop)."""

    def psi(xi):
        return np.sin(2.0 * xi) + xi**2

    def k(xi):
        return kernel(delta, xi, eps_star, lam_star)

    i_psi = quad(lambda s: k(s) * psi(s), 0, delta, epsabs=1e-14, epsrel=1e-13)[0]
    i_lin = quad(lambda s: k(s) * s / delta, 0, delta, epsabs=1e-14, epsrel=1e-13)[0]
    alpha = (i_psi - psi(delta)) / (1.0 - i_lin)
    return lambda xi: psi(xi) + alpha * xi / delta


@pytest.mark.parametrize("lam_star", [3.0, -3.0])
def test_face_value_quadrature_is_second_order(lam_star):
    eps_star, delta = 0.8, 2.0
    phi = consistent_profile(eps_star, lam_star, delta)
    exact = phi(delta)
    ns = [40, 80, 160, 320]
    errs = []
    for n in ns:
        x = delta / n * np.arange(1, n + 1)
        column = phi(x)
        column[-1] = 1e6  # the face row is what is being set: it must not matter
        errs.append(abs(BoundaryController(x, delta, eps_star, lam_star).control(column) - exact))
    rate = -np.polyfit(np.log(ns), np.log(errs), 1)[0]
    assert rate == pytest.approx(2.0, abs=0.1)


def test_control_is_vectorised_over_lateral_columns():
    rng = np.random.default_rng(4)
    grid = rectangle_grid(5.0, 12.0, 8.0, nx=16, ny=9, nz=6)
    ctrl = BoundaryController.from_grid(grid, 1.3, 2.1)
    phi = rng.standard_normal(grid.shape)
    u = ctrl.control(phi)
    assert u.shape == (grid.ny, grid.nz)
    loop = np.array([[ctrl.control(phi[:, a, b]) for b in range(grid.nz)] for a in range(grid.ny)])
    np.testing.assert_allclose(u, loop, rtol=1e-14, atol=1e-14)
    assert np.ndim(ctrl.control(phi[:, 0, 0])) == 0
    with pytest.raises(ValueError, match="depth rows"):
        ctrl.control(phi[:-1])


def test_coarse_grid_with_negative_reaction_is_refused():
    x = np.arange(1, 3) * 1.0
    with pytest.raises(InputError, match="too coarse"):
        BoundaryController(x, 2.0, 1.0, -4.0)


# -------------------------------------------------------------- closed-loop decay


def laplacian_1d(n: int, h: float) -> sp.csr_matrix:
    """Dirichlet second difference on n interior nodes."""
    return sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n, n)) / (h * h)


def error_pde_operator(gains, hx, eps_star, lam_star, lateral=()):
    """Method-of-lines operator of φ_t = ε*Δφ + λ*φ on the interior depth nodes.

    The face value U = gains · φ (per lateral column) enters the last interior row as
    its Dirichlet neighbour; gains = 0 is the open loop (φ(δ) = 0).
    """
    n = gains.size - 1
    depth = laplacian_1d(n, hx).tolil()
    depth[n - 1, :] = depth[n - 1, :] + gains[:n] / (hx * hx)
    lat = sp.identity(1, format="csr") * 0.0
    size = 1
    for count, h in lateral:
        op = laplacian_1d(count, h)
        lat = sp.kron(lat, sp.identity(count)) + sp.kron(sp.identity(size), op)
        size *= count
    a = eps_star * (sp.kron(depth.tocsr(), sp.identity(size)) + sp.kron(sp.identity(n), lat))
    return (a + lam_star * sp.identity(n * size)).tocsc()


def fitted_rate(a, phi0, dt, t_end, window):
    """Implicit Euler; the eigenvalue of A behind the late log-L2 slope.

    For an eigenmode implicit Euler multiplies by ρ = 1/(1 − σ dt); σ = (1 − 1/ρ)/dt
    undoes that mapping, so the time step adds no error to the fitted rate.
    """
    lu = splu((sp.identity(a.shape[0], format="csc") - dt * a).tocsc())
    steps = round(t_end / dt)
    t = dt * np.arange(steps + 1)
    norms = np.empty(steps + 1)
    phi = phi0.ravel().copy()
    norms[0] = np.linalg.norm(phi)
    for k in range(1, steps + 1):
        phi = lu.solve(phi)
        norms[k] = np.linalg.norm(phi)
    late = t >= window
    slope = np.polyfit(t[late], np.log(norms[late]), 1)[0]
    rho = math.exp(slope * dt)
    return (1.0 - 1.0 / rho) / dt


@pytest.mark.parametrize("lam_star", [25.0, -20.0])
def test_closed_loop_spectrum_converges_to_the_target_system(lam_star):
    # 1D, δ = 1, ε* = 1: rightmost eigenvalue of the discrete closed loop → −ε*π²/δ².
    eps_star, delta = 1.0, 1.0
    ns = [20, 40, 80, 160]
    errs = []
    for nx in ns:
        hx = delta / nx
        ctrl = BoundaryController(hx * np.arange(1, nx + 1), delta, eps_star, lam_star)
        a = error_pde_operator(ctrl.control(np.eye(nx)), hx, eps_star, lam_star).toarray()
        top = np.linalg.eigvals(a)
        top = top[np.argmax(top.real)]
        errs.append(abs(top - (-eps_star * math.pi**2)) / (eps_star * math.pi**2))
    rate = -np.polyfit(np.log(ns), np.log(errs), 1)[0]
    assert rate == pytest.approx(2.0, abs=0.15)
    assert errs[-1] < 3e-3


def test_inner_loop_stabilises_1d():
    eps_star, lam_star, delta, nx = 2.0, 60.0, 1.0, 100
    hx = delta / nx
    x = hx * np.arange(1, nx)
    phi0 = np.sin(1.3 * x) + 0.4 * x**2
    mu1 = math.pi**2 / delta**2
    open_gains = np.zeros(nx)
    grow = fitted_rate(error_pde_operator(open_gains, hx, eps_star, lam_star), phi0, 2e-3, 1.0, 0.5)
    assert grow == pytest.approx(lam_star - eps_star * mu1, rel=0.05)
    assert grow > 0
    ctrl = BoundaryController(hx * np.arange(1, nx + 1), delta, eps_star, lam_star)
    a = error_pde_operator(ctrl.control(np.eye(nx)), hx, eps_star, lam_star)
    decay = -fitted_rate(a, phi0, 2e-3, 1.0, 0.5)
    assert decay == pytest.approx(eps_star * mu1, rel=0.05)


# slow: a 3-D spectrum fit (~5 s here); the default tier keeps the 1-D case above and the
# 3-D inner loop inside every closed-loop press (test_press)
@pytest.mark.slow
def test_inner_loop_stabilises_3d_rectangle():
    # Ω = [0, 10] × [−10, 10] × [−8, 8] mm, φ_e = 0 on the support and the lateral sides.
    delta, width, height = 10.0, 20.0, 16.0
    eps_star = 5.0
    mu_gamma = math.pi**2 / width**2 + math.pi**2 / height**2
    target = eps_star * (math.pi**2 / delta**2 + mu_gamma)
    lam_star = 2.0 * target  # open loop unstable: λ* > ε* μ1
    grid = rectangle_grid(delta, width, height, nx=40, ny=15, nz=11)
    x, y, z = grid.x[:-1], grid.y, grid.z
    xx, yy, zz = np.meshgrid(x, y, z, indexing="ij")
    phi0 = (
        (xx / delta)
        * (1 - (2 * yy / width) ** 2)
        * (1 - (2 * zz / height) ** 2)
        * (1 + 0.5 * np.sin(math.pi * xx / delta) + 0.3 * np.sin(2 * math.pi * yy / width))
    )
    lateral = [(grid.ny, grid.hy), (grid.nz, grid.hz)]
    ctrl = BoundaryController.from_grid(grid, eps_star, lam_star)
    gains = ctrl.control(np.eye(grid.nx))
    open_loop = error_pde_operator(np.zeros(grid.nx), grid.hx, eps_star, lam_star, lateral)
    grow = fitted_rate(open_loop, phi0, 0.02, 8.0, 4.0)
    assert grow == pytest.approx(lam_star - target, rel=0.05)
    closed = error_pde_operator(gains, grid.hx, eps_star, lam_star, lateral)
    decay = -fitted_rate(closed, phi0, 0.02, 12.0, 6.0)
    assert decay == pytest.approx(target, rel=0.05)


# ----------------------------------------------------------- fingertip depth helpers


@settings(max_examples=100, deadline=None, database=None)
@given(d0=st.floats(-5.0, 20.0), seed=st.integers(0, 2**32 - 1))
def test_face_depth_fit_recovers_the_depth(d0, seed):
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(1, 8)), int(rng.integers(1, 8)))
    g = rng.uniform(0.0, 3.0, shape)
    w = rng.uniform(0.0, 4.0, shape) * (rng.uniform(size=shape) > 0.3)
    w.flat[int(rng.integers(w.size))] = 1.0  # at least one contact node
    target = d0 - g
    target[w == 0] = np.nan  # off-contact values must not matter
    assert face_depth_fit(target, g, w) == pytest.approx(d0, abs=1e-12 * (1 + abs(d0)))


def test_face_depth_fit_is_the_weighted_least_squares_depth():
    rng = np.random.default_rng(7)
    target, g, w = rng.uniform(0, 2, 20), rng.uniform(0, 1, 20), rng.uniform(0.1, 1, 20)
    d = face_depth_fit(target, g, w)

    def cost(dd):
        return float(np.sum(w * (dd - g - target) ** 2))

    assert cost(d) < min(cost(d - 1e-6), cost(d + 1e-6))
    with pytest.raises(InputError, match="all zero"):
        face_depth_fit(target, g, np.zeros(20))
    with pytest.raises(InputError, match="one shape"):
        face_depth_fit(target, g[:-1], w)
    with pytest.raises(InputError, match="non-negative"):
        face_depth_fit(target, g, -w)


depths = st.floats(-10.0, 30.0)


@settings(max_examples=300, deadline=None, database=None)
@given(
    d_cmd=depths,
    d_prev=depths,
    d_max=st.floats(0.5, 20.0),
    dt=st.floats(1e-4, 0.1),
    approaching=st.booleans(),
)
def test_limit_depth_never_exceeds_rate_or_depth(d_cmd, d_prev, d_max, dt, approaching):
    d_prev = min(d_prev, d_max)  # every previous command went through the clip
    d = limit_depth(d_cmd, d_prev, dt, d_max=d_max, approaching=approaching)
    v = 2.0 if approaching else 20.0
    assert abs(d - d_prev) <= v * dt * (1 + 1e-12) + 1e-12
    assert d <= d_max
    if abs(d_cmd - d_prev) <= v * dt and d_cmd <= d_max:
        assert d == pytest.approx(d_cmd, abs=1e-12)


def test_limit_depth_speeds_and_clip():
    dt = 1e-3
    assert limit_depth(5.0, 0.0, dt, d_max=10.0) == pytest.approx(0.02)
    assert limit_depth(5.0, 0.0, dt, d_max=10.0, approaching=True) == pytest.approx(0.002)
    assert limit_depth(-5.0, 1.0, dt, d_max=10.0) == pytest.approx(0.98)
    assert limit_depth(12.0, 9.995, dt, d_max=10.0) == 10.0
    assert limit_depth(12.0, 11.0, dt, d_max=10.0) == 10.0  # safety clip wins
    with pytest.raises(InputError, match="v_min"):
        limit_depth(1.0, 0.0, dt, v_min=30.0, d_max=10.0)
    with pytest.raises(InputError):
        limit_depth(math.nan, 0.0, dt, d_max=10.0)


@settings(max_examples=100, deadline=None, database=None)
@given(
    targets=st.lists(st.floats(-50.0, 50.0), min_size=1, max_size=60),
    rate=st.floats(0.1, 50.0),
    dt=st.floats(1e-4, 0.1),
)
def test_rate_limiter_never_exceeds_its_rate(targets, rate, dt):
    lim = RateLimiter(rate, dt, initial=0.0)
    prev = 0.0
    for target in targets:
        out = lim.step(target)
        assert abs(out - prev) <= rate * dt * (1 + 1e-12) + 1e-12
        assert abs(target - out) <= abs(target - prev) + 1e-12  # moves toward the target
        prev = out


def test_rate_limiter_reaches_a_constant_target():
    lim = RateLimiter(20.0, 1e-3)
    outs = [lim.step(1.0) for _ in range(60)]
    assert outs[49] == pytest.approx(1.0) and outs[-1] == 1.0
    assert outs[0] == pytest.approx(0.02)
    lim.reset(3.0)
    assert lim.value == 3.0


# The library's θ under its default reading (the contact layer) on each Table II
# material's own controller grid: ε is 10³–10⁴ mm²/s there, the depth grid 12 cells of a
# 1–30 mm sample. λ1 puts λ* = 2 ε*(π²/δ² + μ_Γ), so the error PDE grows in open loop and
# only the kernel can make it decay at the target rate.
TABLE2 = (
    "silicone-40a",
    "silicone-60a",
    "nano-foam",
    "ceramic-plate",
    "glass-tube",
    "thin-porcelain",
)


@pytest.mark.parametrize(
    "name",
    # the soft default material and the glass tube (the farthest from its target, 3 %) in
    # the default tier, ~1.5 s each; the other four in the slow tier
    [
        pytest.param(n, marks=[] if n in ("nano-foam", "glass-tube") else [pytest.mark.slow])
        for n in TABLE2
    ],
)
def test_inner_loop_decays_at_the_target_rate_on_the_library_materials(name, catalogue):
    """The inner loop decays at ε*(π²/δ² + μ_Γ) (within 5 %) with the library's θ of the
    default (contact-layer) reading, on each Table II sample's own box."""
    material = catalogue.get(name)
    assert material.reading == "contact-layer"
    # the depth refined from the controller's 12 cells to 40 (the rate is compared with
    # the continuous ε*(π²/δ² + μ_Γ), and the kernel's quadrature error on 12 cells is
    # 4–8 % at this λ*), 4 mm sideways (the kernel acts per column; the lateral modes only
    # add ε*μ_Γ, to 0.8 % at this spacing): seconds instead of minutes per material
    grid = material.sample.grid(lateral_spacing_mm=4.0, depth_cells=40)
    width, height = material.sample.width_mm, material.sample.height_mm
    delta = material.sample.thickness_mm
    mu = math.pi**2 / delta**2 + math.pi**2 / width**2 + math.pi**2 / height**2
    lambda2 = 0.5
    eps_star = material.theta.epsilon / (1 - lambda2)
    target = eps_star * mu
    lambda1 = 2 * target * (1 - lambda2) - material.theta.lam  # λ* = 2 ε* μ
    gains = AdmittanceGains(lambda1, lambda2)
    eps_c, lam_star = inner_loop_coefficients(material.theta.epsilon, material.theta.lam, gains)
    assert eps_c == pytest.approx(eps_star) and lam_star == pytest.approx(2 * target)
    x, y, z = grid.x[:-1], grid.y, grid.z
    xx, yy, zz = np.meshgrid(x, y, z, indexing="ij")
    phi0 = (
        (xx / delta)
        * (1 - (2 * yy / width) ** 2)
        * (1 - (2 * zz / height) ** 2)
        * (1 + 0.5 * np.sin(math.pi * xx / delta) + 0.3 * np.sin(2 * math.pi * yy / width))
    )
    lateral = [(grid.ny, grid.hy), (grid.nz, grid.hz)]
    gains_u = BoundaryController.from_grid(grid, eps_star, lam_star).control(np.eye(grid.nx))
    dt = 0.04 / target  # fitted_rate removes the step's effect on the rate exactly
    open_loop = error_pde_operator(np.zeros(grid.nx), grid.hx, eps_star, lam_star, lateral)
    grow = fitted_rate(open_loop, phi0, dt, 8.0 / target, 4.0 / target)
    assert grow == pytest.approx(lam_star - target, rel=0.05)
    closed = error_pde_operator(gains_u, grid.hx, eps_star, lam_star, lateral)
    decay = -fitted_rate(closed, phi0, dt, 12.0 / target, 6.0 / target)
    print(f"{name}: target {target:.5g}/s, closed loop {decay:.5g}/s ({decay / target - 1:+.2%})")
    assert decay == pytest.approx(target, rel=0.05)


def test_the_kernel_on_the_plants_own_interior_decays_at_eps_mu_plus_lambda1():
    """Below the face f = 0 (the force enters at the face, under either reading), so the
    interior error obeys (ε, λ), not the reduction's (ε*, λ*). The (ε*, λ*) kernel turns
    it into w_t = ε w_xx − λ1 w (docs/control.md §4): decay ε π²/δ² + λ1."""
    eps, lam, delta, nx = 2.0, 30.0, 1.0, 100
    gains = AdmittanceGains(8.0, 0.5)
    eps_star, lam_star = inner_loop_coefficients(eps, lam, gains)
    hx = delta / nx
    x = hx * np.arange(1, nx)
    phi0 = np.sin(1.3 * x) + 0.4 * x**2
    ctrl = BoundaryController(hx * np.arange(1, nx + 1), delta, eps_star, lam_star)
    interior = error_pde_operator(ctrl.control(np.eye(nx)), hx, eps, lam)
    decay = -fitted_rate(interior, phi0, 2e-3, 1.0, 0.5)
    assert decay == pytest.approx(eps * math.pi**2 / delta**2 + gains.lambda1, rel=0.01)
    assert decay != pytest.approx(eps_star * math.pi**2 / delta**2, rel=0.05)
