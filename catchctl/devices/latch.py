"""The newest-frame-not-yet-read latch that stations hand frames out through."""

from __future__ import annotations

from catchctl.core.frames import SensorFrame

__all__ = ["FrameLatch"]


class FrameLatch:
    """Holds the newest frame; :meth:`take` returns it once, then None until a newer one."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        """Forget every frame (at stage)."""
        self.newest: SensorFrame | None = None
        self._taken_seq: int | None = None

    def put(self, frame: SensorFrame) -> None:
        """A newer frame arrived (older unread ones are dropped, as on a real sensor)."""
        self.newest = frame

    def take(self) -> SensorFrame | None:
        """The newest frame if it was not taken yet, else None."""
        f = self.newest
        if f is None or f.seq == self._taken_seq:
            return None
        self._taken_seq = f.seq
        return f
