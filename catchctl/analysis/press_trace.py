"""What a press report draws: :class:`PressTrace` (arrays only; imports no matplotlib).

Kept apart from :mod:`catchctl.analysis.press_report` so that a press can build its
trace, and hand it to :mod:`catchctl.analysis.report_worker`, without importing the
plotting library in its own process.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PressTrace"]


@dataclass
class PressTrace:
    """What a press report draws, as arrays (frames at the sensor rate, control decimated).

    Attributes
    ----------
    frame_t, force_n, ee_depth_mm, max_deformation_mm : ndarray
        Per sensor frame.
    hull_area_mm2, subtaxel_area_mm2 : ndarray
        Per sensor frame: the measured contact area by the paper's definition (convex
        hull of the activated taxels) and the sub-taxel estimate, mm² (the latter fitted
        at 10 Hz and linear in between, ``catchctl.runtime.press.REPORT_AREA_HZ``).
    reference_area_mm2, reference_subtaxel_area_mm2 : ndarray
        Per sensor frame: the reference's contact area on the grid and its sub-taxel
        estimate on the taxels (10 Hz, as above), mm².
    true_force_n, true_area_mm2 : ndarray or None
        The plant's resultant (N) and contact area (mm²) per frame (simulation only).
    taxel_force_n : ndarray, shape (frames, taxels)
        Taxel forces per frame.
    taxel_yz_mm : ndarray, shape (taxels, 2)
        Taxel positions in the contact plane.
    control_t, target_force_n, reference_depth_mm, command_depth_mm : ndarray
        Per recorded control step.
    """

    frame_t: np.ndarray
    force_n: np.ndarray
    ee_depth_mm: np.ndarray
    hull_area_mm2: np.ndarray
    subtaxel_area_mm2: np.ndarray
    true_force_n: np.ndarray | None
    true_area_mm2: np.ndarray | None
    max_deformation_mm: np.ndarray
    taxel_force_n: np.ndarray
    taxel_yz_mm: np.ndarray
    control_t: np.ndarray
    target_force_n: np.ndarray
    reference_depth_mm: np.ndarray
    reference_area_mm2: np.ndarray
    reference_subtaxel_area_mm2: np.ndarray
    command_depth_mm: np.ndarray
