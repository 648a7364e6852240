"""The run engine: plans as message lists without a station, the engine on a stub station.

Press, calibrate's excitations and simulate's open loop are plans (runtime/plans.py); the
engine (runtime/engine.py) is the one place that stages, stops, retracts, reports
progress and closes the log. The plan tests need no station, plant or clock.
"""

from __future__ import annotations

import signal
from types import SimpleNamespace

import numpy as np
import pytest

from catchctl.core.commands import DepthCommand, ForceCommand
from catchctl.core.progress import Progress
from catchctl.devices.safety import GuardedStation, SafetyLimits
from catchctl.errors import DeviceError, InputError, SafetyStop, Terminated
from catchctl.runtime.engine import RETRACT_RECORD_S, FrameList, RunOutcome, close_log, run_plan
from catchctl.runtime.plans import (
    MOVE,
    READ,
    RECORD,
    STAGE,
    UNSTAGE,
    WAIT,
    Msg,
    excitation_plan,
    messages,
    open_loop_plan,
    press_plan,
)

DT = 1e-3


def _frame(t: float, seq: int = 0, force: float = 1.0, depth: float = 0.5):
    return SimpleNamespace(
        t=t, seq=seq, resultant_force=force, ee_depth=depth, taxel_force=np.zeros(3)
    )


class Controller:
    """A stand-in press controller: depth = 1000 t, and a log of what it was told."""

    def __init__(self):
        self.frames, self.steps, self.resets = [], [], 0

    def reset(self):
        self.resets += 1

    def on_frame(self, t, force, depth):
        self.frames.append((t, force, depth))

    def step(self, t):
        self.steps.append(t)
        return SimpleNamespace(t=t, command_depth_mm=1000.0 * t)


def _by(msgs, command):
    return [m for m in msgs if m.command == command]


# ---- plans as messages -------------------------------------------------------------------


def test_a_message_is_a_tuple_of_command_and_arguments():
    m = Msg(WAIT, 0.25)
    assert m == (WAIT, 0.25) and m.command == WAIT and m.args == (0.25,)
    assert Msg(STAGE).args == () and "wait" in repr(m)


@pytest.mark.parametrize("every", [1, 10])
def test_the_press_plan_reads_moves_records_and_waits_once_per_step(every):
    ctl = Controller()
    steps = 25
    # a frame on every 4th read (a slower sensor than the 1 kHz loop)
    answers = [_frame(k * DT) if k % 4 == 0 else None for k in range(steps + 1)]
    msgs = messages(press_plan(ctl, steps * DT, DT, record_every=every), answers)
    assert msgs[0] == Msg(STAGE) and msgs[-1] == Msg(UNSTAGE)
    assert len(_by(msgs, STAGE)) == len(_by(msgs, UNSTAGE)) == 1
    assert ctl.resets == 1
    waits = [m.args[0] for m in _by(msgs, WAIT)]
    assert waits == pytest.approx([(k + 1) * DT for k in range(steps)])
    assert np.all(np.diff(waits) > 0)
    # the depth sent is the controller's, for the time the step ends at
    moves = [m.args[0] for m in _by(msgs, MOVE)]
    assert all(isinstance(c, DepthCommand) for c in moves)
    assert [c.depth_mm for c in moves] == pytest.approx([1000.0 * t for t in waits])
    assert ctl.steps == waits
    # one read per step and one after the last wait; every frame read is recorded, and
    # all but the last are fed to the controller
    assert len(_by(msgs, READ)) == steps + 1
    frames = [m.args[1] for m in _by(msgs, RECORD) if m.args[0] == "frame"]
    assert frames == [f for f in answers if f is not None]
    assert len(ctl.frames) == len(frames) - (answers[-1] is not None)
    controls = [m.args[1].t for m in _by(msgs, RECORD) if m.args[0] == "control"]
    assert controls == pytest.approx([(k + 1) * DT for k in range(0, steps, every)])


def test_the_press_plan_sends_before_it_waits_and_reads_before_it_sends():
    msgs = messages(press_plan(Controller(), 3 * DT, DT))
    commands = [m.command for m in msgs]
    assert commands[:5] == [STAGE, READ, MOVE, RECORD, WAIT]
    for k, c in enumerate(commands):
        if c == MOVE:
            assert READ in commands[k - 2 : k] and WAIT in commands[k + 1 : k + 3]


