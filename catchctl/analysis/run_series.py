"""A press's time series at its logged control samples, as columns of one table.

Press logs the controller every 10th 1 kHz step (100 Hz) and the sensor's frames at the
station's frame rate. The table has one row per logged control sample: what the
controller had (target, the force it used, reference and commanded depth, admittance
output, boundary value) beside what the latest sensor frame at or before that instant
said (the end-effector depth and, in simulation, the plant's true resultant).

:meth:`catchctl.runtime.press.PressResult.to_pandas` builds it from the arrays press
keeps in memory and :func:`catchctl.analysis.logs.read_control_series` from the run's
log; both go through :func:`at_control_samples`. Pure: no I/O, no clock. Units mm, N, s.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["CONTROL_COLUMNS", "FRAME_COLUMNS", "SERIES_COLUMNS", "at_control_samples"]

CONTROL_COLUMNS: tuple[str, ...] = (
    "t_s",
    "target_force_n",
    "measured_force_n",
    "reference_depth_mm",
    "command_depth_mm",
    "admittance_mm",
    "boundary_mm",
)
"""The controller's values at a control sample (``measured_force_n``: the resultant it
used, held or predicted between frames)."""

FRAME_COLUMNS: tuple[str, ...] = ("ee_depth_mm", "true_force_n")
"""The latest sensor frame's values (``true_force_n``: the plant's resultant at that
frame's sampling instant; NaN off the simulator)."""

SERIES_COLUMNS: tuple[str, ...] = (*CONTROL_COLUMNS, *FRAME_COLUMNS)

# the frame and the control clocks are rounded to the plant's 1 ms step; a log stores
# times in ns: a frame stamped at a control sample's instant counts as before it
_TOL_S = 1e-9


def at_control_samples(
    control: Mapping[str, np.ndarray],
    frame_t: np.ndarray,
    frames: Mapping[str, np.ndarray | None],
) -> dict[str, np.ndarray]:
    """The series' columns, in :data:`SERIES_COLUMNS` order.

    Parameters
    ----------
    control : mapping
        :data:`CONTROL_COLUMNS` → arrays of shape (c,), one value per control sample
        (``t_s`` ascending).
    frame_t : ndarray, shape (m,)
        Sensor frame times, s, ascending.
    frames : mapping
        :data:`FRAME_COLUMNS` → arrays of shape (m,), one value per frame; None for a
        column the run does not have (the truth off the simulator).

    Returns
    -------
    dict of str to ndarray
        Every column as float, shape (c,); a frame column is NaN at a control sample
        before the first frame.
    """
    t = np.asarray(control["t_s"], dtype=float)
    ft = np.asarray(frame_t, dtype=float)
    k = np.searchsorted(ft, t + _TOL_S, side="right") - 1
    seen = k >= 0
    out = {name: np.asarray(control[name], dtype=float) for name in CONTROL_COLUMNS}
    for name in FRAME_COLUMNS:
        column = np.full(t.shape, np.nan)
        values = frames.get(name)
        if values is not None:
            column[seen] = np.asarray(values, dtype=float)[k[seen]]
        out[name] = column
    return out
