"""The paper's two performance metrics: force tracking error and the dual-validation index.

* **FTE** (N): ``|F_target − F_actual|`` of the resultant force at the sample times,
  by default ``t = 5, 9, 13, 17 s`` (paper, Table II and §V-B), read in the first frame
  at or after each (:func:`catchctl.analysis.run_metrics.sample_metrics`).
* **CDE** (paper §V-C, "dual-validation index"):
  ``ε_total = α·ε_dist + β·ε_area`` with ``α = 0.4``, ``β = 0.6``, where ``ε_dist`` (mm)
  is the quadratic mean of ``p_i^r − p_i^a`` over the reference points and
  ``ε_area = |A_target − A_actual|`` (mm²) compares the areas of the 2-D convex hulls of
  the reference points and of the activated taxels. The paper adds mm to mm²; both parts
  are reported beside the index so that nothing is hidden in the sum.

Point matching (see ``docs/analysis.md``): a reference point is paired with the
activated taxel that carries the same taxel index when both sets carry indices and that
index is activated; otherwise with its nearest activated point (Euclidean, k-d tree).
Hulls of 3-D points (taxels on a curved fingertip) are taken in the best-fit plane of
the points (SVD); fewer than 3 points or collinear points have area 0.

Units: mm, mm², N, s. No I/O, no clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, KDTree, QhullError

from catchctl.core.defaults import SAMPLE_TIMES_S
from catchctl.errors import InputError

__all__ = [
    "CDE_WEIGHTS",
    "SAMPLE_TIMES_S",
    "CDEResult",
    "Matching",
    "PlaneProjection",
    "cde",
    "hull_area",
    "match_points",
    "project_to_plane",
]

"""The paper's sample times (Table II), s."""

CDE_WEIGHTS: tuple[float, float] = (0.4, 0.6)
"""(α, β) of the dual-validation index, paper §V-C."""

# Relative size of the second singular value below which a point set counts as
# collinear: Qhull would either fail or return a sliver whose area is rounding noise.
_COLLINEAR_RTOL = 1e-9


# --------------------------------------------------------------------------- hulls


@dataclass(frozen=True)
class PlaneProjection:
    """Points expressed in their best-fit plane.

    Attributes
    ----------
    uv : ndarray, shape (n, 2)
        In-plane coordinates, mm, about ``origin`` along ``basis``.
    origin : ndarray, shape (3,)
        Centroid of the points.
    basis : ndarray, shape (2, 3)
        Orthonormal in-plane directions (the two leading right singular vectors).
    normal : ndarray, shape (3,)
        Unit normal (the least-variance direction).
    rms_out_of_plane : float
        RMS distance of the points from the plane, mm (0 for a planar set; a measure of
        how curved the patch is).
    """

    uv: np.ndarray
    origin: np.ndarray
    basis: np.ndarray
    normal: np.ndarray
    rms_out_of_plane: float


def _as_points(points: np.ndarray | Sequence[Sequence[float]], name: str) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.size == 0:
        return p.reshape(0, p.shape[1] if p.ndim == 2 else 2)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise InputError(f"{name} must be an array of shape (n, 2) or (n, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{name} contains NaN or infinite coordinates")
    return p


def project_to_plane(points: np.ndarray | Sequence[Sequence[float]]) -> PlaneProjection:
    """Project 3-D points onto their least-squares plane (total least squares, via SVD).

    The plane passes through the centroid; its normal is the right singular vector of
    the centred points with the smallest singular value, which minimises the sum of
    squared orthogonal distances.
    """
    p = _as_points(points, "points")
    if p.shape[0] == 0 or p.shape[1] != 3:
        raise InputError("project_to_plane needs a non-empty array of 3-D points (n, 3)")
    origin = p.mean(axis=0)
    q = p - origin
    _, _, vt = np.linalg.svd(q, full_matrices=True)
    basis = vt[:2]
    normal = vt[2]
    rms = float(np.sqrt(np.mean((q @ normal) ** 2)))
    return PlaneProjection(q @ basis.T, origin, basis, normal, rms)


