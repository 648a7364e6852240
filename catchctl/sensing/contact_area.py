"""Contact area from taxel readings: the paper's hull and a sub-taxel estimate.

Two definitions, one name each (docs/sensing.md, "Contact area"), both in mm² on the
contact plane:

``hull_area_mm2``
    The paper's (§V-C): the area of the convex hull of the activated taxels' positions.
    It moves in steps of whole taxels and is 0 with fewer than three activated taxels.
``subtaxel_area_mm2``
    A model fit (:func:`fit_contact_patch`): the taxel forces are explained by a contact
    pressure of the family

    ``p(x) = p0 (1 + t · ξ) (1 − |ξ|²)₊^m``,  ``ξ = L (x − c)``,  ``−1/2 ≤ m ≤ 1``,
    ``|t| ≤ 1``,

    integrated over each taxel's tributary cell as the fingertip integrates the traction
    (``F_i = ∫_{cell_i} p dA``, :func:`cell_loads`). ``|ξ| ≤ 1`` is the contact ellipse
    (``L`` lower triangular: centre, two semi-axes and their direction). The family holds
    the classical pressures of an elastic contact: ``m = 1/2`` Hertz's sphere (an
    ellipse for unequal curvatures), ``m = −1/2`` the rigid flat punch (Sneddon),
    ``m = 1`` a paraboloid on a Winkler foundation, ``m = 0`` uniform pressure; the tilt
    ``t`` is the linear term a moment about the centre adds (Sneddon's tilted punch).
    ``c``, ``L`` and ``m`` are fitted by least squares, ``p0`` and ``p0 t`` in closed form
    for each of them; the area is the ellipse's on the pad (clipped to the taxels'
    convex hull; ``π / det L`` inside it).

    Why a fit: the pressure of a sphere falls to 0 at the contact's edge, so a boundary
    cell that the contact covers partly reads a mean pressure well below its covered
    fraction times its neighbour's. The former coverage estimate (each activated taxel
    counted ``min(1, p_i / p̂_i)`` of its area) was therefore 15–25 % low; the fit models
    the fall and the cell integration instead. It fits the taxels' forces, not their
    activation, so the estimate moves continuously with the readings (activation only
    picks the working set of taxels, see :func:`fit_contact_patch`). It uses taxel
    positions (and the cells they imply), forces and the activation threshold, and,
    when the fingertip's model has crosstalk, its fraction: it runs on the rig.

    A first attempt, the threshold contour of the interpolated pressure on the taxel
    triangulation, overshot the plant's area 2–3× (the interpolant between a loaded and
    an unloaded taxel reaches the threshold near the unloaded one), and was dropped.

Pure numerics.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import Delaunay

from catchctl.errors import InputError

__all__ = [
    "EXPONENT_RANGE",
    "WELL_POSED_TAXELS",
    "ContactPatch",
    "TaxelCells",
    "TaxelTriangulation",
    "cell_loads",
    "fit_contact_patch",
    "subtaxel_area",
]

#: Activated taxels from which the fit is well posed (the issue's "≥ 7 taxels").
WELL_POSED_TAXELS = 7

#: Bounds of the pressure exponent ``m``: the rigid flat punch (−1/2) to a paraboloid
#: on a Winkler foundation (1).
EXPONENT_RANGE: tuple[float, float] = (-0.5, 1.0)

# Gauss–Legendre nodes on [0, 1] for each smooth piece of a cell edge.
_GX, _GW = np.polynomial.legendre.leggauss(6)
_GX = 0.5 * (_GX + 1.0)
_GW = 0.5 * _GW


@dataclass(frozen=True)
class TaxelCells:
    """Tributary cells of the taxels, as the edges of their polygons.

    The cells are the Voronoi cells of the taxel positions clipped to their convex hull
    (:func:`catchctl.sensing.layout.voronoi_cells`), the same cells the fingertip
    integrates the traction over.

    Attributes
    ----------
    owner : ndarray of int, shape (e,)
        The taxel whose cell each edge bounds.
    start, end : ndarray, shape (e, 2)
        End points of each edge (counter-clockwise about its cell), mm.
    first : ndarray of int, shape (n + 1,)
        Edges of cell ``i`` are ``first[i]:first[i + 1]``.
    areas_mm2 : ndarray, shape (n,)
        Cell areas, mm².
    polar_mm2 : ndarray, shape (n,)
        Mean of ``|x − x_i|²`` over cell ``i`` (``x_i`` the taxel), mm².
    reach_mm : ndarray, shape (n,)
        Largest distance of a cell's vertex from its taxel, mm.
    edge_id, edge_sign : ndarray of int, shape (e,)
        An edge shared by two cells is one edge: its id, and +1 or −1 as the cell runs
        along it or against it (so it is integrated once).
    """

    owner: np.ndarray
    start: np.ndarray
    end: np.ndarray
    first: np.ndarray
    areas_mm2: np.ndarray
    polar_mm2: np.ndarray
    reach_mm: np.ndarray
    edge_id: np.ndarray
    edge_sign: np.ndarray

    @classmethod
    def of(cls, positions_mm: np.ndarray) -> TaxelCells:
        """The cells of ``(n, 2)`` taxel positions (mm)."""
        from catchctl.sensing.layout import voronoi_cells

        p = np.asarray(positions_mm, dtype=float)
        owner, start, end, first = [], [], [], [0]
        areas, polar, reach = [], [], []
        for i, poly in enumerate(voronoi_cells(p)):
            nxt = np.roll(poly, -1, axis=0)
            keep = np.hypot(*(nxt - poly).T) > 1e-12
            owner.append(np.full(int(keep.sum()), i))
            start.append(poly[keep])
            end.append(nxt[keep])
            first.append(first[-1] + int(keep.sum()))
            # area and second moment about the taxel, by the triangle fan from the taxel
            q0, q1 = poly - p[i], nxt - p[i]
            cross = q0[:, 0] * q1[:, 1] - q0[:, 1] * q1[:, 0]
            area = 0.5 * float(cross.sum())
            moment = float((cross * ((q0**2).sum(1) + (q0 * q1).sum(1) + (q1**2).sum(1))).sum())
            areas.append(area)
            polar.append(moment / 12.0 / area if area > 0 else 0.0)
            reach.append(float(np.hypot(*q0.T).max()))
        s0, s1 = np.concatenate(start), np.concatenate(end)
        # the two cells along a shared edge computed its end points each; match to 1 nm
        k0, k1 = (np.round(v * 1e6).astype(np.int64) for v in (s0, s1))
        forward = (k0[:, 0] < k1[:, 0]) | ((k0[:, 0] == k1[:, 0]) & (k0[:, 1] < k1[:, 1]))
        key = np.where(forward[:, None], np.hstack([k0, k1]), np.hstack([k1, k0]))
        _, edge_id = np.unique(key, axis=0, return_inverse=True)
        return cls(
            np.concatenate(owner),
            s0,
            s1,
            np.asarray(first),
            np.asarray(areas),
            np.asarray(polar),
            np.asarray(reach),
            edge_id.ravel(),
            np.where(forward, 1, -1),
        )


@dataclass(frozen=True)
class TaxelTriangulation:
    """Delaunay triangulation of taxel positions on the contact plane.

    Attributes
    ----------
    simplices : ndarray of int, shape (m, 3)
        Taxel indices of each triangle.
    areas_mm2 : ndarray, shape (m,)
        Triangle areas, mm².
    edges : ndarray of int, shape (e, 2)
        Each triangulation edge once (``i < j``): the taxels' neighbours.
    positions_mm : ndarray, shape (n, 2)
        The taxel positions, mm.
    """

    simplices: np.ndarray
    areas_mm2: np.ndarray
    edges: np.ndarray
    positions_mm: np.ndarray

    @classmethod
    def of(cls, positions_mm: np.ndarray) -> TaxelTriangulation:
        """Triangulate ``(n, 2)`` taxel positions (mm)."""
        p = np.asarray(positions_mm, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3:
            raise InputError(f"taxel positions must be (n >= 3, 2), got {p.shape}")
        tri = Delaunay(p)
        s = tri.simplices
        a, b, c = p[s[:, 0]], p[s[:, 1]], p[s[:, 2]]
        area = 0.5 * np.abs(
            (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        )
        keep = area > 1e-12 * max(float(area.max()), 1e-300)  # drop Qhull's slivers
        s, area = s[keep], area[keep]
        e = np.sort(np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]]), axis=1)
        return cls(s, area, np.unique(e, axis=0), p.copy())

    @property
    def count(self) -> int:
        """Number of taxels."""
        return int(self.positions_mm.shape[0])

    @cached_property
    def cells(self) -> TaxelCells:
        """The taxels' tributary cells (built at first use)."""
        return TaxelCells.of(self.positions_mm)

    @cached_property
    def _neighbours(self) -> np.ndarray:
        """Boolean adjacency (n, n) of the triangulation, without the diagonal."""
        n = self.count
        adj = np.zeros((n, n), dtype=bool)
        adj[self.edges[:, 0], self.edges[:, 1]] = True
        adj[self.edges[:, 1], self.edges[:, 0]] = True
        return adj

    def uncrossed(self, force_n: np.ndarray, crosstalk: float) -> np.ndarray:
        """Forces before the fingertip's crosstalk: ``C⁻¹ F`` (rows of ``force_n``).

        ``C`` is the fingertip model's (:func:`catchctl.sensing.fingertip.crosstalk_matrix`):
        each Delaunay neighbour reads the fraction ``crosstalk`` of a taxel's force.
        """
        f = np.asarray(force_n, dtype=float)
        if crosstalk == 0:
            return f
        from catchctl.sensing.fingertip import crosstalk_matrix

        c = crosstalk_matrix(self.edges, self.count, crosstalk).toarray()
        return np.linalg.solve(c, f.T).T

    def rings(self, seed: np.ndarray, k: int) -> np.ndarray:
        """Taxels within ``k`` triangulation edges of the ``seed`` mask (a mask)."""
        out = np.asarray(seed, dtype=bool).copy()
        for _ in range(k):
            out = out | self._neighbours[out].any(axis=0)
        return out


