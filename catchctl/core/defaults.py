"""The physical and procedural defaults of catchctl, each with its unit, written once.

Every default that more than one module needs lives here; the name ends in its unit
(``_S``, ``_MM_S``, ``_PER_S``). Nothing here imports anything.
"""

from __future__ import annotations

__all__ = [
    "BLOCK_S",
    "CONTROL_DT_S",
    "DEFAULT_MATERIAL",
    "DEFAULT_READING",
    "FILTER_RATE_PER_S",
    "MAX_SPEED_MM_S",
    "SAMPLE_TIMES_S",
]

CONTROL_DT_S: float = 1e-3
"""The control and plant step, s: the 1 kHz inner loop (paper §IV)."""

SAMPLE_TIMES_S: tuple[float, ...] = (5.0, 9.0, 13.0, 17.0)
"""Times at which FTE and CDE are reported, s (paper, Table II and §V-B)."""

MAX_SPEED_MM_S: float = 20.0
"""Fastest fingertip motion, mm/s: the controller's and the safety layer's default limit
and a station's when its file names none."""

DEFAULT_MATERIAL: str = "nano-foam"
"""The material press and calibrate use when none is named (the paper's sample)."""

DEFAULT_READING: str = "contact-layer"
"""The reading of the contact force the library, the simulator and the controller use
(docs/model.md §1; :data:`catchctl.core.names.READINGS`)."""

FILTER_RATE_PER_S: float = 1.0
"""The regressor filter's pole L′ of calibrate, 1/s (docs/calibration.md: the
errors-in-variables trade-off)."""

BLOCK_S: float = 1.0
"""Length of the time blocks of calibrate's least-squares covariance, s."""
