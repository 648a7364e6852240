"""The ``catchctl.station`` record of a run log: its one encoder and its decoders.

The recorder writes a station's :class:`~catchctl.core.station.StationInfo` as plain
data (:func:`encode_station`); whoever reads a log back rebuilds what it needs here, so
the record's keys are spelled in this module only: the replay device and calibrate's
historical replay rebuild the taxel layout and the grid (:func:`decode_layout`,
:func:`decode_grid`), which must be complete; analysis reads what a record holds and
falls back where it holds less (:class:`RecordedStation`). Units: mm, Hz.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from catchctl.core.layouts import TaxelLayout
from catchctl.core.station import StationInfo
from catchctl.errors import LogFormatError
from catchctl.model.grid import Grid, column_grid, disk_grid, rectangle_grid

__all__ = ["RecordedStation", "decode_grid", "decode_layout", "encode_station"]


def encode_station(info: StationInfo) -> dict[str, Any]:
    """The station record of ``info``: name, channels, frame rate, commands, taxels, grid.

    Arrays stay NumPy arrays here; :func:`catchctl.recording.writer.encode_metadata`
    turns them into JSON lists.
    """
    layout = info.taxels
    grid = info.grid
    return {
        "name": info.name,
        "channels": list(info.channels),
        "frame_rate_hz": info.frame_rate_hz,
        "commands": [c.__name__ for c in info.commands],
        "taxels": {
            "name": layout.name,
            "count": layout.count,
            "positions_mm": layout.positions_mm,
            "heights_mm": layout.heights_mm,
            "areas_mm2": layout.areas_mm2,
            "indices": layout.indices,
        },
        "grid": grid.describe() if hasattr(grid, "describe") else grid,
        "metadata": info.metadata,
    }


def decode_layout(record: Mapping[str, Any], where: str) -> TaxelLayout:
    """The taxel layout of a station record (:func:`encode_station`'s ``taxels``).

    Raises
    ------
    LogFormatError
        The record has no complete taxel layout; the message starts with ``where``.
    """
    try:
        t = record["taxels"]
        return TaxelLayout(
            str(t["name"]),
            np.asarray(t["positions_mm"], dtype=float),
            np.asarray(t["heights_mm"], dtype=float),
            np.asarray(t["areas_mm2"], dtype=float),
            np.asarray(t["indices"], dtype=int),
        )
    except (KeyError, TypeError, ValueError):
        raise LogFormatError(f"{where}: the log does not describe its taxel layout") from None


def decode_grid(record: Mapping[str, Any], where: str) -> Grid:
    """The grid of a station record's ``grid`` entry (:meth:`Grid.describe`'s keys).

    Raises
    ------
    LogFormatError
        The entry is missing or does not describe a grid; the message starts with ``where``.
    """
    try:
        g = record["grid"] or {}
        kind = g["cross_section"]
        depth, nx = float(g["depth_mm"]), int(g["nx"])
        if kind == "rectangle":
            w, h = (float(v) for v in g["size_mm"])
            return rectangle_grid(depth, w, h, nx, int(g["ny"]), int(g["nz"]))
        if kind == "disk":
            return disk_grid(depth, float(g["size_mm"][0]), nx, int(g["ny"]))
        if kind == "column":
            return column_grid(depth, nx)
    except (KeyError, TypeError, ValueError, IndexError):
        pass
    raise LogFormatError(f"{where}: the log does not describe its grid")


@dataclass(frozen=True)
class RecordedStation:
    """A station record read leniently: each part as recorded, or empty if absent.

    For readers that work with less (a log without a station record, or one written
    before a key existed) and choose their own fallback. ``record`` is the record as
    :attr:`catchctl.recording.reader.RunLog.station` returns it, or None.
    """

    record: Mapping[str, Any] | None

    @property
    def _taxels(self) -> Mapping[str, Any]:
        return (self.record or {}).get("taxels") or {}

    @property
    def frame_rate_hz(self) -> float | None:
        """The nominal frame rate, Hz, if recorded as a finite number."""
        try:
            rate = float((self.record or {}).get("frame_rate_hz"))  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return None
        return rate if math.isfinite(rate) else None

    @property
    def channels(self) -> tuple[str, ...]:
        """The channels its frames carried (empty if not recorded)."""
        return tuple((self.record or {}).get("channels", ()))

    @property
    def metadata(self) -> Mapping[str, Any]:
        """The station's own metadata (empty if not recorded)."""
        return (self.record or {}).get("metadata") or {}

    @property
    def taxel_count(self) -> int:
        """The recorded number of taxels (0 if not recorded)."""
        return int(self._taxels.get("count") or 0)

    @property
    def taxel_positions_mm(self) -> np.ndarray:
        """Taxel (y, z), mm, shape (n, 2); empty if not recorded."""
        return np.asarray(self._taxels.get("positions_mm", []), dtype=float)

    @property
    def taxel_areas_mm2(self) -> np.ndarray:
        """Taxel areas, mm², shape (n,); empty if not recorded."""
        return np.asarray(self._taxels.get("areas_mm2", []), dtype=float)

    def taxel_indices(self, n: int) -> np.ndarray:
        """The vendor's taxel numbering; ``0 … n-1`` if not recorded."""
        return np.asarray(self._taxels.get("indices", np.arange(n)))
