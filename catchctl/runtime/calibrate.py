"""``catchctl calibrate``: excite, record, replay, identify θ, report, write the calibration.

1. Check everything that can be checked before anything moves: the material, the
   options, every replayed log (complete, same material, same grid, the channel needed).
2. Run the excitation programs (excitation.py) as force commands on the station, each
   recorded to ``<out>/<run-id>/run.mcap`` with what it is (material, program, seed,
   channel, the true θ when simulated). The safety layer (devices/safety.py) stops a run
   that leaves the material's range.
3. Stack the current runs and the replayed ones (the paper's historical replay) and
   identify θ from them (identification/orchestrate.py: the adaptive observer and batch
   least squares on the full field, or the PDE copy fitted to the contact face; the
   persistence-of-excitation figures say whether the data determine θ); judge the
   estimate (identification/verdict.py).
4. Draw ``report.png`` (analysis/calibration_figure.py); log θ̂(t) to
   ``<out>/<cal-id>/calibration.mcap``; write the calibration file atomically — only
   when the estimate is trustworthy, or with ``force`` (then marked ``trustworthy =
   false``). A failed or interrupted run never touches an existing calibration file.

This module owns the time and the files; the numerics are identification/'s, the
report catchctl/commands/calibrate_output.py's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import catchctl
from catchctl.core.defaults import CONTROL_DT_S
from catchctl.core.files import atomic_write_bytes
from catchctl.core.frames import SensorFrame
from catchctl.core.progress import Progress
from catchctl.devices.protocol import Station
from catchctl.devices.safety import GuardedStation
from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
from catchctl.errors import CalibrationError, InputError, LogFormatError, MaterialError
from catchctl.identification.excitation import (
    DEFAULT_SEQUENCE,
    ExcitationProgram,
    make_program,
)
from catchctl.identification.orchestrate import identify
from catchctl.identification.result import Identification
from catchctl.identification.run_data import RunData, same_grid
from catchctl.identification.verdict import unmodelled_sensor_effects, verdict
from catchctl.materials import resolve_material
from catchctl.model.material import Material, Theta
from catchctl.recording import schemas
from catchctl.recording.live import LiveServer, live_server
from catchctl.recording.reader import open_run
from catchctl.recording.station_record import RecordedStation, decode_grid, decode_layout
from catchctl.recording.writer import RunRecorder
from catchctl.runtime.blas import single_blas_thread
from catchctl.runtime.calibrate_config import CalibrateConfig
from catchctl.runtime.calibrate_config import check_calibrate_config as _validate
from catchctl.runtime.calibrate_config import check_calibrate_outputs as _check_outputs
from catchctl.runtime.calibrate_result import CalibrationResult
from catchctl.runtime.calibration_file import (
    CalibrationRecord,
    keep_previous,
    write_calibration,
)
from catchctl.runtime.engine import FrameList, close_log, run_plan
from catchctl.runtime.live_options import check_live
from catchctl.runtime.plans import excitation_plan
from catchctl.runtime.plausible import check_material
from catchctl.runtime.signals import deferred_signals
from catchctl.runtime.stations import guarded
from catchctl.sensing.presets import FingertipParams

__all__ = ["calibrate", "load_replay", "run_excitation"]


# ---- runs -------------------------------------------------------------------------------


def load_replay(path: Path, material: Material) -> RunData:
    """Read a recorded run for stacking.

    Raises
    ------
    LogFormatError
        Missing, not a catchctl log, truncated (never closed), stopped early, or without
        a station description.
    InputError
        A run on another material.
    """
    log = open_run(path)
    if not log.is_complete:
        raise LogFormatError(
            f"{path}: truncated log (the recorder never closed it); replay needs a complete run"
        )
    if not log.completed:
        raise LogFormatError(f"{path}: the run stopped early ({log.stop_reason}); not used")
    run = log.run
    recorded = run.get("material")
    if recorded != material.name:
        raise InputError(f"{path}: a run on {recorded!r}, not {material.name!r}")
    station = log.station
    if not station:
        raise LogFormatError(f"{path}: the log does not describe its station")
    grid = decode_grid(station, str(path))
    layout = decode_layout(station, str(path))
    frames = list(log.frames())
    if len(frames) < 10:
        raise LogFormatError(f"{path}: only {len(frames)} frames; not enough to calibrate")
    program = run.get("program") if isinstance(run.get("program"), dict) else {}
    meta = station.get("metadata") or {}
    return RunData(
        run_id=str(run.get("run_id", Path(path).parent.name)),
        path=Path(path),
        program=dict(program) if program else {"kind": str(run.get("kind", "?"))},
        replayed=True,
        frames=frames,
        window_start_s=float((program or {}).get("window_start_s", 0.0)),
        grid=grid,
        layout=layout,
        channels=RecordedStation(station).channels,
        true_theta=run.get("true_theta"),
        true_layer_mm=run.get("true_contact_layer_mm"),
        threshold_n=float(meta.get("sensor_threshold_n", 0.02)),
        field_noise_mm=float(meta.get("field_noise_mm") or 0.0),
    )


def _new_run_id(material: str, index: int, kind: str, stamp: str) -> str:
    return f"cal-{material}-{stamp}-{index + 1}-{kind}"


def run_excitation(
    station: Station,
    program: ExcitationProgram,
    recorder: RunRecorder | None = None,
    progress: Progress | None = None,
    control_dt_s: float = CONTROL_DT_S,
) -> list[SensorFrame]:
    """Run a force program on ``station`` at ``1/control_dt_s`` Hz; return its frames.

    The plan is :func:`~catchctl.runtime.plans.excitation_plan`, run by the engine like
    every run: every frame and every command goes to ``recorder``, whose log is closed
    with how the run ended; the station is always stopped and unstaged. A
    :class:`~catchctl.errors.SafetyStop` (force or depth beyond the limits), a device
    fault or an interrupt propagates after that.
    """
    steps = round(program.duration_s / control_dt_s)
    forces = np.asarray(program.force(np.arange(1, steps + 1) * control_dt_s))
    frames: list[SensorFrame] = []
    subscribers: list[Any] = [FrameList(frames)]
    if recorder is not None:
        subscribers.append(_CommandLog(recorder))
    outcome = run_plan(
        excitation_plan(forces, control_dt_s),
        station,
        subscribers=subscribers,
        recorder=recorder,
        progress=progress,
    )
    if recorder is not None:
        close_log(recorder, outcome)
    outcome.raise_error()
    return frames


class _CommandLog:
    """Writes every force command to the run's log."""

    def __init__(self, recorder: RunRecorder) -> None:
        self.on_command = recorder.write_command


