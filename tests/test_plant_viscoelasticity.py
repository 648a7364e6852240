"""The contact-layer reading (docs/model.md §1) against independent references.

* the lumped limit is the paper's eq. general1D (standard linear solid) in closed form;
* a column's whole relaxation and creep curves against the numerically inverted
  transforms of the continuum problem (Talbot), and second order in time from the first
  step on;
* the library's soft samples relax under a held depth and creep under a held force,
  monotonically, with their stated relaxation time, E∞/E0 and retardation time (an SLS
  fitted to the plant's curve; the SLS is the reference model, not the code);
* static sphere indentation against Hertz.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from closed_forms import talbot

from catchctl.analysis.ramp_hold import fit_ramp_hold
from catchctl.devices.simulator import force_patch
from catchctl.materials import load_catalogue
from catchctl.model.grid import column_grid
from catchctl.model.material import Theta
from catchctl.model.plant import ViscoelasticPlant
from catchctl.model.templates import FlatTip, SphereTip

SOFT = ["silicone-40a", "silicone-60a", "nano-foam"]
RAMP_S = 0.05


@pytest.fixture(scope="module")
def layered():
    """The library mapped for the contact-layer reading."""
    return load_catalogue(reading="contact-layer")


SPHERE = SphereTip(13.0, footprint_mm=13.0)


def _fit_sls(t: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(final, instant, τ) of the SLS ramp response closest to ``y`` (the fit is checked
    against an independently integrated SLS in test_analysis_ramp_hold.py)."""
    fit = fit_ramp_hold(t, y, RAMP_S)
    return fit.final, fit.instant, fit.tau_s


# -- the lumped limit ------------------------------------------------------------------


def _lumped(h: float) -> tuple[ViscoelasticPlant, Theta]:
    """A column whose bulk is negligible: a 0.05 nm half cell, no diffusion to speak of."""
    theta = Theta(epsilon=1e-16, a1=40.0, a2=12.0, lam=-1.0)  # β = 1/40, γ = 0.3, k = 1/40
    return ViscoelasticPlant(column_grid(2e-7, 2), theta, dt=1e-4, contact_layer_mm=h), theta


def test_lumped_limit_relaxation_is_general1d():
    """Step strain U: t = k h U + (β h/γ − k h) U e^{−t/γ} (eq. general1D), to 1e-6."""
    h, u = 5.0, 0.4
    plant, th = _lumped(h)
    k, beta, gamma = -th.lam / th.a1, th.beta, th.gamma
    worst = 0.0
    for step in range(1, 20001):
        plant.step_indent(u, FlatTip(10.0))
        if step % 500 == 0:
            t = step * plant.dt
            exact = k * h * u + (beta * h / gamma - k * h) * u * math.exp(-t / gamma)
            worst = max(worst, abs(plant.traction[0, 0] / exact - 1))
    assert worst < 1e-6


def test_lumped_limit_creep_is_general1d():
    """Step traction T: φ = T/(k h) + (γ/(β h) − 1/(k h)) T e^{−t k/β}, to 1e-6."""
    h, traction = 5.0, 0.01
    plant, th = _lumped(h)
    k, beta, gamma = -th.lam / th.a1, th.beta, th.gamma
    worst = 0.0
    for step in range(1, 20001):
        plant.step_traction(traction)
        if step % 500 == 0:
            t = step * plant.dt
            exact = traction / (k * h) + (gamma / (beta * h) - 1 / (k * h)) * traction * math.exp(
                -t * k / beta
            )
            worst = max(worst, abs(plant.face_phi[0, 0] / exact - 1))
    assert worst < 1e-6


# -- the column against its transforms ---------------------------------------------------

COLUMN_THETA = Theta(epsilon=40.0, a1=30.0, a2=9.0, lam=-0.1)  # γ = 0.3 s
COLUMN_DELTA, COLUMN_LAYER = 20.0, 15.0


def _face_impedance(s: np.ndarray) -> np.ndarray:
    """t(s)/U(s) of the continuum column: the layer's Maxwell arm beside the bulk."""
    th = COLUMN_THETA
    q = np.sqrt((s - th.lam) / th.epsilon)
    layer = th.beta * COLUMN_LAYER * (s - th.lam) / (1 + th.gamma * s)
    return layer + th.beta * th.epsilon * q / np.tanh(q * COLUMN_DELTA)


def test_column_indentation_and_creep_against_talbot():
    """Whole curves of a held depth and a held traction, against the inverse transforms."""
    u, traction = 0.5, 0.02
    grid = column_grid(COLUMN_DELTA, 400)
    relax = ViscoelasticPlant(grid, COLUMN_THETA, dt=2e-4, contact_layer_mm=COLUMN_LAYER)
    creep = ViscoelasticPlant(grid, COLUMN_THETA, dt=2e-4, contact_layer_mm=COLUMN_LAYER)
    errors = []
    for k in range(1, 10001):
        relax.step_indent(u, FlatTip(10.0))
        creep.step_traction(traction)
        if k % 1000 == 0:
            t = k * 2e-4
            force = talbot(lambda s: (u / s) * _face_impedance(s), t)
            depth = talbot(lambda s: (traction / s) / _face_impedance(s), t)
            errors.append(abs(relax.traction[0, 0] / force - 1))
            errors.append(abs(creep.face_phi[0, 0] / depth - 1))
    assert max(errors) < 2e-3