def cell_loads(
    cells: TaxelCells,
    taxels: np.ndarray,
    centre_mm: np.ndarray,
    radius_mm: np.ndarray,
    exponent: np.ndarray,
) -> np.ndarray:
    """``∫_{cell_i} (1 − |x − c|²/a²)₊^m dA`` for the listed cells, for K parameter sets.

    Each cell is the signed sum of the triangles (c, v_k, v_{k+1}) over its edges; over
    such a triangle the integral of a radial function ``f(|x − c|)`` is
    ``∫ G(|x(t) − c|) (x − c) × dx / |x − c|²`` along the edge, ``G(r) = ∫_0^r f ρ dρ``,
    here ``G = a² (1 − (1 − r²/a²)₊^{m+1}) / (2(m + 1))`` in closed form. Each edge is
    split where it crosses the circle ``|x − c| = a``: outside it ``G = G(a)`` and the
    pieces there contribute ``G(a)`` times the angle they subtend at ``c`` (exact); the
    chord inside takes a 6-point Gauss–Legendre rule (exact for ``m`` = 0 and 1, within
    1e-5 of the largest load for ``m`` = 0.35–0.5 and 5e-4 for ``m = −1/2``). The loads
    are smooth in ``(c, a, m)``.

    Parameters
    ----------
    cells : TaxelCells
    taxels : ndarray of int, shape (r,)
        The cells to integrate over.
    centre_mm : ndarray, shape (K, 2)
    radius_mm, exponent : ndarray, shape (K,)
        ``a > 0`` and ``m > −1``.

    Returns
    -------
    ndarray, shape (K, r)
        The loads, mm² (the force per unit peak pressure ``p0``).
    """
    a = np.asarray(radius_mm, dtype=float)
    shape = np.eye(2)[None] / a[:, None, None]
    return _Region.of(cells, taxels).loads(centre_mm, shape, exponent)