def _record_run(
    cfg: CalibrateConfig,
    material: Material,
    station: Station,
    program: ExcitationProgram,
    run_id: str,
    channel: str,
    progress: Progress | None,
    live: LiveServer | None = None,
) -> RunData:
    run_dir = Path(cfg.out) / run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "run.mcap"
    info = station.info
    limits = station.limits if isinstance(station, GuardedStation) else material.limits
    meta = {
        "kind": "calibration",
        "run_id": run_id,
        "material": material.name,
        "device": cfg.device,
        "program": program.describe(),
        "seed": cfg.seed,
        "channel": channel,
        "channels_recorded": list(info.channels),
        "true_theta": info.metadata.get("true_theta"),
        "true_contact_layer_mm": info.metadata.get("contact_layer_mm"),
        "duration_s": program.duration_s,
        # the limits the guard enforces (the material's, or a stricter rig's)
        "limits": {
            "max_force_n": limits.max_force_n,
            "max_depth_mm": limits.max_depth_mm,
        },
        "command_line": list(cfg.command_line),
    }
    if progress is not None:
        progress.segment(run_id)
    with RunRecorder(path, meta, station=info, sink=live) as rec:
        frames = run_excitation(station, program, rec, progress)
    return RunData(
        run_id=run_id,
        path=path,
        program=program.describe(),
        replayed=False,
        frames=frames,
        window_start_s=program.window_start_s,
        grid=info.grid,
        layout=info.taxels,
        channels=tuple(info.channels),
        true_theta=info.metadata.get("true_theta"),
        true_layer_mm=info.metadata.get("contact_layer_mm"),
        threshold_n=float(info.metadata.get("sensor_threshold_n", 0.02)),
        field_noise_mm=float(info.metadata.get("field_noise_mm") or 0.0),
    )


