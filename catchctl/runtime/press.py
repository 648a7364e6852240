"""``catchctl press``: the dual-loop controller on a station, logged to MCAP, with a report.

Writes ``<out>/<run-id>/`` with ``run.mcap`` (the ROS 2 MCAP log, the report attached),
``report.png`` and ``summary.json`` (FTE and CDE at the sample times, the stop reason).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import catchctl
from catchctl.analysis.metrics import hull_area
from catchctl.analysis.run_metrics import TruthArrays
from catchctl.control.gains import AdmittanceGains, parse_gains
from catchctl.control.press_controller import (
    ControlOutput,
    PressController,
    PressTargets,
    force_profile,
)
from catchctl.core.files import atomic_write_bytes, atomic_write_text
from catchctl.core.frames import SensorFrame
from catchctl.core.layouts import TaxelLayout
from catchctl.core.progress import Progress
from catchctl.devices.safety import GuardedStation
from catchctl.errors import InputError, OutputError
from catchctl.materials import resolve_material
from catchctl.model.material import Material, Theta
from catchctl.model.templates import parse_template
from catchctl.recording import schemas
from catchctl.recording.live import live_server
from catchctl.recording.writer import RunRecorder
from catchctl.runtime.blas import single_blas_thread
from catchctl.runtime.checks import check_float
from catchctl.runtime.engine import OutcomeView, RunOutcome, close_log
from catchctl.runtime.hull_log import HullLog
from catchctl.runtime.live_options import check_live
from catchctl.runtime.plausible import check_material, check_theta
from catchctl.runtime.press_config import (
    DEFAULT_GAINS,
    DEFAULT_MATERIAL,
    MAX_DURATION_S,
    MAX_NOISE_N,
    PressConfig,
    check_press_config,
)
from catchctl.runtime.run_loop import run_press_loop
from catchctl.runtime.signals import deferred_signals
from catchctl.runtime.stations import (
    activation_threshold,
    crosstalk_fraction,
    guarded,
    make_station,
    station_limits,
)
from catchctl.sensing.sensor_model import SensorModel
from catchctl.units import UNITS

if TYPE_CHECKING:
    import pandas as pd

    from catchctl.analysis.press_trace import PressTrace
    from catchctl.analysis.report_areas import AreaFitInputs, UnfittedTrace
    from catchctl.analysis.report_worker import ReportWorker

__all__ = [
    "DEFAULT_GAINS",
    "DEFAULT_MATERIAL",
    "MAX_DURATION_S",
    "MAX_NOISE_N",
    "REPORT_AREA_HZ",
    "PressConfig",
    "PressResult",
    "new_run_id",
    "run_press",
]

CONTROL_LOG_EVERY = 10
"""Controller topics are logged at 100 Hz (every 10th 1 kHz step)."""


@dataclass(frozen=True)
class PressResult(OutcomeView):
    """Where a press went and how it did: ``summary.json`` as typed attributes.

    Attributes
    ----------
    run_dir : Path
        ``<out>/<run-id>/``: ``run.mcap``, ``report.png``, ``summary.json``.
    outcome : RunOutcome
        How the run ended (``completed``, ``stop_reason``, ``duration_s`` are its).
    run_id, material, device, profile : str
        As run.
    target_force_n : float
        The nominal target force, N.
    theta_used : Theta
        θ̂ the controller used, and ``theta_source`` where it came from.
    gains : AdmittanceGains
        (λ1, λ2).
    seed : int
        The run's seed.
    samples : list of dict
        FTE and CDE at the sample times: the rows of
        :func:`~catchctl.analysis.run_metrics.sample_metrics`, which ``analyze``
        recomputes from the log.
    metrics_against : str
        Whether the samples hold metrics against the plant's truth too.
    fingertip : str or None
        The simulated fingertip's preset (None on a rig or a replay).
    warnings : list of str
        What the command warns about (before the summary).
    extra_metadata : dict
        Keys a batch adds to the run (``PressConfig.extra_metadata``), last in the summary.
    units, catchctl_version
        The unit system and the version that ran the press.
    """

    run_dir: Path
    outcome: RunOutcome
    run_id: str
    material: str
    device: str
    target_force_n: float
    profile: str
    theta_used: Theta
    theta_source: str
    gains: AdmittanceGains
    seed: int
    samples: list[dict[str, Any]]
    metrics_against: str
    fingertip: str | None
    warnings: list[str] = field(default_factory=list)
    extra_metadata: dict[str, Any] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=lambda: dict(UNITS))
    catchctl_version: str = catchctl.__version__
    series: dict[str, np.ndarray] = field(default_factory=dict, repr=False, compare=False)
    """The columns of :meth:`to_pandas` (:data:`~catchctl.analysis.run_series.SERIES_COLUMNS`)."""

    def to_dict(self) -> dict[str, Any]:
        """``summary.json`` (and ``catchctl press --json``), key for key."""
        return {
            "run_id": self.run_id,
            "material": self.material,
            "device": self.device,
            "target_force_n": self.target_force_n,
            "profile": self.profile,
            "completed": self.completed,
            "stop_reason": self.stop_reason,
            "duration_s": self.duration_s,
            "theta_used": self.theta_used.to_dict(),
            "theta_source": self.theta_source,
            "gains": [self.gains.lambda1, self.gains.lambda2],
            "seed": self.seed,
            "samples": self.samples,
            "metrics_against": self.metrics_against,
            "fingertip": self.fingertip,
            "units": self.units,
            "catchctl_version": self.catchctl_version,
            "warnings": self.warnings,
            **self.extra_metadata,
        }

    def to_pandas(self) -> pd.DataFrame:
        """The press's time series, one row per logged control sample (100 Hz).

        Columns :data:`~catchctl.analysis.run_series.SERIES_COLUMNS`: ``t_s``, the
        controller's target, the force it used, its reference and commanded depth, the
        admittance output and boundary value, and from the latest sensor frame the
        end-effector depth and (simulation) the plant's true resultant, NaN otherwise.
        :func:`catchctl.analysis.logs.read_control_series` reads the same table back
        from ``run.mcap``.
        """
        import pandas as pd

        from catchctl.analysis.run_series import SERIES_COLUMNS

        return pd.DataFrame({name: self.series[name] for name in SERIES_COLUMNS})


def new_run_id(material: str, seed: int) -> str:
    """``press-<material>-<UTC time>-s<seed>``."""
    return f"press-{material}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-s{seed}"


#: Rate at which the press report's sub-taxel area traces are fitted, Hz (each fit takes
#: milliseconds; docs/sensing.md, "Contact area").
REPORT_AREA_HZ = 10.0


class _Trace:
    """Keeps what the report and the metrics need, and the reference on the taxels.

    At every frame it asks the planner for the reference of the target at that instant
    and samples it on the taxels (noise-free), so the log carries the reference that
    ``analyze`` needs to recompute CDE. Taxel values are kept as float32, exactly as
    the log stores them, so that ``analyze`` reproduces the summary's numbers.
    """

    def __init__(self, layout: TaxelLayout, controller: PressController, grid_sensor: SensorModel):
        self.layout = layout
        self.controller = controller
        self.sensor = grid_sensor
        self.yz = np.asarray(layout.positions_mm, dtype=float)
        self.frames: list[SensorFrame] = []
        self.reference: list[tuple[float, np.ndarray, np.ndarray, float]] = []
        self.controls: list[ControlOutput] = []  # every CONTROL_LOG_EVERY-th step's
        self.recorder: RunRecorder | None = None
        self.hulls: HullLog | None = None  # CDE's contact hulls to the log, every frame
        self.frame_period_s = 0.0
        self.crosstalk = 0.0  # the fingertip model's, for the measured sub-taxel area
        # a fingertip of several: its own /catchctl/finger<i>/… (schemas.topic_namer)
        self.topic = schemas.topic_namer(None)
        # a fingertip of several: the coupled plan's reference, sampled where it sits
        self.plan_reference: Callable[[float], Any] = controller.planner.plan
        self.centre_yz: tuple[float, float] | None = None  # None: the array at the centre
        self._last_reference: tuple[float, tuple[Any, ...]] | None = None

    def on_frame(self, frame: SensorFrame) -> None:
        target = self.controller.targets.profile(frame.t)
        ref, defo, active, area, force = self._reference(target)
        # both lists together, so that an interrupt cannot leave them of unequal length
        self.frames.append(frame)
        self.reference.append((target, defo, active, area, force))
        if self.recorder is not None:
            self.recorder.write(
                self.topic(schemas.TOPIC_REFERENCE),
                frame.t,
                target_force=target,
                reference_depth=ref.depth_mm,
                reference_area=area,
                point_y=self.yz[:, 0],
                point_z=self.yz[:, 1],
                point_deformation=defo,
                point_index=np.asarray(self.layout.indices),
                point_activated=active,
                point_force=force,
            )
            if self.hulls is not None:
                self.hulls.write(frame.t, active, frame.activated)

    def _reference(self, target: float) -> tuple[Any, np.ndarray, np.ndarray, float, np.ndarray]:
        """The planner's reference of ``target`` on the taxels: (plan, deformation,
        activation, grid contact area, taxel forces). The plan is a function of the
        target alone, so a target held from the last frame (a step profile's plateau:
        most of a press) reuses it instead of planning and sampling it again."""
        last = self._last_reference
        if last is not None and last[0] == target:
            return last[1]
        ref = self.plan_reference(target)
        at = () if self.centre_yz is None else (self.centre_yz,)
        force = self.sensor.taxel_forces(ref.face_traction, *at).astype(np.float32)
        active = force > self.sensor.threshold_n
        defo = self.sensor.taxel_displacements(ref.face, *at).astype(np.float32)
        # the reference's contact area on the grid: the definition of the plant's truth
        grid = self.sensor.grid
        area = float(np.count_nonzero(ref.contact & grid.mask) * grid.cell_area)
        out = (ref, defo, active, area, force)
        self._last_reference = (target, out)
        return out

    def on_control(self, out: ControlOutput) -> None:
        self.controls.append(out)

    def truth(self) -> TruthArrays | None:
        """The plant's truth per frame (float32 as logged), or None off the simulator."""
        f = self.frames
        if not f or any(x.truth is None for x in f):
            return None
        n = self.layout.count
        return TruthArrays(
            force_n=np.array([x.truth.resultant_force for x in f]),  # type: ignore[union-attr]
            area_mm2=np.array([x.truth.contact_area for x in f]),  # type: ignore[union-attr]
            taxel_force_n=np.array(
                [x.truth.taxel_force.astype(np.float32) for x in f]  # type: ignore[union-attr]
            ).reshape(len(f), n),
            taxel_displacement_mm=np.array(
                [x.truth.taxel_displacement.astype(np.float32) for x in f]  # type: ignore[union-attr]
            ).reshape(len(f), n),
            reference_area_mm2=np.array([r[3] for r in self.reference]),
        )

    def metrics(self, times: Sequence[float]) -> list[dict[str, Any]]:
        """The sample rows (FTE, CDE, areas; against the truth in simulation)."""
        from catchctl.analysis.run_metrics import sample_metrics

        return sample_metrics(self.run_arrays(), times, self.truth())

    def run_arrays(self) -> Any:
        """The run's per-frame arrays as :mod:`catchctl.analysis.run_metrics` reads them."""
        f = self.frames
        n = self.layout.count
        # imported here, not at the top: a refused press never pays for matplotlib and
        # scipy.spatial, so bad input is answered at once
        from catchctl.analysis.run_metrics import RunArrays

        return RunArrays(
            frame_t=np.array([x.t for x in f]),
            force_n=np.array([x.resultant_force for x in f]),
            taxel_displacement_mm=np.array(
                [x.taxel_displacement.astype(np.float32) for x in f]
            ).reshape(len(f), n),
            activated=np.array([x.activated for x in f]).reshape(len(f), n),
            target_force_n=np.array([r[0] for r in self.reference]),
            reference_displacement_mm=np.array([r[1] for r in self.reference]).reshape(len(f), n),
            reference_activated=np.array([r[2] for r in self.reference]).reshape(len(f), n),
            taxel_yz_mm=self.yz,
            taxel_index=np.asarray(self.layout.indices),
            taxel_force_n=np.array([x.taxel_force.astype(np.float32) for x in f]).reshape(
                len(f), n
            ),
            reference_taxel_force_n=np.array([r[4] for r in self.reference]).reshape(len(f), n),
            taxel_area_mm2=np.asarray(self.layout.areas_mm2, dtype=float),
            threshold_n=self.sensor.threshold_n,
            frame_period_s=self.frame_period_s,
            crosstalk=self.crosstalk,
        )

    def series(self) -> dict[str, np.ndarray]:
        """The columns of :meth:`PressResult.to_pandas`: every logged control sample with
        the latest frame's end-effector depth and true resultant."""
        from catchctl.analysis.run_series import at_control_samples

        c = self.controls
        control = {
            "t_s": np.array([x.t for x in c], dtype=float),
            "target_force_n": np.array([x.target_force_n for x in c], dtype=float),
            "measured_force_n": np.array([x.measured_force_n for x in c], dtype=float),
            "reference_depth_mm": np.array([x.reference_depth_mm for x in c], dtype=float),
            "command_depth_mm": np.array([x.command_depth_mm for x in c], dtype=float),
            "admittance_mm": np.array([x.admittance_mm for x in c], dtype=float),
            "boundary_mm": np.array([x.boundary_mm for x in c], dtype=float),
        }
        truth = self.truth()
        frames = {
            "ee_depth_mm": np.array([x.ee_depth for x in self.frames], dtype=float),
            "true_force_n": None if truth is None else truth.force_n,
        }
        return at_control_samples(control, np.array([x.t for x in self.frames]), frames)

    def fit_inputs(self) -> AreaFitInputs:
        """What the report's sub-taxel fits need besides the forces (known at the start)."""
        from catchctl.analysis.report_areas import AreaFitInputs

        return AreaFitInputs(
            taxel_yz_mm=self.yz,
            taxel_area_mm2=np.asarray(self.layout.areas_mm2, dtype=float),
            threshold_n=float(self.sensor.threshold_n),
            crosstalk=float(self.crosstalk),
            frame_period_s=float(self.frame_period_s),
            rate_hz=REPORT_AREA_HZ,
        )

    def _hull_areas(self) -> np.ndarray:
        """The hull area of each frame's activated taxels; a set of activated taxels
        seen before (most frames of a held force) reuses its hull."""
        seen: dict[bytes, float] = {}
        out = np.empty(len(self.frames))
        for k, x in enumerate(self.frames):
            active = np.asarray(x.activated, dtype=bool)
            key = active.tobytes()
            if key not in seen:
                seen[key] = hull_area(self.yz[active])
            out[k] = seen[key]
        return out

    def arrays(self) -> PressTrace:
        """The report's arrays, the sub-taxel area traces fitted here."""
        from catchctl.analysis.report_areas import fill_areas

        return fill_areas(self.unfitted_arrays())

    def unfitted_arrays(self) -> UnfittedTrace:
        """The report's arrays without the sub-taxel area traces, and what fitting them
        needs: the report's worker fits them (:mod:`catchctl.analysis.report_areas`)."""
        from catchctl.analysis.press_trace import PressTrace
        from catchctl.analysis.report_areas import UnfittedTrace

        f, c = self.frames, self.controls
        truth = self.truth()
        trace = PressTrace(
            frame_t=np.array([x.t for x in f]),
            force_n=np.array([x.resultant_force for x in f]),
            ee_depth_mm=np.array([x.ee_depth for x in f]),
            hull_area_mm2=self._hull_areas(),
            subtaxel_area_mm2=np.zeros(0),
            true_force_n=None if truth is None else truth.force_n,
            true_area_mm2=None if truth is None else truth.area_mm2,
            max_deformation_mm=np.array([float(np.max(x.taxel_displacement)) for x in f]),
            taxel_force_n=np.array([x.taxel_force for x in f]).reshape(len(f), -1),
            taxel_yz_mm=self.yz,
            control_t=np.array([x.t for x in c]),
            target_force_n=np.array([x.target_force_n for x in c]),
            reference_depth_mm=np.array([x.reference_depth_mm for x in c]),
            reference_area_mm2=np.array([r[3] for r in self.reference]),
            reference_subtaxel_area_mm2=np.zeros(0),
            command_depth_mm=np.array([x.command_depth_mm for x in c]),
        )
        ref_force = np.array([r[4] for r in self.reference]).reshape(len(f), -1)
        return UnfittedTrace(trace, ref_force, self.fit_inputs())