@dataclass(frozen=True)
class _Region:
    """The edges of some cells, gathered once for repeated :func:`cell_loads`."""

    start: np.ndarray  # (2, E)
    edge: np.ndarray  # (2, E)
    gather: np.ndarray  # (E, size): ±1 where the edge bounds the cell, along or against

    @classmethod
    def of(cls, cells: TaxelCells, taxels: np.ndarray) -> _Region:
        taxels = np.asarray(taxels, dtype=int)
        lo, hi = cells.first[taxels], cells.first[taxels + 1]
        counts = hi - lo
        idx = np.repeat(hi - np.cumsum(counts), counts) + np.arange(int(counts.sum()))
        ids, first, row = np.unique(cells.edge_id[idx], return_index=True, return_inverse=True)
        sign = cells.edge_sign[idx]
        # each edge once, in its forward direction
        pick = idx[first]
        fwd = cells.edge_sign[pick] > 0
        start = np.where(fwd[:, None], cells.start[pick], cells.end[pick])
        end = np.where(fwd[:, None], cells.end[pick], cells.start[pick])
        gather = np.zeros((ids.size, taxels.size))
        np.add.at(gather, (row.ravel(), np.repeat(np.arange(taxels.size), counts)), sign)
        return cls(start.T.copy(), (end - start).T.copy(), gather)

    def loads(
        self,
        centre_mm: np.ndarray,
        shape: np.ndarray,
        exponent: np.ndarray,
        moments: bool = False,
    ) -> np.ndarray:
        """The loads of the region's cells for ellipses ``|L (x − c)| ≤ 1``, shape
        (K, size); with ``moments`` (K, 3, size): the loads of ``1`` and of the two
        components of ``L (x − c)`` times the profile ``(1 − |L (x − c)|²)₊^m``."""
        return _loads(self, centre_mm, shape, exponent, moments)


