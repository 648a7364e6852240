"""The device protocol: what every station (simulator, log replay, real rig) offers.

A *station* is the fingertip sensor and the arm that moves it, seen as one device. The
run loop talks to it only through :class:`Station`; nothing above this layer knows
whether frames come from the built-in plant, a recorded log or hardware.

Time is the station's own: :meth:`Station.now` is seconds since :meth:`Station.stage`,
and :meth:`Station.wait_until` returns when that time is reached (a real rig sleeps, the
simulator integrates its plant). Units: mm, N, s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "CHANNEL_FIELD",
    "CHANNEL_RESULTANT",
    "CHANNEL_TAXELS",
    "DepthCommand",
    "ForceCommand",
    "GroundTruth",
    "SensorFrame",
    "Station",
    "StationInfo",
    "TaxelLayout",
]

CHANNEL_TAXELS = "taxels"
"""Per-taxel normal force and surface displacement (what a real fingertip gives)."""
CHANNEL_RESULTANT = "resultant"
"""The resultant normal force."""
CHANNEL_FIELD = "field"
"""The full-field 'visual' channel: compression and force density on the whole grid."""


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


@dataclass(frozen=True)
class DepthCommand:
    """Move the fingertip to ``depth_mm`` below first contact (position in)."""

    depth_mm: float


@dataclass(frozen=True)
class ForceCommand:
    """Apply a normal force of ``force_n`` newtons (force in; calibration excitation)."""

    force_n: float


@dataclass(frozen=True)
class StationInfo:
    """What a station is and what it offers.

    Attributes
    ----------
    name : str
        Human-readable station name.
    channels : tuple of str
        Channels its frames carry (``CHANNEL_*``).
    frame_rate_hz : float
        Nominal sensor frame rate.
    taxels : TaxelLayout
        The fingertip's taxel layout.
    commands : tuple of type
        Command types it accepts.
    grid : Any
        The grid the field channel lives on (``catchctl.model.grid.Grid``), or None.
    metadata : dict
        Anything the station wants recorded (serials, firmware, ground truth of a
        simulated sample); logged verbatim, never interpreted above the device layer.
    """

    name: str
    channels: tuple[str, ...]
    frame_rate_hz: float
    taxels: TaxelLayout
    commands: tuple[type, ...] = (DepthCommand,)
    grid: Any = None
    metadata: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Station(Protocol):
    """A fingertip sensor plus the arm that moves it.

    Lifecycle: ``stage()`` (connect, zero, home), then any number of ``command`` /
    ``wait_until`` / ``read_frame`` calls, then ``stop()`` (retract, safe state) and
    ``unstage()`` (disconnect). ``stop`` must be safe to call at any time and twice.
    """

    @property
    def info(self) -> StationInfo:
        """What the station is and offers."""
        ...

    def stage(self) -> None:
        """Connect, zero the sensor and home the arm; station time starts at 0."""
        ...

    def unstage(self) -> None:
        """Disconnect. Calls :meth:`stop` first if the station is still moving."""
        ...

    def now(self) -> float:
        """Station time since stage, s."""
        ...

    def wait_until(self, t: float) -> None:
        """Return once station time has reached ``t`` (s)."""
        ...

    def read_frame(self) -> SensorFrame | None:
        """The newest frame not yet read, or None if none arrived since the last call."""
        ...

    def command(self, cmd: DepthCommand | ForceCommand) -> None:
        """Set the end-effector command, held until the next one."""
        ...

    def stop(self) -> None:
        """Retract and bring the station to a safe state."""
        ...
