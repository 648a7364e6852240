"""One timestamped sensor frame, and the plant's truth a simulated frame carries (mm, N, s)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GroundTruth", "SensorFrame"]


@dataclass(frozen=True)
class GroundTruth:
    """What the plant really did at a frame's sampling instant (simulation only).

    Attributes
    ----------
    resultant_force : float
        The plant's resultant contact force ``Σ t · cell_area``, N.
    contact_area : float
        The plant's contact area (face nodes in contact × cell area), mm².
    taxel_force : ndarray, shape (n,)
        Noise-free taxel forces (traction integrated over each cell), N.
    taxel_displacement : ndarray, shape (n,)
        Noise-free face compression at the taxels, mm.
    face_phi, face_traction : ndarray, shape (ny, nz)
        The contact face's compression (mm) and traction (N/mm²).
    """

    resultant_force: float
    contact_area: float
    taxel_force: np.ndarray
    taxel_displacement: np.ndarray
    face_phi: np.ndarray
    face_traction: np.ndarray


@dataclass(frozen=True)
class SensorFrame:
    """One timestamped sensor frame.

    Attributes
    ----------
    t : float
        Station time of the sample, s.
    seq : int
        Frame counter since stage; gaps mean dropped frames.
    taxel_force : ndarray, shape (n,)
        Normal force per taxel, N (quantised as the sensor reports it).
    taxel_displacement : ndarray, shape (n,)
        Surface compression under each taxel, mm (positive into the sample).
    activated : ndarray of bool, shape (n,)
        Taxels whose force is above the activation threshold.
    resultant_force : float
        Resultant normal force, N.
    ee_depth : float
        Measured end-effector depth below first contact, mm.
    field_phi : ndarray or None
        Full-field compression on the station grid, mm (``CHANNEL_FIELD`` only).
    field_force : ndarray or None
        Contact traction on the face nodes, N/mm² (``CHANNEL_FIELD`` only).
    truth : GroundTruth or None
        The plant's truth at the sampling instant (simulator only; never on a rig).
    """

    t: float
    seq: int
    taxel_force: np.ndarray
    taxel_displacement: np.ndarray
    activated: np.ndarray
    resultant_force: float
    ee_depth: float
    field_phi: np.ndarray | None = None
    field_force: np.ndarray | None = None
    truth: GroundTruth | None = None
