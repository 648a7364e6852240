"""The device protocol: what every station (simulator, log replay, real rig) offers.

A *station* is the fingertip sensor and the arm that moves it, seen as one device. The
run loop talks to it only through :class:`Station`; nothing above this layer knows
whether frames come from the built-in plant, a recorded log or hardware.

Time is the station's own: :meth:`Station.now` is seconds since :meth:`Station.stage`,
and :meth:`Station.wait_until` returns when that time is reached (a real rig sleeps, the
simulator integrates its plant). Units: mm, N, s.

The types a station hands out and takes in (frames, commands, its :class:`StationInfo`)
live in :mod:`catchctl.core`, because layers below the devices share them.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from catchctl.core.commands import DepthCommand, ForceCommand
from catchctl.core.frames import SensorFrame
from catchctl.core.station import StationInfo

__all__ = ["Station"]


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
