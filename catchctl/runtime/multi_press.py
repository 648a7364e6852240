"""``catchctl press --finger … --finger …``: N fingertips on one sample (issue 15).

The single press's pieces, once per fingertip, on the run engine
(:mod:`catchctl.runtime.engine`): the simulator with N fingertips
(:class:`~catchctl.devices.multi_simulator.MultiFingerStation`), one guard per fingertip
stopped together (:class:`~catchctl.devices.safety.MultiGuardedStation`), one press
controller per fingertip under the coupled plan
(:class:`~catchctl.control.multi_press_controller.MultiPressController`), and per
fingertip the single press's trace and log writer on ``/catchctl/finger<i>/…``
(:func:`catchctl.recording.schemas.finger_topic`); the object's topics keep their names.
The folder is the single press's: ``run.mcap``, ``report.png`` (the fingertips side by
side), ``summary.json`` (per-fingertip samples and the object's).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from catchctl.control.gains import parse_gains
from catchctl.control.multi_planner import MultiFingerPlanner
from catchctl.control.multi_press_controller import MultiPressController
from catchctl.control.press_controller import PressTargets, force_profile
from catchctl.core.files import atomic_write_bytes, atomic_write_text
from catchctl.devices.multi_simulator import MultiFingerStation
from catchctl.devices.safety import MultiGuardedStation
from catchctl.devices.simulator import SimulatorConfig
from catchctl.errors import InputError
from catchctl.model.fingers import FingerPlacement, check_placements, parse_finger
from catchctl.model.material import Material
from catchctl.recording import schemas
from catchctl.recording.live import live_server
from catchctl.recording.writer import RunRecorder
from catchctl.runtime.blas import single_blas_thread
from catchctl.runtime.checks import check_float
from catchctl.runtime.engine import OutcomeView, RunOutcome, close_log, run_plan
from catchctl.runtime.hull_log import HullLog
from catchctl.runtime.live_options import check_live
from catchctl.runtime.multi_press_reference import CoupledReference
from catchctl.runtime.plans import multi_press_plan
from catchctl.runtime.plausible import check_theta
from catchctl.runtime.press import (
    CONTROL_LOG_EVERY,
    PressConfig,
    _check_force_limit,
    _controller,
    _Log,
    _make_run_dir,
    _material_for,
    _press_progress,
    _press_record,
    _profile_peak,
    _theta_for,
    _Trace,
    new_run_id,
)
from catchctl.runtime.press_config import check_press_config
from catchctl.runtime.signals import deferred_signals
from catchctl.runtime.stations import activation_threshold, crosstalk_fraction, guarded
from catchctl.sensing.sensor_model import SensorModel

__all__ = [
    "MultiPressResult",
    "finger_placements",
    "finger_targets",
    "is_multi_finger",
    "run_multi_press",
]


def is_multi_finger(cfg: PressConfig) -> bool:
    """Whether the press runs on the fingertip path: any ``--finger`` but one at the
    centre (which is ``--template`` itself, the single press)."""
    if not cfg.fingers:
        return False
    if len(cfg.fingers) > 1:
        return True
    try:
        p = parse_finger(cfg.fingers[0])
    except InputError as exc:
        raise InputError(f"--finger: {exc}") from None
    return (p.y_mm, p.z_mm) != (0.0, 0.0)


def finger_placements(cfg: PressConfig, material: Material) -> tuple[FingerPlacement, ...]:
    """The fingertips of ``--finger``, checked on the sample's face.

    Raises
    ------
    InputError
        ``--finger: …``: a template or position that does not parse, a fingertip off the
        face, or two whose footprints overlap.
    """
    try:
        placements = tuple(parse_finger(text) for text in cfg.fingers)
        check_placements(material.sample.grid(), placements)
    except InputError as exc:
        raise InputError(f"--finger: {exc}") from None
    return placements


def finger_targets(cfg: PressConfig, n: int, material: Material) -> list[float]:
    """One nominal target force per fingertip, N (the material's when none is given)."""
    raw: Any = cfg.finger_target_forces_n or cfg.target_force_n
    if raw is None:
        return [material.limits.target_force_n] * n
    values = [float(v) for v in raw] if isinstance(raw, tuple | list) else [float(raw)]
    if len(values) != n:
        raise InputError(
            f"--target-force: {len(values)} target forces given for {n} fingertips "
            "(--finger); give one per fingertip, comma-separated"
        )
    for v in values:
        check_float(
            "--target-force",
            v,
            0.0,
            material.limits.max_force_n,
            lo_open=True,
            unit="N",
            why=f"the maximum force of {material.name}",
        )
    return values


@dataclass
class _MultiPress:
    """A press of N fingertips that passed every check."""

    material: Material
    tip: Any
    theta: Any
    theta_source: str
    warnings: list[str]
    gains: Any
    placements: tuple[FingerPlacement, ...]
    targets: list[float]
    controller: MultiPressController
    device: MultiFingerStation
    station: MultiGuardedStation


def _prepare(cfg: PressConfig) -> _MultiPress:
    """Check everything and build the controllers and the guarded station; nothing moves."""
    tip = check_press_config(cfg)
    material = _material_for(cfg)
    gains = parse_gains(cfg.gains)
    placements = finger_placements(cfg, material)
    theta, theta_source, warnings, layer = _theta_for(cfg, material)
    if cfg.calibration is not None and cfg.theta_override is None:
        check_theta(theta, f"{cfg.calibration}", prefix="[theta] ")
    targets = finger_targets(cfg, len(placements), material)
    profiles = [force_profile(cfg.profile, f) for f in targets]
    for j, profile in enumerate(profiles):
        peak = _profile_peak(profile, cfg.duration_s)
        _check_force_limit(peak, material.limits.max_force_n, f"{material.name} (fingertip {j})")
    device = MultiFingerStation(
        material,
        SimulatorConfig(template=placements[0].template, seed=cfg.seed, fingertip=tip),
        placements,
    )
    # each fingertip's own limits: the material's, as the single press's guard has them
    limits = guarded(device.port(0), material).limits
    station = MultiGuardedStation(device, [limits] * len(placements))
    controllers = [
        _controller(
            material,
            theta,
            theta_source,
            p.template,
            gains,
            PressTargets(profile, f, limits.max_depth_mm, limits.max_speed_mm_s),
            layer,
        )
        for p, profile, f in zip(placements, profiles, targets, strict=True)
    ]
    try:
        planner = MultiFingerPlanner(
            material.sample.grid(), theta, placements, limits.max_depth_mm, layer
        )
        controller = MultiPressController(controllers, planner)
    except InputError as exc:
        raise InputError(f"--target-force: {exc}") from None
    controller.use_frame_period(1.0 / device.info.frame_rate_hz)
    return _MultiPress(
        material, tip, theta, theta_source, warnings, gains, placements, targets,
        controller, device, station,
    )  # fmt: skip


class _Fingers:
    """The per-fingertip subscribers (trace, log writer) fed their part of each record."""

    def __init__(self, traces: Sequence[_Trace], logs: Sequence[_Log]) -> None:
        self.traces, self.logs = tuple(traces), tuple(logs)

    def on_frame(self, frame: Any) -> None:
        for trace, f in zip(self.traces, frame.fingers, strict=True):
            trace.on_frame(f)

    def on_control(self, outs: Sequence[Any]) -> None:
        for trace, log, out in zip(self.traces, self.logs, outs, strict=True):
            trace.on_control(out)
            log.on_control(out)


class _BoardLog:
    """The run's log as the engine sees it: a board frame is one frame per fingertip on
    its own topics, its taxels where that fingertip's array sits; the rest as is."""

    def __init__(self, recorder: RunRecorder, placements: Sequence[FingerPlacement], layout: Any):
        self.recorder = recorder
        self._yz = [
            np.asarray(layout.positions_mm, dtype=float) + np.array(p.centre_yz) for p in placements
        ]
        self._heights = np.asarray(layout.heights_mm, dtype=float)

    def write_frame(self, frame: Any) -> None:
        for j, f in enumerate(frame.fingers):
            yz = self._yz[j]
            pos = np.column_stack([f.ee_depth - self._heights, yz[:, 0], yz[:, 1]])
            self.recorder.write_frame(f, pos, finger=j)

    def write(self, topic: str, t: float, /, **fields: Any) -> None:
        self.recorder.write(topic, t, **fields)


def _metadata(cfg: PressConfig, p: _MultiPress, run_id: str) -> dict[str, Any]:
    """The run's metadata: the single press's keys, with ``fingers`` and
    ``finger_count``, and ``target_force_n`` the list of per-fingertip targets."""
    fingers = [
        {
            "index": j,
            "template": pl.template.describe(),
            "y_mm": pl.y_mm,
            "z_mm": pl.z_mm,
            "target_force_n": _profile_peak(c.targets.profile, cfg.duration_s),
            "profile": cfg.profile,
        }
        for j, (pl, c) in enumerate(zip(p.placements, p.controller.controllers, strict=True))
    ]
    truth = [
        schemas.finger_topic(j, t)
        for j in range(len(p.placements))
        for t in (schemas.TOPIC_TRUE_WRENCH, schemas.TOPIC_TRUE_CONTACT)
    ]
    return _press_record(
        cfg,
        p,
        run_id,
        target_force_n=list(p.targets),
        template=p.placements[0].template.describe(),
        fingers=fingers,
        fingertip=p.tip.describe(),
        ground_truth_topics=[*truth, schemas.TOPIC_TRUE_FACE],
        contact_area_definitions={
            "true_area_mm2": "face nodes in contact × cell area, per fingertip (simulation), mm²"
        },
    )


@dataclass(frozen=True)
class MultiPressResult(OutcomeView):
    """Where a press of N fingertips went and how it did: ``summary.json``."""

    run_dir: Path
    outcome: RunOutcome
    summary: dict[str, Any]
    traces: tuple[Any, ...] = ()

    @property
    def samples(self) -> list[dict[str, Any]]:
        """The object's rows at the sample times (:func:`_object_rows`); each
        fingertip's are in ``summary["fingers"][i]["samples"]``."""
        return list(self.summary["samples"])

    @property
    def warnings(self) -> list[str]:
        """What the command warns about (before the summary)."""
        return list(self.summary.get("warnings", []))

    @property
    def run_id(self) -> str:
        """The run's id."""
        return str(self.summary["run_id"])

    def to_dict(self) -> dict[str, Any]:
        """``summary.json`` (and ``catchctl press --json``)."""
        return dict(self.summary)


def _traces(p: _MultiPress) -> list[_Trace]:
    """One single-press trace per fingertip, on its own topics; with several, each
    measures against its share of the coupled reference, sampled where it sits."""
    station, n = p.station, len(p.placements)
    layout = station.info.taxels
    grid = p.controller.controllers[0].grid
    sensor = SensorModel(layout, grid, quantum_n=0.0, threshold_n=activation_threshold(p.device))
    coupled = None  # one fingertip keeps its own planner's reference: the single press's
    if n > 1:
        coupled = CoupledReference(p.controller.planner, p.targets, p.controller.plan)
    traces = []
    for j, c in enumerate(p.controller.controllers):
        trace = _Trace(layout, c, sensor)
        trace.frame_period_s = 1.0 / station.info.frame_rate_hz
        trace.crosstalk = crosstalk_fraction(p.device)
        trace.topic = schemas.topic_namer(j)
        if coupled is not None:
            trace.plan_reference = functools.partial(coupled.plan_for, j)
            trace.centre_yz = p.placements[j].centre_yz
        traces.append(trace)
    return traces


@single_blas_thread
def run_multi_press(cfg: PressConfig) -> MultiPressResult:
    """Run one press of N fingertips and write its folder; everything is checked first.

    Raises
    ------
    InputError, GainError, MaterialError
        Bad configuration (nothing was started, no folder created).
    """
    p = _prepare(cfg)
    run_id = cfg.run_id or new_run_id(p.material.name, cfg.seed)
    run_dir = Path(cfg.out) / run_id
    metadata = _metadata(cfg, p, run_id)
    live_at = check_live(cfg)
    _make_run_dir(run_dir)
    station, n = p.station, len(p.placements)
    layout = station.info.taxels
    traces = _traces(p)
    from catchctl.analysis.report_worker import start_report_worker

    worker = start_report_worker()
    with (
        worker,
        # every channel advertised at once (the SDK refuses a subscription to a channel
        # added while a client connects), and no plain per-fingertip one this log lacks
        live_server(
            live_at,
            f"catchctl press {run_id}",
            announce=cfg.progress,
            topics=schemas.multi_finger_topics(n),
        ) as live,
        RunRecorder(
            run_dir / "run.mcap",
            metadata,
            station=station.info,
            sink=live,
            extra_topics=schemas.finger_topics(n),
        ) as recorder,
    ):
        for j, trace in enumerate(traces):
            trace.recorder = recorder
            # in the contact frame, where fingertip j's array (and its taxel cloud) sits
            trace.hulls = HullLog(
                recorder,
                trace.yz,
                topic=schemas.topic_namer(j),
                offset_yz=p.placements[j].centre_yz,
            )
        logs = [_Log(recorder, schemas.topic_namer(j)) for j in range(n)]
        with _press_progress(cfg, p.material.name) as progress:
            outcome = run_plan(
                multi_press_plan(p.controller, cfg.duration_s, record_every=CONTROL_LOG_EVERY),
                station,
                subscribers=[_Fingers(traces, logs)],
                recorder=_BoardLog(recorder, p.placements, layout),
                progress=progress,
            )
        with deferred_signals():
            return _finish(cfg, p, run_id, run_dir, outcome, traces, worker, recorder)


def _finish(
    cfg: PressConfig,
    p: _MultiPress,
    run_id: str,
    run_dir: Path,
    outcome: RunOutcome,
    traces: Sequence[_Trace],
    worker: Any,
    recorder: RunRecorder,
) -> MultiPressResult:
    """The report, the metrics, the log's end, ``report.png`` and ``summary.json``."""
    names = [f"finger{j} ({pl.describe()})" for j, pl in enumerate(p.placements)]
    targets = ", ".join(f"{f:g}" for f in p.targets)
    title = f"press {p.material.name} ({run_id}), {len(names)} fingertips, targets {targets} N"
    arrays = tuple(t.arrays() for t in traces)
    worker.submit(
        (arrays, names), title, p.theta.to_dict(), cfg.sample_times_s, outcome.stop_reason
    )
    from catchctl.analysis.run_metrics import sample_metrics

    # each fingertip's arrays and truth, built once for its rows and the object's
    runs = [t.run_arrays() for t in traces]
    truths = [t.truth() for t in traces]
    times = cfg.sample_times_s
    per_finger = [sample_metrics(r, times, tr) for r, tr in zip(runs, truths, strict=True)]
    object_rows = _object_rows(runs, truths, per_finger, times)
    has_truth = all(tr is not None for tr in truths)
    summary = _summary(cfg, p, run_id, outcome, per_finger, object_rows, has_truth)
    png = worker.result()
    recorder.add_attachment(schemas.REPORT_ATTACHMENT, png, "image/png")
    close_log(recorder, outcome)
    atomic_write_bytes(run_dir / "report.png", png)
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2, default=float))
    return MultiPressResult(run_dir, outcome, summary, tuple(traces))


