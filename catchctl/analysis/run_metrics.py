"""FTE and CDE of one run at its sample times, from frame and reference arrays.

One function serves ``press`` (on the arrays it keeps in memory) and ``analyze`` (on the
arrays it reads back from the log), so the two report the same numbers (model.md §5).

Measured by the fingertip (every run):

* ``fte_n`` = |F_target − F| of the measured resultant in the first frame at or after
  each sample time;
* ``cde`` (the paper's, contact area = ``hull_area_mm2``) = 0.4·ε_dist + 0.6·ε_area:
  ε_dist compares the reference deformation with the measured one taxel by taxel over
  every taxel that either activates, ε_area = |A_ref − A_act| with the convex hulls of
  the reference-activated and of the activated taxel positions;
* ``cde_subtaxel``: the same ε_dist, ε_area with the sub-taxel areas
  (:func:`catchctl.sensing.contact_area.subtaxel_area`) of the reference's taxel forces
  and of the measured ones (when both are given).

Against the plant's truth (simulation only, when the truth arrays are given):

* ``fte_true_n`` = |F_target − F_true|, the plant's resultant at the frame's sampling
  instant;
* ``cde_true``: ε_dist between the reference deformation and the plant's true face
  compression at the taxels (over taxels the reference or the truth loads above the
  threshold), ε_area = |A_ref − A_true| between the reference's and the plant's contact
  areas on the grid (``reference_area_mm2``, ``true_area_mm2``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from catchctl.analysis.metrics import cde, hull_area
from catchctl.sensing.contact_area import TaxelTriangulation, subtaxel_area

__all__ = ["TruthArrays", "sample_metrics"]


class TruthArrays:
    """The plant's truth per frame (simulation), for :func:`sample_metrics`.

    Parameters
    ----------
    force_n : ndarray, shape (m,)
        True resultant, N.
    area_mm2 : ndarray, shape (m,)
        True contact area, mm².
    taxel_force_n, taxel_displacement_mm : ndarray, shape (m, n)
        Noise-free taxel forces (N) and compressions (mm).
    reference_area_mm2 : ndarray, shape (m,)
        The reference's contact area on the grid, mm².
    """

    def __init__(
        self,
        force_n: np.ndarray,
        area_mm2: np.ndarray,
        taxel_force_n: np.ndarray,
        taxel_displacement_mm: np.ndarray,
        reference_area_mm2: np.ndarray,
    ) -> None:
        self.force_n = np.asarray(force_n, dtype=float)
        self.area_mm2 = np.asarray(area_mm2, dtype=float)
        self.taxel_force_n = np.asarray(taxel_force_n, dtype=float)
        self.taxel_displacement_mm = np.asarray(taxel_displacement_mm, dtype=float)
        self.reference_area_mm2 = np.asarray(reference_area_mm2, dtype=float)


def _num(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def sample_metrics(
    frame_t: np.ndarray,
    force_n: np.ndarray,
    taxel_displacement_mm: np.ndarray,
    activated: np.ndarray,
    target_force_n: np.ndarray,
    reference_displacement_mm: np.ndarray,
    reference_activated: np.ndarray,
    taxel_yz_mm: np.ndarray,
    taxel_index: np.ndarray,
    times: Sequence[float],
    *,
    taxel_force_n: np.ndarray | None = None,
    reference_taxel_force_n: np.ndarray | None = None,
    taxel_area_mm2: np.ndarray | None = None,
    threshold_n: float | None = None,
    truth: TruthArrays | None = None,
    frame_period_s: float = 0.0,
    crosstalk: float = 0.0,
) -> list[dict[str, Any]]:
    """Metrics at each of ``times``.

    Parameters
    ----------
    frame_t, force_n : ndarray, shape (m,)
        Frame times (s) and measured resultant forces (N).
    taxel_displacement_mm, activated : ndarray, shape (m, n)
        Measured taxel compression and activation per frame.
    target_force_n : ndarray, shape (m,)
        Target force at each frame's time.
    reference_displacement_mm, reference_activated : ndarray, shape (m, n)
        The planner's reference at each frame, on the taxels.
    taxel_yz_mm : ndarray, shape (n, 2)
        Taxel positions on the contact plane.
    taxel_index : ndarray, shape (n,)
        Taxel numbering.
    times : sequence of float
        Sample times, s.
    taxel_force_n, reference_taxel_force_n : ndarray, shape (m, n), optional
        Measured and reference taxel forces (N), for the sub-taxel areas.
    taxel_area_mm2 : ndarray, shape (n,), optional
        Tributary areas (mm²), for the sub-taxel areas.
    threshold_n : float, optional
        The activation threshold (N), for the sub-taxel areas.
    truth : TruthArrays, optional
        The plant's truth (simulation).
    crosstalk : float
        The fingertip's crosstalk fraction, for the measured sub-taxel area
        (:func:`~catchctl.sensing.contact_area.subtaxel_area`).
    frame_period_s : float
        The sensor's frame period, s: a sample time after the last frame counts as
        reached (with the last frame) when it is less than 1.5 periods after it (the
        frame clock is rounded to the plant step and jitters), because a frame delivered
        with latency may leave none at or after the run's end.

    Returns
    -------
    list of dict
        One row per sample time; ``available`` is False past the end of the run.
    """
    rows: list[dict[str, Any]] = []
    ft = np.asarray(frame_t, dtype=float)
    yz = np.asarray(taxel_yz_mm, dtype=float)
    sub = (
        taxel_force_n is not None
        and reference_taxel_force_n is not None
        and taxel_area_mm2 is not None
        and threshold_n is not None
    )
    tri = TaxelTriangulation.of(yz) if sub or truth is not None else None
    late = 1.5 * max(float(frame_period_s), 0.0)
    for ts in times:
        if ft.size == 0 or ts > ft[-1] + 1e-9 + late:
            rows.append({"t_s": float(ts), "available": False})
            continue
        k = int(min(np.searchsorted(ft, ts - 1e-9), ft.size - 1))
        act = np.asarray(activated[k], dtype=bool)
        ref_act = np.asarray(reference_activated[k], dtype=bool)
        both = act | ref_act
        idx = np.asarray(taxel_index)[both]
        ref_pts = np.column_stack([yz[both], reference_displacement_mm[k][both]])
        act_pts = np.column_stack([yz[both], taxel_displacement_mm[k][both]])
        a_hull, a_ref_hull = hull_area(yz[act]), hull_area(yz[ref_act])
        result = cde(
            ref_pts, act_pts, ref_area=a_ref_hull, act_area=a_hull, ref_index=idx, act_index=idx
        ).to_dict()
        target, force = float(target_force_n[k]), float(force_n[k])
        row: dict[str, Any] = {
            "t_s": float(ts),
            "available": True,
            "frame_t_s": float(ft[k]),
            "target_force_n": target,
            "force_n": force,
            "fte_n": abs(target - force),
            "cde": result["index"],
            "cde_dist_mm": result["dist_mm"],
            "cde_area_mm2": result["area_mm2"],
            "cde_reason": result.get("reason"),
            "hull_area_mm2": a_hull,
            "reference_hull_area_mm2": a_ref_hull,
        }
        if sub:
            assert tri is not None and taxel_force_n is not None
            assert reference_taxel_force_n is not None and threshold_n is not None
            a_sub = float(
                subtaxel_area(tri, taxel_force_n[k], taxel_area_mm2, threshold_n, crosstalk)
            )
            a_ref_sub = float(
                subtaxel_area(tri, reference_taxel_force_n[k], taxel_area_mm2, threshold_n)
            )
            r_sub = cde(
                ref_pts, act_pts, ref_area=a_ref_sub, act_area=a_sub, ref_index=idx, act_index=idx
            ).to_dict()
            row.update(
                subtaxel_area_mm2=a_sub,
                reference_subtaxel_area_mm2=a_ref_sub,
                cde_subtaxel=r_sub["index"],
                cde_subtaxel_area_mm2=r_sub["area_mm2"],
            )
        if truth is not None:
            thr = 0.0 if threshold_n is None else threshold_n
            true_act = truth.taxel_force_n[k] > thr
            tb = true_act | ref_act
            tidx = np.asarray(taxel_index)[tb]
            a_true, a_ref = float(truth.area_mm2[k]), float(truth.reference_area_mm2[k])
            r_true = cde(
                np.column_stack([yz[tb], reference_displacement_mm[k][tb]]),
                np.column_stack([yz[tb], truth.taxel_displacement_mm[k][tb]]),
                ref_area=a_ref,
                act_area=a_true,
                ref_index=tidx,
                act_index=tidx,
            ).to_dict()
            f_true = float(truth.force_n[k])
            row.update(
                true_force_n=f_true,
                fte_true_n=abs(target - f_true),
                true_area_mm2=a_true,
                reference_area_mm2=_num(a_ref),
                cde_true=r_true["index"],
                cde_true_dist_mm=r_true["dist_mm"],
                cde_true_area_mm2=r_true["area_mm2"],
            )
        rows.append(row)
    return rows
