"""``rig emulate --live`` (issue 17): the virtual rig's board, arm and plant truth, served live.

A client speaking the Foxglove protocol (tests/live_client.py) subscribes to a running
rig's server while the arm is driven 1 mm into the sample through the rig's own SDK
stand-in. What it receives is decoded with mcap-ros2's decoders, as the log tests decode
logs, and checked against what must hold independently of the publisher: the channels
are the log's topics, types and schema texts; the board's taxel forces are the plant's
noise-free taxel forces quantised at 0.1 N (half a count of error), its resultant the
plant's total to within the per-taxel rounding; the commanded depth is the one sent to
the arm; frames come at the board's rate. The refusals run the real CLI.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from live_client import LiveClient
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from catchctl.recording import schemas
from catchctl.recording.live import LiveServer
from catchctl.recording.live_address import LiveAddress
from catchctl.recording.live_rig import RIG_TOPICS, RigLive

pytest.importorskip("paxini_sdk")

CATCHCTL = [sys.executable, "-m", "catchctl.cli"]
DEPTH_MM = 1.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _decoded(received) -> dict[str, list[tuple[int, object]]]:
    """topic → [(log time, decoded message)], with each channel's advertised schema."""
    channels = {ch["topic"]: ch for ch in received.channels.values()}
    factory = DecoderFactory()
    out: dict[str, list[tuple[int, object]]] = defaultdict(list)
    for topic, log_time, data in received.messages:
        ch = channels[topic]
        schema = Schema(
            id=ch["id"],
            name=ch["schemaName"],
            encoding=ch["schemaEncoding"],
            data=ch["schema"].encode(),
        )
        out[topic].append((log_time, factory.decoder_for(ch["encoding"], schema)(data)))
    return out


@pytest.fixture(scope="module")
def rig_live():
    """A rig served live, its arm driven to DEPTH_MM, a client subscribed throughout."""
    from catchctl.devices.emulation import realman_link
    from catchctl.devices.emulation.rig import BASELINE_COUNTS, RigSettings, VirtualRig
    from catchctl.materials import resolve_material
    from catchctl.model.templates import parse_template

    rig = VirtualRig(
        resolve_material("nano-foam"), RigSettings(template=parse_template("sphere:13"))
    )
    try:
        with LiveServer(LiveAddress("127.0.0.1", 0), topics=dict(RIG_TOPICS)) as server:
            client = LiveClient(server.port)
            assert client.subscribed.wait(10)
            rig.observer = RigLive(server, rig, BASELINE_COUNTS)
            arm = realman_link.RoboticArm(realman_link.rm_thread_mode_e.RM_TRIPLE_MODE_E)
            assert arm.rm_create_robot_arm("127.0.0.1", rig.arm.port).id == 1
            try:
                assert arm.rm_movel(rig.geometry.sdk_pose(DEPTH_MM), 10, 0, 0, 1) == 0
                time.sleep(0.6)
            finally:
                arm.rm_delete_robot_arm()
            rig.observer = None
        received = client.close()
    finally:
        rig.close()
    return rig, received, _decoded(received)


def test_the_rig_serves_the_logs_topics_types_and_schemas(rig_live):
    _, received, _ = rig_live
    advertised = {ch["topic"]: ch for ch in received.channels.values()}
    assert set(advertised) == set(RIG_TOPICS)
    for topic, ch in advertised.items():
        assert ch["schemaName"] == schemas.TOPICS[topic]
        assert ch["schema"] == schemas.message_definition(schemas.TOPICS[topic])
        assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg")


def test_frames_come_at_the_boards_rate_with_the_arms_depth(rig_live):
    rig, _, msgs = rig_live
    frames = msgs[schemas.TOPIC_FRAME]
    assert len(frames) >= 30
    t = np.array([ns for ns, _ in frames]) / 1e9
    period = (t[-1] - t[0]) / (len(t) - 1)
    assert period == pytest.approx(1.0 / rig.settings.frame_rate_hz, rel=0.1)
    seqs = [m.seq for _, m in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    depth = [m.depth for _, m in msgs[schemas.TOPIC_DEPTH_COMMAND]]
    assert depth[-1] == pytest.approx(DEPTH_MM, abs=1e-9)  # the pose the arm was sent
    assert min(depth) >= 0.0


def _cloud(msg) -> dict[str, np.ndarray]:
    offsets = {f.name: f.offset for f in msg.fields}
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.width, msg.point_step)
    cols = {}
    for name, (dtype, _) in schemas.TAXEL_DTYPE.fields.items():
        off = offsets[name]
        cols[name] = raw[:, off : off + dtype.itemsize].copy().view(dtype).ravel()
    return cols


