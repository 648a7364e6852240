"""Test doubles of the rig: Paxini boards on a pty, a Realman SDK double, a station file."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from catchctl.core.layouts import TaxelLayout
from catchctl.devices.station_config import StationConfig, parse_station_config

__all__ = ["BASE_STATION", "make_layout", "make_station_config"]

BASE_STATION: dict[str, Any] = {
    "name": "test-rig",
    "tactile": {
        "port": "/dev/null",
        "board": "high-speed",
        "frame_rate_hz": 100.0,
        "timeout_s": 0.2,
        "zero_frames": 10,
    },
    "arm": {
        "ip": "192.168.1.18",
        "port": 8080,
        "approach_pose": [300.0, 0.0, 250.0, 3.1416, 0.0, 0.0],
        "press_axis": [0.0, 0.0, -1.0],
        "contact_distance_mm": 5.0,
        "canfd_period_s": 0.01,
        "ee_depth_source": "command",
    },
    "limits": {
        "max_force_n": 20.0,
        "max_depth_mm": 10.0,
        "max_speed_mm_s": 20.0,
        "watchdog_s": 0.1,
        "workspace": {"min_mm": [200.0, -100.0, 200.0], "max_mm": [400.0, 100.0, 300.0]},
    },
}


def make_station_config(**tables: dict[str, Any]) -> StationConfig:
    """``BASE_STATION`` with some keys of some tables replaced (value None deletes a key)."""
    data = copy.deepcopy(BASE_STATION)
    for table, values in tables.items():
        for key, value in values.items():
            if value is None:
                data[table].pop(key, None)
            else:
                data[table][key] = value
    return parse_station_config(data, source="test-station.toml")


def make_layout(n: int, seed: int = 0) -> TaxelLayout:
    """A layout of ``n`` taxels whose vendor numbers (1..n) are shuffled (seeded)."""
    rng = np.random.default_rng(seed)
    return TaxelLayout(
        name="test-array",
        positions_mm=rng.uniform(-5, 5, size=(n, 2)),
        heights_mm=rng.uniform(0, 1, size=n),
        areas_mm2=np.full(n, 4.0),
        indices=rng.permutation(n) + 1,
    )