def test_column_closed_form_is_second_order_in_space():
    """The layered column's impedance t/U against its closed form at s → 0 (held depth,
    the static scheme) and along a held-traction curve (small dt): the error falls 4× per
    halving of the depth spacing."""
    u = 0.5
    static_errors, creep_errors = [], []
    for cells in (10, 20, 40):
        grid = column_grid(COLUMN_DELTA, cells)
        plant = ViscoelasticPlant(grid, COLUMN_THETA, 1.0, "static", COLUMN_LAYER)
        plant.step_indent(u, FlatTip(10.0))
        exact = u * _face_impedance(1e-12)
        static_errors.append(abs(plant.traction[0, 0] / exact - 1))
        creep = ViscoelasticPlant(grid, COLUMN_THETA, dt=1e-4, contact_layer_mm=COLUMN_LAYER)
        for _ in range(2000):
            creep.step_traction(0.02)
        depth = talbot(lambda s: (0.02 / s) / _face_impedance(s), 0.2)
        creep_errors.append(abs(creep.face_phi[0, 0] / depth - 1))
    for errors in (static_errors, creep_errors):
        rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
        assert rates == pytest.approx([2.0, 2.0], abs=0.3), (errors, rates)


def test_time_stepping_is_second_order_from_the_first_step():
    """Error at 0.05 s after a step falls 4× per halving of dt (the first steps included)."""
    grid = column_grid(COLUMN_DELTA, 40)
    reference = ViscoelasticPlant(grid, COLUMN_THETA, dt=5e-6, contact_layer_mm=COLUMN_LAYER)
    for _ in range(10000):
        reference.step_traction(0.02)
    exact = reference.face_phi[0, 0]
    errors = []
    for dt in (2e-3, 1e-3, 5e-4):
        plant = ViscoelasticPlant(grid, COLUMN_THETA, dt=dt, contact_layer_mm=COLUMN_LAYER)
        for _ in range(round(0.05 / dt)):
            plant.step_traction(0.02)
        errors.append(abs(plant.face_phi[0, 0] - exact))
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert rates == pytest.approx([2.0, 2.0], abs=0.3)


# -- the library's soft samples ------------------------------------------------------------


def _target_depth(material) -> float:
    static = ViscoelasticPlant(
        material.sample.grid(), material.theta, 1.0, "static", material.contact_layer_mm
    )
    lo, hi = 0.0, material.limits.max_depth_mm
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        static.step_indent(mid, SPHERE)
        below = static.resultant_force() < material.limits.target_force_n
        lo, hi = (mid, hi) if below else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("name", SOFT)
def test_held_depth_relaxes_with_the_materials_time_and_ratio(name, layered):
    """Ramp (50 ms) to the target force's depth and hold: the force peaks, then falls
    monotonically; the SLS fitted to it has the stated τ and E∞/E0 within 10 %."""
    m = layered.get(name)
    depth = _target_depth(m)
    tau, ratio = m.mechanics.relaxation_time_s, m.mechanics.relaxed_ratio
    plant = ViscoelasticPlant(m.sample.grid(), m.theta, 1e-3, "bdf2", m.contact_layer_mm)
    t = np.arange(1, round(6 * tau / ratio / 1e-3) + 1) * 1e-3
    force = np.array(
        [(plant.step_indent(depth * min(s / RAMP_S, 1.0), SPHERE), plant.resultant_force())[1]
         for s in t]
    )  # fmt: skip
    held = force[t >= RAMP_S]
    assert np.max(np.diff(held)) <= 1e-9 * held[0]
    final, instant, tau_fit = _fit_sls(t, force)
    assert tau_fit == pytest.approx(tau, rel=0.10)
    assert final / instant == pytest.approx(ratio, rel=0.10)


@pytest.mark.parametrize("name", SOFT)
def test_held_force_creeps_with_the_materials_retardation_time(name, layered):
    """Ramp a pressure patch of about the reference contact to the target force and hold:
    the face creeps monotonically deeper with the SLS retardation time τ/(E∞/E0)."""
    m = layered.get(name)
    tau, ratio = m.mechanics.relaxation_time_s, m.mechanics.relaxed_ratio
    grid = m.sample.grid()
    radius = m.mechanics.reference_contact(m.limits.target_force_n)[0]
    y, z = grid.face_coordinates()
    patch = m.limits.target_force_n * force_patch(y, z, 1.6 * radius, grid.cell_area)
    plant = ViscoelasticPlant(grid, m.theta, 1e-3, "bdf2", m.contact_layer_mm)
    t = np.arange(1, round(6 * tau / ratio / 1e-3) + 1) * 1e-3
    depth = []
    for s in t:
        plant.step_traction(min(s / RAMP_S, 1.0) * patch)
        depth.append(plant.face_phi.max())
    depth = np.array(depth)
    held = depth[t >= RAMP_S]
    assert np.min(np.diff(held)) >= -1e-9 * held[-1]
    _, _, retardation = _fit_sls(t, depth)
    assert retardation == pytest.approx(tau / ratio, rel=0.10)


@pytest.mark.parametrize("name", SOFT)
def test_static_sphere_indentation_follows_hertz(name, layered):
    """R = 13 mm, 0.1–1 mm deep, 1 mm grid: F within 15 % of (4/3) E* √R d^{3/2}."""
    m = layered.get(name)
    estar = m.mechanics.indentation_modulus
    grid = m.sample.grid(lateral_spacing_mm=1.0, depth_cells=m.sample.thickness_mm)
    static = ViscoelasticPlant(grid, m.theta, 1.0, "static", m.contact_layer_mm)
    for depth in (0.1, 0.2, 0.5, 1.0):
        static.step_indent(depth, SPHERE)
        hertz = 4.0 / 3.0 * estar * math.sqrt(13.0) * depth**1.5
        assert static.resultant_force() == pytest.approx(hertz, rel=0.15), depth