class _Log:
    """Records commands and controller state to the run's MCAP log (the plan records them
    at 100 Hz; the engine writes the frames and the stop)."""

    def __init__(self, recorder: RunRecorder, topic: Callable[[str], str] | None = None) -> None:
        self.recorder = recorder
        # a fingertip of several: /catchctl/finger<i>/… (schemas.topic_namer)
        self.topic = topic or schemas.topic_namer(None)

    def on_control(self, out: ControlOutput) -> None:
        r, t, topic = self.recorder, out.t, self.topic
        r.write(topic(schemas.TOPIC_DEPTH_COMMAND), t, depth=out.command_depth_mm)
        r.write(
            topic(schemas.TOPIC_ERROR),
            t,
            force_error=out.target_force_n - out.measured_force_n,
            depth_error=out.reference_depth_mm - out.command_depth_mm,
        )
        r.write(
            topic(schemas.TOPIC_CONTROLLER),
            t,
            mode="press",
            commanded_depth=out.command_depth_mm,
            measured_force=out.measured_force_n,
            admittance_output=out.admittance_mm,
            boundary_value=out.boundary_mm,
        )


def _theta_for(cfg: PressConfig, material: Material) -> tuple[Theta, str, list[str], float | None]:
    """θ̂ for the controller, where it came from, warnings about it, and the contact layer
    ``h`` the controller's model uses (None under the face-traction reading)."""
    if cfg.theta_override is not None:
        return cfg.theta_override, "given", [], material.contact_layer_mm
    if cfg.calibration is not None:
        from catchctl.runtime.calibration_file import read_calibration

        record = read_calibration(cfg.calibration)
        if record.material != material.name:
            raise InputError(
                f"{cfg.calibration}: calibration is for {record.material}, not {material.name}"
            )
        calibrated = "traction" if record.contact_layer_mm is None else "contact-layer"
        if calibrated != material.reading:
            raise InputError(
                f"{cfg.calibration}: calibrated for the {calibrated} reading of the PDE, but "
                f"the plant model is the {material.reading} reading (docs/model.md §1); "
                "run catchctl calibrate again"
            )
        warnings = []
        if not record.trustworthy:
            warnings.append(
                f"{cfg.calibration} is marked not trustworthy (its data were not "
                "persistently exciting): θ̂ may be far off"
            )
        return (
            record.theta,
            f"calibration {cfg.calibration}",
            warnings,
            record.contact_layer_mm,
        )
    return material.theta, "material library", [], material.contact_layer_mm


