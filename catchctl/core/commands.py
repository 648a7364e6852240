"""The end-effector commands a station accepts: a depth (position in) or a force (force in)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DepthCommand", "ForceCommand"]


@dataclass(frozen=True)
class DepthCommand:
    """Move the fingertip to ``depth_mm`` below first contact (position in)."""

    depth_mm: float


@dataclass(frozen=True)
class ForceCommand:
    """Apply a normal force of ``force_n`` newtons (force in; calibration excitation)."""

    force_n: float
