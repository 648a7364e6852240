"""press: the closed loop on every Table II material, robustness, safety, logs, replay."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from catchctl.cli import app
from catchctl.model.material import Theta
from catchctl.recording import schemas
from catchctl.recording.reader import open_run
from catchctl.runtime.press import PressConfig, run_press

TABLE2 = [
    "silicone-40a",
    "silicone-60a",
    "nano-foam",
    "ceramic-plate",
    "glass-tube",
    "thin-porcelain",
]
STEADY = (9.0, 13.0, 17.0)
FAST = ("silicone-40a", "nano-foam")
"""The default tier presses one silicone and the foam (the logs the reader tests open);
the other four Table II materials are pressed in the slow tier (each 17 s press costs
seconds of wall time)."""


def _table2() -> list:
    """TABLE2 as parameters, the materials not in :data:`FAST` marked slow."""
    return [pytest.param(n, marks=[] if n in FAST else [pytest.mark.slow]) for n in TABLE2]


class _Runs(dict):
    """The paper's press (seed 1) per material, run when first asked for."""

    def __init__(self, out: Path) -> None:
        super().__init__()
        self.out = out

    def __missing__(self, name: str):
        self[name] = run_press(PressConfig(material=name, out=self.out, run_id=name, seed=1))
        return self[name]


@pytest.fixture(scope="module")
def table2_runs(tmp_path_factory):
    return _Runs(tmp_path_factory.mktemp("table2"))


@pytest.mark.parametrize("name", _table2())
def test_closed_loop_tracks_force_within_five_percent(name, table2_runs):
    """FTE below 5 % of the target at 9, 13 and 17 s, as the fingertip measures it and
    against the plant's true resultant (the ground truth no sensor noise hides), under
    the library's default reading (the contact layer: the sample relaxes and creeps)."""
    result = table2_runs[name]
    assert result.completed and result.stop_reason is None
    assert result.metrics_against == "measured and ground truth"
    target = result.target_force_n
    for row in result.samples:
        assert row["available"]
        if row["t_s"] in STEADY:
            assert row["fte_n"] < 0.05 * target, row
            assert row["fte_true_n"] < 0.05 * target, row
            assert row["cde_dist_mm"] < 1.0, row


