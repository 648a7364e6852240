"""Which station a command runs on: ``--device sim`` (default), ``replay`` or ``hardware``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from catchctl.core.defaults import MAX_SPEED_MM_S
from catchctl.core.names import DEVICES
from catchctl.devices.protocol import Station
from catchctl.devices.safety import GuardedStation, SafetyLimits
from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
from catchctl.errors import InputError
from catchctl.model.material import Material
from catchctl.model.templates import Template
from catchctl.sensing.presets import FingertipParams

__all__ = ["DEVICES", "activation_threshold", "guarded", "make_station", "station_limits"]


def make_station(
    device: str,
    material: Material,
    template: Template,
    *,
    seed: int = 0,
    noise_n: float = 0.005,
    fingertip: FingertipParams | None = None,
    station_file: Path | None = None,
    replay: Path | None = None,
) -> Station:
    """Build the station named by ``--device``.

    Raises
    ------
    InputError
        An unknown device, or a device's missing file argument.
    DeviceError
        The hardware extra is missing (the message names the package to install).
    """
    if device == "sim":
        return SimulatedStation(
            material,
            SimulatorConfig(template=template, seed=seed, noise_n=noise_n, fingertip=fingertip),
        )
    if device == "replay":
        if replay is None:
            raise InputError("--device replay needs --replay RUN.mcap")
        from catchctl.devices.replay import ReplayStation

        return ReplayStation(replay)
    if device == "hardware":
        if station_file is None:
            raise InputError("--device hardware needs --station station.toml")
        from catchctl.devices.hardware import HardwareStation, require_hardware_sdks
        from catchctl.devices.station_config import load_station_config

        config = load_station_config(station_file)
        require_hardware_sdks(config=config)  # the virtual rig's arm needs no robotic-arm
        return HardwareStation(config)
    raise InputError(f"unknown device {device!r}: use one of {', '.join(DEVICES)}")


def activation_threshold(station: Station) -> float:
    """The activation threshold a station's fingertip uses, N."""
    tip = getattr(station, "fingertip_params", None)
    if isinstance(tip, FingertipParams):
        return tip.threshold_n
    tactile = getattr(getattr(station, "config", None), "tactile", None)
    value = getattr(tactile, "activation_threshold_n", None)
    if isinstance(value, int | float):
        return float(value)
    meta = station.info.metadata
    for key in ("sensor_threshold_n", "activation_threshold_n"):
        if isinstance(meta.get(key), int | float):
            return float(meta[key])
    return 0.02  # the former default of the simulated fingertip


def crosstalk_fraction(station: Station) -> float:
    """The crosstalk fraction of a station's fingertip model, 1 (0 when it has none:
    the hardware's is not known, its readings are fitted as they come)."""
    tip = getattr(station, "fingertip_params", None)
    if isinstance(tip, FingertipParams):
        return float(tip.crosstalk)
    return 0.0


def station_limits(station: Station) -> SafetyLimits | None:
    """The rig's own limits from its station file (hardware), or None (sim, replay)."""
    limits = getattr(getattr(station, "config", None), "limits", None)
    return limits if isinstance(limits, SafetyLimits) else None


def guarded(
    station: Station,
    material: Material,
    station_limits: SafetyLimits | None = None,
    watchdog_s: float = 0.1,
) -> GuardedStation:
    """Wrap ``station`` in the safety limits: the stricter of the material's and the rig's.

    The material sets the maximum force and depth; a station file (hardware) may set
    stricter ones, a workspace box and its own watchdog; the speed is never above 20 mm/s.
    """
    if station_limits is None:
        limits = SafetyLimits(
            max_force_n=material.limits.max_force_n,
            max_depth_mm=material.limits.max_depth_mm,
            max_speed_mm_s=MAX_SPEED_MM_S,
            watchdog_s=watchdog_s,
        )
    else:
        limits = dataclasses.replace(
            station_limits,
            max_force_n=min(material.limits.max_force_n, station_limits.max_force_n),
            max_depth_mm=min(material.limits.max_depth_mm, station_limits.max_depth_mm),
            max_speed_mm_s=min(MAX_SPEED_MM_S, station_limits.max_speed_mm_s),
        )
    return GuardedStation(station, limits)