def _replayed_material(cfg: PressConfig) -> str | None:
    """The material of the log a replay plays back (None when not replaying)."""
    if cfg.device != "replay" or cfg.replay is None:
        return None
    from catchctl.recording.reader import open_run

    material = open_run(cfg.replay).run.get("material")
    return str(material) if material else None


def _check_force_limit(target_peak: float, max_force: float, what: str) -> None:
    """Refuse a target whose peak is above the maximum force, before anything moves."""
    if target_peak > max_force:
        raise InputError(
            f"--target-force: the target reaches {target_peak:g} N, above the maximum force "
            f"of {what} ({max_force:g} N); allowed: a target force in (0, {max_force:g}] N"
        )


def _profile_peak(profile: Any, duration_s: float) -> float:
    """The largest target force over the run (a sine profile exceeds its nominal target)."""
    # 1 ms steps, at most 20 000 samples (a sine's peak is then missed by < 0.03 %)
    step = max(1e-3, duration_s / 20_000)
    t = np.arange(0.0, duration_s + step, step)
    return float(max(profile(float(x)) for x in t))


def _controller(
    material: Material,
    theta: Theta,
    theta_source: str,
    template: Any,
    gains: Any,
    targets: Any,
    contact_layer_mm: float | None,
) -> PressController:
    """The press controller; numerics it cannot handle become a message naming θ's source."""
    try:
        return PressController(
            material.sample.grid(),
            theta,
            template,
            gains,
            targets,
            contact_layer_mm=contact_layer_mm,
        )
    except InputError as exc:
        if "boundary kernel" not in str(exc):
            raise
        # the kernel's own advice ("refine the depth grid") is no option of press
        where = (
            f"{material.source} [{material.name}] theta"
            if theta_source == "material library"
            else f"{theta_source} [theta]"
        )
        raise InputError(
            f"{where}: epsilon = {theta.epsilon:g} with lambda = {theta.lam:g} cannot be "
            f"controlled on the sample's depth grid ({str(exc).split('; refine')[0]})"
        ) from None


