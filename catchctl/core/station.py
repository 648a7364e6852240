"""What a station is and offers (:class:`StationInfo`), and the channels its frames carry."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from catchctl.core.commands import DepthCommand
from catchctl.core.layouts import TaxelLayout

__all__ = [
    "CHANNEL_FIELD",
    "CHANNEL_RESULTANT",
    "CHANNEL_TAXELS",
    "StationInfo",
]

CHANNEL_TAXELS = "taxels"
"""Per-taxel normal force and surface displacement (what a real fingertip gives)."""
CHANNEL_RESULTANT = "resultant"
"""The resultant normal force."""
CHANNEL_FIELD = "field"
"""The full-field 'visual' channel: compression and force density on the whole grid."""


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
