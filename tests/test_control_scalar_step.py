"""A control step reads precomputed scalars (issue 14); each one against its definition.

The table interpolation against ``numpy.interp``; the per-contact-set sums against masked
sums; the inner loop's boundary value against ``mean over the reference contact of
∫k (φ̂ − φ_d)`` computed from the observer's full field and the planner's reference field,
as the step computed it before.
"""

from __future__ import annotations

import numpy as np
import pytest

from catchctl.control.gains import AdmittanceGains
from catchctl.control.planner import interp
from catchctl.control.press_controller import PressController, PressTargets, force_profile
from catchctl.materials import load_catalogue
from catchctl.model.templates import SphereTip


@pytest.mark.parametrize("seed", range(5))
def test_interp_is_numpy_interp(seed):
    rng = np.random.default_rng(seed)
    # non-decreasing with repeated runs, like a force table that starts at zero
    xp = np.sort(np.round(rng.random(30) * 5, 1))
    xp[:4] = 0.0
    fp = np.cumsum(rng.random(30))
    xs = np.concatenate([rng.uniform(-1, 6, 200), xp, [xp[0], xp[-1]]])
    got = [interp(float(x), xp.tolist(), fp.tolist()) for x in xs]
    assert np.array_equal(got, np.interp(xs, xp, fp))


@pytest.fixture(scope="module")
def controller():
    foam = load_catalogue().get("nano-foam")
    ctl = PressController(
        foam.sample.grid(),
        foam.theta,
        SphereTip(),
        AdmittanceGains(0.2, 0.5),
        PressTargets(force_profile("step", 8.0), 8.0, foam.limits.max_depth_mm),
        contact_layer_mm=foam.contact_layer_mm,
    )
    ctl.reset()
    return ctl


def test_contact_sums_are_masked_sums(controller):
    planner = controller.planner
    values = np.random.default_rng(3).normal(size=planner.grid.mask.shape)
    sums = planner.contact_sums(values)
    for j, size in enumerate(planner.contact_sizes):
        contact = planner.contact_at(j, 0.0)
        assert size == int(contact.sum())
        assert sums[j] == pytest.approx(values[contact].sum(), abs=1e-12)


def test_boundary_is_the_mean_kernel_integral_of_the_error(controller):
    """The step's boundary value, from the full fields (the step's former arithmetic)."""
    ctl = controller
    rng = np.random.default_rng(11)
    reference_integrals = ctl.planner.project(ctl.boundary.gains)  # ∫k φ_d per table depth
    checked = 0
    for f in range(40):
        t = f / 60
        ctl.on_frame(t, float(rng.uniform(0, 10)), float(rng.uniform(0, 3)))
        estimate = ctl.boundary.control(ctl.observer.phi)  # ∫k φ̂ from the rebuilt field
        out = ctl.step(t)
        k, w = ctl.planner.bracket(out.reference_depth_mm)
        contact = ctl.planner.contact_at(k, w)
        if not contact.any():
            assert out.boundary_mm == 0.0
            continue
        reference = (1 - w) * reference_integrals[k] + w * reference_integrals[k + 1]
        expected = float((estimate - reference)[contact].mean())
        assert out.boundary_mm == pytest.approx(expected, rel=1e-9, abs=1e-12)
        checked += 1
    assert checked > 20