def test_the_excitation_plan_sends_the_programs_forces_in_order_and_records_each():
    forces = [0.5, 1.0, 1.5, 2.0]
    msgs = messages(excitation_plan(forces, DT), [_frame(0.0), None, _frame(0.003)])
    sent = [m.args[0] for m in _by(msgs, MOVE)]
    assert all(isinstance(c, ForceCommand) for c in sent)
    assert [c.force_n for c in sent] == forces
    recorded = [m.args[1:] for m in _by(msgs, RECORD) if m.args[0] == "command"]
    assert [t for t, _ in recorded] == pytest.approx([k * DT for k in range(len(forces))])
    assert [c for _, c in recorded] == sent
    assert [m.args[0] for m in _by(msgs, WAIT)] == pytest.approx(
        [(k + 1) * DT for k in range(len(forces))]
    )
    assert len([m for m in _by(msgs, RECORD) if m.args[0] == "frame"]) == 2
    assert msgs[0] == Msg(STAGE) and msgs[-1] == Msg(UNSTAGE)


def test_the_open_loop_plan_commands_the_program_at_the_end_of_each_step():
    seen = []

    def program(t):
        seen.append(t)
        return DepthCommand(2.0 * t)

    msgs = messages(open_loop_plan(program, 0.01, DT))
    waits = [m.args[0] for m in _by(msgs, WAIT)]
    assert seen == waits and len(waits) == 10
    assert [m.args[0].depth_mm for m in _by(msgs, MOVE)] == pytest.approx([2 * t for t in seen])
    assert len(_by(msgs, READ)) == 11
    assert msgs[0] == Msg(STAGE) and msgs[-1] == Msg(UNSTAGE)


@pytest.mark.parametrize(("mode", "kind"), [("indent", DepthCommand), ("force", ForceCommand)])
def test_simulates_plan_ramps_to_the_level_and_holds_it(mode, kind):
    from catchctl.runtime.simulate import ramp_hold_program

    msgs = messages(open_loop_plan(ramp_hold_program(mode, 2.0, 0.01), 0.03, DT))
    sent = [m.args[0] for m in _by(msgs, MOVE)]
    assert all(isinstance(c, kind) for c in sent) and len(sent) == 30
    values = np.array([c.depth_mm if mode == "indent" else c.force_n for c in sent])
    assert np.all(np.diff(values) >= 0) and values[0] > 0
    assert values[9:] == pytest.approx(2.0) and np.all(values[:9] < 2.0)


@pytest.mark.parametrize("duration", [0.0, -1.0, float("nan"), float("inf")])
def test_a_plan_of_no_positive_duration_is_refused_when_it_is_made(duration):
    for make in (
        lambda: press_plan(Controller(), duration),
        lambda: open_loop_plan(lambda t: DepthCommand(0.0), duration),
    ):
        with pytest.raises(InputError, match="duration must be > 0 s"):
            make()


# ---- the engine on a stub station ----------------------------------------------------------


class Station:
    """A stub station: a frame every ``frame_every`` ms, a clock, a call log; raises
    ``fail`` from the ``fail_at``-th command."""

    def __init__(self, frame_every=5, fail=None, fail_at=None, fail_stage=None):
        self.clock, self.calls, self.commands = 0.0, [], []
        self.frame_every, self.fail, self.fail_at, self.fail_stage = (
            frame_every,
            fail,
            fail_at,
            fail_stage,
        )
        self.seq = 0
        self._last_frame_t = -1.0
        self.info = SimpleNamespace(metadata={})

    def stage(self):
        self.calls.append("stage")
        if self.fail_stage is not None:
            raise self.fail_stage

    def unstage(self):
        self.calls.append("unstage")

    def stop(self):
        self.calls.append("stop")

    def now(self):
        return self.clock

    def wait_until(self, t):
        self.clock = max(self.clock, t)

    def command(self, cmd):
        self.commands.append(cmd)
        if self.fail is not None and len(self.commands) == self.fail_at:
            raise self.fail

    def read_frame(self):
        due = round(self.clock / DT) % self.frame_every == 0
        if due and self.clock > self._last_frame_t:
            self._last_frame_t = self.clock
            self.seq += 1
            return _frame(self.clock, self.seq, force=0.0, depth=0.0)
        return None