def _run_excitations(
    cfg: CalibrateConfig,
    material: Material,
    station: Station,
    want_field: bool,
    cal_path: Path,
    live: LiveServer | None = None,
) -> list[RunData]:
    """Run ``cfg.runs`` excitation programs in turn on ``station``, each to its own log."""
    runs: list[RunData] = []
    kinds = cfg.programs or DEFAULT_SEQUENCE
    stamp = _stamp()
    progress = (
        Progress("calibrate", cfg.runs * cfg.duration_s, unit="s of excitation")
        if cfg.progress
        else None
    )
    try:
        for i in range(cfg.runs):
            kind = kinds[i % len(kinds)]
            program = make_program(
                kind, material, cfg.duration_s, cfg.frame_rate_hz, seed=cfg.seed + i
            )
            run_id = _new_run_id(material.name, i, kind, stamp)
            runs.append(
                _record_run(
                    cfg,
                    material,
                    station,
                    program,
                    run_id,
                    "field" if want_field else "face",
                    progress,
                    live,
                )
            )
    except KeyboardInterrupt as exc:
        # the station has retracted and the run's log is closed (run_excitation,
        # RunRecorder); say what is left, as the summary of an interrupted calibrate
        exc.add_note(
            f"calibrate interrupted during run {len(runs) + 1} of {cfg.runs}: the station "
            f"retracted; {len(runs)} complete run log(s) and the interrupted one's (closed) "
            f"are in {cfg.out}; no calibration file written ({cal_path} is unchanged)"
        )
        raise
    finally:
        if progress is not None:
            progress.close()
    return runs


# ---- outputs ----------------------------------------------------------------------------


