"""GuardedStation and SafetyLimits on a trivial fake station (no hardware, no threads)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from catchctl.core.commands import DepthCommand, ForceCommand
from catchctl.core.frames import SensorFrame
from catchctl.core.layouts import TaxelLayout
from catchctl.core.station import CHANNEL_RESULTANT, CHANNEL_TAXELS, StationInfo
from catchctl.devices.protocol import Station
from catchctl.devices.safety import GuardedStation, SafetyLimits, WorkspaceBox
from catchctl.errors import DeviceError, InputError, SafetyStop

N_TAXELS = 4


class FakeStation:
    """A station with an exact clock: frames at ``rate_hz``, force = k·depth.

    Knobs: ``frames_until`` (no frames after this time), ``nan_at`` (frame seq with a NaN
    resultant), ``skip_seq`` (seq offset added from some frame on), ``depth_offset``
    (measured minus commanded depth), ``position`` (tool point), ``fail_read``.
    """

    def __init__(self, rate_hz: float = 100.0, stiffness_n_mm: float = 1.0) -> None:
        self.rate_hz = rate_hz
        self.k = stiffness_n_mm
        self.t = 0.0
        self.depth = 0.0
        self.commands: list[tuple[float, object]] = []
        self.stops = 0
        self.frames_until = math.inf
        self.nan_at: int | None = None
        self.skip_from: int | None = None
        self.skip_by = 0
        self.backwards_at: int | None = None
        self.depth_offset = 0.0
        self.position: np.ndarray | None = None
        self.fail_read: Exception | None = None
        self._last_read = -1
        layout = TaxelLayout(
            "fake",
            np.zeros((N_TAXELS, 2)),
            np.zeros(N_TAXELS),
            np.ones(N_TAXELS),
            np.arange(1, N_TAXELS + 1),
        )
        self._info = StationInfo("fake", (CHANNEL_TAXELS, CHANNEL_RESULTANT), rate_hz, layout)

    @property
    def info(self) -> StationInfo:
        return self._info

    def stage(self) -> None:
        self.t = 0.0
        self.depth = 0.0
        self._last_read = -1

    def unstage(self) -> None:
        pass

    def now(self) -> float:
        return self.t

    def wait_until(self, t: float) -> None:
        self.t = max(self.t, t)

    def command(self, cmd: object) -> None:
        self.commands.append((self.t, cmd))
        if isinstance(cmd, DepthCommand):
            self.depth = cmd.depth_mm

    def stop(self) -> None:
        self.stops += 1
        self.depth = 0.0  # retract

    def tool_position_mm(self) -> np.ndarray | None:
        return self.position

    def read_frame(self) -> SensorFrame | None:
        if self.fail_read is not None:
            raise self.fail_read
        k = math.floor(min(self.t, self.frames_until) * self.rate_hz + 1e-9)
        if k <= self._last_read:
            return None
        self._last_read = k
        seq = k
        if self.skip_from is not None and k >= self.skip_from:
            seq += self.skip_by
        if self.backwards_at is not None and k >= self.backwards_at:
            seq -= 5
        force = self.k * max(self.depth, 0.0)
        resultant = math.nan if k == self.nan_at else force
        return SensorFrame(
            t=k / self.rate_hz,
            seq=seq,
            taxel_force=np.full(N_TAXELS, force / N_TAXELS),
            taxel_displacement=np.full(N_TAXELS, max(self.depth, 0.0)),
            activated=np.full(N_TAXELS, force > 0),
            resultant_force=resultant,
            ee_depth=self.depth + self.depth_offset,
        )

    def depth_commands(self) -> list[tuple[float, float]]:
        return [(t, c.depth_mm) for t, c in self.commands if isinstance(c, DepthCommand)]


LIMITS = SafetyLimits(max_force_n=10.0, max_depth_mm=8.0, max_speed_mm_s=20.0, watchdog_s=0.1)


def run(guard: GuardedStation, until: float, target: float | None = None, dt: float = 1e-3) -> None:
    """A 1 kHz loop: wait, read, command ``target`` (if given)."""
    t = guard.now()
    while t < until - 1e-12:
        t += dt
        guard.wait_until(t)
        guard.read_frame()
        if target is not None:
            guard.command(DepthCommand(target))


def staged(
    station: FakeStation | None = None, limits: SafetyLimits = LIMITS, **kw
) -> tuple[GuardedStation, FakeStation]:
    s = station or FakeStation()
    g = GuardedStation(s, limits, **kw)
    g.stage()
    return g, s


# ---- limits validation ---------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_force_n": 0.0},
        {"max_force_n": -1.0},
        {"max_force_n": math.nan},
        {"max_depth_mm": math.inf},
        {"max_speed_mm_s": 0},
        {"watchdog_s": -0.1},
        {"max_missed_frames": -1},
        {"max_missed_frames": 1.5},
        {"depth_tolerance_mm": -0.1},
        {"max_force_n": "10"},
        {"max_force_n": True},
    ],
)
def test_nonsense_limits_are_input_errors(kwargs):
    args = {"max_force_n": 10.0, "max_depth_mm": 5.0, **kwargs}
    with pytest.raises(InputError, match=next(iter(kwargs))):
        SafetyLimits(**args)


def test_workspace_box_validation_and_containment():
    with pytest.raises(InputError, match="below max_mm"):
        WorkspaceBox((0, 0, 0), (1, 1, 0))
    with pytest.raises(InputError, match="3 finite numbers"):
        WorkspaceBox((0, 0), (1, 1, 1))
    box = WorkspaceBox((0, 0, 0), (1, 2, 3))
    assert box.contains((1, 2, 3)) and box.contains((0.5, 1, 1))
    assert box.violation((0.5, 2.5, 1)).startswith("tool y = 2.50 mm outside")
    assert not box.contains((math.nan, 0, 0))


def test_guarded_station_is_a_station_and_records_its_limits():
    g, _ = staged()
    assert isinstance(g, Station)
    assert g.info.metadata["safety_limits"]["max_speed_mm_s"] == 20.0
    assert g.info.taxels.count == N_TAXELS


# ---- commands: clipping and rate limit ---------------------------------------------------


def test_depth_ramp_follows_max_speed_exactly():
    g, s = staged()
    g.command(DepthCommand(1.0))  # 1 mm at 20 mm/s: a 50 ms ramp in 1 ms steps
    g.wait_until(0.2)
    cmds = s.depth_commands()
    ts = np.array([c[0] for c in cmds])
    ds = np.array([c[1] for c in cmds])
    # Analytic ramp from depth 0 at t = 0: d(t) = min(1, v·t), sampled every 1 ms.
    np.testing.assert_allclose(ds, np.minimum(1.0, 20.0 * ts), atol=1e-9)
    np.testing.assert_allclose(np.diff(ts), 1e-3, atol=1e-12)
    assert ds[-1] == 1.0 and len(ds) == 50


def test_depth_commands_are_clipped_to_max_depth():
    g, s = staged()
    run(g, 1.0, target=50.0)
    ds = [d for _, d in s.depth_commands()]
    assert max(ds) == LIMITS.max_depth_mm
    assert g.commanded_depth_mm == LIMITS.max_depth_mm
    assert g.clipped_commands == 1000


def test_initial_depth_anchors_the_ramp():
    g, s = staged(initial_depth_mm=-5.0)
    g.command(DepthCommand(0.0))
    g.wait_until(1e-3)
    assert s.depth_commands() == [(1e-3, pytest.approx(-5.0 + 0.02))]


@settings(max_examples=60, deadline=None)
@given(
    ops=st.lists(
        st.tuples(
            st.floats(-10.0, 40.0, allow_nan=False),  # depth command
            st.floats(0.0, 0.05, allow_nan=False),  # wait after it
        ),
        min_size=1,
        max_size=30,
    ),
    ramp=st.sampled_from([5e-4, 1e-3, 2e-3]),
)
def test_rate_limit_is_never_exceeded(ops, ramp):
    limits = SafetyLimits(
        max_force_n=1e6,
        max_depth_mm=15.0,
        max_speed_mm_s=20.0,
        watchdog_s=10.0,
        max_missed_frames=10**6,
    )
    g, s = staged(FakeStation(stiffness_n_mm=0.0), limits, ramp_step_s=ramp)
    for depth, wait in ops:
        g.command(DepthCommand(depth))
        g.wait_until(g.now() + wait)
        g.read_frame()
    prev_t, prev_d = 0.0, 0.0
    for t, d in s.depth_commands():
        assert d <= limits.max_depth_mm
        assert abs(d - prev_d) <= limits.max_speed_mm_s * min(t - prev_t, ramp) + 1e-9
        prev_t, prev_d = t, d
    # Liveness: given time, the guard reaches the (clipped) last target.
    target = min(ops[-1][0], limits.max_depth_mm)
    g.wait_until(g.now() + 60.0 / limits.max_speed_mm_s)
    assert g.commanded_depth_mm == pytest.approx(target, abs=1e-9)


# ---- each limit trips with its reason -------------------------------------------------------


def expect_trip(g: GuardedStation, s: FakeStation, match: str, fn) -> SafetyStop:
    with pytest.raises(SafetyStop, match=match) as info:
        fn()
    assert s.stops == 1
    assert g.tripped and g.stop_reason == info.value.reason
    with pytest.raises(SafetyStop, match=match):  # no command gets through afterwards
        g.command(DepthCommand(0.0))
    return info.value


def test_force_limit_trips_on_the_frame_that_exceeds_it():
    g, s = staged(FakeStation(stiffness_n_mm=2.0))  # 10 N at 5 mm
    exc = expect_trip(
        g, s, r"resultant force 1\d\.\d+ N above max 10\.000 N", lambda: run(g, 2.0, target=7.0)
    )
    assert exc.reason.startswith("resultant force")
    # It tripped at the first frame above 10 N: depth 5 mm reached at 0.25 s, frames at 100 Hz.
    t_trip = s.t
    assert 0.25 < t_trip <= 0.25 + 0.011


def test_nan_in_a_frame_trips():
    s = FakeStation()
    s.nan_at = 7
    g, _ = staged(s)
    expect_trip(g, s, "non-finite resultant_force in frame 7", lambda: run(g, 1.0, target=0.5))


def test_measured_depth_above_max_trips():
    s = FakeStation(stiffness_n_mm=0.0)
    s.depth_offset = 0.5  # arm overshoots the commanded depth by 0.5 mm
    g, _ = staged(s)
    expect_trip(g, s, r"depth 8\.\d+ mm above max 8\.000 mm", lambda: run(g, 2.0, target=8.0))
    # Measured = commanded + 0.5 crosses 8.1 mm when the command passes 7.6 mm; frames come
    # every 10 ms, in which the ramp moves 0.2 mm.
    last = s.depth_commands()[-1][1]
    assert 7.6 < last <= 7.6 + 0.2 + 1e-9


def test_sequence_gap_trips_but_tolerated_gaps_pass():
    s = FakeStation()
    s.skip_from, s.skip_by = 20, 2  # two frames lost: within max_missed_frames = 2
    g, _ = staged(s)
    run(g, 0.5)
    assert not g.tripped
    s2 = FakeStation()
    s2.skip_from, s2.skip_by = 20, 3
    g2, _ = staged(s2)
    expect_trip(g2, s2, "3 frames missing between seq 19 and 23", lambda: run(g2, 0.5))


def test_sequence_going_backwards_trips():
    s = FakeStation()
    s.backwards_at = 10
    g, _ = staged(s)
    expect_trip(g, s, "frame sequence went backwards: 5 after 9", lambda: run(g, 0.5))


def test_watchdog_trips_when_frames_stop():
    s = FakeStation(rate_hz=60.0)
    s.frames_until = 0.5
    g, _ = staged(s)
    expect_trip(
        g,
        s,
        r"watchdog: no fresh sensor frame for 0\.10\d s \(limit 0\.100 s\)",
        lambda: run(g, 2.0, target=0.2),
    )
    last_frame_t = math.floor(0.5 * 60.0) / 60.0
    assert last_frame_t + 0.1 < s.t <= last_frame_t + 0.1 + 1e-3 + 1e-9


def test_watchdog_also_guards_commands_without_reads():
    g, s = staged()
    g.wait_until(0.2)  # frames arrived, but the loop never read one
    expect_trip(g, s, "watchdog", lambda: g.command(DepthCommand(0.1)))


def test_force_command_above_max_is_refused_and_not_forwarded():
    g, s = staged()
    run(g, 0.05)
    g.command(ForceCommand(4.0))
    assert isinstance(s.commands[-1][1], ForceCommand)
    n = len(s.commands)
    expect_trip(
        g,
        s,
        r"force command 12\.000 N refused: above max force 10\.000 N",
        lambda: g.command(ForceCommand(12.0)),
    )
    assert len(s.commands) == n


def test_workspace_violation_trips():
    limits = SafetyLimits(10.0, 8.0, workspace=WorkspaceBox((-10, -10, -10), (10, 10, 10)))
    s = FakeStation()
    s.position = np.array([0.0, 0.0, 5.0])
    g, _ = staged(s, limits)
    run(g, 0.1)
    s.position = np.array([0.0, 0.0, 12.0])
    expect_trip(g, s, r"tool z = 12\.00 mm outside workspace", lambda: run(g, 0.2))


def test_wrapped_station_fault_is_recorded_as_stop_reason():
    g, s = staged()
    s.fail_read = DeviceError("tactile: board disconnected")
    with pytest.raises(DeviceError):
        g.read_frame()
    assert g.stop_reason == "tactile: board disconnected"
    with pytest.raises(SafetyStop, match="board disconnected"):
        g.command(DepthCommand(0.0))


def test_stage_resets_a_trip():
    g, _ = staged(FakeStation(stiffness_n_mm=5.0))
    with pytest.raises(SafetyStop):
        run(g, 2.0, target=3.0)
    g.stage()
    assert not g.tripped and g.stop_reason is None
    run(g, 0.05, target=0.5)