class Recorder:
    def __init__(self):
        self.frames, self.records, self.closed = [], [], None

    def write_frame(self, frame):
        self.frames.append(frame)

    def write(self, topic, t, **fields):
        self.records.append((topic, t, fields))

    def close(self, stop_reason=None):
        if self.closed is None:
            self.closed = ("closed", stop_reason)


class Ends:
    def __init__(self):
        self.outcomes = []

    def on_end(self, outcome):
        self.outcomes.append(outcome)


def test_a_completed_plan_stages_once_unstages_once_and_records_every_frame():
    station, rec, ends, frames = Station(), Recorder(), Ends(), FrameList()
    lines = []
    progress = Progress("test", 0.2, live=False, echo=lines.append)
    out = run_plan(
        excitation_plan([1.0] * 200, DT),
        station,
        subscribers=[frames, ends],
        recorder=rec,
        progress=progress,
    )
    assert out.completed and out.stop_reason is None and out.exit_code == 0
    assert out.duration_s == pytest.approx(0.2)
    assert station.calls.count("stage") == 1 and station.calls[-1] == "unstage"
    assert station.calls.count("unstage") == 1 and "stop" in station.calls
    assert len(station.commands) == 200
    assert rec.frames == frames.frames and len(frames.frames) == 41
    assert rec.records == []  # no stop, no stop record
    assert ends.outcomes == [out]
    assert "0 of 0.2" in lines[0] and "ended at 0.2 s" in lines[-1]


@pytest.mark.parametrize(
    ("error", "code", "words"),
    [
        (SafetyStop("force 30 N above the limit"), 6, "safety stop: force 30 N"),
        (DeviceError("arm: CAN bus timeout"), 5, "device error: arm: CAN bus timeout"),
    ],
)
def test_a_stop_retracts_records_the_retract_and_the_reason_and_keeps_the_error(error, code, words):
    station, rec, ends = Station(fail=error, fail_at=50), Recorder(), Ends()
    out = run_plan(press_plan(Controller(), 1.0, DT), station, subscribers=[ends], recorder=rec)
    assert not out.completed and not out.interrupted
    assert words in out.stop_reason and out.error_exit_code == code == out.exit_code
    assert out.error is error
    with pytest.raises(type(error)):
        out.raise_error()
    # the station stopped, then ran on for the retract, then was unstaged
    assert station.calls[-1] == "unstage" and "stop" in station.calls
    assert station.clock == pytest.approx(out.duration_s + RETRACT_RECORD_S)
    assert rec.frames[-1].t > out.duration_s
    (record,) = rec.records
    assert record[2] == {"reason": out.stop_reason, "limit": "safety", "stop": True}
    assert ends.outcomes == [out]
    close_log(rec, out)
    assert rec.closed == ("closed", out.stop_reason)


@pytest.mark.parametrize(
    ("interrupt", "signum", "code", "name"),
    [
        (KeyboardInterrupt(), None, 130, "Ctrl-C"),
        (Terminated(signal.SIGTERM), signal.SIGTERM, 143, "SIGTERM"),
    ],
)
def test_an_interrupt_ends_the_plan_with_the_signal_and_its_exit_code(
    interrupt, signum, code, name
):
    class Interrupt:
        def on_control(self, out):
            if out.t >= 0.02:
                raise interrupt

    rec = Recorder()
    station = Station()
    out = run_plan(
        press_plan(Controller(), 1.0, DT), station, subscribers=[Interrupt()], recorder=rec
    )
    assert out.interrupted and not out.completed and out.signal == signum
    assert out.exit_code == code and name in out.stop_reason
    assert rec.records[0][2]["limit"] == "interrupt"
    assert station.calls[-1] == "unstage"


def test_a_failure_to_stage_propagates_and_nothing_runs():
    station = Station(fail_stage=DeviceError("tactile board not found"))
    ends = Ends()
    with pytest.raises(DeviceError, match="tactile board"):
        run_plan(press_plan(Controller(), 0.1, DT), station, subscribers=[ends])
    assert station.commands == [] and "unstage" not in station.calls
    assert ends.outcomes == []


