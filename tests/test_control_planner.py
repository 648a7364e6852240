"""Physics-guided planning under the contact-layer reading: the creep of a held force.

- :class:`HeldForcePlan` on a contact whose relaxed and unrelaxed force–depth maps are
  linear (``F∞ = K∞ d``, ``F0 = K0 d``) is the standard linear solid's creep under a
  step force, ``d(t) = F/K∞ − (F/K∞ − F/K0) exp(−t (K∞/K0)/γ)`` (closed form);
- on the built-in plant (the library's foam, default reading) the planned depth program,
  played open loop at the controller's rate limit, holds the true resultant at the target
  while the sample creeps, where holding the quasi-static depth overshoots by about the
  unrelaxed-to-relaxed ratio E0/E∞;
- the outer loop's resultant-level a2: with the layer's force leading its strain the
  loop gain must fall below one well before the frame rate (docs/control.md §1).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from catchctl.control.backstepping import RateLimiter
from catchctl.control.gains import AdmittanceGains
from catchctl.control.planner import HeldForcePlan, QuasiStaticPlanner
from catchctl.control.press_controller import LAMBDA_REF_PER_S, resultant_rate_coefficient
from catchctl.errors import InputError
from catchctl.model.material import FREE_FACE_LAG, Theta
from catchctl.model.plant import ViscoelasticPlant
from catchctl.model.templates import SphereTip


def _linear_planner(k_relaxed: float, k_instant: float, gamma: float) -> SimpleNamespace:
    """What HeldForcePlan reads of a planner, for linear maps up to 10 mm."""
    depths = np.linspace(0.0, 10.0, 101)
    theta = Theta(epsilon=1.0, a1=1.0, a2=gamma, lam=-0.01)
    return SimpleNamespace(
        depths=depths, forces=k_relaxed * depths, instant_forces=k_instant * depths, theta=theta
    )


@pytest.mark.parametrize(("ratio", "gamma"), [(0.4, 0.667), (0.5, 0.25), (0.9, 0.00833)])
def test_held_force_plan_is_the_creep_of_a_standard_linear_solid(ratio, gamma):
    k_relaxed, force, dt = 6.0, 8.0, 1e-3
    k_instant = k_relaxed / ratio
    plan = HeldForcePlan(_linear_planner(k_relaxed, k_instant, gamma), dt)  # type: ignore[arg-type]
    tau = FREE_FACE_LAG * gamma / ratio  # the retardation time of the resultant
    steps = round(5 * tau / dt)
    depth = np.array([plan.step(force) for _ in range(steps)])
    t = dt * np.arange(1, steps + 1)
    exact = force / k_relaxed - (force / k_relaxed - force / k_instant) * np.exp(-t / tau)
    np.testing.assert_allclose(depth, exact, rtol=1e-9)
    plan.reset()
    assert plan.step(force) == pytest.approx(exact[0], rel=1e-9)


def test_held_force_plan_needs_an_instantaneous_map():
    planner = _linear_planner(6.0, 12.0, 0.5)
    planner.instant_forces = None
    with pytest.raises(InputError, match="instantaneous"):
        HeldForcePlan(planner, 1e-3)  # type: ignore[arg-type]


def test_planned_creep_holds_the_plants_true_force(catalogue):
    """Open loop on the plant: the plan holds the force; the relaxed depth overshoots."""
    foam = catalogue.get("nano-foam")
    grid, tip, target, dt = foam.sample.grid(), SphereTip(13.0), foam.limits.target_force_n, 1e-3
    planner = QuasiStaticPlanner(
        grid, foam.theta, tip, foam.limits.max_depth_mm, force_cap_n=3 * target,
        contact_layer_mm=foam.contact_layer_mm,
    )  # fmt: skip
    assert planner.instant_forces is not None
    assert np.all(planner.instant_forces >= planner.forces)
    plan = HeldForcePlan(planner, dt)
    static_depth = planner.depth_for_force(target)
    held = ViscoelasticPlant(grid, foam.theta, dt, "bdf2", foam.contact_layer_mm)
    relaxed = ViscoelasticPlant(grid, foam.theta, dt, "bdf2", foam.contact_layer_mm)
    rate_held, rate_relaxed = RateLimiter(20.0, dt), RateLimiter(20.0, dt)
    f_held, f_relaxed = [], []
    for _ in range(round(4.0 / dt)):
        held.step_indent(rate_held.step(plan.step(target)), tip)
        relaxed.step_indent(rate_relaxed.step(static_depth), tip)
        f_held.append(held.resultant_force())
        f_relaxed.append(relaxed.resultant_force())
    f_held, f_relaxed = np.array(f_held), np.array(f_relaxed)
    after_approach = slice(round(0.2 / dt), None)
    worst = float(np.max(np.abs(f_held[after_approach] / target - 1)))
    print(f"held: worst {worst:.2%} off; relaxed depth: peak {f_relaxed.max() / target:.3f}×")
    assert worst < 0.05
    # the depth the force relaxes to first carries about E0/E∞ = 1/0.4 of it
    assert f_relaxed.max() > 1.8 * target
    assert f_relaxed[-1] == pytest.approx(target, rel=0.05)


def _loop_gain(omega, a1, a2, gains, k_relaxed, gamma, ratio):
    """|G P|: the admittance G times the contact's SLS stiffness P, at ω."""
    s = 1j * omega
    g = (a1 + a2 * s) / (gains.lambda1 + gains.lambda2 * s)
    p = k_relaxed * (1 + gamma / ratio * s) / (1 + gamma * s)
    return np.abs(g * p)