def hull_area(points: np.ndarray | Sequence[Sequence[float]]) -> float:
    """Area of the 2-D convex hull of a point set, mm².

    3-D points are first projected onto their best-fit plane
    (:func:`project_to_plane`); the area is that of the projected hull, not of the
    curved surface. Fewer than 3 points, coincident or collinear points give 0.0.
    """
    p = _as_points(points, "points")
    if p.shape[0] < 3:
        return 0.0
    uv = project_to_plane(p).uv if p.shape[1] == 3 else p - p.mean(axis=0)
    s = np.linalg.svd(uv, compute_uv=False)
    if s[0] == 0.0 or s[1] <= _COLLINEAR_RTOL * s[0]:
        return 0.0
    try:
        # For a 2-D hull Qhull's "volume" is the enclosed area ("area" is the perimeter).
        return float(ConvexHull(uv).volume)
    except QhullError:
        return 0.0


# --------------------------------------------------------------------------- matching


@dataclass(frozen=True)
class Matching:
    """Which activated point each reference point is compared with.

    Attributes
    ----------
    ref_rows, act_rows : ndarray of int
        Row indices into the reference and activated arrays, one pair per reference
        point (activated points may be used more than once, or not at all).
    distance_mm : ndarray
        Euclidean distance of each pair, mm.
    by_index : ndarray of bool
        True where the pair was formed by equal taxel index, False where by nearest
        neighbour.
    """

    ref_rows: np.ndarray
    act_rows: np.ndarray
    distance_mm: np.ndarray
    by_index: np.ndarray

    @property
    def n_by_index(self) -> int:
        """Number of pairs formed by taxel index."""
        return int(np.count_nonzero(self.by_index))


def _unique_index(index: np.ndarray | Sequence[int], n: int, name: str) -> np.ndarray:
    idx = np.asarray(index)
    if idx.shape != (n,):
        raise InputError(f"{name} has {idx.size} entries for {n} points")
    if np.unique(idx).size != n:
        raise InputError(f"{name} repeats a taxel index; each taxel may appear once")
    return idx


def match_points(
    ref: np.ndarray | Sequence[Sequence[float]],
    act: np.ndarray | Sequence[Sequence[float]],
    ref_index: np.ndarray | Sequence[int] | None = None,
    act_index: np.ndarray | Sequence[int] | None = None,
) -> Matching:
    """Pair every reference point with one activated point.

    With both ``ref_index`` and ``act_index`` (taxel ids), a reference point whose taxel
    is among the activated ones is paired with that taxel; every other reference point
    (or all of them, without both indices) is paired with its nearest activated point.

    Raises
    ------
    InputError
        For mismatched dimensions, index arrays of the wrong length or repeated ids, or an
        empty set (there is nothing to pair with; :func:`cde` handles that case).
    """
    r = _as_points(ref, "reference points")
    a = _as_points(act, "activated points")
    if r.shape[0] == 0 or a.shape[0] == 0:
        raise InputError("match_points needs at least one reference and one activated point")
    if r.shape[1] != a.shape[1]:
        raise InputError(
            f"reference points are {r.shape[1]}-D but activated points are {a.shape[1]}-D"
        )
    act_rows = np.full(r.shape[0], -1, dtype=int)
    by_index = np.zeros(r.shape[0], dtype=bool)
    if ref_index is not None and act_index is not None:
        ri = _unique_index(ref_index, r.shape[0], "ref_index")
        ai = _unique_index(act_index, a.shape[0], "act_index")
        row_of = {k: j for j, k in enumerate(ai.tolist())}
        for i, k in enumerate(ri.tolist()):
            j = row_of.get(k)
            if j is not None:
                act_rows[i] = j
                by_index[i] = True
    rest = ~by_index
    if np.any(rest):
        _, nn = KDTree(a).query(r[rest])
        act_rows[rest] = np.asarray(nn, dtype=int)
    dist = np.linalg.norm(r - a[act_rows], axis=1)
    return Matching(np.arange(r.shape[0]), act_rows, dist, by_index)


# --------------------------------------------------------------------------- CDE


