"""The plant's two solver paths step the same discrete system to round-off.

A rectangle is stepped in the Laplacian's eigenbasis (the contact layer as a Sherman–
Morrison face correction, its history kept in lateral modes); any other cross-section
with a sparse LU of the whole field (the layer's face term on the diagonal, its history
on the face nodes). Relabelled as a disk, a rectangle goes down the second path with the
same nodes and Laplacian, so the second is an independent reference for the first:
whole trajectories, contact sets included, through ramps (BDF2's extrapolated restarts
at the corners), a hold and a force program, in both readings and all three schemes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from catchctl.devices.simulator import force_patch
from catchctl.materials import load_catalogue
from catchctl.model.grid import rectangle_grid
from catchctl.model.plant import ViscoelasticPlant
from catchctl.model.templates import FlatTip, SphereTip

GRID = rectangle_grid(10.0, 20.0, 16.0, 6, 11, 9)


def _program(grid):
    """``(kind, value)`` steps: an off-centre sphere in and out, held, then a force sine."""
    y, z = grid.face_coordinates()
    patch = 2.0 * force_patch(y, z, 4.0, grid.cell_area)
    ramp = [("sphere", 1.0 - abs(1.0 - 0.01 * k)) for k in range(200)]
    hold = [("sphere", 0.6)] * 40 + [("flat", 0.3)] * 20
    force = [("force", (1.0 + np.sin(0.1 * k)) * patch) for k in range(80)]
    return ramp + hold + force


def _step(plant, kind, value):
    if kind == "sphere":
        plant.step_indent(value, SphereTip(13.0), (0.7, -0.4))
    elif kind == "flat":
        plant.step_indent(value, FlatTip(3.0))
    else:
        plant.step_traction(value)


@pytest.mark.parametrize("scheme", ["bdf2", "backward-euler", "static"])
@pytest.mark.parametrize("reading", ["contact-layer", "traction"])
def test_spectral_and_sparse_paths_agree(reading, scheme):
    material = load_catalogue(reading=reading).get("nano-foam")
    twin = dataclasses.replace(GRID, cross_section="disk")  # full mask, sparse LU
    spectral, sparse = (
        ViscoelasticPlant(g, material.theta, 1e-3, scheme, material.contact_layer_mm)
        for g in (GRID, twin)
    )
    assert type(spectral._state).__name__ == "_SpectralState"
    assert type(sparse._state).__name__ == "_FieldState"
    worst = dict.fromkeys(("traction", "layer_traction", "face_phi", "phi"), 0.0)
    scale = dict.fromkeys(worst, 0.0)
    for kind, value in _program(GRID):
        _step(spectral, kind, value)
        _step(sparse, kind, value)
        assert np.array_equal(spectral.contact_mask, sparse.contact_mask)
        for name in worst:
            a, b = getattr(spectral, name), getattr(sparse, name)
            worst[name] = max(worst[name], float(np.abs(a - b).max()))
            scale[name] = max(scale[name], float(np.abs(b).max()))
    assert spectral.resultant_force() > 0
    for name in worst:
        # measured 8e-16 to 8e-15 of each quantity's largest value (2026-12-16)
        assert worst[name] <= 1e-10 * scale[name], (name, worst[name], scale[name])
    if reading == "contact-layer" and scheme != "static":
        assert scale["layer_traction"] > 0  # the layer carried force, so it was compared


@pytest.mark.parametrize("scheme", ["bdf2", "backward-euler"])
@pytest.mark.parametrize("drive", ["sphere", "force"])
def test_layer_force_obeys_its_discrete_law(scheme, drive):
    """``t_L + γ D[t_L] = β h (D[U] − λ U)`` at every node and step, D the scheme's rate.

    Read off the plant's outputs alone (layer force and face compression), so it checks
    the layer's history bookkeeping independently of how either path stores it. A held
    depth or a held force restarts BDF2 only at the first step (an extrapolated blend),
    so every later step is a plain BDF2 step.
    """
    material = load_catalogue(reading="contact-layer").get("nano-foam")
    th, h, dt = material.theta, material.contact_layer_mm, 1e-3
    plant = ViscoelasticPlant(GRID, th, dt, scheme, h)
    y, z = GRID.face_coordinates()
    patch = 2.0 * force_patch(y, z, 4.0, GRID.cell_area)
    faces, layers = [plant.face_phi.copy()], [plant.layer_traction.copy()]
    for _ in range(120):
        if drive == "sphere":
            plant.step_indent(0.6, SphereTip(13.0), (0.7, -0.4))
        else:
            plant.step_traction(patch)
        faces.append(plant.face_phi.copy())
        layers.append(plant.layer_traction.copy())
    u, t_l = np.array(faces), np.array(layers)
    assert t_l.max() > 0
    if scheme == "bdf2":
        c0, c1, c2 = 1.5, -2.0, 0.5
        n = np.arange(2, u.shape[0])  # step 1 is the extrapolated start
    else:
        c0, c1, c2 = 1.0, -1.0, 0.0
        n = np.arange(1, u.shape[0])

    def rate(x):
        return (c0 * x[n] + c1 * x[n - 1] + c2 * x[n - 2]) / dt

    lhs = t_l[n] + th.gamma * rate(t_l)
    rhs = th.beta * h * (rate(u) - th.lam * u[n])
    size = max(np.abs(th.gamma * rate(t_l)).max(), np.abs(th.beta * h * rate(u)).max())
    assert np.abs(lhs - rhs).max() <= 1e-9 * size