def _loads(
    region: _Region,
    centre_mm: np.ndarray,
    shape: np.ndarray,
    exponent: np.ndarray,
    moments: bool = False,
) -> np.ndarray:
    """The loads (K, size); with ``moments`` also the tilt loads, (K, 3, size): the
    compiled twin of :func:`_loads_numpy` (``cell_kernel.edge_loads``), which the fit
    calls ~10 times a frame (issue 14)."""
    # imported on first use: reading a log or a calibration needs no numba
    from catchctl.sensing.cell_kernel import edge_loads

    c = np.ascontiguousarray(centre_mm, dtype=float)
    lm = np.ascontiguousarray(shape, dtype=float)
    m1 = np.asarray(exponent, dtype=float) + 1.0
    v = edge_loads(region.start, region.edge, c, lm, m1, _GX, _GW, moments)
    if not moments:
        return v[:, 0] @ region.gather
    return v @ region.gather


def _loads_numpy(
    region: _Region,
    centre_mm: np.ndarray,
    shape: np.ndarray,
    exponent: np.ndarray,
    moments: bool = False,
) -> np.ndarray:
    """The loads (K, size); with ``moments`` also the tilt loads, (K, 3, size): numpy,
    the reference the compiled :func:`_loads` is tested against.

    ``shape`` (K, 2, 2) is lower triangular with a positive diagonal: it maps the
    contact ellipse ``|L (x − c)| ≤ 1`` onto the unit disc, where the radial formula of
    :func:`cell_loads` applies (``dA = dA' / det L``; the map keeps the cells' sense).
    """
    c = np.asarray(centre_mm, dtype=float)
    lm = np.asarray(shape, dtype=float)
    l00, l10, l11 = lm[:, 0, 0][:, None], lm[:, 1, 0][:, None], lm[:, 1, 1][:, None]
    m1 = np.asarray(exponent, dtype=float)[:, None] + 1.0
    dx = region.start[0][None] - c[:, :1]
    dy = region.start[1][None] - c[:, 1:]
    px, py = l00 * dx, l10 * dx + l11 * dy  # (K, E), on the unit disc's plane
    ex = l00 * region.edge[0][None]
    ey = l10 * region.edge[0][None] + l11 * region.edge[1][None]
    qa = ex * ex + ey * ey
    qb = 2.0 * (px * ex + py * ey)
    pp = px * px + py * py
    disc = qb * qb - 4.0 * qa * (pp - 1.0)
    sq = np.sqrt(np.maximum(disc, 0.0))
    t1 = np.clip((-qb - sq) / (2 * qa), 0.0, 1.0)
    t2 = np.clip((-qb + sq) / (2 * qa), 0.0, 1.0)
    t2 = np.where(disc > 0, t2, t1)
    # outside the circle G is constant: the pieces [0, t1] and [t2, 1] of an edge
    # contribute G(a) times the angle they subtend at c
    ta = np.stack([np.zeros_like(t1), t2])
    tb = np.stack([t1, np.ones_like(t2)])
    ax, ay, bx, by = px + ta * ex, py + ta * ey, px + tb * ex, py + tb * ey
    edge = np.arctan2(ax * by - ay * bx, ax * bx + ay * by).sum(axis=0)
    # inside, the chord [t1, t2] takes the Gauss rule; u = |x − c|²/a² along it
    ln = t2 - t1
    t = t1[..., None] + ln[..., None] * _GX
    u = (qa[..., None] * t + qb[..., None]) * t + pp[..., None]
    u = np.clip(u, 1e-300, 1.0 - 1e-16)
    q = -np.expm1(m1[..., None] * np.log1p(-u))  # 1 − (1 − u)^{m+1}
    cross = px * ey - py * ex  # (x − c) × e is constant along an edge
    edge = edge + cross * ln * ((q / u) @ _GW)
    scale = 1.0 / (2.0 * m1 * l00 * l11)
    if not moments:
        return (edge * scale) @ region.gather
    # ∫ x' f dA' = ∮ G n' ds' (divergence theorem, ∇G(|x'|) = x' f) on the unit disc's
    # plane; ∫ q dt along an edge, q = 1 outside the circle
    qint = 1.0 - ln + ln * (q @ _GW)
    v = np.stack([edge, ey * qint, -ex * qint], axis=1) * scale[:, None]  # (K, 3, E)
    return v @ region.gather


