"""Contact area from taxel readings: the paper's hull and a sub-taxel estimate.

Two definitions, one name each (docs/sensing.md, "Contact area"), both in mm² on the
contact plane:

``hull_area_mm2``
    The paper's (§V-C): the area of the convex hull of the activated taxels' positions.
    It moves in steps of whole taxels and is 0 with fewer than three activated taxels.
``subtaxel_area_mm2``
    A coverage estimate that moves continuously with the readings: each activated taxel
    counts with the fraction ``min(1, p_i / p̂_i)`` of its tributary area, ``p_i = F_i /
    A_i`` its mean pressure and ``p̂_i`` the largest mean pressure among it and its
    activated Delaunay neighbours (the pressure of the most loaded cell next to it). Cells
    inside a uniform contact count fully; a boundary cell that the contact covers partly
    reads a smaller mean pressure than its loaded neighbour, so the fraction estimates
    the covered part. A newly activated taxel adds only ``F_thr / p̂``: no jumps. Where
    the pressure falls towards the edge of the contact (a sphere's does) the estimate is
    low: measured 15–25 % below the plant's contact area (docs/sensing.md).

    A first attempt, the threshold contour of the interpolated pressure on the taxel
    triangulation, overshot the plant's area 2–3× (the interpolant between a loaded and
    an unloaded taxel reaches the threshold near the unloaded one), and was dropped.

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
    f = np.atleast_2d(np.asarray(force_n, dtype=float))
    a = np.asarray(taxel_area_mm2, dtype=float)
    act = f > threshold_n
    p = np.where(act, f / a, 0.0)
    i, j = tri.edges[:, 0], tri.edges[:, 1]
    # largest pressure among each taxel and its activated neighbours
    p_hat = p.copy()
    for src, dst in ((i, j), (j, i)):
        np.maximum.at(p_hat.T, dst, p[:, src].T)
    frac = np.minimum(1.0, p / np.where(p_hat > 0, p_hat, 1.0))
    area = np.where(act, frac, 0.0) @ a
    return float(area[0]) if np.ndim(force_n) == 1 else area