@pytest.mark.parametrize(("ratio", "gamma"), [(0.4, 0.667), (0.5, 0.25), (0.9, 0.00833)])
def test_resultant_a2_lets_the_loop_gain_fall_below_one_before_the_frame_rate(ratio, gamma):
    gains, k_relaxed = AdmittanceGains(0.2, 0.5), 6.0
    a1 = LAMBDA_REF_PER_S / k_relaxed
    theta = Theta(epsilon=1.0, a1=1.0, a2=gamma, lam=-0.01)
    nyquist = math.pi * 60.0  # the 60 Hz frames' Nyquist frequency, rad/s
    a2 = resultant_rate_coefficient(a1, theta, contact_layer_mm=1.0)
    assert _loop_gain(nyquist, a1, a2, gains, k_relaxed, gamma, ratio) < 0.2
    maxwell = resultant_rate_coefficient(a1, theta, contact_layer_mm=None)
    assert maxwell == pytest.approx(gamma * a1)
    if nyquist * gamma > 10:
        # the soft samples: the traction reading's a2 = γ a1 would leave the loop gain at
        # λ_ref (γ/(E∞/E0))/λ2 > 1 up to the frame rate (a limit cycle in the press)
        high = _loop_gain(nyquist, a1, maxwell, gains, k_relaxed, gamma, ratio)
        assert high == pytest.approx(LAMBDA_REF_PER_S * gamma / ratio / gains.lambda2, rel=0.05)
        assert high > 1


# -- several fingertips (issue 15): the coupled quasi-static plan -------------------------


def _two_spheres(spacing_mm: float):
    from catchctl.model.fingers import FingerPlacement

    s = spacing_mm / 2
    return [FingerPlacement(SphereTip(), -s, 0.0), FingerPlacement(SphereTip(), s, 0.0)]


@pytest.mark.parametrize("name", ["nano-foam", "silicone-40a"])
def test_multi_finger_plan_reproduces_the_targets_on_the_relaxed_plant(name):
    """Touching (26 mm) to far apart (80 mm), 5/5 N and 3/7 N: within 1 % on a plant
    the planner never saw (backward Euler held at the planned depths until relaxed)."""
    from catchctl.control.multi_planner import MultiFingerPlanner
    from catchctl.materials import load_catalogue
    from catchctl.model.grid import rectangle_grid

    m = load_catalogue().get(name)
    grid = rectangle_grid(m.sample.thickness_mm, 120.0, 40.0, 12, 59, 19)
    gains = []
    for spacing in (26.0, 40.0, 80.0):
        tips = _two_spheres(spacing)
        planner = MultiFingerPlanner(grid, m.theta, tips, m.limits.max_depth_mm, m.contact_layer_mm)
        for targets in ([5.0, 5.0], [3.0, 7.0]):
            plan = planner.plan(targets)
            held = ViscoelasticPlant(grid, m.theta, 0.5, "backward-euler", m.contact_layer_mm)
            for _ in range(60):  # 30 s: many relaxation times of the layer
                held.step_fingers(plan.depths_mm, tips)
            assert held.finger_forces() == pytest.approx(targets, rel=0.01)
            assert plan.achieved_n == pytest.approx(targets, rel=1e-5)
            k = plan.stiffness_n_per_mm
            assert k[0, 1] < 0 and k[1, 0] < 0 and np.all(np.diag(k) > 0)
            # beside a pressing neighbour each fingertip must go deeper than alone
            assert np.all(plan.depths_mm >= plan.alone_depths_mm)
            gains.append(float(np.max(plan.depths_mm / plan.alone_depths_mm - 1)))
    # the extra depth the neighbour costs shrinks with spacing (per target pair)
    assert gains[0] > gains[2] > gains[4] and gains[1] > gains[3] > gains[5]
    # measured at 26 mm: 2.1 % (foam), 0.94 % (silicone-40a); at 80 mm 1.1e-4, 2.1e-5
    assert gains[0] > 0.005 and gains[4] < 1e-3


def test_multi_finger_plan_is_refused_in_one_line():
    from catchctl.control.multi_planner import MultiFingerPlanner
    from catchctl.materials import load_catalogue

    m = load_catalogue().get("nano-foam")
    grid = m.sample.grid()
    planner = MultiFingerPlanner(
        grid, m.theta, _two_spheres(26.0), m.limits.max_depth_mm, m.contact_layer_mm
    )
    for targets, words in (([5.0], "1 target forces given for 2"), ([5.0, -1.0], ">= 0 N")):
        with pytest.raises(InputError, match=words):
            planner.plan(targets)
    with pytest.raises(InputError, match="cannot reach 1e\\+06 N"):
        planner.plan([5.0, 1e6])
    with pytest.raises(InputError, match="overlap"):
        MultiFingerPlanner(grid, m.theta, _two_spheres(20.0), 20.0, m.contact_layer_mm)
    lifted = planner.plan([0.0, 5.0])
    assert lifted.depths_mm[0] == 0.0 and lifted.achieved_n[1] == pytest.approx(5.0, rel=1e-5)