@dataclass(frozen=True)
class ContactPatch:
    """The fitted contact pressure and the area of its ellipse.

    The pressure is ``p0 (1 + t · ξ) (1 − |ξ|²)₊^m`` with ``ξ = L (x − c)``: ``|ξ| ≤ 1``
    is the contact ellipse.

    Attributes
    ----------
    centre_mm : tuple of float
        ``c`` on the contact plane, mm.
    semi_axes_mm : tuple of float
        The ellipse's semi-axes, major first, mm.
    angle_rad : float
        Direction of the major axis from the y axis, rad, in (−π/2, π/2].
    exponent : float
        ``m``.
    peak_pressure : float
        ``p0``, N/mm².
    tilt : tuple of float
        ``t`` (``|t| ≤ 1``).
    shape : tuple of float
        ``(L₀₀, L₁₀, L₁₁)`` of the lower-triangular ``L``, 1/mm.
    area_mm2 : float
        Area of the ellipse on the pad (clipped to the taxels' convex hull), mm².
    rms_residual_n : float
        Root mean square of the force residuals over the fitted taxels, N.
    taxels : int
        Number of taxels fitted (0: no taxel activated, no fit).
    activated : int
        Number of activated taxels.
    """

    centre_mm: tuple[float, float]
    semi_axes_mm: tuple[float, float]
    angle_rad: float
    exponent: float
    peak_pressure: float
    tilt: tuple[float, float]
    shape: tuple[float, float, float]
    area_mm2: float
    rms_residual_n: float
    taxels: int
    activated: int


_NAN2 = (float("nan"), float("nan"))
_NO_CONTACT = ContactPatch(
    _NAN2, (0.0, 0.0), 0.0, float("nan"), 0.0, (0.0, 0.0), (0.0,) * 3, 0.0, 0.0, 0, 0
)


