"""--device hardware and devices check without the hardware extra: one line, non-zero."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from typer.testing import CliRunner

from catchctl.cli import app

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "station.example.toml"
ARM_SDK = importlib.util.find_spec("Robotic_Arm") is not None


@pytest.mark.skipif(ARM_SDK, reason="the Realman SDK is installed here")
@pytest.mark.parametrize(
    "args",
    [
        ["press", "--material", "foam", "--device", "hardware", "--station", str(EXAMPLE)],
        ["devices", "check", "--station", str(EXAMPLE)],
    ],
)
def test_missing_hardware_extra_names_the_package(args, tmp_path):
    result = CliRunner().invoke(
        app, [*args[:1], *args[1:], *(["--out", str(tmp_path)] if args[0] == "press" else [])]
    )
    assert result.exit_code == 5
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1
    assert 'pip install -e ".[hardware]"' in lines[0] and "robotic-arm" in lines[0]
    # devices check does not speak of an option it does not have
    assert ("--device hardware" in lines[0]) == (args[0] == "press")
    assert not any(tmp_path.iterdir())


def test_hardware_without_a_station_file_says_so(tmp_path):
    result = CliRunner().invoke(
        app, ["press", "--material", "foam", "--device", "hardware", "--out", str(tmp_path)]
    )
    assert result.exit_code == 2
    assert "--station" in result.output


def test_unknown_device_lists_the_known_ones(tmp_path):
    result = CliRunner().invoke(
        app, ["press", "--material", "foam", "--device", "robot", "--out", str(tmp_path)]
    )
    assert result.exit_code == 2
    assert "sim" in result.output and "hardware" in result.output
