"""Hulls, matching and CDE against hand-made sets with known answers."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from catchctl.analysis.metrics import (
    cde,
    hull_area,
    match_points,
    project_to_plane,
)
from catchctl.errors import InputError

SQUARE = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])


def regular_polygon_area(m: int, r: float) -> float:
    """Area of a regular m-gon inscribed in a circle of radius r."""
    return 0.5 * m * r * r * np.sin(2 * np.pi / m)


# --------------------------------------------------------------------------- hulls


def test_hull_area_square_and_triangle_and_shuffled_order():
    rng = np.random.default_rng(1)
    assert hull_area(SQUARE) == pytest.approx(16.0)
    tri = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 2.0]])
    assert hull_area(tri) == pytest.approx(3.0)
    # interior points and any order leave the hull unchanged
    inner = rng.uniform(0.5, 3.5, size=(40, 2))
    pts = np.vstack([SQUARE, inner])
    for _ in range(3):
        assert hull_area(rng.permutation(pts)) == pytest.approx(16.0)


def test_hull_area_degenerate_sets_are_zero_not_errors():
    assert hull_area(np.empty((0, 2))) == 0.0
    assert hull_area([[1.0, 2.0]]) == 0.0
    assert hull_area([[1.0, 2.0], [3.0, 4.0]]) == 0.0
    line = np.column_stack([np.linspace(0, 10, 7), 2 * np.linspace(0, 10, 7) + 1])
    assert hull_area(line) == 0.0
    assert hull_area(np.repeat([[1.0, 1.0]], 5, axis=0)) == 0.0
    line3 = np.column_stack([np.arange(5.0), np.arange(5.0), np.arange(5.0)])
    assert hull_area(line3) == 0.0


def test_hull_area_tilted_planar_3d_set():
    rng = np.random.default_rng(2)
    side = 3.0
    corners = np.array([[0, 0], [side, 0], [side, side], [0, side]], dtype=float)
    inner = rng.uniform(0.2, side - 0.2, size=(30, 2))
    planar = np.column_stack([np.vstack([corners, inner]), np.zeros(34)])
    rot = Rotation.random(random_state=rng)
    pts = rot.apply(planar) + np.array([5.0, -2.0, 7.0])
    assert hull_area(pts) == pytest.approx(side * side, rel=1e-10)
    proj = project_to_plane(pts)
    assert proj.rms_out_of_plane == pytest.approx(0.0, abs=1e-10)
    # the normal is the rotated z axis (up to sign)
    assert abs(proj.normal @ rot.apply([0.0, 0.0, 1.0])) == pytest.approx(1.0, abs=1e-12)
    # a tilted triangle too: area = |(b − a) × (c − a)| / 2
    tri = rot.apply(np.array([[0, 0, 0], [4, 0, 0], [1, 3, 0]], dtype=float))
    assert hull_area(tri) == pytest.approx(6.0, rel=1e-12)


def test_hull_area_curved_cap_is_the_projected_disk_polygon():
    # Taxels on a spherical cap (radius R, half-angle θ0): rings of m points. The
    # best-fit plane is perpendicular to the cap's axis, and the hull of the projection
    # is the rim's regular m-gon of radius R sin θ0.
    rng = np.random.default_rng(3)
    r_sphere, theta0, m = 10.0, 0.6, 24
    pts = [[0.0, 0.0, r_sphere]]
    for theta in np.linspace(theta0 / 3, theta0, 3):
        phi = 2 * np.pi * np.arange(m) / m
        pts += np.column_stack([
            r_sphere * np.sin(theta) * np.cos(phi),
            r_sphere * np.sin(theta) * np.sin(phi),
            r_sphere * np.cos(theta) * np.ones(m),
        ]).tolist()  # fmt: skip
    cap = np.array(pts)
    rot = Rotation.random(random_state=rng)
    cap = rot.apply(cap) + np.array([1.0, 2.0, 3.0])
    expected = regular_polygon_area(m, r_sphere * np.sin(theta0))
    assert hull_area(cap) == pytest.approx(expected, rel=1e-10)
    proj = project_to_plane(cap)
    assert abs(proj.normal @ rot.apply([0.0, 0.0, 1.0])) == pytest.approx(1.0, abs=1e-10)
    assert proj.rms_out_of_plane > 0.1  # it is curved
    # and it is smaller than the curved surface area 2πR²(1 − cos θ0)
    assert hull_area(cap) < 2 * np.pi * r_sphere**2 * (1 - np.cos(theta0))


def test_hull_area_rejects_bad_shapes():
    with pytest.raises(InputError):
        hull_area(np.zeros((4, 4)))
    with pytest.raises(InputError):
        hull_area([[0.0, np.nan], [1.0, 0.0], [0.0, 1.0]])


# --------------------------------------------------------------------------- matching, CDE


def test_match_by_nearest_neighbour_known_shift():
    act = SQUARE + np.array([0.3, 0.4])  # every point moves 0.5 mm
    m = match_points(SQUARE, act)
    np.testing.assert_array_equal(m.act_rows, [0, 1, 2, 3])
    np.testing.assert_allclose(m.distance_mm, 0.5)
    assert m.n_by_index == 0


def test_match_by_taxel_index_overrides_nearest_and_survives_shuffling():
    rng = np.random.default_rng(4)
    # 3 × 3 taxels at 2 mm pitch; z is the surface displacement (mm).
    xy = np.array([[x, y] for x in (0.0, 2.0, 4.0) for y in (0.0, 2.0, 4.0)])
    ids = np.arange(9) + 100
    z_ref = np.full(9, -1.0)
    dz = rng.normal(0.0, 0.2, 9)
    ref = np.column_stack([xy, z_ref])
    act = np.column_stack([xy, z_ref + dz])
    # a stray, deeper activation right next to taxel 104 would win by nearest neighbour
    ref[4, 2] = -3.0
    act_all = np.vstack([act, [[2.0, 2.0, -2.9]]])
    ids_all = np.append(ids, 999)
    perm = rng.permutation(10)
    res = cde(ref, act_all[perm], act_area=0.0, ref_area=0.0,
              ref_index=ids, act_index=ids_all[perm])  # fmt: skip
    d = act[:, 2] - ref[:, 2]
    assert res.n_by_index == 9
    assert res.dist_mm == pytest.approx(np.sqrt(np.mean(d**2)), rel=1e-12)
    # without indices the nearest neighbour of reference 4 is the stray point
    nn = match_points(ref, act_all)
    assert nn.act_rows[4] == 9


def test_match_partial_index_falls_back_to_nearest():
    ref = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    act = np.array([[0.0, 0.5], [4.0, 0.2]])
    m = match_points(ref, act, ref_index=[1, 2, 3], act_index=[1, 3])
    np.testing.assert_array_equal(m.by_index, [True, False, True])
    # reference 2 (at x = 2) is nearest to act 0 (distance √(4 + 0.25)) vs act 1 (√(4 + 0.04))
    assert m.act_rows[1] == 1
    np.testing.assert_allclose(m.distance_mm, [0.5, np.sqrt(4.04), 0.2])


def test_match_rejects_repeated_ids_and_mixed_dimensions():
    with pytest.raises(InputError):
        match_points(SQUARE, SQUARE, ref_index=[1, 1, 2, 3], act_index=[1, 2, 3, 4])
    with pytest.raises(InputError):
        match_points(SQUARE, np.zeros((4, 3)))


def test_cde_known_value_square_against_triangle():
    # ref: 4 × 4 square (16 mm²); act: the lower-left triangle of it (8 mm²).
    act = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]])
    res = cde(SQUARE, act)
    # nearest neighbours: corners 0, 1, 3 match exactly; corner (4, 4) is 4 mm from
    # (4, 0) and (0, 4): ε_dist = sqrt(16 / 4) = 2 mm
    assert res.dist_mm == pytest.approx(2.0)
    assert res.area_mm2 == pytest.approx(8.0)
    assert res.ref_area_mm2 == pytest.approx(16.0)
    assert res.index == pytest.approx(0.4 * 2.0 + 0.6 * 8.0)
    assert res.reason == ""
    d = res.to_dict()
    assert d["index"] == pytest.approx(5.6)
    assert d["weights"] == [0.4, 0.6]


def test_cde_with_given_areas_and_weights():
    res = cde(SQUARE, SQUARE, ref_area=12.0, act_area=10.5, weights=(1.0, 0.0))
    assert res.dist_mm == 0.0
    assert res.area_mm2 == pytest.approx(1.5)
    assert res.index == 0.0


def test_cde_empty_sets_give_nan_distance_with_reason():
    res = cde(SQUARE, np.empty((0, 2)))
    assert np.isnan(res.dist_mm) and np.isnan(res.index)
    assert res.area_mm2 == pytest.approx(16.0)  # the area part is still defined
    assert "no activated taxels" in res.reason
    assert res.to_dict()["dist_mm"] is None
    res2 = cde(np.empty((0, 2)), SQUARE)
    assert "no reference points" in res2.reason
    res3 = cde([], [])
    assert res3.area_mm2 == 0.0 and np.isnan(res3.index)


def test_cde_collinear_activation_has_zero_area():
    act = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    res = cde(SQUARE, act)
    assert res.act_area_mm2 == 0.0
    assert res.area_mm2 == pytest.approx(16.0)
    assert np.isfinite(res.index)
