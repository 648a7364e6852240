"""Contact area from taxel readings: the paper's hull and a sub-taxel estimate.

Two definitions, one name each (docs/sensing.md, "Contact area"), both in mm² on the
contact plane:

``hull_area_mm2``
    The paper's (§V-C): the area of the convex hull of the activated taxels' positions.
    It moves in steps of whole taxels and is 0 with fewer than three activated taxels.
``subtaxel_area_mm2``
    The area where the piecewise-linear interpolant, on the Delaunay triangulation of
    the taxel positions, of ``g_i = (F_i − F_thr) / A_i`` is positive, ``F_i`` the taxel's
    force, ``F_thr`` the activation threshold and ``A_i`` its tributary area. ``g_i > 0``
    exactly when taxel ``i`` is activated, so the region holds every activated taxel and
    its edge is the threshold contour of the interpolated excess pressure; it moves
    continuously with the readings, hence with depth.

Pure numerics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from catchctl.errors import InputError

__all__ = ["TaxelTriangulation", "subtaxel_area"]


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
    """

    simplices: np.ndarray
    areas_mm2: np.ndarray
    edges: np.ndarray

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
        return cls(s, area, np.unique(e, axis=0))


def subtaxel_area(
    tri: TaxelTriangulation,
    force_n: np.ndarray,
    taxel_area_mm2: np.ndarray,
    threshold_n: float,
) -> float | np.ndarray:
    """The sub-taxel contact area, mm² (module docstring).

    Parameters
    ----------
    tri : TaxelTriangulation
    force_n : ndarray, shape (n,) or (k, n)
        Taxel forces (tared readings or truth), N; several frames at once as rows.
    taxel_area_mm2 : ndarray, shape (n,)
        Tributary area of each taxel, mm².
    threshold_n : float
        Activation threshold, N.

    Returns
    -------
    float, or ndarray of shape (k,)
    """
    f = np.asarray(force_n, dtype=float)
    g = (f - threshold_n) / np.asarray(taxel_area_mm2, dtype=float)
    gv = g[..., tri.simplices]  # (..., m, 3)
    pos = gv > 0
    npos = pos.sum(axis=-1)
    frac = np.zeros(gv.shape[:-1])
    frac[npos == 3] = 1.0
    # One vertex above: the positive corner triangle, fraction g_p² / ((g_p − g_a)(g_p − g_b)).
    # Two above: the whole less the negative corner, with the same formula for g_n.
    for count, lone_sign in ((1, True), (2, False)):
        sel = npos == count
        if not np.any(sel):
            continue
        v = gv[sel]
        lone_mask = pos[sel] if lone_sign else ~pos[sel]
        k = np.argmax(lone_mask, axis=-1)
        rows = np.arange(v.shape[0])
        gl = v[rows, k]
        others = np.stack([v[rows, (k + 1) % 3], v[rows, (k + 2) % 3]], axis=-1)
        corner = gl**2 / ((gl - others[:, 0]) * (gl - others[:, 1]))
        frac[sel] = corner if lone_sign else 1.0 - corner
    area = (frac * tri.areas_mm2).sum(axis=-1)
    return float(area) if np.ndim(area) == 0 else area
