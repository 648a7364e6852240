"""The real rig as a :class:`~catchctl.devices.protocol.Station`: Paxini fingertip + Realman arm.

:class:`HardwareStation` is built from a :class:`~catchctl.devices.station_config.StationConfig`:

- ``stage()``: connect the arm (select and check the tool frame), connect the tactile
  board, planned move to the approach pose, zero the sensor there (average
  ``zero_frames`` frames at no contact, in the pressing orientation), start the CANFD
  servo; station time starts at 0;
- ``command(DepthCommand)``: the servo thread moves the tool along the pressing axis
  towards the depth at the CANFD period (speed, depth and workspace limited there too);
- ``wait_until(t)``: sleeps on ``time.monotonic()`` since stage, watching for faults;
- ``read_frame()``: the newest tactile frame (taxel forces in N in the layout's order,
  resultant, activated taxels) with ``ee_depth`` from the arm's state read each servo tick
  or, when a state read is too slow for the period, the depth last commanded to the arm
  (``ArmConfig.ee_depth_source``; the choice is in ``info.metadata``). There is no per-taxel
  displacement sensor: ``taxel_displacement`` is the rigid-tip estimate
  ``max(0, ee_depth − height)`` under each taxel;
- ``stop()``: slow stop and planned retract to the approach pose; after an arm fault the
  servo thread has already emergency-stopped the arm and no retract is attempted.

A tactile disconnect or timeout stops the arm (slow stop, retract) and raises
:class:`~catchctl.errors.DeviceError` from the next call; the reason stays in
:attr:`HardwareStation.stop_reason`. Wrap the station in
:class:`~catchctl.devices.safety.GuardedStation` for the controller-independent limits.
"""

from __future__ import annotations

import importlib.util
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from catchctl.core.commands import DepthCommand, ForceCommand
from catchctl.core.frames import SensorFrame
from catchctl.core.layouts import TaxelLayout
from catchctl.core.realtime import enter_real_time, leave_real_time
from catchctl.core.station import CHANNEL_RESULTANT, CHANNEL_TAXELS, StationInfo
from catchctl.devices.paxini import PaxiniTactile, SensorReading, TactileReading, resolve_layout
from catchctl.devices.realman import RealmanArm
from catchctl.devices.station_config import REALMAN_SDK_MODULE, StationConfig
from catchctl.errors import CatchctlError, DeviceError, InputError, SafetyStop
from catchctl.sensing.tare import activation

__all__ = [
    "HARDWARE_SDKS",
    "INSTALL_HARDWARE",
    "HardwareStation",
    "HealthReport",
    "SensorHealth",
    "check_station",
    "require_hardware_sdks",
]

HARDWARE_SDKS: dict[str, str] = {"paxini_sdk": "paxini-sdk", "Robotic_Arm": "robotic-arm"}
"""Import name → PyPI package of the SDKs the ``hardware`` extra installs."""

_FAULT_POLL_S = 0.005


INSTALL_HARDWARE = (
    "pip install -e \".[hardware]\" in a checkout (pip install 'catchctl[hardware]' from a "
    "package index)"
)
"""How to install the extra: a checkout is installed editable, so its extra is too."""


def require_hardware_sdks(
    purpose: str = "--device hardware", config: StationConfig | None = None
) -> None:
    """Check that the hardware SDKs are installed, without importing them.

    ``purpose`` names what needs them in the message (``--device hardware``,
    ``devices check``). With the station's ``config``, an arm whose ``[arm] sdk_module``
    is not Realman's SDK (the virtual rig's stand-in) does not need ``robotic-arm``.

    Raises
    ------
    DeviceError
        One line naming the extra to install and the missing packages.
    """
    missing = []
    sdks = dict(HARDWARE_SDKS)
    if config is not None and config.arm.sdk_module != REALMAN_SDK_MODULE:
        del sdks["Robotic_Arm"]
    for module, package in sdks.items():
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            missing.append(package)
    if missing:
        raise DeviceError(
            f"{purpose} needs the hardware SDKs (missing: {', '.join(missing)}): "
            + INSTALL_HARDWARE
        )


