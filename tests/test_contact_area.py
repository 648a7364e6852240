"""The sub-taxel contact area (catchctl/sensing/contact_area.py) against independent
references: cell integrals by brute-force quadrature of analytic contact pressures (fast),
and the plant's own contact area on a fine grid (slow)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay, cKDTree

from catchctl.sensing.contact_area import (
    TaxelTriangulation,
    cell_loads,
    fit_contact_patch,
    subtaxel_area,
)
from catchctl.sensing.layout import load_m2826_layout

H = 0.05  # lattice of the brute-force quadrature, mm


@pytest.fixture(scope="module")
def pad():
    """The M2826 layout, its triangulation and a fine lattice labelled by cell."""
    lay = load_m2826_layout()
    pos = lay.positions_mm
    g = np.arange(-9.0 + H / 2, 9.0, H)
    y, z = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    pts = np.column_stack([y, z])
    pts = pts[Delaunay(pos).find_simplex(pts) >= 0]  # the cells tile the hull
    label = cKDTree(pos).query(pts)[1]  # the cell of a point is its nearest taxel's
    return lay, TaxelTriangulation.of(pos), pts, label


def _forces(pad, centre, a, m=0.5, p0=0.3, tilt=(0.0, 0.0), b=None):
    """Cell integrals of ``p0 (1 + t·(x − c)/a) (1 − ρ²)^m`` on the lattice, ρ² =
    ((y − c_y)/a)² + ((z − c_z)/b)², and the true contact area π a b."""
    lay, _, pts, label = pad
    b = a if b is None else b
    dy, dz = pts[:, 0] - centre[0], pts[:, 1] - centre[1]
    u = (dy / a) ** 2 + (dz / b) ** 2
    inside = u < 1
    p = np.zeros(len(pts))
    p[inside] = p0 * (1 - u[inside]) ** m * (1 + (tilt[0] * dy + tilt[1] * dz)[inside] / a)
    return np.bincount(label, weights=p * H * H, minlength=lay.count), np.pi * a * b


def test_cell_loads_are_the_cell_integrals(pad):
    lay, tri, _, _ = pad
    every = np.arange(tri.count)
    # a disc covering the pad with m = 0: the cell areas
    g = cell_loads(tri.cells, every, np.zeros((1, 2)), np.array([100.0]), np.array([0.0]))[0]
    np.testing.assert_allclose(g, lay.areas_mm2, rtol=1e-12, atol=1e-12)
    # a disc inside the pad: the total is π a² / (m + 1), also for the punch's singularity
    for m in (-0.5, 0.0, 0.35, 1.0):
        g = cell_loads(tri.cells, every, np.array([[0.3, -0.2]]), np.array([4.0]), np.array([m]))
        assert g.sum() == pytest.approx(np.pi * 16 / (m + 1), rel=1e-9)
    # per cell, against the brute-force quadrature (its error is O(H) at the edge)
    for m in (0.0, 0.5, 1.0):
        f, _ = _forces(pad, (0.7, -0.4), 3.3, m=m, p0=1.0)
        g = cell_loads(tri.cells, every, np.array([[0.7, -0.4]]), np.array([3.3]), np.array([m]))
        np.testing.assert_allclose(g[0], f, atol=0.06)


@pytest.mark.parametrize(
    ("case", "kw", "rtol"),
    [
        ("Hertz", dict(centre=(0.0, 0.0), a=3.0), 0.04),
        ("Hertz, larger", dict(centre=(0.0, 0.0), a=4.5), 0.04),
        ("Hertz, off-centre", dict(centre=(1.2, -0.8), a=4.0), 0.04),
        ("Hertz, tilted load", dict(centre=(0.5, 0.3), a=4.0, tilt=(0.5, 0.0)), 0.04),
        ("rigid flat punch", dict(centre=(0.3, -0.2), a=3.0, m=-0.5, p0=0.1), 0.04),
        ("uniform", dict(centre=(0.0, 0.0), a=3.5, m=0.0, p0=0.15), 0.04),
        ("Winkler paraboloid", dict(centre=(0.0, 0.0), a=4.0, m=1.0), 0.04),
        ("Hertz, ellipse b/a = 0.7", dict(centre=(0.0, 0.0), a=4.5, b=3.15), 0.04),
        ("Hertz, ellipse b/a = 0.5", dict(centre=(0.6, 0.2), a=5.0, b=2.5), 0.04),
    ],
)
def test_subtaxel_area_of_analytic_contacts(pad, case, kw, rtol):
    """Measured: −2.1 … +1.4 % with ideal readings, −0.9 … +3.5 % with the readings of
    a noisy fingertip (σ 0.005 N, 0.01 N steps, threshold 0.05 N)."""
    _, tri, _, _ = pad
    f, true = _forces(pad, **kw)
    assert (f > 0.02).sum() >= 7, case
    assert fit_contact_patch(tri, f, 0.02).area_mm2 == pytest.approx(true, rel=rtol), case
    rng = np.random.default_rng(0)
    noisy = np.rint((f + rng.normal(0.0, 0.005, f.shape)) / 0.01) * 0.01
    assert fit_contact_patch(tri, noisy, 0.05).area_mm2 == pytest.approx(true, rel=rtol + 0.02)


def test_subtaxel_area_grows_continuously_and_monotonically(pad):
    """A Hertz contact growing in radius by 0.05 mm steps: where ≥ 7 taxels activate the
    area rises at every step, within 3 % of π a², and never steps by more than 1.5 times
    the circle's own growth 2π a Δa (no jump when a taxel activates)."""
    lay, tri, _, _ = pad
    radii = np.arange(2.9, 6.0, 0.05)
    forces = np.array([_forces(pad, (0.4, -0.3), a)[0] for a in radii])
    n_act = (forces > 0.02).sum(axis=1)
    area = subtaxel_area(tri, forces, lay.areas_mm2, 0.02)
    assert n_act[0] >= 7
    step = np.diff(area)
    assert np.all(step > 0)
    assert np.all(step < 1.5 * 2 * np.pi * radii[1:] * 0.05)
    np.testing.assert_allclose(area, np.pi * radii**2, rtol=0.03)