def test_the_boards_forces_are_the_plants_quantised(rig_live):
    rig, _, msgs = rig_live
    quantum = rig.settings.newtons_per_count
    truth = dict(msgs[schemas.TOPIC_TRUE_CONTACT])
    true_wrench = dict(msgs[schemas.TOPIC_TRUE_WRENCH])
    wrench = dict(msgs[schemas.TOPIC_WRENCH])
    depth = dict(msgs[schemas.TOPIC_DEPTH_COMMAND])
    taxels = msgs[schemas.TOPIC_TAXELS]
    # the server stops while the rig's thread publishes: the frame it was sending may
    # arrive in part, but only that one, at the end
    whole = [
        (ns, m) for ns, m in taxels if all(ns in d for d in (truth, true_wrench, wrench, depth))
    ]
    cut = [ns for ns, _ in taxels if ns not in dict(whole)]
    assert not cut or min(cut) > whole[-1][0], f"frames cut before the stream's end: {cut}"
    assert len(cut) <= 1
    pressed = [(ns, m) for ns, m in whole if abs(depth[ns].depth - DEPTH_MM) < 1e-9]
    assert len(pressed) >= 10
    heights = np.asarray(rig.layout.heights_mm, dtype=np.float32)
    for ns, msg in pressed:
        cloud = _cloud(msg)
        plant = truth[ns]
        # half a count of rounding on each taxel, of the plant's noise-free force
        expected = np.maximum(np.asarray(plant.point_force, dtype=float), 0.0)
        assert np.abs(cloud["force"] - expected).max() <= quantum / 2 + 1e-6
        np.testing.assert_allclose(cloud["x"], np.float32(DEPTH_MM) - heights, atol=1e-6)
        assert np.isnan(cloud["deformation"]).all()  # the board sends no compression
        f_board = wrench[ns].wrench.force.x
        assert abs(f_board / quantum - round(f_board / quantum)) < 1e-6  # whole counts
        # the resultant channel: the taxels' total, rounded once (float32 sums: 1e-4 N)
        assert abs(f_board - expected.sum()) <= quantum / 2 + 1e-4
        assert true_wrench[ns].wrench.force.x == plant.resultant_force
    assert plant.resultant_force > 1.0 and plant.contact_area > 0.0


def test_a_failing_publisher_stops_publishing_not_the_rigs_plant_thread():
    class Layout:
        count = 2
        positions_mm = np.zeros((2, 2))
        heights_mm = np.zeros(2)
        indices = np.arange(2)

    class Rig:  # the rig's parts RigLive reads; its plant raises
        layout = Layout()
        settings = type("S", (), {"frame_rate_hz": 60.0, "newtons_per_count": 0.1})()
        sim = type("Sim", (), {"fingertip_params": type("F", (), {"threshold_n": 0.02})()})()

    class Sink:
        def __init__(self):
            self.topics = []

        def publish(self, topic, *args):
            self.topics.append(topic)

    sink = Sink()
    live = RigLive(sink, Rig(), baseline_counts=3, start_ns=0)
    live(0.0, 0.5, np.array([3, 13]), 10)  # the plant has no `plant`: the truth fails
    assert live.error is not None and "AttributeError" in live.error
    before = list(sink.topics)
    assert schemas.TOPIC_TAXELS in before and schemas.TOPIC_TRUE_CONTACT not in before
    live(1.0, 0.5, np.array([3, 13]), 10)  # no exception, nothing more published
    assert sink.topics == before


def _emulate(*args: str, station: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CATCHCTL, "rig", "emulate", "--station-out", str(station), *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_rig_emulate_refuses_a_remote_address_and_a_taken_port_before_starting(tmp_path):
    station = tmp_path / "station.toml"
    r = _emulate("--live-address", "0.0.0.0:0", station=station)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "--live-allow-remote" in r.stderr and "Traceback" not in r.stderr
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        r = _emulate("--live-address", f"127.0.0.1:{port}", station=station)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "cannot listen there" in r.stderr
    assert not station.exists() and list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.slow
@pytest.mark.realtime
def test_rig_emulate_live_serves_a_client_until_stopped(tmp_path):
    station, port = tmp_path / "station.toml", _free_port()
    cmd = [*CATCHCTL, "rig", "emulate", "--station-out", str(station), "--clients", "0"]
    cmd += ["--live-address", f"127.0.0.1:{port}"]
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as proc:
        try:
            client = LiveClient(port, timeout_s=60)
            assert client.subscribed.wait(60)
            time.sleep(1.0)
            received = client.close()
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert proc.returncode == 0, err
    assert f"live at ws://127.0.0.1:{port}" in err and "rig: stopped" in out
    counts = defaultdict(int)
    for topic, _, _ in received.messages:
        counts[topic] += 1
    assert set(counts) == set(RIG_TOPICS)
    assert counts[schemas.TOPIC_FRAME] >= 30  # ~60 Hz for about a second