@pytest.mark.parametrize("name", _table2())
def test_every_run_folder_has_log_report_and_summary(name, table2_runs):
    run_dir = table2_runs[name].run_dir
    for file in ("run.mcap", "report.png", "summary.json"):
        assert (run_dir / file).stat().st_size > 0
    assert (run_dir / "report.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_log_opens_with_the_mcap_reader(table2_runs):
    from mcap.reader import make_reader

    path = table2_runs["nano-foam"].run_dir / "run.mcap"
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count > 1000
        encodings = {ch.message_encoding for ch in summary.channels.values()}
        assert encodings == {"cdr"}
        assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        types = {summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        assert "geometry_msgs/msg/WrenchStamped" in types
        assert "sensor_msgs/msg/PointCloud2" in types
        names = [m.name for m in reader.iter_metadata()]
        assert "catchctl.run" in names
        attachments = [a.name for a in reader.iter_attachments()]
        assert attachments == ["report.png"]


def test_log_opens_with_rosbags_and_the_force_matches_the_summary(table2_runs):
    from rosbags.highlevel import AnyReader

    result = table2_runs["silicone-40a"]
    path = result.run_dir / "run.mcap"
    forces, times = [], []
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == schemas.TOPIC_WRENCH]
        for conn, stamp, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            forces.append(msg.wrench.force.x)
            times.append(stamp)
    t = (np.array(times) - times[0]) / 1e9
    row = next(r for r in result.samples if r["t_s"] == 9.0)
    k = np.searchsorted(t, row["frame_t_s"] - 1e-6)
    assert forces[k] == pytest.approx(row["force_n"], abs=1e-12)


# 0.8 in the default tier, 1.2 in the slow one (a 17 s press each)
@pytest.mark.parametrize("scale", [0.8, pytest.param(1.2, marks=pytest.mark.slow)])
def test_twenty_percent_wrong_theta_stays_stable_with_a_bounded_error(scale, tmp_path, catalogue):
    """θ̂ off by ±20 % (every parameter): the loop stays stable; the error is reported."""
    foam = catalogue.get("nano-foam")
    wrong = Theta.from_array(foam.theta.to_array() * scale)
    result = run_press(
        PressConfig(
            material="foam",
            theta_override=wrong,
            out=tmp_path,
            run_id="wrong",
            extra_metadata={"trial": 3, "condition": f"theta x{scale}"},
        )
    )
    assert result.completed
    assert result.to_dict()["trial"] == 3
    assert open_run(tmp_path / "wrong" / "run.mcap").run["condition"] == f"theta x{scale}"
    errors = [r["fte_n"] for r in result.samples if r["t_s"] in STEADY]
    print(f"theta x{scale}: steady FTE {errors} N of {result.target_force_n} N")
    assert max(errors) < 0.10 * result.target_force_n


@pytest.mark.parametrize("gains", ["0.5,1.2", "0,0.5", "0.5,-0.1", "0.5,1"])
def test_gains_that_violate_passivity_are_refused_before_anything_moves(gains, tmp_path):
    result = CliRunner().invoke(
        app, ["press", "--material", "foam", "--gains", gains, "--out", str(tmp_path)]
    )
    assert result.exit_code == 2
    assert "lambda" in result.output.lower() or "λ" in result.output
    assert list(tmp_path.iterdir()) == []


def test_target_beyond_the_maximum_force_is_refused_before_anything_moves(tmp_path):
    result = CliRunner().invoke(
        app, ["press", "--material", "foam", "--target-force", "40", "--out", str(tmp_path)]
    )
    assert result.exit_code == 2, result.output
    assert "(0, 15] N (the maximum force of nano-foam), got 40.0" in result.output
    assert list(tmp_path.iterdir()) == []


def test_target_at_the_maximum_force_stops_with_the_reason_in_the_log(tmp_path):
    """A step aimed at the limit itself overshoots it a little: the guard stops the press."""
    result = CliRunner().invoke(
        app,
        [
            "press",
            "--material",
            "foam",
            "--target-force",
            "15",
            "--duration",
            "3",
            "--out",
            str(tmp_path),
            "--run-id",
            "over",
        ],
    )
    assert result.exit_code == 6, result.output
    summary = json.loads((tmp_path / "over" / "summary.json").read_text())
    assert "above max" in summary["stop_reason"]
    log = open_run(tmp_path / "over" / "run.mcap")
    assert log.is_complete and "above max" in log.stop_reason
    events = list(log.iter(schemas.TOPIC_SAFETY))
    assert events and "above max" in events[-1][1].reason
    forces = log.read_topic_arrays(schemas.TOPIC_WRENCH, ["wrench.force.x"])["wrench.force.x"]
    assert forces.size > 0


def test_a_killed_press_leaves_a_readable_log(tmp_path):
    """SIGKILL mid-run: the chunks flushed so far are readable (docs/logs.md, recovery)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "catchctl.cli",
            "press",
            "--material",
            "silicone-40a",
            "--duration",
            "60",
            "--out",
            str(tmp_path),
            "--run-id",
            "killed",
        ],
        env=env,
    )
    log_path = tmp_path / "killed" / "run.mcap"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (
        not log_path.exists() or log_path.stat().st_size < 200_000
    ):
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    log = open_run(log_path)
    assert not log.completed
    frames = log.frame_arrays()
    assert frames["t"].size > 30
    assert np.all(np.diff(frames["t"]) > 0)


# the stiff glass tube in the slow tier, the foam (pressed by the default tier anyway) here
@pytest.mark.parametrize("name", ["nano-foam", pytest.param("glass-tube", marks=pytest.mark.slow)])
def test_replay_reproduces_a_simulated_runs_metrics_exactly(name, table2_runs, tmp_path):
    source = table2_runs[name]
    replay = run_press(
        PressConfig(
            device="replay",
            replay=source.run_dir / "run.mcap",
            out=tmp_path,
            run_id="replay",
            seed=1,
        )
    )
    assert replay.material == name
    for a, b in zip(source.samples, replay.samples, strict=True):
        for key in ("fte_n", "cde", "cde_dist_mm", "cde_area_mm2", "force_n"):
            assert a[key] == b[key], key


def test_ctrl_c_retracts_stops_and_leaves_a_complete_log(tmp_path, catalogue):
    from catchctl.control.gains import AdmittanceGains
    from catchctl.control.press_controller import PressController, PressTargets, force_profile
    from catchctl.devices.simulator import SimulatedStation
    from catchctl.model.templates import SphereTip
    from catchctl.recording.writer import RunRecorder
    from catchctl.runtime.run_loop import run_press_loop
    from catchctl.runtime.stations import guarded

    foam = catalogue.get("foam")
    station = guarded(SimulatedStation(foam), foam)
    ctl = PressController(
        foam.sample.grid(),
        foam.theta,
        SphereTip(),
        AdmittanceGains(0.2, 0.5),
        PressTargets(force_profile("step", 8.0), 8.0, foam.limits.max_depth_mm),
        contact_layer_mm=foam.contact_layer_mm,
    )

    class CtrlC:
        def on_control(self, out):
            if out.t >= 1.0:
                raise KeyboardInterrupt

    path = tmp_path / "run.mcap"
    with RunRecorder(path, {"kind": "press", "material": "nano-foam"}, station=station.info) as rec:

        class Frames:
            def on_frame(self, frame):
                rec.write_frame(frame)

        outcome = run_press_loop(station, ctl, 5.0, [Frames(), CtrlC()])
        rec.close(outcome.stop_reason)
    assert outcome.interrupted and "Ctrl-C" in outcome.stop_reason
    log = open_run(path)
    assert log.is_complete and "Ctrl-C" in log.stop_reason
    frames = log.frame_arrays()
    # the retract was recorded: the force falls back after the interrupt
    assert frames["resultant_force"][-1] < 0.5 * frames["resultant_force"][frames["t"] < 1.0].max()


def test_bare_usage_line_works(tmp_path):
    result = CliRunner().invoke(
        app, ["press", "--material", "foam", "--duration", "2", "--out", str(Path(tmp_path))]
    )
    assert result.exit_code == 0, result.output
    assert "FTE" in result.output


def test_press_uses_a_calibration_file_and_checks_its_material(tmp_path, catalogue):
    from catchctl.runtime.calibration_file import CalibrationRecord, write_calibration

    foam = catalogue.get("nano-foam")
    theta = Theta.from_array(foam.theta.to_array() * 1.1)

    def calibration(name: str, layer_mm: float | None) -> Path:
        path = tmp_path / name
        write_calibration(
            path,
            CalibrationRecord(
                material="nano-foam",
                theta=theta,
                halfwidth={},
                trustworthy=False,
                channel="field",
                force_source="taxels",
                estimator="test",
                identifiability="test",
                pe={},
                runs=[],
                software_version="test",
                created_utc="2026-12-13T00:00:00Z",
                contact_layer_mm=layer_mm,
            ),
        )
        return path

    # the library's default reading is the contact layer: a calibration carries its h
    path = calibration("cal.toml", 1.1 * foam.contact_layer_mm)
    result = run_press(
        PressConfig(material="foam", calibration=path, duration_s=1.0, out=tmp_path, run_id="c")
    )
    assert result.theta_used.to_dict() == pytest.approx(theta.to_dict())
    assert any("not trustworthy" in w for w in result.warnings)
    # one of the superseded face-traction reading (no h) is refused before anything moves
    old = calibration("traction.toml", None)
    refused = CliRunner().invoke(
        app, ["press", "--material", "foam", "--calibration", str(old), "--out", str(tmp_path)]
    )
    assert refused.exit_code == 2 and "calibrated for the traction reading" in refused.output
    wrong = CliRunner().invoke(
        app, ["press", "--material", "glass", "--calibration", str(path), "--out", str(tmp_path)]
    )
    assert wrong.exit_code == 2 and "calibration is for nano-foam" in wrong.output


@pytest.mark.parametrize("rate_hz", [30.0, 100.0])
def test_the_field_observer_steps_at_the_stations_frame_rate(tmp_path, rate_hz):
    """A fingertip at 30 or 100 Hz (not the assumed 60): the observer's period is the
    station's, the log records it, and the press tracks the plant's true force."""
    from importlib.resources import files

    from catchctl.recording.reader import open_run
    from catchctl.runtime.press import PressConfig, run_press

    text = files("catchctl.sensing").joinpath("data/fingertips/white-noise.toml").read_text()
    text = text.replace('name = "white-noise"', f'name = "white-noise-{rate_hz:g}hz"')
    head, rest = text.split("[rate_hz]", 1)
    rest = rest.replace("value = 60.0", f"value = {rate_hz}", 1)
    preset = tmp_path / "tip.toml"
    preset.write_text(head + "[rate_hz]" + rest)
    res = run_press(
        PressConfig(
            material="nano-foam", fingertip=str(preset), out=tmp_path, seed=1, duration_s=9.0
        )
    )
    assert res.outcome.completed
    meta = open_run(res.run_dir / "run.mcap").run
    assert meta["frame_period_s"] == pytest.approx(1.0 / rate_hz)
    rows = [r for r in res.samples if r["available"]]
    assert rows
    for r in rows:
        assert r["fte_true_n"] < 0.05 * r["target_force_n"], r