def _object_rows(
    runs: Sequence[Any],
    truths: Sequence[Any],
    per_finger: Sequence[list[dict[str, Any]]],
    times: Sequence[float],
) -> list[dict[str, Any]]:
    """The object's rows, as ``catchctl analyze`` computes them from the log
    (:func:`catchctl.analysis.fingers.object_samples`, docs/analysis.md §8): total force
    against total target, the union contact area, CDE on the union of the point sets."""
    from catchctl.analysis.fingers import object_samples, point_counts

    counts = [
        point_counts(run, truth, times, run.threshold_n)
        for run, truth in zip(runs, truths, strict=True)
    ]
    return object_samples(per_finger, counts)


def _summary(
    cfg: PressConfig,
    p: _MultiPress,
    run_id: str,
    outcome: RunOutcome,
    per_finger: Sequence[list[dict[str, Any]]],
    object_rows: list[dict[str, Any]],
    has_truth: bool,
) -> dict[str, Any]:
    """``summary.json``: the single press's keys, per-fingertip samples and the object's."""
    import catchctl
    from catchctl.units import UNITS

    return {
        "run_id": run_id,
        "material": p.material.name,
        "device": cfg.device,
        "target_force_n": list(p.targets),
        "profile": cfg.profile,
        "completed": outcome.completed,
        "stop_reason": outcome.stop_reason,
        "duration_s": outcome.duration_s,
        "theta_used": p.theta.to_dict(),
        "theta_source": p.theta_source,
        "gains": [p.gains.lambda1, p.gains.lambda2],
        "seed": cfg.seed,
        "finger_count": len(p.placements),
        "fingers": [
            {"index": j, "finger": pl.describe(), "target_force_n": f, "samples": rows}
            for j, (pl, f, rows) in enumerate(zip(p.placements, p.targets, per_finger, strict=True))
        ],
        "samples": object_rows,
        "metrics_against": "measured and ground truth" if has_truth else "measured only",
        "fingertip": p.tip.name,
        "units": dict(UNITS),
        "catchctl_version": catchctl.__version__,
        "warnings": p.warnings,
        **cfg.extra_metadata,
    }
