"""The taxel layout of a fingertip array: where each taxel sits, how high and how large."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TaxelLayout"]


@dataclass(frozen=True)
class TaxelLayout:
    """Taxel positions of a fingertip array, in the contact frame.

    Attributes
    ----------
    name : str
        Sensor model, e.g. ``"PX6AX-GEN3-DP-M2826"``.
    positions_mm : ndarray, shape (n, 2)
        (y, z) of each taxel projected on the contact plane, relative to the fingertip
        centre, mm.
    heights_mm : ndarray, shape (n,)
        Height of each taxel above the fingertip's lowest point along the pressing
        direction, mm (0 at the tip; the pad's curvature).
    areas_mm2 : ndarray, shape (n,)
        Tributary area of each taxel on the contact plane, mm².
    indices : ndarray, shape (n,)
        The vendor's taxel numbering.
    """

    name: str
    positions_mm: np.ndarray
    heights_mm: np.ndarray
    areas_mm2: np.ndarray
    indices: np.ndarray

    @property
    def count(self) -> int:
        """Number of taxels."""
        return int(self.positions_mm.shape[0])