@dataclass
class _Press:
    """A press that passed every check: what it runs on and with."""

    material: Material
    tip: Any
    theta: Theta
    theta_source: str
    warnings: list[str]
    gains: Any
    template: Any
    target: float
    controller: PressController
    device: Any
    station: GuardedStation


def _material_for(cfg: PressConfig) -> Material:
    """The material pressed: ``--material``, else the replayed log's, else the default."""
    replayed = _replayed_material(cfg)
    material = resolve_material(cfg.material or replayed or DEFAULT_MATERIAL, cfg.material_files)
    if replayed is not None and material.name != replayed:
        raise InputError(f"{cfg.replay}: the log is a run on {replayed}, not {material.name}")
    check_material(material)
    return material


def _target_profile(cfg: PressConfig, material: Material) -> tuple[float, Any, float]:
    """The nominal target force, its profile over time and the profile's peak, N; a
    target above the material's maximum force is refused."""
    if isinstance(cfg.target_force_n, tuple | list):  # one per fingertip, one fingertip
        cfg = dataclasses.replace(cfg, target_force_n=float(cfg.target_force_n[0]))
    if cfg.finger_target_forces_n:
        cfg = dataclasses.replace(cfg, target_force_n=float(cfg.finger_target_forces_n[0]))
    if cfg.target_force_n is not None:
        check_float(
            "--target-force",
            cfg.target_force_n,
            0.0,
            material.limits.max_force_n,
            lo_open=True,
            unit="N",
            why=f"the maximum force of {material.name}",
        )
    target = cfg.target_force_n or material.limits.target_force_n
    profile = force_profile(cfg.profile, target)
    peak = _profile_peak(profile, cfg.duration_s)
    _check_force_limit(peak, material.limits.max_force_n, material.name)
    return target, profile, peak


