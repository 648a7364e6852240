"""The fingertip layout and the sensor model (catchctl.sensing), checked against geometry,
closed-form integrals, convergence rates and sampling statistics."""

from __future__ import annotations

import importlib.metadata
import itertools
from importlib.resources import files

import numpy as np
import pytest
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation
from scipy.stats import norm

from catchctl.core.layouts import TaxelLayout
from catchctl.core.station import CHANNEL_FIELD
from catchctl.errors import InputError
from catchctl.model.grid import disk_grid, rectangle_grid
from catchctl.sensing.layout import (
    M2826_DATA_FILE,
    fit_pad_sphere,
    layout_from_points,
    load_m2826_layout,
    load_m2826_points,
    pad_sphere,
    taxel_spacing_mm,
    voronoi_cells,
)
from catchctl.sensing.sensor_model import SensorModel, frame_times, resultant_force

# An off-lattice fingertip centre, so that no test relies on taxels meeting grid nodes.
CENTRE = (0.7, -0.4)


@pytest.fixture(scope="module")
def layout() -> TaxelLayout:
    return load_m2826_layout()


@pytest.fixture(scope="module")
def grid():
    # 40 x 36 mm face, ny != nz and hy != hz; the pad (26 x 28 mm) lies inside the nodes.
    return rectangle_grid(10.0, 40.0, 36.0, 4, 21, 17)