def _write_log(
    path: Path,
    result: CalibrationResult,
    png: bytes | None,
    meta: dict[str, Any],
    live: LiveServer | None = None,
) -> None:
    """The θ̂ log: θ̂(t) (at most ~2000 samples), the final θ̂ with its covariance, the
    summary as metadata and the figure as an attachment."""
    ident = result.ident
    cov = None
    if ident.batch is not None and np.all(np.isfinite(ident.batch.covariance)):
        cov = ident.batch.covariance
    pe_min = ident.pe.min_eig if ident.pe is not None else math.nan
    with RunRecorder(path, meta, sink=live) as rec:
        th = ident.history_theta
        every = max(1, th.shape[0] // 2000)
        for k in range(0, th.shape[0], every):
            rec.write(
                schemas.TOPIC_THETA,
                float(ident.history_t[k]),
                epsilon=float(th[k, 0]),
                a1=float(th[k, 1]),
                a2=float(th[k, 2]),
                lam=float(th[k, 3]),
            )
        last_t = float(ident.history_t[-1]) if ident.history_t.size else 0.0
        rec.write(
            schemas.TOPIC_THETA,
            last_t,
            epsilon=float(ident.theta[0]),
            a1=float(ident.theta[1]),
            a2=float(ident.theta[2]),
            lam=float(ident.theta[3]),
            covariance=cov if cov is not None else np.empty(0),
            pe_min_eig=pe_min,
        )
        rec.add_metadata("catchctl.calibration", result.to_dict())
        if png is not None:
            rec.add_attachment(schemas.REPORT_ATTACHMENT, png, "image/png")


def _estimator(ident: Identification) -> str:
    """The calibration file's ``estimator``: which fit θ̂ comes from."""
    if ident.channel == "field" and ident.layer_mm is not None:
        return (
            "Gauss–Newton on the contact-layer reading's interior and face rows "
            "(group-weighted, errors-in-variables corrected), θ̂(t) online beside it"
        )
    if ident.channel == "field":
        return (
            "batch least squares (group-weighted, errors-in-variables corrected) on "
            "the stacked rows; adaptive observer beside it"
        )
    return "output-error fit of the PDE copy to the contact face"


def _calibration_record(result: CalibrationResult) -> CalibrationRecord:
    """The calibration file's contents.

    Raises
    ------
    CalibrationError
        θ̂ is not a valid θ (e.g. a2 < 0): a non-physical estimate is not stored.
    """
    ident = result.ident
    try:
        theta_hat = Theta.from_array(ident.theta)
    except MaterialError as exc:
        raise CalibrationError(f"the estimate is not a valid θ ({exc}); nothing written") from None
    pe = (
        ident.pe.to_dict()
        if ident.pe is not None
        else {
            "jacobian_singular_values": ident.face.singular_values.tolist()
            if ident.face is not None
            else [],
        }
    )
    return CalibrationRecord(
        material=result.material.name,
        theta=theta_hat,
        halfwidth=Theta.named(ident.halfwidth),
        trustworthy=result.trustworthy,
        channel=ident.channel,
        force_source=ident.force_source,
        estimator=_estimator(ident),
        identifiability=ident.identifiability,
        pe=pe,
        runs=[r.describe() for r in result.runs],
        software_version=catchctl.__version__,
        created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        theta_online=None if ident.theta_online is None else Theta.named(ident.theta_online),
        extra={"calibration_log": str(result.log_path), "verdict": result.verdict},
        contact_layer_mm=ident.layer_mm,
    )


def _stamp() -> str:
    """UTC time to the second and a microsecond tail: run and calibration ids."""
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + f"{time.time_ns() % 10**6:06d}"


# ---- calibrate --------------------------------------------------------------------------


@dataclass(frozen=True)
class _Inputs:
    """What calibrate checked before anything moves."""

    material: Material
    calibration_path: Path
    fingertip: FingertipParams | None
    replays: list[RunData]
    want_field: bool


def _checked_inputs(cfg: CalibrateConfig) -> _Inputs:
    """The material, the outputs, the fingertip and every replayed log, checked."""
    _validate(cfg)
    material = resolve_material(cfg.material, cfg.material_files)
    check_material(material)
    cal_path = (
        Path(cfg.calibration_file)
        if cfg.calibration_file
        else (Path(cfg.out) / f"calibration-{material.name}.toml")
    )
    _check_outputs(cfg, cal_path)
    tip = None
    if cfg.fingertip is not None:
        from catchctl.sensing.presets import load_fingertip

        tip = load_fingertip(cfg.fingertip)
    replays = [load_replay(Path(p), material) for p in cfg.replay]
    if cfg.channel == "field" and any(not r.has_field for r in replays):
        bad = next(r for r in replays if not r.has_field)
        raise InputError(f"{bad.path}: no full-field channel in this run; use --channel face")
    want_field = cfg.channel == "field" or (
        cfg.channel == "auto" and all(r.has_field for r in replays)
    )
    return _Inputs(material, cal_path, tip, replays, want_field)


def _simulated_station(cfg: CalibrateConfig, inputs: _Inputs) -> Station:
    """The guarded simulator the excitations run on, on the replays' grid."""
    sim_cfg = SimulatorConfig(
        field_channel=inputs.want_field,
        frame_rate_hz=cfg.frame_rate_hz,
        noise_n=cfg.noise_n,
        displacement_noise_mm=cfg.displacement_noise_mm,
        quantum_n=cfg.quantum_n,
        seed=cfg.seed,
        **(
            {} if cfg.lateral_spacing_mm is None else {"lateral_spacing_mm": cfg.lateral_spacing_mm}
        ),
        **({} if cfg.depth_cells is None else {"depth_cells": cfg.depth_cells}),
        fingertip=inputs.fingertip,
        field_noise_mm=cfg.field_noise_mm,
    )
    device = SimulatedStation(inputs.material, sim_cfg)
    for r in inputs.replays:
        if not same_grid(r.grid, device.grid):
            raise InputError(
                f"{r.path}: recorded on the grid {r.grid.describe()}, the simulator "
                f"uses {device.grid.describe()}; stacking needs one grid"
            )
    return guarded(device, inputs.material)


def _identify(
    cfg: CalibrateConfig, inputs: _Inputs, runs: list[RunData]
) -> tuple[Identification, bool, list[str]]:
    """θ̂ from the stacked runs, whether it is trustworthy, and why not."""
    try:
        ident = identify(
            runs,
            inputs.material,
            cfg.channel,
            cfg.force_source,
            cfg.filter_rate,
            cfg.block_s,
            inputs.fingertip,
        )
    except KeyboardInterrupt as exc:
        exc.add_note(
            f"calibrate interrupted while identifying: {len(runs)} complete run log(s) are "
            f"in {cfg.out}; no calibration file written ({inputs.calibration_path} is "
            "unchanged)"
        )
        raise
    trustworthy, lines = verdict(ident, cfg.rel_tol)
    tip = inputs.fingertip
    if tip is not None and cfg.runs > 0:
        unmodelled = unmodelled_sensor_effects(tip, runs)
        if unmodelled:
            trustworthy = False
            lines.append(
                f"the fingertip ({tip.name}) has "
                + ", ".join(unmodelled)
                + ": the estimator does not model it, and its cost to θ̂ is not in the "
                "intervals (docs/calibration.md §10)"
            )
    return ident, trustworthy, lines


def _draw_figure(result: CalibrationResult, cal_dir: Path) -> bytes:
    """``report.png``: θ̂ against the simulator's θ (or the final θ̂), written to ``cal_dir``."""
    from catchctl.analysis.calibration_figure import calibration_figure

    ident, true_theta = result.ident, result.true_theta
    ref = true_theta if true_theta is not None else ident.theta
    label = "true θ (simulator)" if true_theta is not None else "final θ̂"
    what = "θ̂(t)" if ident.channel == "field" else "θ̂"
    png = calibration_figure(
        ident,
        ref,
        f"{result.material.name}: {what} relative to {label}; channel {ident.channel}",
        result.true_layer_mm if true_theta is not None else None,
    )
    result.figure_path = atomic_write_bytes(cal_dir / "report.png", png)
    return png


@single_blas_thread
def calibrate(cfg: CalibrateConfig) -> CalibrationResult:
    """Run ``calibrate`` end to end (module docstring).

    Raises
    ------
    InputError, MaterialError, LogFormatError
        Bad options or replay files: nothing was started and nothing written.
    SafetyStop
        A run left the material's range (its log records why).
    CalibrationError
        The runs cannot be stacked.
    """
    t_start = time.perf_counter()
    inputs = _checked_inputs(cfg)
    name = f"catchctl calibrate {inputs.material.name}"
    with live_server(check_live(cfg), name, announce=cfg.progress) as live:
        return _calibrate(cfg, inputs, t_start, live)


def _calibrate(
    cfg: CalibrateConfig, inputs: _Inputs, t_start: float, live: LiveServer | None
) -> CalibrationResult:
    """:func:`calibrate` once its inputs are checked; every log also goes to ``live``."""
    material = inputs.material
    timings: dict[str, float] = {}
    runs = _all_runs(cfg, inputs, timings, live)
    t0 = time.perf_counter()
    ident, trustworthy, lines = _identify(cfg, inputs, runs)
    timings["identify_s"] = time.perf_counter() - t0
    true = next((r.true_theta for r in runs if r.true_theta), None)
    cal_id = f"calibrate-{material.name}-{_stamp()}"
    cal_dir = Path(cfg.out) / cal_id
    cal_dir.mkdir(parents=True, exist_ok=True)
    result = CalibrationResult(
        material=material,
        runs=runs,
        ident=ident,
        trustworthy=trustworthy,
        verdict=lines,
        true_theta=None if true is None else Theta.from_dict(true).to_array(),
        calibration_path=inputs.calibration_path,
        calibration_written=False,
        log_path=cal_dir / "calibration.mcap",
        figure_path=None,
        timings=timings,
    )
    png = _draw_figure(result, cal_dir) if cfg.figure else None
    meta = {
        "kind": "calibration-result",
        "run_id": cal_id,
        "material": material.name,
        "device": cfg.device,
        "channel": ident.channel,
        "true_theta": true,
        "command_line": list(cfg.command_line),
    }
    _write_log(cal_dir / "calibration.mcap", result, png, meta, live)
    if trustworthy or cfg.force:
        _write_calibration(result, inputs.calibration_path)
    timings["total_s"] = time.perf_counter() - t_start
    return result


def _all_runs(
    cfg: CalibrateConfig, inputs: _Inputs, timings: dict[str, float], live: LiveServer | None
) -> list[RunData]:
    """The excitation runs recorded now (timed as ``runs_s``), then the replayed ones."""
    runs: list[RunData] = []
    if cfg.runs > 0:
        station = _simulated_station(cfg, inputs)
        t0 = time.perf_counter()
        runs.extend(
            _run_excitations(
                cfg, inputs.material, station, inputs.want_field, inputs.calibration_path, live
            )
        )
        timings["runs_s"] = time.perf_counter() - t0
    return runs + inputs.replays


def _write_calibration(result: CalibrationResult, path: Path) -> None:
    """Write the calibration file, the previous one kept beside it (calibration_file.py)."""
    record = _calibration_record(result)
    # SIGTERM and SIGHUP wait until both the keep and the write are done
    with deferred_signals():
        result.previous_calibration = keep_previous(path)
        write_calibration(path, record)
    result.calibration_written = True