def test_a_bug_propagates_after_the_station_is_stopped_and_unstaged():
    class Broken(Controller):
        def step(self, t):
            if t > 0.005:
                raise ZeroDivisionError("a bug")
            return super().step(t)

    station = Station()
    with pytest.raises(ZeroDivisionError):
        run_plan(press_plan(Broken(), 0.1, DT), station)
    assert station.calls[-2:] == ["stop", "unstage"]


def test_an_unknown_message_is_a_bug_and_the_station_is_still_unstaged():
    def plan():
        yield Msg(STAGE)
        yield Msg("teleport", 3.0)

    station = Station()
    with pytest.raises(ValueError, match="teleport"):
        run_plan(plan(), station)
    assert station.calls[-1] == "unstage"


def test_the_engine_guards_an_unguarded_station_with_the_limits_it_is_given():
    station = Station(frame_every=1)
    limits = SafetyLimits(max_force_n=1.0, max_depth_mm=2.0)
    out = run_plan(excitation_plan([0.5, 0.5, 3.0, 0.5], DT), station, guard=limits)
    assert not out.completed and out.exit_code == SafetyStop.exit_code
    assert "force command 3.000 N refused" in out.stop_reason
    assert [c.force_n for c in station.commands] == [0.5, 0.5]
    # an already guarded station is not wrapped twice
    guarded = GuardedStation(Station(frame_every=1), limits)
    out = run_plan(excitation_plan([0.5] * 3, DT), guarded, guard=limits)
    assert out.completed


def test_progress_advances_with_station_time_across_segments():
    class Sink:
        def __init__(self):
            self.ts, self.ends = [], []

        def update(self, t):
            self.ts.append(t)

        def run_ended(self, duration_s, stop_reason=None):
            self.ends.append((duration_s, stop_reason))

    sink = Sink()
    run_plan(open_loop_plan(lambda t: DepthCommand(0.0), 0.5, DT), Station(), progress=sink)
    assert np.all(np.diff(sink.ts) >= 0.05 - 1e-9) and sink.ts[-1] <= 0.5 + 1e-9
    assert len(sink.ts) >= 9 and sink.ends == [(pytest.approx(0.5), None)]
    lines = []
    bar = Progress("calibrate", 2.0, unit="s of excitation", live=False, echo=lines.append)
    for label in ("run-1", "run-2"):
        bar.segment(label)
        run_plan(excitation_plan([0.0] * 1000, DT), Station(), progress=bar)
    bar.close()
    assert any("run run-2" in line for line in lines)
    assert "ended at 1 s" in lines[-1] and "2 of 2" not in lines[0]


def test_an_outcome_compares_without_its_error():
    a = RunOutcome(False, "x", False, 1.0, error=ValueError("a"))
    assert a == RunOutcome(False, "x", False, 1.0) and a.exit_code == SafetyStop.exit_code


# ---- the limits a run records are the ones enforced ----------------------------------------


def test_press_plans_within_and_records_the_limits_the_guard_enforces(tmp_path, monkeypatch):
    """A rig stricter than the material (station file): the controller plans and
    rate-limits within the stricter depth and speed, and the log's ``limits`` are the
    guard's, not the material's and a literal 20 mm/s."""
    import catchctl.runtime.press as press
    from catchctl.recording import schemas
    from catchctl.recording.reader import open_run

    rig = SafetyLimits(max_force_n=12.0, max_depth_mm=6.0, max_speed_mm_s=5.0)
    monkeypatch.setattr(press, "station_limits", lambda device: rig)
    built = []
    real = press._controller

    def spy(*args, **kwargs):
        built.append(args[5])
        return real(*args, **kwargs)

    monkeypatch.setattr(press, "_controller", spy)
    res = press.run_press(
        press.PressConfig(material="nano-foam", duration_s=1.0, out=tmp_path, run_id="rig")
    )
    log = open_run(res.run_dir / "run.mcap")
    assert log.run["limits"] == {"max_force_n": 12.0, "max_depth_mm": 6.0, "max_speed_mm_s": 5.0}
    assert log.station["metadata"]["safety_limits"]["max_speed_mm_s"] == 5.0
    assert (built[-1].max_depth_mm, built[-1].max_speed_mm_s) == (6.0, 5.0)
    depth = log.read_topic_arrays(schemas.TOPIC_DEPTH_COMMAND, ["t", "depth"])
    rate = np.diff(depth["depth"]) / np.diff(depth["t"])
    assert depth["depth"].max() <= 6.0 and rate.max() <= 5.0 + 1e-6