@dataclass(frozen=True)
class CDEResult:
    """The dual-validation index and its two parts.

    Attributes
    ----------
    index : float
        ``α·dist_mm + β·area_mm2`` (mixed units, as in the paper); NaN when ``dist_mm``
        is undefined.
    dist_mm : float
        ε_dist, RMS distance of the matched pairs, mm; NaN when either set is empty.
    area_mm2 : float
        ε_area = ``|ref_area_mm2 − act_area_mm2|``, mm².
    ref_area_mm2, act_area_mm2 : float
        A_target and A_actual, mm².
    n_ref, n_act : int
        Number of reference points and of activated taxels.
    n_by_index : int
        Pairs formed by taxel index (the rest by nearest neighbour).
    weights : tuple of float
        (α, β).
    reason : str
        Why ``dist_mm`` (and so ``index``) is NaN; empty otherwise.
    """

    index: float
    dist_mm: float
    area_mm2: float
    ref_area_mm2: float
    act_area_mm2: float
    n_ref: int
    n_act: int
    n_by_index: int
    weights: tuple[float, float] = CDE_WEIGHTS
    reason: str = ""
    matching: Matching | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict[str, object]:
        """Plain, JSON-ready values (NaN becomes None)."""

        def num(x: float) -> float | None:
            return None if not np.isfinite(x) else float(x)

        return {
            "index": num(self.index),
            "dist_mm": num(self.dist_mm),
            "area_mm2": num(self.area_mm2),
            "ref_area_mm2": num(self.ref_area_mm2),
            "act_area_mm2": num(self.act_area_mm2),
            "n_ref": self.n_ref,
            "n_act": self.n_act,
            "n_by_index": self.n_by_index,
            "weights": list(self.weights),
            "reason": self.reason,
        }


def cde(
    ref_points: np.ndarray | Sequence[Sequence[float]],
    act_points: np.ndarray | Sequence[Sequence[float]],
    ref_area: float | None = None,
    act_area: float | None = None,
    ref_index: np.ndarray | Sequence[int] | None = None,
    act_index: np.ndarray | Sequence[int] | None = None,
    weights: tuple[float, float] = CDE_WEIGHTS,
) -> CDEResult:
    """Composite deformation error (paper §V-C, the dual-validation index).

    ``ε_total = α·ε_dist + β·ε_area``, ``ε_dist = sqrt(mean_i |p_i^r − p_i^a|²)`` over the
    reference points with the pairing of :func:`match_points`, and
    ``ε_area = |A_target − A_actual|`` with the areas of the 2-D convex hulls
    (:func:`hull_area`).

    Parameters
    ----------
    ref_points : array_like, shape (n, 2) or (n, 3)
        Reference (target) points, mm.
    act_points : array_like, shape (m, 2) or (m, 3)
        Activated taxel points, mm (same dimension as ``ref_points``).
    ref_area, act_area : float, optional
        Areas to use instead of the hulls of the points (e.g. the template's exact
        contact area), mm².
    ref_index, act_index : array_like of int, optional
        Taxel ids of the points, for matching by index.
    weights : (float, float)
        (α, β); the paper's (0.4, 0.6) by default.

    Notes
    -----
    Empty sets: the hull area of no points is 0, so ``ε_area`` is always defined. The
    distance part is not: with no activated taxel there is nothing to compare the
    reference with (and with no reference point, nothing to average over), so
    ``dist_mm`` and ``index`` are NaN and ``reason`` says why. Tables count such a run
    as missing for CDE (it lowers ``n``) rather than inventing a distance.
    """
    r = _as_points(ref_points, "reference points")
    a = _as_points(act_points, "activated points")
    alpha, beta = (float(w) for w in weights)
    a_ref = hull_area(r) if ref_area is None else float(ref_area)
    a_act = hull_area(a) if act_area is None else float(act_area)
    area_err = abs(a_ref - a_act)
    if r.shape[0] == 0 or a.shape[0] == 0:
        reason = "no reference points" if r.shape[0] == 0 else "no activated taxels"
        if r.shape[0] == 0 and a.shape[0] == 0:
            reason = "no reference points and no activated taxels"
        return CDEResult(
            np.nan, np.nan, area_err, a_ref, a_act, r.shape[0], a.shape[0], 0,
            (alpha, beta), f"ε_dist undefined: {reason}",
        )  # fmt: skip
    m = match_points(r, a, ref_index, act_index)
    dist = float(np.sqrt(np.mean(m.distance_mm**2)))
    return CDEResult(
        alpha * dist + beta * area_err, dist, area_err, a_ref, a_act,
        r.shape[0], a.shape[0], m.n_by_index, (alpha, beta), "", m,
    )  # fmt: skip
