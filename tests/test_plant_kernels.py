"""The compiled spectral step (catchctl.model.kernels) against independent numpy/scipy paths.

The kernels replaced the numpy passes of the spectral state (issue 14). Two references:
the lateral transform is checked against the dense products ``S_y V S_z``; whole steps
against the sparse-LU field path, which steps the same discrete system with scipy (a
rectangle relabelled as a disk goes down it), from random seeded states and programs.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from catchctl.materials import load_catalogue
from catchctl.model import kernels
from catchctl.model.grid import rectangle_grid
from catchctl.model.plant import ViscoelasticPlant
from catchctl.model.solvers import dst_matrix
from catchctl.model.templates import FlatTip, SphereTip

GRID = rectangle_grid(10.0, 22.0, 16.0, 7, 12, 9)  # ny ≠ nz: a swapped axis shows


@pytest.mark.parametrize("fill", [0.0, 0.05, 0.5, 1.0])
def test_lateral_transform_is_the_dense_product(fill):
    rng = np.random.default_rng(14)
    ny, nz = 12, 9
    s_y, s_z = dst_matrix(ny), dst_matrix(nz)
    v = rng.normal(size=(ny, nz)) * (rng.random((ny, nz)) < fill)
    out = np.full(ny * nz, np.nan)
    kernels.lateral(v.ravel(), s_y, s_z, out)
    expected = s_y @ v @ s_z
    assert np.allclose(out.reshape(ny, nz), expected, rtol=0, atol=1e-14 * max(1, abs(v).max()))


def _random_state(grid, rng):
    shape = grid.shape
    depth = grid.x[:, None, None] / grid.depth_mm
    phi0 = 0.3 * depth * rng.random(shape)
    return phi0, phi0 + 0.01 * rng.normal(size=shape)


@pytest.mark.parametrize("reading", ["contact-layer", "traction"])
def test_compiled_and_sparse_paths_agree_from_a_random_state(reading):
    """1e-12 of each quantity's largest value over a random program (issue 14's bound)."""
    rng = np.random.default_rng(1414)
    material = load_catalogue(reading=reading).get("silicone-40a")
    twin = dataclasses.replace(GRID, cross_section="disk")  # full mask, sparse LU
    phi0, phi_prev = _random_state(GRID, rng)
    plants = [ViscoelasticPlant(g, material.theta, 1e-3, "bdf2", material.contact_layer_mm)
              for g in (GRID, twin)]  # fmt: skip
    assert [type(p._state).__name__ for p in plants] == ["_SpectralState", "_FieldState"]
    for p in plants:
        p.reset(phi0, phi_prev)
    tips = [SphereTip(11.0), FlatTip(3.0)]
    program = []
    for _ in range(120):
        kind = rng.integers(3)
        if kind == 2:
            program.append(("force", rng.random(GRID.mask.shape) * 0.02))
        else:
            centre = (float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2)))
            program.append((tips[kind], float(rng.uniform(0.2, 0.9)), centre))
    worst = dict.fromkeys(("traction", "layer_traction", "face_phi", "phi"), 0.0)
    scale = dict.fromkeys(worst, 0.0)
    for step in program:
        for p in plants:
            if step[0] == "force":
                p.step_traction(step[1])
            else:
                p.step_indent(step[1], step[0], step[2])
        assert np.array_equal(plants[0].contact_mask, plants[1].contact_mask)
        for name in worst:
            a, b = getattr(plants[0], name), getattr(plants[1], name)
            worst[name] = max(worst[name], float(np.abs(a - b).max()))
            scale[name] = max(scale[name], float(np.abs(b).max()))
    assert plants[0].contact_area() > 0
    for name in worst:
        assert worst[name] <= 1e-12 * max(scale[name], 1e-300), (name, worst[name], scale[name])


def test_depth_sum_is_the_weighted_sum_of_the_field():
    rng = np.random.default_rng(7)
    material = load_catalogue().get("nano-foam")
    weights = rng.normal(size=GRID.nx)
    for grid in (GRID, dataclasses.replace(GRID, cross_section="disk")):
        plant = ViscoelasticPlant(grid, material.theta, 1e-3, "bdf2", material.contact_layer_mm)
        plant.reset(*_random_state(grid, rng))
        plant.step_indent(0.5, SphereTip(12.0))
        expected = np.tensordot(weights, plant.phi, axes=1)
        got = plant.depth_sum(weights)
        assert np.allclose(got, expected, rtol=0, atol=1e-13 * abs(expected).max())