def _prepare(cfg: PressConfig) -> _Press:
    """Check everything and build the controller and the guarded station; nothing moves."""
    tip = check_press_config(cfg)
    material = _material_for(cfg)
    gains = parse_gains(cfg.gains)
    template = parse_template(cfg.template)
    theta, theta_source, warnings, layer = _theta_for(cfg, material)
    if cfg.calibration is not None and cfg.theta_override is None:
        check_theta(theta, f"{cfg.calibration}", prefix="[theta] ")
    target, profile, peak = _target_profile(cfg, material)
    targets = PressTargets(profile, target, material.limits.max_depth_mm)
    controller = _controller(material, theta, theta_source, template, gains, targets, layer)
    device = make_station(
        cfg.device,
        material,
        template,
        seed=cfg.seed,
        fingertip=tip,
        station_file=cfg.station_file,
        replay=cfg.replay,
    )
    rig = station_limits(device)
    if rig is not None:
        _check_force_limit(peak, rig.max_force_n, f"the rig ({cfg.station_file})")
    station = guarded(device, material, rig)
    # the controller plans and rate-limits within the limits the guard enforces (the
    # stricter of the material's and the rig's), not the material's alone
    enforced = station.limits
    if (enforced.max_depth_mm, enforced.max_speed_mm_s) != (
        targets.max_depth_mm,
        targets.max_speed_mm_s,
    ):
        targets = PressTargets(profile, target, enforced.max_depth_mm, enforced.max_speed_mm_s)
        controller = _controller(material, theta, theta_source, template, gains, targets, layer)
    if not controller.reachable:
        warnings.append(
            f"target {target:g} N is not reached quasi-statically within the safe depth "
            f"({targets.max_depth_mm:g} mm) with θ̂ from {theta_source}"
        )
    # the field observer steps at the station's frame period, not an assumed 60 Hz
    controller.use_frame_period(1.0 / device.info.frame_rate_hz)
    return _Press(
        material=material,
        tip=tip,
        theta=theta,
        theta_source=theta_source,
        warnings=warnings,
        gains=gains,
        template=template,
        target=target,
        controller=controller,
        device=device,
        station=station,
    )