class HardwareStation:
    """The rig described by a station file.

    Parameters
    ----------
    config : StationConfig
        The parsed ``station.toml``.
    layout : TaxelLayout, optional
        Taxel layout; by default the project's layout for the configured sensor model.
    tactile : PaxiniTactile, optional
        Tactile device (tests pass one on an emulated board).
    arm : RealmanArm, optional
        Arm device (tests pass one over an SDK double).

    Attributes
    ----------
    stop_reason : str or None
        Why the station stopped itself (a device fault or a limit), None otherwise.
    sensor_readings : tuple of SensorReading
        With several sensors on the board (``[[tactile.sensors]]``): every sensor's part
        of the frame :meth:`read_frame` last returned (same timestamp); the frame itself
        is the press sensor's. Empty with one sensor.
    """

    def __init__(
        self,
        config: StationConfig,
        *,
        layout: TaxelLayout | None = None,
        tactile: PaxiniTactile | None = None,
        arm: RealmanArm | None = None,
    ) -> None:
        self.config = config
        if tactile is None or arm is None:
            require_hardware_sdks(config=config)
        self.layout = resolve_layout(config.tactile.sensor_model, layout)
        self.tactile = (
            tactile if tactile is not None else PaxiniTactile(config.tactile, self.layout)
        )
        self.arm = arm if arm is not None else RealmanArm(config.arm, config.limits)
        self.stop_reason: str | None = None
        self.sensor_readings: tuple[SensorReading, ...] = ()
        self._error: CatchctlError | None = None
        self._t0: float | None = None
        self._index0 = 0
        self._staged = False
        self._stopped = True
        self._real_time = False  # the interpreter's real-time settings are in force

    # ---- protocol -------------------------------------------------------------------

    @property
    def info(self) -> StationInfo:
        """The rig: channels, nominal rate, layout and what is recorded about it."""
        tc, ac = self.config.tactile, self.config.arm
        meta: dict[str, Any] = {
            "station_file": self.config.source,
            "tactile_board": tc.board,
            "tactile_port": tc.port,
            "tactile_baud": tc.baud,
            "sensor_model": tc.sensor_model,
            "tactile_module": self.tactile.module,
            "tactile_firmware": self.tactile.firmware,
            "newtons_per_count": tc.newtons_per_count,
            "activation_threshold_n": tc.activation_threshold_n,
            "arm_address": f"{ac.ip}:{ac.port}",
            "tool_frame": None if ac.tool is None else ac.tool.name,
            "approach_pose": list(ac.approach_pose),
            "press_axis": list(ac.press_axis),
            "contact_distance_mm": ac.contact_distance_mm,
            "canfd_period_s": ac.canfd_period_s,
            "high_follow": ac.high_follow,
            "ee_depth_source": self.arm.ee_depth_source,
            "arm_state_read_s": self.arm.state_read_s,
            "taxel_displacement": "rigid-tip estimate max(0, ee_depth - height)",
            "fingertip": "the real fingertip (no preset)",
            "ground_truth": "none: a rig measures only; FTE and CDE are as measured",
        }
        if tc.sensors:
            meta["tactile_sensors"] = [
                {"name": x.name, "module": x.module, "sensor_model": x.sensor_model}
                for x in tc.sensors
            ]
            meta["press_sensor"] = tc.press_sensor
        return StationInfo(
            name=self.config.name,
            channels=(CHANNEL_TAXELS, CHANNEL_RESULTANT),
            frame_rate_hz=tc.frame_rate_hz,
            taxels=self.layout,
            commands=(DepthCommand,),
            metadata=meta,
        )

    def stage(self) -> None:
        """Connect both devices, move to the approach pose, zero the sensor, start servoing."""
        if self._staged:
            self.unstage()
        self.stop_reason = None
        self._error = None
        # the servo and reader threads share the interpreter with the run loop: before
        # anything moves (core/realtime.py: the switch interval, the collector's heap)
        if not self._real_time:
            enter_real_time()
            self._real_time = True
        try:
            self.arm.connect()
            self.tactile.open()
            self.arm.move_to_approach()
            self.tactile.zero()
            self.arm.start_servo()
        except CatchctlError:
            self._abort_stage()
            raise
        except Exception as exc:
            self._abort_stage()
            raise DeviceError(f"staging the hardware failed: {exc}") from exc
        self._staged = True
        self._stopped = False
        self.tactile.take_latest()
        self._index0 = self.tactile.stats.frames
        self._t0 = time.monotonic()

    def _abort_stage(self) -> None:
        try:
            self.arm.stop_servo()
            if self.arm.connected and self.arm.fault is None:
                self.arm.slow_stop()
        except CatchctlError:
            pass
        finally:
            self._release()

    def unstage(self) -> None:
        """Stop if still moving, then disconnect both devices."""
        try:
            if self._staged and not self._stopped:
                self.stop()
        finally:
            self._staged = False
            self._release()

    def _release(self) -> None:
        """Disconnect both devices and give the interpreter its settings back."""
        self.tactile.close()
        self.arm.disconnect()
        if self._real_time:
            leave_real_time()
            self._real_time = False

    def now(self) -> float:
        """Seconds since the end of stage (``time.monotonic``)."""
        if self._t0 is None:
            return 0.0
        return time.monotonic() - self._t0

    def wait_until(self, t: float) -> None:
        """Sleep until station time ``t``, checking the devices every few ms."""
        self._check()
        while (remaining := t - self.now()) > 0:
            time.sleep(min(remaining, _FAULT_POLL_S))
            self._check()

    def read_frame(self) -> SensorFrame | None:
        """The newest tactile frame not yet read, or None."""
        self._check()
        r = self.tactile.take_latest()
        if r is None or self._t0 is None or r.t_mono < self._t0 or r.index < self._index0:
            return None  # frames before t = 0 belong to zeroing
        self.sensor_readings = r.sensors
        return self._frame(r)

    def command(self, cmd: DepthCommand | ForceCommand) -> None:
        """Servo the tool towards a depth below first contact."""
        self._check()
        if not isinstance(cmd, DepthCommand):
            raise InputError(
                f"the hardware station takes DepthCommand only, not {type(cmd).__name__} "
                "(the arm is position-controlled)"
            )
        if not self._staged or self._stopped:
            raise DeviceError("hardware station is not staged (or has been stopped)")
        self.arm.set_target_depth(cmd.depth_mm)

    def stop(self) -> None:
        """Slow stop and retract to the approach pose; safe to call at any time and twice."""
        if self._stopped:
            return
        self._stopped = True
        self.arm.stop_servo()
        if not self.arm.connected or self.arm.fault is not None:
            return  # after a fault the arm is emergency-stopped: no planned move
        self.arm.slow_stop()
        self.arm.move_to_approach()

    def tool_position_mm(self) -> np.ndarray | None:
        """Tool point in the work frame, mm (for the workspace check)."""
        return self.arm.tool_position_mm() if self._staged else None

    # ---- internals ------------------------------------------------------------------

    def _frame(self, r: TactileReading) -> SensorFrame:
        depth = self.arm.ee_depth_mm()
        force = r.taxel_force_n
        return SensorFrame(
            t=r.t_mono - (self._t0 or 0.0),
            seq=r.index - self._index0,
            taxel_force=force,
            taxel_displacement=np.maximum(
                0.0, depth - np.asarray(self.layout.heights_mm, dtype=float)
            ),
            activated=activation(force, self.config.tactile.activation_threshold_n),
            resultant_force=float(r.resultant_n),
            ee_depth=float(depth),
        )

    def _check(self) -> None:
        """Raise (after stopping safely) if a device has faulted."""
        if self._error is not None:
            raise self._error
        if not self._staged:
            return
        if self.arm.fault is not None:
            self._fail(DeviceError(f"{self.arm.fault}; arm emergency-stopped"), retract=False)
        if self.tactile.fault is not None:
            self._fail(DeviceError(f"tactile: {self.tactile.fault}; arm stopped and retracted"))
        if self.arm.safety_event is not None:
            self._fail(SafetyStop(f"{self.arm.safety_event}; arm stopped and retracted"))

    def _fail(self, error: CatchctlError, *, retract: bool = True) -> None:
        reason = str(error)
        try:
            if retract:
                self.stop()
            else:
                self._stopped = True
                self.arm.stop_servo()
        except CatchctlError as exc:
            reason = f"{reason} (stopping failed: {exc})"
            error = type(error)(reason)
        self.stop_reason = reason
        self._error = error
        raise error


