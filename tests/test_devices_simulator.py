"""The simulator as a station: protocol, frame timing, commands."""

from __future__ import annotations

import numpy as np
import pytest

from catchctl.core.commands import DepthCommand, ForceCommand
from catchctl.devices.protocol import Station
from catchctl.devices.simulator import SimulatedStation, SimulatorConfig, force_patch
from catchctl.errors import DeviceError


@pytest.fixture
def station(catalogue):
    return SimulatedStation(catalogue.get("silicone-40a"), SimulatorConfig(field_channel=True))


def test_satisfies_the_station_protocol(station):
    assert isinstance(station, Station)
    assert "field" in station.info.channels
    assert station.info.taxels.count == 127


def test_frames_arrive_at_sixty_hertz(station):
    station.stage()
    seqs, times = [], []
    for k in range(1, 1001):
        station.command(DepthCommand(0.3 * k / 1000))
        station.wait_until(k * 1e-3)
        frame = station.read_frame()
        if frame is not None:
            seqs.append(frame.seq)
            times.append(frame.t)
        assert station.read_frame() is None
    assert seqs == list(range(61))  # frame 0 is taken at stage
    assert np.allclose(np.diff(times), 1 / 60, atol=1e-3)
    station.unstage()


def test_force_command_presses_with_that_resultant(station):
    station.stage()
    station.command(ForceCommand(5.0))
    station.wait_until(0.5)
    assert station.plant.resultant_force() == pytest.approx(5.0, rel=1e-12)
    frame = station.read_frame()
    assert frame is not None and frame.field_phi is not None
    assert frame.field_phi.shape == station.grid.shape
    station.stop()
    station.unstage()


def test_force_patch_integrates_to_one(station):
    y, z = station.grid.face_coordinates()
    p = force_patch(y, z, 6.0, station.grid.cell_area)
    assert p.sum() * station.grid.cell_area == pytest.approx(1.0)


def test_commands_before_stage_are_refused(station):
    with pytest.raises(DeviceError):
        station.command(DepthCommand(0.1))