def _centroid_area(poly: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid and signed-free area of a simple polygon (closed-form shoelace moments)."""
    y, z = poly[:, 0], poly[:, 1]
    yn, zn = np.roll(y, -1), np.roll(z, -1)
    cross = y * zn - yn * z
    a = cross.sum() / 2
    return np.array([((y + yn) * cross).sum(), ((z + zn) * cross).sum()]) / (6 * a), abs(a)


# -- layout -------------------------------------------------------------------------------


def test_m2826_layout_has_127_uniquely_numbered_taxels(layout):
    assert layout.count == 127
    assert layout.positions_mm.shape == (127, 2)
    assert layout.heights_mm.shape == layout.areas_mm2.shape == (127,)
    assert sorted(layout.indices.tolist()) == list(range(1, 128))
    assert "M2826" in layout.name
    assert load_m2826_layout() is layout  # cached
    assert not layout.positions_mm.flags.writeable


def test_shipped_copy_carries_mit_attribution():
    _, _, meta = load_m2826_points()
    att = meta["attribution"]
    assert att["license"] == "MIT"
    assert att["package"] == "paxini-sdk"
    assert att["derived_from"].endswith("pxsr_stddp03b_points.json")
    assert att["copyright"] in att["license_text"]
    assert "Permission is hereby granted" in att["license_text"]
    license_file = files("catchctl.sensing").joinpath("data", att["license_file"])
    assert att["license_text"] in license_file.read_text("utf-8")


def test_shipped_copy_equals_the_paxini_sdk_file():
    registry = pytest.importorskip("paxini_sdk.sensor_registry")
    xyz, idx, meta = load_m2826_points()
    theirs = np.array(registry.load_points("PXSR-STDDP03B"))
    np.testing.assert_array_equal(xyz, theirs)
    np.testing.assert_array_equal(idx, np.arange(1, 128))
    variant = registry.find_by_part_code("PXSR-STDDP03B")
    assert variant.sensor_model == meta["sensor_model"]
    assert variant.json_file == meta["attribution"]["derived_from"].rsplit("/", 1)[-1]
    dist = importlib.metadata.distribution("paxini-sdk")
    lic = next(f for f in dist.files if f.name == "LICENSE")
    copyright_line = next(
        line for line in lic.read_text().splitlines() if line.startswith("Copyright")
    )
    assert copyright_line == meta["attribution"]["copyright"]
    assert meta["attribution"]["package_version"] == dist.version
    assert M2826_DATA_FILE.endswith(".json")


def test_projection_preserves_the_pad_distances(layout):
    # Orthogonal projection: |Δp|² + Δh² must be the vendor 3-D distance² for every pair.
    xyz, idx, _ = load_m2826_points()
    order = np.argsort(idx)
    assert np.array_equal(layout.indices, idx)
    d3 = pdist(xyz[order])
    d2 = pdist(layout.positions_mm[order])
    dh = pdist(layout.heights_mm[order, None])
    np.testing.assert_allclose(d2**2 + dh**2, d3**2, rtol=1e-12, atol=1e-9)
    assert np.all(d2 <= d3 + 1e-9)


def test_heights_start_at_the_lowest_taxel_in_the_centre(layout):
    assert layout.heights_mm.min() == 0.0
    assert np.all(layout.heights_mm >= 0)
    tip = np.argmin(layout.heights_mm)
    np.testing.assert_array_equal(layout.positions_mm[tip], [0.0, 0.0])
    # The pad wraps round the finger: its sides stand ~13-15 mm above the tip.
    assert 12.0 < layout.heights_mm.max() < 16.0


def test_nearest_neighbour_spacing_as_measured(layout):
    nn = taxel_spacing_mm(layout)
    xyz, _, _ = load_m2826_points()
    d, _ = cKDTree(xyz).query(xyz, k=2)
    np.testing.assert_allclose(np.sort(nn), np.sort(d[:, 1]), rtol=1e-12)
    # Measured on the GEN3 layout: median 2.52 mm, range 1.89-3.45 mm; the paper's
    # "2.0-2.5 mm" for GEN2 brackets it at the upper end.
    assert 2.40 < np.median(nn) < 2.65
    assert 1.85 < nn.min() and nn.max() < 3.5
    # On the contact plane the side walls crowd together (median 1.53 mm).
    assert np.median(taxel_spacing_mm(layout, projected=True)) < np.median(nn)


def test_footprint_matches_the_part_code(layout):
    # "M2826": a 28 x 26 mm part; the taxel centres span 25.7 x 28.0 mm.
    extent = np.sort(np.ptp(layout.positions_mm, axis=0))
    assert 24.5 < extent[0] < 26.5 and 27.0 < extent[1] < 29.0


def test_tributary_areas_are_the_voronoi_tiling_of_the_hull(layout):
    pos = layout.positions_mm
    hull_area = ConvexHull(pos).volume
    assert np.all(layout.areas_mm2 > 0)
    np.testing.assert_allclose(layout.areas_mm2.sum(), hull_area, rtol=1e-10)
    # Every vertex of cell i is at least as near to taxel i as to any other taxel.
    for i, cell in enumerate(voronoi_cells(pos)):
        dist = np.linalg.norm(cell[:, None, :] - pos[None, :, :], axis=2)
        assert np.all(dist[:, i] <= dist.min(axis=1) + 1e-9)


def _spherical_cap(radius: float, rings: int, step_deg: float) -> np.ndarray:
    """A pole and rings of 6j points: isotropic in-plane, so the cap's axis is principal."""
    pts = [[0.0, 0.0, radius]]
    for j in range(1, rings + 1):
        th = np.radians(j * step_deg)
        ph = 2 * np.pi * np.arange(6 * j) / (6 * j) + 0.3 * j
        r = radius * np.sin(th)
        pts += np.column_stack(
            [r * np.cos(ph), r * np.sin(ph), np.full(ph.size, radius * np.cos(th))]
        ).tolist()
    return np.array(pts)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_layout_of_a_spherical_cap_in_any_pose(seed):
    rng = np.random.default_rng(seed)
    radius = 20.0
    cap = _spherical_cap(radius, rings=5, step_deg=8.0)
    rot = Rotation.random(random_state=rng)
    pts = rot.apply(cap) + rng.uniform(-50, 50, 3)
    lay = layout_from_points(pts, np.arange(cap.shape[0]), "cap")
    theta = np.arccos(np.clip(cap[:, 2] / radius, -1, 1))
    # Convex side out, whatever the pose: the pole is the tip, at the origin.
    np.testing.assert_allclose(lay.heights_mm, radius * (1 - np.cos(theta)), atol=1e-9)
    np.testing.assert_allclose(np.hypot(*lay.positions_mm.T), radius * np.sin(theta), atol=1e-9)
    assert fit_pad_sphere(lay, max_height_mm=None) == pytest.approx(radius, rel=1e-8)
    fit = pad_sphere(lay, max_height_mm=2.0)
    assert fit.radius_mm == pytest.approx(radius, rel=1e-6)
    assert fit.apex_height_mm == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(fit.centre_yz, [0.0, 0.0], atol=1e-6)


def test_sphere_fit_tolerates_noise():
    rng = np.random.default_rng(7)
    cap = _spherical_cap(25.0, rings=6, step_deg=6.0)
    noisy = cap + rng.normal(0, 0.02, cap.shape)
    lay = layout_from_points(noisy, np.arange(cap.shape[0]), "noisy cap")
    fit = pad_sphere(lay, max_height_mm=None)
    assert fit.radius_mm == pytest.approx(25.0, rel=0.03)
    assert fit.rms_mm < 0.05


def test_m2826_layout_is_invariant_under_rigid_motion(layout):
    rng = np.random.default_rng(11)
    xyz, idx, _ = load_m2826_points()
    moved = Rotation.random(random_state=rng).apply(xyz) + rng.uniform(-30, 30, 3)
    other = layout_from_points(moved, idx, "moved")
    np.testing.assert_allclose(other.heights_mm, layout.heights_mm, atol=1e-9)
    np.testing.assert_allclose(other.areas_mm2, layout.areas_mm2, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(pdist(other.positions_mm), pdist(layout.positions_mm), atol=1e-9)


def test_bad_point_clouds_are_refused():
    good = _spherical_cap(20.0, 2, 10.0)
    with pytest.raises(InputError):
        layout_from_points(good[:3], np.arange(3), "too few")
    with pytest.raises(InputError):
        layout_from_points(good, np.zeros(len(good)), "repeated indices")
    line = np.column_stack([np.arange(6.0), np.zeros(6), np.zeros(6)])
    with pytest.raises(InputError):
        layout_from_points(line, np.arange(6), "collinear")


# -- sensor model: interpolation and integration ------------------------------------------


def test_displacement_is_exact_for_a_linear_field(layout, grid):
    # Bilinear interpolation reproduces any linear field exactly.
    model = SensorModel(layout, grid)
    yy, zz = grid.face_coordinates()
    phi = 0.3 + 0.02 * yy - 0.013 * zz
    got = model.taxel_displacements(phi, CENTRE)
    p = layout.positions_mm + CENTRE
    np.testing.assert_allclose(got, 0.3 + 0.02 * p[:, 0] - 0.013 * p[:, 1], atol=1e-13)


def test_force_is_exact_for_a_linear_traction(layout, grid):
    # ∫_cell (a + b y + c z) dA = area · value at the centroid.
    model = SensorModel(layout, grid)
    yy, zz = grid.face_coordinates()

    def traction(y, z):
        return 0.02 + 1e-3 * y - 4e-4 * z

    got = model.taxel_forces(traction(yy, zz), CENTRE)
    want = []
    for cell in voronoi_cells(layout.positions_mm):
        c, a = _centroid_area(cell + CENTRE)
        want.append(a * traction(*c))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


def _quadratic(y, z):
    return 0.02 + 1e-3 * (y - 1) ** 2 + 5e-4 * (y - 1) * (z + 2) + 2e-3 * (z + 2) ** 2


def _exact_cell_integral(poly: np.ndarray) -> float:
    """∫ of the quadratic over a convex polygon: edge-midpoint rule, exact for degree 2."""
    v0, total = poly[0], 0.0
    for a, b in itertools.pairwise(poly[1:]):
        area = 0.5 * abs((a[0] - v0[0]) * (b[1] - v0[1]) - (a[1] - v0[1]) * (b[0] - v0[0]))
        mids = np.array([(v0 + a) / 2, (a + b) / 2, (b + v0) / 2])
        total += area / 3 * _quadratic(mids[:, 0], mids[:, 1]).sum()
    return total


def test_taxel_forces_converge_at_second_order(layout):
    exact = np.array([_exact_cell_integral(c + CENTRE) for c in voronoi_cells(layout.positions_mm)])
    hs, errs = [], []
    for n in (19, 39, 79):
        g = rectangle_grid(10.0, 40.0, 40.0, 2, n, n)
        yy, zz = g.face_coordinates()
        forces = SensorModel(layout, g).taxel_forces(_quadratic(yy, zz), CENTRE)
        hs.append(g.hy)
        errs.append(np.max(np.abs(forces - exact) / exact))
    rate = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 1.8 < rate < 2.2, (hs, errs)
    assert errs[-1] < 1e-2


def _patch(grid, centre, kind: str, a: float = 6.0, p0: float = 0.05):
    """A traction patch under the pad and its exact resultant (N)."""
    yy, zz = grid.face_coordinates()
    r2 = (yy - centre[0]) ** 2 + (zz - centre[1]) ** 2
    if kind == "gauss":  # sd a/4 = 1.5 mm; the pad's rim is > 11 mm away: tails < 1e-24
        sd = a / 4
        return p0 * np.exp(-r2 / (2 * sd**2)), p0 * 2 * np.pi * sd**2
    # Hertz pressure of a sphere on a half-space, contact radius a.
    return p0 * np.sqrt(np.maximum(1 - r2 / a**2, 0.0)), 2 / 3 * np.pi * a**2 * p0


def test_taxel_forces_conserve_the_resultant(layout):
    # The cells tile the pad, so for a traction under the pad the taxels carry all of
    # Σ t·h² at every resolution, and both converge to the continuum resultant (the
    # trapezoid rule on a Gaussian: spectrally).
    errs = []
    for n in (15, 31, 63):
        g = rectangle_grid(10.0, 40.0, 40.0, 2, n, n)
        traction, exact = _patch(g, CENTRE, "gauss")
        total = SensorModel(layout, g).taxel_forces(traction, CENTRE).sum()
        assert total == pytest.approx(resultant_force(traction, g), rel=1e-11)
        errs.append(abs(total / exact - 1))
    assert errs[0] > 100 * errs[1] and errs[2] < 1e-10, errs


# slow: a grid-refinement study up to 79×79 (~2–4 s here); the default tier keeps the
# second-order convergence of the taxel forces above
@pytest.mark.slow
def test_sum_of_taxel_forces_converges_to_the_hertz_resultant(layout):
    # The Hertz pressure's edge makes the error depend on where the nodes fall: average
    # over fingertip positions, then the error must shrink with the spacing.
    rng = np.random.default_rng(5)
    offsets = rng.uniform(-1.0, 1.0, (4, 2))
    errs = []
    for n in (19, 39, 79):
        g = rectangle_grid(10.0, 40.0, 40.0, 2, n, n)
        model = SensorModel(layout, g)
        e = []
        for c in offsets:
            traction, exact = _patch(g, c, "hertz")
            e.append(model.taxel_forces(traction, c).sum() / exact - 1)
        errs.append(np.sqrt(np.mean(np.square(e))))
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[2] < 3e-3


def test_taxels_off_the_sample_read_nothing(layout, grid):
    model = SensorModel(layout, grid)
    phi = np.full(grid.mask.shape, 0.5)
    traction = np.full(grid.mask.shape, 0.01)
    frame = model.sample(0.0, 0, phi, traction, 1.0, centre_yz=(200.0, 0.0))
    assert np.all(frame.taxel_force == 0) and np.all(frame.taxel_displacement == 0)
    # Half on: taxels whose cells lie beyond the wall (y > 20 mm) read 0, the rest do not.
    centre = (15.0, 0.0)
    forces = model.taxel_forces(traction, centre)
    disp = model.taxel_displacements(phi, centre)
    cells = voronoi_cells(layout.positions_mm)
    beyond = np.array([c[:, 0].min() + centre[0] >= 20.0 for c in cells])
    inner = layout.positions_mm[:, 0] + centre[0] <= grid.y[-1]
    assert beyond.any() and inner.any()
    assert np.all(forces[beyond] == 0) and np.all(disp[beyond] == 0)
    np.testing.assert_allclose(disp[inner], 0.5, rtol=1e-12)
    assert np.all(forces[inner] > 0)


def test_nodes_outside_the_disk_are_ignored(layout):
    g = disk_grid(10.0, 34.0, 3, 25)
    model = SensorModel(layout, g)
    yy, zz = g.face_coordinates()
    traction = np.where(g.mask, 0.01 * np.exp(-(yy**2 + zz**2) / 50), 0.0)
    phi = np.where(g.mask, 0.2, 0.0)
    garbage_t = np.where(g.mask, traction, 1e3)
    garbage_phi = np.where(g.mask, phi, -1e3)
    np.testing.assert_array_equal(
        model.taxel_forces(garbage_t, CENTRE), model.taxel_forces(traction, CENTRE)
    )
    np.testing.assert_array_equal(
        model.taxel_displacements(garbage_phi, CENTRE), model.taxel_displacements(phi, CENTRE)
    )


# -- sensor model: what the sensor reports -------------------------------------------------


def _uniform_load(grid, level: float = 0.1):
    return np.full(grid.mask.shape, 0.2), np.full(grid.mask.shape, level)


def test_reported_forces_are_multiples_of_the_quantum(layout, grid):
    rng = np.random.default_rng(3)
    model = SensorModel(layout, grid, noise_n=0.02, quantum_n=0.01)
    phi, _ = _uniform_load(grid)
    traction, _ = _patch(grid, CENTRE, "hertz")
    for k in range(20):
        f = model.sample(k / 60, k, phi, traction, 1.0, CENTRE, rng=rng).taxel_force
        counts = f / 0.01
        np.testing.assert_allclose(counts, np.rint(counts), atol=1e-9)
        assert np.all(f >= 0)


def test_noise_statistics_include_the_quantisation_variance(layout, grid):
    # sd(reported − true) = sqrt(σ² + q²/12) (Sheppard), once σ is not small against q.
    rng = np.random.default_rng(2024)
    sigma, q, sigma_d = 0.01, 0.01, 0.003
    model = SensorModel(layout, grid, noise_n=sigma, displacement_noise_mm=sigma_d, quantum_n=q)
    phi, traction = _uniform_load(grid, level=1.0)  # every taxel far above 0: no clipping
    true_f = model.taxel_forces(traction, CENTRE)
    true_d = model.taxel_displacements(phi, CENTRE)
    assert true_f.min() > 10 * sigma
    frames = [model.sample(k / 60, k, phi, traction, 1.0, CENTRE, rng=rng) for k in range(400)]
    err_f = np.array([fr.taxel_force for fr in frames]) - true_f
    err_d = np.array([fr.taxel_displacement for fr in frames]) - true_d
    assert err_f.std() == pytest.approx(np.sqrt(sigma**2 + q**2 / 12), rel=0.012)
    assert abs(err_f.mean()) < 4 * err_f.std() / np.sqrt(err_f.size)
    assert err_d.std() == pytest.approx(sigma_d, rel=0.012)
    assert abs(err_d.mean()) < 4 * sigma_d / np.sqrt(err_d.size)


def test_noise_on_an_unloaded_taxel_is_clipped_at_zero(layout, grid):
    # A zero force reads 0 whenever the noise rounds to ≤ 0: P = Φ(q / 2σ).
    rng = np.random.default_rng(9)
    sigma, q = 0.01, 0.01
    model = SensorModel(layout, grid, noise_n=sigma, quantum_n=q)
    zero = np.zeros(grid.mask.shape)
    f = np.array([model.sample(0.0, k, zero, zero, 0.0, rng=rng).taxel_force for k in range(400)])
    assert f.min() == 0.0
    assert np.mean(f == 0) == pytest.approx(norm.cdf(q / (2 * sigma)), abs=0.01)


def test_activation_is_strictly_above_the_threshold(layout, grid):
    phi, traction = _uniform_load(grid, level=0.004)
    probe = SensorModel(layout, grid, threshold_n=0.0)
    reported = probe.sample(0.0, 0, phi, traction, 1.0, CENTRE).taxel_force
    # Put the threshold exactly on a reported value: that taxel must not be activated.
    threshold = float(np.median(reported))
    model = SensorModel(layout, grid, threshold_n=threshold)
    frame = model.sample(0.0, 0, phi, traction, 1.0, CENTRE)
    np.testing.assert_array_equal(frame.activated, reported > threshold + 1e-12)
    assert 0 < frame.activated.sum() < layout.count
    assert not frame.activated[reported == threshold].any()
    zero = np.zeros(grid.mask.shape)
    assert not probe.sample(0.0, 1, zero, zero, 0.0).activated.any()


def test_frame_carries_reported_and_exact_resultants(layout, grid):
    model = SensorModel(layout, grid, quantum_n=0.01)
    phi, _ = _uniform_load(grid)
    traction, exact = _patch(grid, CENTRE, "gauss")
    frame = model.sample(0.5, 30, phi, traction, 1.25, CENTRE)
    assert frame.resultant_force == pytest.approx(frame.taxel_force.sum(), abs=1e-12)
    # Rounding each of 127 taxels moves the sum by at most 127·q/2.
    assert abs(frame.resultant_force - resultant_force(traction, grid)) <= 127 * 0.005
    assert resultant_force(traction, grid) == pytest.approx(exact, rel=1e-4)
    assert (frame.t, frame.seq, frame.ee_depth) == (0.5, 30, 1.25)
    assert frame.field_phi is None and frame.field_force is None


def test_field_channel_carries_copies(layout, grid):
    model = SensorModel(layout, grid, field_channel=True)
    assert CHANNEL_FIELD in model.channels
    phi, traction = _uniform_load(grid)
    full = np.ones(grid.shape)
    frame = model.sample(0.0, 0, phi, traction, 1.0, field_phi=full)
    full[:] = 7.0
    traction[:] = 7.0
    np.testing.assert_array_equal(frame.field_phi, np.ones(grid.shape))
    np.testing.assert_array_equal(frame.field_force, np.full(grid.mask.shape, 0.1))
    face_only = model.sample(0.0, 1, phi, traction, 1.0)
    np.testing.assert_array_equal(face_only.field_phi, phi)
    assert CHANNEL_FIELD not in SensorModel(layout, grid).channels


def test_seeded_noise_is_reproducible(layout, grid):
    model = SensorModel(layout, grid, noise_n=0.01, displacement_noise_mm=0.01)
    phi, traction = _uniform_load(grid)
    a = model.sample(0.0, 0, phi, traction, 1.0, rng=np.random.default_rng(1))
    b = model.sample(0.0, 0, phi, traction, 1.0, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(a.taxel_force, b.taxel_force)
    np.testing.assert_array_equal(a.taxel_displacement, b.taxel_displacement)
    with pytest.raises(InputError, match="rng"):
        model.sample(0.0, 0, phi, traction, 1.0)


def test_frame_timing():
    assert frame_times(1.0, 60.0).size == 61
    np.testing.assert_allclose(frame_times(1.0, 60.0)[[0, 60]], [0.0, 1.0])
    assert np.all(np.diff(frame_times(2.0, 60.0)) == pytest.approx(1 / 60))
    model = SensorModel(load_m2826_layout(), rectangle_grid(5.0, 30.0, 30.0, 2, 5, 5))
    assert model.period_s == pytest.approx(1 / 60)
    assert model.frame_time(600) == pytest.approx(10.0, abs=1e-12)
    assert model.next_frame_time(0.5) == pytest.approx(0.5 + 1 / 60)


@pytest.mark.parametrize(
    "kwargs",
    [{"noise_n": -0.1}, {"quantum_n": float("nan")}, {"threshold_n": -1.0}, {"rate_hz": 0.0}],
)
def test_bad_settings_are_refused(layout, grid, kwargs):
    with pytest.raises(InputError):
        SensorModel(layout, grid, **kwargs)


def test_wrong_field_shape_is_refused(layout, grid):
    model = SensorModel(layout, grid)
    with pytest.raises(InputError, match="shape"):
        model.taxel_forces(np.zeros((3, 3)))
    with pytest.raises(InputError, match="shape"):
        resultant_force(np.zeros((3, 3)), grid)


def test_weights_are_shared_by_models_on_the_same_layout_and_grid(layout):
    """A second model on the same layout and grid reuses the first one's weights (a
    press builds two), and they equal weights built afresh; another grid gets its own."""
    from catchctl.sensing import sensor_model as sm

    grid = rectangle_grid(10.0, 40.0, 36.0, 4, 15, 15)
    a = SensorModel(layout, grid, noise_n=0.1)
    b = SensorModel(layout, grid, threshold_n=0.05)
    wa, wb = a.force_weights((0.3, -0.2)), b.force_weights((0.3, -0.2))
    assert wa is wb and a.displacement_weights((0.3, -0.2)) is b.displacement_weights((0.3, -0.2))
    fresh = a._build_force_weights(np.array([0.3, -0.2]))
    assert (abs(fresh - wa)).max() == 0.0
    other = SensorModel(layout, rectangle_grid(10.0, 40.0, 36.0, 4, 17, 17))
    assert other.force_weights((0.3, -0.2)).shape[1] == 17 * 17
    assert sm._SHARED_WEIGHTS  # the cache is the module's, not the instance's
