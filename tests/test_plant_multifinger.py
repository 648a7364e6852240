"""Several rigid fingertips on one plant (issue 15): superposition, N = 1, interaction.

- Prescribed tractions (fixed contact sets): the N-fingertip field is the sum of the
  fingertips' own fields to 1e-9, over a dynamic program with the contact layer, on the
  compiled spectral path and on the sparse one; each fingertip's field reaches the
  other's footprint, so a sum that ignored either would fail.
- Position in: the joint press's field is the sum of each fingertip's own traction
  history replayed alone (the contact solve's multipliers drive the same linear PDE).
- N = 1 is the single press to the last bit, and it meets the closed forms the single
  press meets (tests/closed_forms.py: step indentation and creep by Talbot inversion).
- Unilateral contact: two spheres lose force to each other (the face sinks under the
  neighbour), measured; the loss decays monotonically with spacing, below 1e-3 far apart.
- Bad placements are refused in one line.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from closed_forms import creep_transform, indentation_transform, talbot

from catchctl.devices.simulator import force_patch
from catchctl.errors import InputError
from catchctl.materials import load_catalogue
from catchctl.model.fingers import FingerPlacement, check_placements
from catchctl.model.grid import column_grid, rectangle_grid
from catchctl.model.material import Theta
from catchctl.model.plant import ViscoelasticPlant
from catchctl.model.templates import CylinderTip, FlatTip, SphereTip

THETA = Theta(epsilon=102.4, a1=43.8, a2=13.14, lam=-1.6667)  # the closed forms' θ
DELTA = 20.0
FOAM = load_catalogue().get("nano-foam")
GRID = rectangle_grid(FOAM.sample.thickness_mm, 60.0, 30.0, 10, 29, 14)


def _plant(grid, scheme="bdf2", material=FOAM, dt=1e-3):
    return ViscoelasticPlant(grid, material.theta, dt, scheme, material.contact_layer_mm)


def _patches(grid, centres, radius=5.0):
    y, z = grid.face_coordinates()
    return np.array([force_patch(y - cy, z - cz, radius, grid.cell_area) for cy, cz in centres])


def _relative(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("path", ["spectral", "sparse"])
def test_prescribed_tractions_superpose_exactly(path):
    grid = GRID if path == "spectral" else dataclasses.replace(GRID, cross_section="disk")
    centres = [(-9.0, 0.0), (8.0, 2.0)]
    patches = _patches(grid, centres)
    joint, one, two = (_plant(grid) for _ in range(3))
    assert (type(joint._state).__name__ == "_SpectralState") == (path == "spectral")
    worst = 0.0
    for k in range(1, 301):
        t = k * 1e-3
        forces = (6.0 * min(t / 0.1, 1.0), 3.0 + 2.0 * math.sin(40.0 * t))
        joint.step_finger_forces(forces, patches)
        one.step_finger_forces(forces[:1], patches[:1])
        two.step_finger_forces(forces[1:], patches[1:])
        if k % 50 == 0:
            for name in ("phi", "traction", "layer_traction"):
                a = getattr(joint, name)
                b = getattr(one, name) + getattr(two, name)
                worst = max(worst, _relative(a, b))
    assert worst < 1e-9
    # not trivially so: each fingertip's own field is felt under the other's patch
    face_one, face_two = one.face_phi, two.face_phi
    under_two = patches[1] > 0
    assert face_one[under_two].max() > 0.01 * face_one.max()
    assert face_two[patches[0] > 0].max() > 0.01 * face_two.max()


def test_a_joint_press_is_the_sum_of_its_fingertips_own_traction_histories():
    """Position in (backward Euler: no self-starting step blends two contact solves)."""
    tips = [FingerPlacement(SphereTip(), -11.0, 0.0), FingerPlacement(FlatTip(4.0), 10.0, 1.0)]
    joint = _plant(GRID, "backward-euler")
    alone = [_plant(GRID, "backward-euler") for _ in tips]
    shape = GRID.mask.shape
    for k in range(1, 121):
        d = (1.2 * min(k / 60, 1.0), 0.8 * math.sin(math.pi * k / 240))
        joint.step_fingers(d, tips)
        masks = joint.finger_contact_masks()
        assert not (masks[0] & masks[1]).any()
        for j, plant in enumerate(alone):
            own = np.where(joint.finger_contact_masks()[j], joint.traction, 0.0)
            plant.step_traction(own.reshape(shape))
    total = alone[0].phi + alone[1].phi
    assert _relative(joint.phi, total) < 1e-9
    assert _relative(joint.layer_traction, alone[0].layer_traction + alone[1].layer_traction) < 1e-9
    assert joint.finger_forces().min() > 0.5
    # the other fingertip's share of the field under each contact is far above 1e-9
    for j in range(2):
        under = joint.finger_contact_masks()[j]
        other = alone[1 - j].face_phi[under]
        assert np.abs(other).max() > 1e-3 * np.abs(joint.face_phi).max()


def test_one_fingertip_is_the_single_press_bit_for_bit():
    placement = FingerPlacement(SphereTip(11.0), 2.0, -1.0)
    single, many = _plant(GRID), _plant(GRID)
    for k in range(1, 160):
        d = 1.0 * min(k / 40, 1.0) + 0.05 * math.sin(k / 9)
        a = single.step_indent(d, placement.template, placement.centre_yz)
        b = many.step_fingers([d], [placement])
        assert np.array_equal(a.active, b.active) and a.iterations == b.iterations
    for name in ("phi", "traction", "layer_traction"):
        assert np.array_equal(getattr(single, name), getattr(many, name)), name
    assert many.finger_forces()[0] == pytest.approx(single.resultant_force(), rel=1e-12)
    assert many.finger_contact_areas()[0] == single.contact_area()


def test_one_fingertip_meets_the_step_indentation_closed_form():
    u, dt = 0.5, 2e-4
    plant = ViscoelasticPlant(column_grid(DELTA, 200), THETA, dt=dt)
    single = ViscoelasticPlant(column_grid(DELTA, 200), THETA, dt=dt)
    transform = indentation_transform(u, THETA.epsilon, THETA.a1, THETA.a2, THETA.lam, DELTA)
    tip = [FingerPlacement(FlatTip(radius_mm=10.0))]
    errors = []
    for k in range(1, 10001):
        plant.step_fingers([u], tip)
        single.step_indent(u, tip[0].template)
        if k % 1000 == 0:
            errors.append(abs(plant.traction[0, 0] / talbot(transform, k * dt) - 1))
            assert plant.finger_forces()[0] == pytest.approx(single.resultant_force(), rel=1e-12)
    assert max(errors) < 1e-3


def test_one_fingertip_force_in_meets_the_creep_closed_form():
    traction, dt = 0.05, 5e-4
    grid = column_grid(DELTA, 160)
    plant, single = ViscoelasticPlant(grid, THETA, dt=dt), ViscoelasticPlant(grid, THETA, dt=dt)
    patch = np.full((1, 1, 1), 1.0 / grid.cell_area)
    transform = creep_transform(traction, THETA.epsilon, THETA.a1, THETA.a2, THETA.lam, DELTA)
    for k in range(1, 4001):
        plant.step_finger_forces([traction * grid.cell_area], patch)
        single.step_traction(traction)
        if k % 1000 == 0:
            face = plant.face_phi[0, 0]
            assert face == pytest.approx(talbot(transform, k * dt), rel=2e-3)
            assert face == pytest.approx(single.face_phi[0, 0], rel=1e-12)


def _interaction(material, spacings, depth):
    grid = rectangle_grid(material.sample.thickness_mm, 160.0, 40.0, 12, 79, 19)
    plant = _plant(grid, "static", material, dt=1.0)
    out = []
    for s in spacings:
        a, b = FingerPlacement(SphereTip(), -s / 2, 0.0), FingerPlacement(SphereTip(), s / 2, 0.0)
        plant.step_fingers([depth], [a])
        alone = plant.finger_forces()[0]
        plant.step_fingers([depth, depth], [a, b])
        jointly = plant.finger_forces()
        assert jointly[0] == pytest.approx(jointly[1], rel=1e-9)  # mirror images
        out.append((alone - jointly[0]) / alone)
    return np.array(out)


@pytest.mark.parametrize("name, depth", [("nano-foam", 1.5), ("silicone-40a", 0.6)])
def test_unilateral_interaction_decays_with_spacing(name, depth):
    """Touching (26 mm: the 13 mm pads' rims meet) to far apart."""
    spacings = [26.0, 30.0, 40.0, 60.0, 80.0, 100.0]
    loss = _interaction(load_catalogue().get(name), spacings, depth)
    assert loss[0] > 0.01  # measured 3.1 % (foam), 1.6 % (silicone-40a)
    assert np.all(np.diff(loss) < 0) and np.all(loss > 0)
    assert loss[-1] < 1e-3


def test_far_apart_each_fingertip_presses_at_its_own_depth():
    grid = rectangle_grid(FOAM.sample.thickness_mm, 160.0, 40.0, 12, 79, 19)
    plant = _plant(grid, "static", dt=1.0)
    tips = [FingerPlacement(SphereTip(), -50.0, 0.0), FingerPlacement(FlatTip(5.0), 50.0, 3.0)]
    depths = [1.5, 0.7]
    alone = []
    for d, tip in zip(depths, tips, strict=True):
        plant.step_fingers([d], [tip])
        alone.append(plant.finger_forces()[0])
    plant.step_fingers(depths, tips)
    assert plant.finger_forces() == pytest.approx(alone, rel=1e-3)
    assert abs(alone[0] - alone[1]) > 0.1 * alone[0]  # a swapped depth would show


def test_placements_are_refused_in_one_line():
    sphere = SphereTip()
    bad = {
        "at least one fingertip": [],
        "overlap": [FingerPlacement(sphere, -9.0, 0.0), FingerPlacement(sphere, 9.0, 0.0)],
        "outside the sample's face": [FingerPlacement(sphere, 31.0, 0.0)],
    }
    for words, placements in bad.items():
        with pytest.raises(InputError, match=words) as info:
            check_placements(GRID, placements)
        assert "\n" not in str(info.value)
    # touching rims are allowed; a cylinder's rectangle against a disk is measured exactly
    check_placements(GRID, [FingerPlacement(sphere, -13.0, 0.0), FingerPlacement(sphere, 13.0)])
    cyl = FingerPlacement(CylinderTip(3.0, 10.0), 0.0, 0.0)
    check_placements(GRID, [cyl, FingerPlacement(FlatTip(2.0), 0.0, 7.0)])
    with pytest.raises(InputError, match="overlap"):
        check_placements(GRID, [cyl, FingerPlacement(FlatTip(2.0), 0.0, 6.9)])
    with pytest.raises(InputError, match="overlap"):
        check_placements(GRID, [cyl, FingerPlacement(FlatTip(2.0), 4.4, 6.4)])
    check_placements(GRID, [cyl, FingerPlacement(FlatTip(2.0), 4.5, 6.5)])
    plant = _plant(GRID)
    with pytest.raises(InputError, match="2 fingertip depths given for 1 fingertips"):
        plant.step_fingers([1.0, 1.0], [cyl])
    with pytest.raises(InputError, match="covers no node"):
        plant.step_fingers([1.0], [FingerPlacement(FlatTip(0.1), 1.0, 1.0)])


def test_switching_between_one_and_several_fingertips_keeps_stepping():
    """Single, joint, force-in and single again on one plant (the corner check's history
    mixes one depth, several and a traction's level)."""
    plant = _plant(GRID)
    tips = [FingerPlacement(SphereTip(), -13.0, 0.0), FingerPlacement(SphereTip(), 13.0, 0.0)]
    three = [*tips, FingerPlacement(FlatTip(3.0), 0.0, 12.0)]
    for k in range(1, 41):
        d = 0.02 * k
        plant.step_indent(d, SphereTip())
        plant.step_fingers([d, 0.5 * d], tips)
        plant.step_fingers([d, d, d], three)
        plant.step_traction(0.001)
        plant.step_fingers([d], tips[:1])
    assert np.all(np.isfinite(plant.phi)) and plant.finger_forces()[0] > 0