_AREA_DEFINITIONS = {
    "hull_area_mm2": "convex hull of the activated taxel positions (paper §V-C), mm²",
    "subtaxel_area_mm2": "area on the pad of the contact ellipse fitted to the taxel "
    "forces: p0 (1 + t·ξ) (1 − |ξ|²)^m, ξ = L (x − c), −1/2 ≤ m ≤ 1, integrated over "
    "each taxel's cell (docs/sensing.md, 'Contact area'), mm²",
    "true_area_mm2": "plant: face nodes in contact × cell area (simulation), mm²",
}


def _metadata(cfg: PressConfig, p: _Press, run_id: str) -> dict[str, Any]:
    """The run's metadata record (recording/schemas.py), with ``cfg.extra_metadata``."""
    sim = cfg.device == "sim"
    return _press_record(
        cfg,
        p,
        run_id,
        target_force_n=p.target,
        template=p.template.describe(),
        fingertip=p.tip.describe() if sim else "the station's own fingertip",
        ground_truth_topics=list(schemas.GROUND_TRUTH_TOPICS) if sim else [],
        contact_area_definitions=_AREA_DEFINITIONS,
    )


def _press_record(
    cfg: PressConfig,
    p: Any,
    run_id: str,
    *,
    target_force_n: float | list[float],
    template: dict[str, Any],
    fingertip: Any,
    ground_truth_topics: list[str],
    contact_area_definitions: dict[str, str],
    fingers: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The press's run record, one fingertip's or several's (``fingers``: then
    ``finger_count`` and ``fingers`` follow ``template``), with ``cfg.extra_metadata``.

    ``p`` is the prepared press: its material, θ and its source, gains, station and
    controller.
    """
    limits = p.station.limits
    metadata: dict[str, Any] = {
        "kind": "press",
        "run_id": run_id,
        "material": p.material.name,
        "device": cfg.device,
        "theta_used": p.theta.to_dict(),
        "theta_source": p.theta_source,
        "gains": {"lambda1": p.gains.lambda1, "lambda2": p.gains.lambda2},
        "target_force_n": target_force_n,
        "profile": cfg.profile,
        "duration_s": cfg.duration_s,
        "template": template,
    }
    if fingers is not None:
        metadata["finger_count"] = len(fingers)
        metadata["fingers"] = fingers
    metadata.update(
        {
            "seed": cfg.seed,
            "sample_times_s": list(cfg.sample_times_s),
            "frame_period_s": p.controller.frame_period_s,
            # the limits the guard enforced and the controller planned within
            "limits": {
                "max_force_n": limits.max_force_n,
                "max_depth_mm": limits.max_depth_mm,
                "max_speed_mm_s": limits.max_speed_mm_s,
            },
            "channels_used": ["resultant", "taxels"],
            "command_line": list(cfg.command_line),
            "fingertip": fingertip,
            "ground_truth_topics": ground_truth_topics,
            "contact_area_definitions": contact_area_definitions,
        }
    )
    clash = sorted(set(cfg.extra_metadata) & set(metadata))
    if clash:
        raise InputError(f"run metadata key {clash[0]!r} is set by press itself")
    metadata.update(cfg.extra_metadata)
    return metadata


def _make_run_dir(run_dir: Path) -> None:
    try:
        run_dir.mkdir(parents=True, exist_ok=False)
    except FileExistsError:
        raise InputError(f"run folder {run_dir} exists already; choose another --run-id") from None
    except OSError as exc:
        raise OutputError(f"cannot create the run folder {run_dir}: {exc.strerror}") from None


def _result(
    cfg: PressConfig,
    p: _Press,
    run_id: str,
    outcome: RunOutcome,
    trace: _Trace,
    samples: list[dict[str, Any]],
) -> PressResult:
    """The press's result; its :meth:`~PressResult.to_dict` is ``summary.json``."""
    return PressResult(
        run_dir=Path(cfg.out) / run_id,
        outcome=outcome,
        run_id=run_id,
        material=p.material.name,
        device=cfg.device,
        target_force_n=p.target,
        profile=cfg.profile,
        theta_used=p.theta,
        theta_source=p.theta_source,
        gains=p.gains,
        seed=cfg.seed,
        samples=samples,
        metrics_against="measured only (no ground truth off the simulator)"
        if trace.truth() is None
        else "measured and ground truth",
        fingertip=p.tip.name if cfg.device == "sim" else None,
        warnings=p.warnings,
        extra_metadata=dict(cfg.extra_metadata),
        series=trace.series(),
    )


