"""The ``catchctl.station`` record of a run log: its one encoder and its decoders.

The recorder writes a station's :class:`~catchctl.core.station.StationInfo` as plain
data (:func:`encode_station`); whoever reads a log back (the replay device, calibrate's
historical replay) rebuilds the taxel layout and the grid with :func:`decode_layout` and
:func:`decode_grid`, so the record's keys are spelled in this module only. Units: mm, Hz.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from catchctl.core.layouts import TaxelLayout
from catchctl.core.station import StationInfo
from catchctl.errors import LogFormatError
from catchctl.model.grid import Grid, column_grid, disk_grid, rectangle_grid

__all__ = ["decode_grid", "decode_layout", "encode_station"]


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