def _projected(g: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares coefficients ``β`` (K, 3) of the loads ``g`` (K, 3, r) for forces
    ``f`` (r,), i.e. ``p0`` and ``p0 t``, and the residuals (K, r); ``β = 0`` if
    ``p0 < 0``, and ``|t| ≤ 1`` (``p ≥ 0`` on the disc)."""
    gtg = g @ g.transpose(0, 2, 1)
    gtf = g @ f
    ridge = 1e-12 * (np.trace(gtg, axis1=1, axis2=2)[:, None, None] + 1e-300) * np.eye(3)
    beta = np.linalg.solve(gtg + ridge, gtf[..., None])[..., 0]
    beta = np.where(beta[:, :1] > 0, beta, 0.0)
    # past |t| = 1, the best p0 for t on the unit circle in the same direction
    tilt = np.hypot(beta[:, 1], beta[:, 2]) / np.where(beta[:, 0] > 0, beta[:, 0], 1.0)
    over = tilt > 1.0
    if over.any():
        d = np.concatenate(
            [np.ones((int(over.sum()), 1)), beta[over, 1:] / (tilt[over, None] * beta[over, :1])],
            axis=1,
        )
        h = (d[:, :, None] * g[over]).sum(axis=1)
        p0 = np.clip((h @ f) / np.maximum((h * h).sum(1), 1e-300), 0.0, None)
        beta[over] = p0[:, None] * d
    return beta, (beta[:, :, None] * g).sum(axis=1) - f


#: x = (c_y, c_z, ln L₀₀, ln L₁₁, L₁₀, m): semi-axes 0.05 to 100 mm
_LOWER = np.array([-np.inf, -np.inf, -np.log(100.0), -np.log(100.0), -20.0, EXPONENT_RANGE[0]])
_UPPER = np.array([np.inf, np.inf, -np.log(0.05), -np.log(0.05), 20.0, EXPONENT_RANGE[1]])
_NX = _LOWER.size


def _shape(x: np.ndarray) -> np.ndarray:
    """``L`` (K, 2, 2) of parameter rows ``x`` (K, 6)."""
    out = np.zeros((x.shape[0], 2, 2))
    out[:, 0, 0] = np.exp(x[:, 2])
    out[:, 1, 1] = np.exp(x[:, 3])
    out[:, 1, 0] = x[:, 4]
    return out


def _residuals(region: _Region, f: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``β`` and the force residuals of parameter rows ``x``."""
    x = np.atleast_2d(x)
    return _projected(region.loads(x[:, :2], _shape(x), x[:, 5], moments=True), f)


def _fit(
    region: _Region,
    f: np.ndarray,
    x0: np.ndarray,
    max_iter: int = 60,
    lam: float = 1e-3,
    tol: float = 1e-2,
    ftol: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Projected Levenberg–Marquardt on ``x = (c_y, c_z, ln L₀₀, ln L₁₁, L₁₀, m)``, the
    linear coefficients ``β = (p0, p0 t)`` projected out.

    Returns ``(x, β, cost)``, cost the sum of squared residuals, N². It stops when a
    step lowers the cost by less than ``ftol`` of it, or moves ``x`` by less than 1e-4, or
    is a Gauss–Newton step (damping ≤ 1e-5) smaller than ``tol``: near the minimum
    Gauss–Newton contracts the error by a factor well below 1 a step, so the one left
    is a small fraction of ``tol`` (``x`` holds logarithms of the inverse semi-axes, so
    1e-2 is 1 % of the axes at most, and measured 1e-4 of the area).
    """
    x = np.clip(np.asarray(x0, dtype=float), _LOWER, _UPPER)
    beta, r = _residuals(region, f, x)
    cost = float(r[0] @ r[0])
    h = 1e-6
    scale = float(f @ f) + 1e-300
    eye = np.eye(_NX)
    for _ in range(max_iter):
        # forward differences, backward at an upper bound
        sign = np.where(x + h > _UPPER, -1.0, 1.0)
        _, rp = _residuals(region, f, x + h * np.diag(sign))
        jac = ((rp - r[0]) / (h * sign)[:, None]).T  # (r, 6)
        grad = jac.T @ r[0]
        # a parameter at its bound whose descent leads out of the box is held there
        held = ((x <= _LOWER) & (grad > 0)) | ((x >= _UPPER) & (grad < 0))
        jac[:, held] = 0.0
        jtj, jtr = jac.T @ jac, jac.T @ r[0]
        jtj[held, held] = 1.0
        jtr[held] = 0.0
        done = True
        while lam < 1e10:
            damp = lam * np.diag(np.diag(jtj) + 1e-12 * scale)
            xn = np.clip(x + np.linalg.solve(jtj + damp + 1e-300 * eye, -jtr), _LOWER, _UPPER)
            bn, rn = _residuals(region, f, xn)
            cn = float(rn[0] @ rn[0])
            if cn < cost:
                moved = float(np.abs(xn - x).max())
                done = cost - cn <= ftol * cost + 1e-14 * scale or moved < 1e-4
                done = done or (lam <= 1e-5 and moved < tol)
                x, beta, r, cost = xn, bn, rn, cn
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 4.0
        if done:
            break
    return x, beta[0], cost


def fit_contact_patch(
    tri: TaxelTriangulation,
    force_n: np.ndarray,
    threshold_n: float,
    taxel_area_mm2: np.ndarray | None = None,
    start: ContactPatch | None = None,
) -> ContactPatch:
    """Fit the contact pressure ``p0 (1 + t · ξ) (1 − |ξ|²)₊^m``, ``ξ = L (x − c)``, to
    one frame's taxel forces (module docstring).

    Parameters
    ----------
    tri : TaxelTriangulation
    force_n : ndarray, shape (n,)
        Taxel forces (tared readings or truth), N.
    threshold_n : float
        Activation threshold, N: a taxel reading more is activated.
    taxel_area_mm2 : ndarray, shape (n,), optional
        Tributary areas, mm²; checked against the cells of ``tri`` when given.
    start : ContactPatch, optional
        A neighbouring frame's fit, to start from instead of the moment estimate (a
        speed-up for a sequence of frames). It is used only when both frames have at
        least :data:`WELL_POSED_TAXELS` activated taxels and it explains these forces
        better than the moment start.

    Returns
    -------
    ContactPatch
        Area 0 (and ``taxels`` 0) when no taxel is activated.

    Notes
    -----
    The least squares runs over every taxel, but a taxel whose cell the ellipse does not
    reach adds a constant to it; so it is solved over the activated taxels and their
    Delaunay neighbours, widened while the fitted ellipse reaches a cell outside them.
    Activation only decides that working set, so the fit, and the area, move
    continuously with the forces. The moment start is continuous in the forces too: a
    circle, weights ``w_i = max(F_i − F_thr, 0)``, ``c`` their centroid and ``a² =
    (m + 2) Σ w_i (|x_i − c|² + J_i) / Σ w_i`` with ``m = 1/2`` (for this pressure family
    the force-weighted mean of ``|x − c|²`` is ``a² / (m + 2)``; ``J_i`` is the cell's
    own mean ``|x − x_i|²``). With fewer activated taxels than
    :data:`WELL_POSED_TAXELS` the fit has about as many unknowns as informative readings
    and several minima; a start carried over from such a frame held the fit in a poor
    one (a sliver ellipse left from a one-taxel frame read 85 % low for the next 0.6 mm
    of a press), hence the rule on ``start``. Above it the minimum is unique in every
    case measured, and either start reaches it.
    """
    f = _checked_forces(tri, force_n, taxel_area_mm2)
    act = f > threshold_n
    if not act.any():
        return _NO_CONTACT
    use = tri.rings(act, 1)
    x, lam = _start(tri, f, threshold_n, act, use, start)
    x, beta, cost, region, fitted = _fit_growing(tri, f, x, lam, use)
    return _patch(region, x, beta, cost, fitted, int(act.sum()))


def _checked_forces(
    tri: TaxelTriangulation, force_n: np.ndarray, taxel_area_mm2: np.ndarray | None
) -> np.ndarray:
    """``force_n`` as floats, its shape (and ``taxel_area_mm2``, if given) checked."""
    f = np.asarray(force_n, dtype=float)
    n = tri.count
    if f.shape != (n,):
        raise InputError(f"taxel forces must have shape ({n},), got {f.shape}")
    if taxel_area_mm2 is not None:
        area = np.asarray(taxel_area_mm2, dtype=float)
        if area.shape != (n,) or not np.allclose(area, tri.cells.areas_mm2, rtol=1e-6, atol=1e-9):
            raise InputError("taxel areas do not match the tributary cells of the positions")
    return f


def _moment_start(tri: TaxelTriangulation, f: np.ndarray, threshold_n: float) -> np.ndarray:
    """The moment start of :func:`fit_contact_patch` (Notes): a circle with ``m = 1/2``
    at the centroid of the forces above the threshold, its radius from their spread."""
    pos = tri.positions_mm
    w = np.clip(f - threshold_n, 0.0, None)
    c0 = (w @ pos) / w.sum()
    m0 = 0.5
    spread = (w @ (((pos - c0) ** 2).sum(1) + tri.cells.polar_mm2)) / w.sum()
    s0 = -0.5 * np.log((m0 + 2.0) * spread)
    return np.array([c0[0], c0[1], s0, s0, 0.0, m0])


def _start(
    tri: TaxelTriangulation,
    f: np.ndarray,
    threshold_n: float,
    act: np.ndarray,
    use: np.ndarray,
    start: ContactPatch | None,
) -> tuple[np.ndarray, float]:
    """The fit's first ``x`` and damping: the moment start, or ``start`` when both frames
    are well posed and it explains the forces on ``use`` better (:func:`fit_contact_patch`,
    Notes)."""
    x = _moment_start(tri, f, threshold_n)
    if start is None or start.taxels == 0 or start.activated < WELL_POSED_TAXELS:
        return x, 1e-3
    if act.sum() < WELL_POSED_TAXELS:
        return x, 1e-3
    l00, l10, l11 = start.shape
    warm = np.array([*start.centre_mm, np.log(l00), np.log(l11), l10, start.exponent])
    region = _Region.of(tri.cells, np.flatnonzero(use))
    _, r = _residuals(region, f[use], np.vstack([x, warm]))
    if float(r[1] @ r[1]) < float(r[0] @ r[0]):
        return warm, 1e-6  # close: start as Gauss–Newton
    return x, 1e-3


def _fit_growing(
    tri: TaxelTriangulation, f: np.ndarray, x: np.ndarray, lam: float, use: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, _Region, int]:
    """:func:`_fit` on the working set ``use``, widened (at most 8 times) while the
    fitted ellipse reaches a cell outside it; returns ``(x, β, cost, region, taxels
    fitted)``."""
    pos, cells = tri.positions_mm, tri.cells
    for _ in range(8):
        taxels = np.flatnonzero(use)
        region = _Region.of(cells, taxels)
        x, beta, cost = _fit(region, f[taxels], x, lam=lam)
        _, axes, _ = _ellipse(x)
        near = np.hypot(*(pos - x[:2]).T) - cells.reach_mm < axes[0]
        if not (near & ~use).any():
            break
        use = use | near
    return x, beta, cost, region, int(taxels.size)


def _ellipse(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``L`` (1, 2, 2) of parameters ``x``, the ellipse's semi-axes (major first: 1 /
    the singular values of ``L``) and their directions (columns)."""
    shape = _shape(x[None])
    sv, vec = np.linalg.eigh(shape[0].T @ shape[0])
    return shape, 1.0 / np.sqrt(sv), vec  # the smaller eigenvalue, the major axis, first


def _patch(
    region: _Region,
    x: np.ndarray,
    beta: np.ndarray,
    cost: float,
    fitted: int,
    activated: int,
) -> ContactPatch:
    """The :class:`ContactPatch` of a fit over ``fitted`` taxels: the ellipse's axes,
    direction and area on the pad (``region`` holds every cell the ellipse reaches)."""
    shape, axes, vec = _ellipse(x)
    on_pad = region.loads(x[None, :2], shape, np.array([0.0]))[0]
    major = vec[:, 0]
    angle = float(np.arctan2(major[1], major[0]))
    angle = angle - np.pi if angle > np.pi / 2 else angle + np.pi if angle <= -np.pi / 2 else angle
    tilt = (float(beta[1] / beta[0]), float(beta[2] / beta[0])) if beta[0] > 0 else (0.0, 0.0)
    return ContactPatch(
        (float(x[0]), float(x[1])),
        (float(axes[0]), float(axes[1])),
        angle,
        float(x[5]),
        float(beta[0]),
        tilt,
        (float(shape[0, 0, 0]), float(shape[0, 1, 0]), float(shape[0, 1, 1])),
        float(on_pad.sum()),
        float(np.sqrt(cost / fitted)),
        fitted,
        activated,
    )


def subtaxel_area(
    tri: TaxelTriangulation,
    force_n: np.ndarray,
    taxel_area_mm2: np.ndarray,
    threshold_n: float,
    crosstalk: float = 0.0,
) -> float | np.ndarray:
    """The sub-taxel contact area, mm²: the area of :func:`fit_contact_patch`'s ellipse.

    Parameters
    ----------
    tri : TaxelTriangulation
    force_n : ndarray, shape (n,) or (k, n)
        Taxel forces (tared readings or truth), N; several frames at once as rows (a
        row may start from the previous row's fit, see :func:`fit_contact_patch`).
    taxel_area_mm2 : ndarray, shape (n,)
        Tributary area of each taxel, mm² (the cells of ``tri``'s positions).
    threshold_n : float
        Activation threshold, N.
    crosstalk : float
        The fingertip's crosstalk fraction (its preset's ``crosstalk``; 0 for the ideal
        presets and for readings that are the truth): the readings are unmixed
        (:meth:`TaxelTriangulation.uncrossed`) before the fit. Crosstalk loads the
        cells just outside the contact, so left in it widens the fitted ellipse
        (docs/sensing.md, "Contact area").

    Returns
    -------
    float, or ndarray of shape (k,)
    """
    if not (np.isfinite(crosstalk) and 0 <= crosstalk < 1):
        raise InputError(f"crosstalk must be a fraction 0 to 1, got {crosstalk!r}")
    f = tri.uncrossed(np.atleast_2d(np.asarray(force_n, dtype=float)), crosstalk)
    area = np.zeros(f.shape[0])
    previous: ContactPatch | None = None
    for k, row in enumerate(f):
        if k > 0 and np.array_equal(row, f[k - 1]):
            area[k] = area[k - 1]  # a held reading (the reference between its updates)
            continue
        previous = fit_contact_patch(
            tri, row, threshold_n, taxel_area_mm2 if k == 0 else None, previous
        )
        area[k] = previous.area_mm2
    return float(area[0]) if np.ndim(force_n) == 1 else area