def _warm_kernels(cfg: PressConfig) -> None:
    """Load the controller's compiled kernels before a rig's clock starts.

    A rig's time runs from stage: left to the first control steps, loading them (~0.1 s)
    trips the 0.1 s watchdog. Another controller like the run's (from the same checks;
    its station is never staged) presses the simulator through first contact, where the
    kernels of contact load too: 1.5 s of station time.
    """
    from catchctl.devices.simulator import SimulatedStation, SimulatorConfig

    p = _prepare(cfg)
    sim = SimulatedStation(p.material, SimulatorConfig(template=p.template))
    run_press_loop(guarded(sim, p.material), p.controller, 1.5)


@single_blas_thread
def run_press(cfg: PressConfig) -> PressResult:
    """Run one press and write its folder. Everything is checked before anything moves.

    Raises
    ------
    InputError, GainError, MaterialError
        Bad configuration (nothing was started).

    With ``cfg.fingers`` (several, or one off the centre) the press is
    :func:`catchctl.runtime.multi_press.run_multi_press`'s, and so is the result.
    """
    if cfg.fingers:
        from catchctl.runtime.multi_press import is_multi_finger, run_multi_press

        if is_multi_finger(cfg):
            return run_multi_press(cfg)  # type: ignore[return-value]
        cfg = dataclasses.replace(cfg, template=cfg.fingers[0].partition("@")[0], fingers=())
    p = _prepare(cfg)
    run_id = cfg.run_id or new_run_id(p.material.name, cfg.seed)
    run_dir = Path(cfg.out) / run_id
    metadata = _metadata(cfg, p, run_id)
    live_at = check_live(cfg)  # None unless --live; checked again just before it binds
    _make_run_dir(run_dir)
    station, controller = p.station, p.controller
    threshold = activation_threshold(p.device)
    sensor = SensorModel(station.info.taxels, controller.grid, quantum_n=0.0, threshold_n=threshold)
    trace = _Trace(station.info.taxels, controller, sensor)
    trace.frame_period_s = 1.0 / station.info.frame_rate_hz
    trace.crosstalk = crosstalk_fraction(p.device)
    if cfg.device == "hardware":
        _warm_kernels(cfg)
    from catchctl.analysis.report_worker import ReportPlan, start_report_worker

    # the report's matplotlib is imported, and its figure's panels built, while the press
    # runs, by a child process that draws the report after (not beside a device's clock)
    plan = ReportPlan(n_maps=len(cfg.sample_times_s))
    worker = start_report_worker(plan, real_time=cfg.device == "hardware")
    with (
        worker,
        live_server(live_at, f"catchctl press {run_id}", announce=cfg.progress) as live,
        RunRecorder(run_dir / "run.mcap", metadata, station=station.info, sink=live) as recorder,
    ):
        trace.recorder = recorder
        trace.hulls = HullLog(recorder, trace.yz)
        with _press_progress(cfg, p.material.name) as progress:
            outcome = run_press_loop(
                station,
                controller,
                cfg.duration_s,
                [_Log(recorder), trace],
                record_every=CONTROL_LOG_EVERY,
                recorder=recorder,
                progress=progress,
            )
        # a SIGTERM from here on waits until the log, report and summary are written
        with deferred_signals():
            return _finish(cfg, p, run_id, run_dir, outcome, trace, worker, recorder)