def test_press_on_the_simulator_records_the_materials_limits_and_20_mm_s(tmp_path):
    from catchctl.materials import load_catalogue
    from catchctl.recording.reader import open_run
    from catchctl.runtime.press import PressConfig, run_press

    foam = load_catalogue().get("nano-foam")
    res = run_press(PressConfig(material="nano-foam", duration_s=0.5, out=tmp_path, run_id="s"))
    limits = open_run(res.run_dir / "run.mcap").run["limits"]
    assert limits == {
        "max_force_n": foam.limits.max_force_n,
        "max_depth_mm": foam.limits.max_depth_mm,
        "max_speed_mm_s": 20.0,
    }


def test_an_excitation_stopped_by_the_guard_closes_its_log_with_the_reason(tmp_path):
    """calibrate's excitation runs on the same engine: the retract and the stop are in
    its log, which is closed, and the SafetyStop still reaches the command (exit 6)."""
    from catchctl.devices.simulator import SimulatedStation
    from catchctl.materials import load_catalogue
    from catchctl.recording.reader import open_run
    from catchctl.recording.writer import RunRecorder
    from catchctl.runtime.calibrate import run_excitation

    foam = load_catalogue().get("nano-foam")
    limits = SafetyLimits(max_force_n=1.0, max_depth_mm=foam.limits.max_depth_mm)
    station = GuardedStation(SimulatedStation(foam), limits)
    program = SimpleNamespace(duration_s=0.5, force=lambda t: np.minimum(10.0 * t, 3.0))
    path = tmp_path / "run.mcap"
    with (
        pytest.raises(SafetyStop),
        RunRecorder(path, {"kind": "calibration"}, station=station.info) as rec,
    ):
        run_excitation(station, program, rec)
    log = open_run(path)
    assert log.is_complete and not log.completed
    assert log.stop_reason.startswith("safety stop: force command")
    frames = log.frame_arrays()
    assert frames["t"][-1] > 0.1 + 0.2  # the retract was recorded (1 N is reached at 0.1 s)


@pytest.mark.parametrize("rate_hz", [30.0, 100.0])
def test_the_observers_clock_keeps_the_stations_at_its_frame_rate(rate_hz):
    """The controller is told the station's frame period before the run: over a press
    the field observer advances exactly as far as the station's frames do (at the
    assumed 60 Hz it would run 100/60 too fast at 100 Hz)."""
    from catchctl.control.gains import AdmittanceGains
    from catchctl.control.press_controller import PressController, PressTargets, force_profile
    from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
    from catchctl.materials import load_catalogue
    from catchctl.model.templates import SphereTip
    from catchctl.runtime.run_loop import run_press_loop
    from catchctl.runtime.stations import guarded

    foam = load_catalogue().get("nano-foam")
    station = guarded(SimulatedStation(foam, SimulatorConfig(frame_rate_hz=rate_hz)), foam)
    ctl = PressController(
        foam.sample.grid(),
        foam.theta,
        SphereTip(),
        AdmittanceGains(0.2, 0.5),
        PressTargets(force_profile("step", 8.0), 8.0, foam.limits.max_depth_mm),
        contact_layer_mm=foam.contact_layer_mm,
    )
    ctl.use_frame_period(1.0 / station.info.frame_rate_hz)
    fed, take = [], ctl.on_frame

    def on_frame(t, force, depth):
        fed.append(t)
        take(t, force, depth)

    ctl.on_frame = on_frame
    out = run_press_loop(station, ctl, 1.0)
    assert out.completed and ctl.frame_period_s == pytest.approx(1.0 / rate_hz)
    assert len(fed) == pytest.approx(rate_hz, abs=1)
    period = 1.0 / rate_hz
    # the observer steps once on the first frame, then once per frame period
    observer_time = ctl.observer._copy.t
    assert observer_time == pytest.approx(fed[-1] - fed[0] + period, abs=0.5 * period)