# ---- health check ---------------------------------------------------------------------


@dataclass
class SensorHealth:
    """One sensor of a board with several (``[[tactile.sensors]]``), as checked.

    Attributes
    ----------
    name, module : str
        The station's name for it and its module slot.
    points : int
        Taxels the board sends for it.
    frames : int
        Frames that carried it (every valid board frame does).
    frame_rate_hz : float or None
        Its rate: those frames over their arrival span, Hz.
    resultant_mean_n, resultant_std_n : float or None
        Its resultant at rest (no zeroing), N: offset and noise.
    saturated_taxels : int
        Taxels at the board's full scale (255 counts) at rest: a stuck or overloaded taxel.
    press : bool
        Whether a press uses this sensor (``press_sensor``).
    """

    name: str
    module: str
    points: int = 0
    frames: int = 0
    frame_rate_hz: float | None = None
    resultant_mean_n: float | None = None
    resultant_std_n: float | None = None
    saturated_taxels: int = 0
    press: bool = False


@dataclass
class HealthReport:
    """What ``catchctl devices check`` found.

    Attributes
    ----------
    station : str
        Station name and file.
    tactile : str
        Board kind and port.
    frames_requested, frames_received : int
        Frames asked for and got.
    frame_rate_hz : float or None
        Measured frame rate (valid frames over their arrival span).
    nominal_rate_hz : float
        Configured rate.
    checksum_errors, frame_errors, device_errors, timeouts : int
        Skipped frames and unanswered requests while reading.
    firmware, module : str or None
        Board firmware and module slot.
    resultant_mean_n, resultant_std_n : float or None
        Resultant at rest (no zeroing), N: offset and noise.
    arm : str
        Controller address.
    arm_pose : list of float or None
        Tool pose (x, y, z mm; rx, ry, rz rad).
    arm_joints_deg : list of float or None
        Joint angles.
    arm_errors : list of str
        Controller error codes.
    state_read_ms : float or None
        Median duration of a state read, ms.
    sensors : list of SensorHealth
        Each sensor of a board with several; empty with one.
    wire_rate_hz : float or None
        High-speed board: the most frames a second its baud carries for its frame
        length (every active module); a nominal rate above it is a problem.
    moved : bool
        Whether the check moved the arm (``move=True``).
    move_error_mm : float or None
        Distance between the approach pose and where the arm got to, mm.
    problems : list of str
        Everything that is wrong, one line each.
    """

    station: str
    tactile: str
    arm: str
    frames_requested: int
    nominal_rate_hz: float
    frames_received: int = 0
    frame_rate_hz: float | None = None
    checksum_errors: int = 0
    frame_errors: int = 0
    device_errors: int = 0
    timeouts: int = 0
    firmware: str | None = None
    module: str | None = None
    resultant_mean_n: float | None = None
    resultant_std_n: float | None = None
    arm_pose: list[float] | None = None
    arm_joints_deg: list[float] | None = None
    arm_errors: list[str] = field(default_factory=list)
    state_read_ms: float | None = None
    sensors: list[SensorHealth] = field(default_factory=list)
    wire_rate_hz: float | None = None
    moved: bool = False
    move_error_mm: float | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when nothing is wrong."""
        return not self.problems


def check_station(
    config: StationConfig,
    n_frames: int = 60,
    move: bool = False,
    *,
    layout: TaxelLayout | None = None,
    tactile: PaxiniTactile | None = None,
    arm: RealmanArm | None = None,
) -> HealthReport:
    """Check a rig without running anything: frame rate, frame errors, arm state.

    The arm does not move unless ``move=True`` (then: a planned move to the approach pose
    and a short CANFD hold there; the arm stays at the approach pose).

    Parameters
    ----------
    config : StationConfig
        The station file.
    n_frames : int
        Tactile frames to read.
    move : bool
        Allow the arm to move.
    layout, tactile, arm
        As for :class:`HardwareStation` (tests pass doubles).

    Returns
    -------
    HealthReport
        Device failures are listed in ``problems``, not raised.

    Raises
    ------
    DeviceError
        If the hardware SDKs are not installed.
    """
    if n_frames < 2:
        raise InputError(f"n_frames must be at least 2, got {n_frames}")
    if tactile is None or arm is None:
        require_hardware_sdks(config=config)
    tc, ac = config.tactile, config.arm
    report = HealthReport(
        station=f"{config.name} ({config.source})",
        tactile=f"{tc.board} board on {tc.port} @ {tc.baud} baud",
        arm=f"Realman at {ac.ip}:{ac.port}",
        frames_requested=n_frames,
        nominal_rate_hz=tc.frame_rate_hz,
    )
    try:
        lay = resolve_layout(tc.sensor_model, layout)
    except DeviceError as exc:
        report.problems.append(str(exc))
        return report
    _check_tactile(report, tactile if tactile is not None else PaxiniTactile(tc, lay), n_frames)
    _check_arm(report, arm if arm is not None else RealmanArm(ac, config.limits), move)
    return report


def _check_tactile(report: HealthReport, dev: PaxiniTactile, n_frames: int) -> None:
    cfg = dev.config
    try:
        dev.open()
        report.firmware, report.module = dev.firmware, dev.module
        # None: the serial converter board (or a tactile double) has no line rate
        wire = report.wire_rate_hz = getattr(dev, "wire_rate_hz", None)
        if wire is not None and cfg.frame_rate_hz > wire:
            report.problems.append(
                f"tactile: [tactile] frame_rate_hz = {cfg.frame_rate_hz:g} is more than the "
                f"{wire:.1f} frames/s that {cfg.baud} baud carries for this board's "
                "frame (every active module); lower the board's auto-push rate"
            )
        timeout = 2.0 * n_frames / cfg.frame_rate_hz + 1.0
        try:
            rs = dev.wait_readings(n_frames, timeout)
        except DeviceError as exc:
            report.problems.append(str(exc))
            rs = []
        st = dev.stats
        report.checksum_errors, report.frame_errors = st.checksum_errors, st.frame_errors
        report.device_errors, report.timeouts = st.device_errors, st.timeouts
        report.frames_received = len(rs) if rs else st.frames
        if len(rs) >= 2:
            span = rs[-1].t_mono - rs[0].t_mono
            report.frame_rate_hz = (len(rs) - 1) / span if span > 0 else None
            res = np.array([r.resultant_counts for r in rs]) * cfg.newtons_per_count
            report.resultant_mean_n, report.resultant_std_n = float(res.mean()), float(res.std())
            if report.frame_rate_hz is not None and report.frame_rate_hz < 0.8 * cfg.frame_rate_hz:
                report.problems.append(
                    f"tactile frame rate {report.frame_rate_hz:.1f} Hz is below 80 % of the "
                    f"nominal {cfg.frame_rate_hz:.1f} Hz"
                )
        _check_sensors(report, dev, rs)
        n_err = st.errors
        if n_err and n_err > 0.05 * max(st.frames, 1):
            report.problems.append(
                f"tactile: {n_err} bad frames/requests for {st.frames} good ones"
            )
    except CatchctlError as exc:
        report.problems.append(str(exc))
    finally:
        dev.close()


def _check_sensors(report: HealthReport, dev: PaxiniTactile, rs: list[TactileReading]) -> None:
    """Per-sensor rate and health from the readings of a board with several sensors."""
    cfg = dev.config
    for i, slot in enumerate(cfg.sensors):
        h = SensorHealth(slot.name, slot.module, press=slot.name == cfg.press_sensor)
        parts = [r.sensors[i] for r in rs if len(r.sensors) > i]
        h.points = dev.layouts[slot.name].count
        h.frames = len(parts)
        if len(parts) >= 2:
            span = rs[-1].t_mono - rs[0].t_mono
            h.frame_rate_hz = (len(parts) - 1) / span if span > 0 else None
            res = np.array([p.resultant_counts for p in parts]) * cfg.newtons_per_count
            h.resultant_mean_n, h.resultant_std_n = float(res.mean()), float(res.std())
            h.saturated_taxels = int(np.count_nonzero(parts[-1].counts >= 255))
        if h.saturated_taxels:
            report.problems.append(
                f"tactile sensor '{slot.name}' ({slot.module}): {h.saturated_taxels} taxels at "
                "full scale (255 counts) at rest"
            )
        report.sensors.append(h)


def _check_arm(report: HealthReport, arm: RealmanArm, move: bool) -> None:
    try:
        arm.connect()
        arm.measure_state_read()
        state = arm.read_state()
        report.state_read_ms = None if arm.state_read_s is None else 1000.0 * arm.state_read_s
        report.arm_pose = [*state.position_mm.tolist(), *state.euler_rad.tolist()]
        report.arm_joints_deg = list(state.joint_deg)
        report.arm_errors = list(state.error_codes)
        if state.error_codes:
            report.problems.append(f"arm: controller reports errors {list(state.error_codes)}")
        if move and not state.error_codes:
            report.moved = True
            arm.move_to_approach()
            arm.start_servo()
            time.sleep(max(0.2, 20 * arm.config.canfd_period_s))  # hold the pose via CANFD
            arm.stop_servo()
            if arm.fault is not None:
                report.problems.append(arm.fault)
            reached = arm.read_state().position_mm
            target = arm.geometry.position_mm(arm.geometry.approach_depth_mm)
            report.move_error_mm = float(np.linalg.norm(reached - target))
            if not math.isfinite(report.move_error_mm) or report.move_error_mm > 1.0:
                report.problems.append(
                    f"arm: approach pose missed by {report.move_error_mm:.2f} mm"
                )
    except CatchctlError as exc:
        report.problems.append(str(exc))
    finally:
        arm.disconnect()