def _press_progress(cfg: PressConfig, material: str) -> contextlib.AbstractContextManager[Any]:
    """The press's progress bar over its station time (None without ``cfg.progress``),
    closed when the block ends."""
    if not cfg.progress:
        return contextlib.nullcontext()
    return Progress(f"press {material}", cfg.duration_s)


def _finish(
    cfg: PressConfig,
    p: _Press,
    run_id: str,
    run_dir: Path,
    outcome: RunOutcome,
    trace: _Trace,
    worker: ReportWorker,
    recorder: RunRecorder,
) -> PressResult:
    """After the loop: the report (drawn by ``worker`` meanwhile), the metrics, the log's
    attachment and end, ``report.png`` and ``summary.json``."""
    title = f"press {p.material.name} ({run_id}), target {p.target:g} N, {cfg.profile}"
    # the report's sub-taxel fits are made here: fitted in the child instead, they cost
    # it the fit's imports and numba's set-up (~0.5 s of CPU) on the path after the loop
    # (docs/benchmarks.md, sixth part)
    worker.submit(trace.arrays(), title, p.theta.to_dict(), cfg.sample_times_s, outcome.stop_reason)
    samples = trace.metrics(cfg.sample_times_s)
    result = _result(cfg, p, run_id, outcome, trace, samples)
    png = worker.result()
    recorder.add_attachment(schemas.REPORT_ATTACHMENT, png, "image/png")
    close_log(recorder, outcome)
    atomic_write_bytes(run_dir / "report.png", png)
    atomic_write_text(
        run_dir / "summary.json", json.dumps(result.to_dict(), indent=2, default=float)
    )
    return result
