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
from dataclasses import dataclass
from typing import Any

import numpy as np

from catchctl.analysis.metrics import cde, hull_area
from catchctl.sensing.contact_area import TaxelTriangulation, subtaxel_area

__all__ = ["RunArrays", "TruthArrays", "sample_frame", "sample_metrics"]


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


@dataclass(frozen=True)
class RunArrays:
    """One run's frames and the planner's reference at each, for :func:`sample_metrics`.

    Press builds it from the arrays it keeps in memory, analyze from the log.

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
    taxel_force_n, reference_taxel_force_n : ndarray, shape (m, n), optional
        Measured and reference taxel forces (N), for the sub-taxel areas.
    taxel_area_mm2 : ndarray, shape (n,), optional
        Tributary areas (mm²), for the sub-taxel areas.
    threshold_n : float, optional
        The activation threshold (N), for the sub-taxel areas.
    frame_period_s : float
        The sensor's frame period, s: a sample time after the last frame counts as
        reached (with the last frame) when it is less than 1.5 periods after it (the
        frame clock is rounded to the plant step and jitters), because a frame delivered
        with latency may leave none at or after the run's end.
    crosstalk : float
        The fingertip's crosstalk fraction, for the measured sub-taxel area
        (:func:`~catchctl.sensing.contact_area.subtaxel_area`).
    """

    frame_t: np.ndarray
    force_n: np.ndarray
    taxel_displacement_mm: np.ndarray
    activated: np.ndarray
    target_force_n: np.ndarray
    reference_displacement_mm: np.ndarray
    reference_activated: np.ndarray
    taxel_yz_mm: np.ndarray
    taxel_index: np.ndarray
    taxel_force_n: np.ndarray | None = None
    reference_taxel_force_n: np.ndarray | None = None
    taxel_area_mm2: np.ndarray | None = None
    threshold_n: float | None = None
    frame_period_s: float = 0.0
    crosstalk: float = 0.0

    @property
    def has_subtaxel(self) -> bool:
        """Everything the sub-taxel areas need is given."""
        return (
            self.taxel_force_n is not None
            and self.reference_taxel_force_n is not None
            and self.taxel_area_mm2 is not None
            and self.threshold_n is not None
        )


def sample_frame(frame_t: np.ndarray, t_s: float, frame_period_s: float = 0.0) -> int | None:
    """The index of the first frame at or after ``t_s`` (10⁻⁹ s tolerance), the last
    frame when ``t_s`` is less than 1.5 frame periods after it, else None (past the end)."""
    late = 1.5 * max(float(frame_period_s), 0.0)
    if frame_t.size == 0 or t_s > frame_t[-1] + 1e-9 + late:
        return None
    return int(min(np.searchsorted(frame_t, t_s - 1e-9), frame_t.size - 1))


def sample_metrics(
    run: RunArrays, times: Sequence[float], truth: TruthArrays | None = None
) -> list[dict[str, Any]]:
    """Metrics at each of ``times``: FTE and CDE (paper §V-C) measured, with the
    sub-taxel area when ``run`` has what it needs, and against the plant's ``truth``.

    Parameters
    ----------
    run : RunArrays
        The run's frames and reference.
    times : sequence of float
        Sample times, s.
    truth : TruthArrays, optional
        The plant's truth (simulation).

    Returns
    -------
    list of dict
        One row per sample time; ``available`` is False past the end of the run.
    """
    ft = np.asarray(run.frame_t, dtype=float)
    yz = np.asarray(run.taxel_yz_mm, dtype=float)
    tri = TaxelTriangulation.of(yz) if run.has_subtaxel or truth is not None else None
    rows: list[dict[str, Any]] = []
    for ts in times:
        k = sample_frame(ft, ts, run.frame_period_s)
        if k is None:
            rows.append({"t_s": float(ts), "available": False})
            continue
        row, pts = _measured_row(run, yz, ft, k, float(ts))
        if run.has_subtaxel:
            assert tri is not None
            row.update(_subtaxel_part(run, tri, k, pts))
        if truth is not None:
            row.update(_truth_part(run, truth, yz, k, row["target_force_n"]))
        rows.append(row)
    return rows


def _measured_row(
    run: RunArrays, yz: np.ndarray, ft: np.ndarray, k: int, ts: float
) -> tuple[dict[str, Any], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The row measured by the fingertip at frame ``k``, and the CDE's point sets
    (reference, activated, taxel ids) over the taxels either activates."""
    act = np.asarray(run.activated[k], dtype=bool)
    ref_act = np.asarray(run.reference_activated[k], dtype=bool)
    both = act | ref_act
    idx = np.asarray(run.taxel_index)[both]
    ref_pts = np.column_stack([yz[both], run.reference_displacement_mm[k][both]])
    act_pts = np.column_stack([yz[both], run.taxel_displacement_mm[k][both]])
    a_hull, a_ref_hull = hull_area(yz[act]), hull_area(yz[ref_act])
    result = cde(
        ref_pts, act_pts, ref_area=a_ref_hull, act_area=a_hull, ref_index=idx, act_index=idx
    ).to_dict()
    target, force = float(run.target_force_n[k]), float(run.force_n[k])
    row: dict[str, Any] = {
        "t_s": ts,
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
    return row, (ref_pts, act_pts, idx)


def _subtaxel_part(
    run: RunArrays,
    tri: TaxelTriangulation,
    k: int,
    pts: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> dict[str, Any]:
    """The CDE with the sub-taxel areas of the measured and the reference taxel forces."""
    assert run.taxel_force_n is not None and run.reference_taxel_force_n is not None
    assert run.threshold_n is not None
    areas, thr = run.taxel_area_mm2, run.threshold_n
    a_sub = float(subtaxel_area(tri, run.taxel_force_n[k], areas, thr, run.crosstalk))
    a_ref_sub = float(subtaxel_area(tri, run.reference_taxel_force_n[k], areas, thr))
    ref_pts, act_pts, idx = pts
    r_sub = cde(
        ref_pts, act_pts, ref_area=a_ref_sub, act_area=a_sub, ref_index=idx, act_index=idx
    ).to_dict()
    return {
        "subtaxel_area_mm2": a_sub,
        "reference_subtaxel_area_mm2": a_ref_sub,
        "cde_subtaxel": r_sub["index"],
        "cde_subtaxel_area_mm2": r_sub["area_mm2"],
    }


def _truth_part(
    run: RunArrays, truth: TruthArrays, yz: np.ndarray, k: int, target: float
) -> dict[str, Any]:
    """FTE and CDE against the plant's truth at frame ``k``."""
    thr = 0.0 if run.threshold_n is None else run.threshold_n
    ref_act = np.asarray(run.reference_activated[k], dtype=bool)
    tb = (truth.taxel_force_n[k] > thr) | ref_act
    tidx = np.asarray(run.taxel_index)[tb]
    a_true, a_ref = float(truth.area_mm2[k]), float(truth.reference_area_mm2[k])
    r_true = cde(
        np.column_stack([yz[tb], run.reference_displacement_mm[k][tb]]),
        np.column_stack([yz[tb], truth.taxel_displacement_mm[k][tb]]),
        ref_area=a_ref,
        act_area=a_true,
        ref_index=tidx,
        act_index=tidx,
    ).to_dict()
    f_true = float(truth.force_n[k])
    return {
        "true_force_n": f_true,
        "fte_true_n": abs(target - f_true),
        "true_area_mm2": a_true,
        "reference_area_mm2": _num(a_ref),
        "cde_true": r_true["index"],
        "cde_true_dist_mm": r_true["dist_mm"],
        "cde_true_area_mm2": r_true["area_mm2"],
    }