def test_subtaxel_area_without_contact_and_with_the_pad_covered(pad):
    lay, tri, _, _ = pad
    assert subtaxel_area(tri, np.zeros(lay.count), lay.areas_mm2, 0.02) == 0.0
    # uniform pressure everywhere: the disc covers the pad, clipped to its hull
    full = subtaxel_area(tri, 0.1 * lay.areas_mm2, lay.areas_mm2, 0.02)
    assert full == pytest.approx(lay.areas_mm2.sum(), rel=1e-9)
    with pytest.raises(Exception, match="tributary cells"):
        subtaxel_area(tri, 0.1 * lay.areas_mm2, 2 * lay.areas_mm2, 0.02)


@pytest.mark.slow
def test_subtaxel_area_against_the_plant_on_a_fine_grid(catalogue):
    """Sphere R 13 mm, flat punch R 3 mm and cylinder R 8 mm on silicone-40a, static
    plant, 0.5 mm grid, ideal fingertip: where ≥ 7 taxels activate the sphere's sub-taxel
    area is within 10 % of the plant's contact area (measured −6.2 … +2.2 %) and rises
    with depth; the flat punch's is within 20 % (measured +16.4 %: the plant's punch
    pressure is more concentrated at the rim than the m = −1/2 bound of the model), the
    cylinder's (a rectangle, outside the model) within 25 % (measured −2.2, +21.9 %)."""
    from catchctl.model.plant import ViscoelasticPlant
    from catchctl.model.templates import CylinderTip, FlatTip, SphereTip
    from catchctl.sensing.sensor_model import SensorModel

    material = catalogue.get("silicone-40a")
    grid = material.sample.grid(0.5, 12)
    lay = load_m2826_layout()
    tri = TaxelTriangulation.of(lay.positions_mm)
    sensor = SensorModel(lay, grid, quantum_n=0.0, threshold_n=0.02)

    def press(tip, depths):
        plant = ViscoelasticPlant(
            grid, material.theta, 1e-3, "static", contact_layer_mm=material.contact_layer_mm
        )
        rows = []
        for d in depths:
            for _ in range(2):  # the first step of a static plant is an extrapolated one
                plant.step_indent(float(d), tip)
            f = sensor.taxel_forces(plant.traction)
            rows.append((int((f > 0.02).sum()), fit_contact_patch(tri, f, 0.02).area_mm2,
                         plant.contact_area()))  # fmt: skip
        return np.array(rows)

    sphere = press(SphereTip(13.0), np.linspace(0.6, 1.5, 10))  # ≥ 7 taxels from 0.55 mm
    assert np.all(sphere[:, 0] >= 7)
    np.testing.assert_allclose(sphere[:, 1], sphere[:, 2], rtol=0.10)
    assert np.all(np.diff(sphere[:, 1]) > 0)
    flat = press(FlatTip(3.0), [0.1, 0.2])
    assert np.all(flat[:, 0] >= 7)
    np.testing.assert_allclose(flat[:, 1], flat[:, 2], rtol=0.20)
    cylinder = press(CylinderTip(radius_mm=8.0, length_mm=10.0), [0.5, 0.8])
    assert np.all(cylinder[:, 0] >= 7)
    np.testing.assert_allclose(cylinder[:, 1], cylinder[:, 2], rtol=0.25)


def test_crosstalk_is_unmixed_before_the_fit(pad):
    """The fingertip model's crosstalk (2 % to each Delaunay neighbour) loads the cells
    just outside the contact: fitted as read the area is too large; unmixed it is the
    clean readings' area."""
    from catchctl.sensing.fingertip import crosstalk_matrix

    lay, tri, _, _ = pad
    f, true = _forces(pad, (0.4, -0.3), 4.0)
    mixed = crosstalk_matrix(tri.edges, tri.count, 0.02) @ f
    clean = subtaxel_area(tri, f, lay.areas_mm2, 0.05)
    assert subtaxel_area(tri, mixed, lay.areas_mm2, 0.05, crosstalk=0.02) == pytest.approx(
        clean, rel=1e-6
    )
    assert subtaxel_area(tri, mixed, lay.areas_mm2, 0.05) > 1.05 * true
    with pytest.raises(Exception, match="crosstalk must be a fraction"):
        subtaxel_area(tri, f, lay.areas_mm2, 0.05, crosstalk=1.5)
