"""``catchctl calibrate``: excite, record, replay, identify θ, report, write the calibration.

1. Check everything that can be checked before anything moves: the material, the
   options, every replayed log (complete, same material, same grid, the channel needed).
2. Run the excitation programs (excitation.py) as force commands on the station, each
   recorded to ``<out>/<run-id>/run.mcap`` with what it is (material, program, seed,
   channel, the true θ when simulated). The safety layer (devices/safety.py) stops a run
   that leaves the material's range.
3. Stack the current runs and the replayed ones (the paper's historical replay) and run
   the adaptive observer over them; batch least squares on the same data is the
   reference; the persistence-of-excitation figures say whether the data determine θ.
   With the full-field channel every grid node is a regression row; with the contact
   face alone the observer's PDE copy is fitted to the taxel compressions (face_only.py).
4. Report θ̂ with 95 % intervals, the PE figures and what the channel identifies; draw
   ``report.png``; log θ̂(t) to ``<out>/<cal-id>/calibration.mcap``; write the
   calibration file atomically — only when the estimate is trustworthy, or with
   ``force`` (then marked ``trustworthy = false``). A failed or interrupted run never
   touches an existing calibration file.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import catchctl
from catchctl.core.defaults import CONTROL_DT_S
from catchctl.core.files import atomic_write_bytes
from catchctl.core.frames import SensorFrame
from catchctl.core.layouts import TaxelLayout
from catchctl.core.names import CHANNELS, PARAM_NAMES
from catchctl.core.progress import Progress
from catchctl.devices.protocol import Station
from catchctl.devices.safety import GuardedStation
from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
from catchctl.errors import (
    CalibrationError,
    InputError,
    LogFormatError,
    MaterialError,
)
from catchctl.identification.batch import (
    DEFAULT_BLOCK_S,
    BatchResult,
    batch_least_squares,
    combine_discretisation,
    discretisation_error,
    sampling_error,
)
from catchctl.identification.excitation import (
    DEFAULT_SEQUENCE,
    ExcitationProgram,
    make_program,
)
from catchctl.identification.face_only import (
    FaceFit,
    LayerModalPlant,
    ModalPlant,
    compact_traction,
    face_data,
    fit_face,
    reconstruction_bias,
    traction_inverse,
)
from catchctl.identification.fingertip_inverse import FingertipInverse
from catchctl.identification.layer_fit import (
    LayerFit,
    LayerRowBlock,
    LayerStep,
    fit_layer,
    fit_layer_sums,
)
from catchctl.identification.observer import (
    DEFAULT_FILTER_RATE,
    AdaptiveObserver,
    live_columns,
)
from catchctl.identification.persistence import PEReport, diagnose, pe_report
from catchctl.identification.regressor import FieldRegressor, estimate_taxel_noise
from catchctl.materials import resolve_material
from catchctl.model.grid import Grid
from catchctl.model.material import Material, Theta
from catchctl.recording import schemas
from catchctl.recording.reader import open_run
from catchctl.recording.station_record import RecordedStation, decode_grid, decode_layout
from catchctl.recording.writer import RunRecorder
from catchctl.runtime.calibrate_config import CalibrateConfig
from catchctl.runtime.calibrate_config import check_calibrate_config as _validate
from catchctl.runtime.calibrate_config import check_calibrate_outputs as _check_outputs
from catchctl.runtime.calibration_file import (
    CalibrationRecord,
    keep_previous,
    write_calibration,
)
from catchctl.runtime.engine import FrameList, close_log, run_plan
from catchctl.runtime.plans import excitation_plan
from catchctl.runtime.plausible import check_material
from catchctl.runtime.signals import deferred_signals
from catchctl.runtime.stations import guarded
from catchctl.sensing.presets import FingertipParams
from catchctl.sensing.sensor_model import SensorModel

__all__ = [
    "CHANNELS",
    "CalibrateConfig",
    "CalibrationResult",
    "RunData",
    "calibrate",
    "identify",
    "load_replay",
    "run_excitation",
]

_FACE_START_FACTORS = np.array([2.0, 0.5, 2.0, 0.5])
_FACE_START_LAYER = 0.5
# relative Tikhonov weights of the two traction reconstructions (face_only.traction_inverse)
_FACE_SMOOTHING = (1e-4, 1e-2)


@dataclass
class RunData:
    """One run's frames and what it was.

    Attributes
    ----------
    run_id : str
    path : Path
        Its log.
    program : dict
        The excitation (``ExcitationProgram.describe()``), or what the log says.
    replayed : bool
        Read back from a log given with ``--replay``.
    frames : list of SensorFrame
    window_start_s : float
        Start of the identification window, s.
    grid : Grid
    layout : TaxelLayout
    channels : tuple of str
    true_theta : dict or None
        Ground truth of a simulated sample (reporting only, never the estimator).
    threshold_n : float
        The taxels' activation threshold, N.
    """

    run_id: str
    path: Path
    program: dict[str, Any]
    replayed: bool
    frames: list[SensorFrame]
    window_start_s: float
    grid: Grid
    layout: TaxelLayout
    channels: tuple[str, ...]
    true_theta: dict[str, float] | None
    threshold_n: float = 0.02
    true_layer_mm: float | None = None
    """The simulated sample's contact layer (reporting only), mm."""
    field_noise_mm: float = 0.0
    """The full field's noise as the station declares it (its camera's), mm."""

    @property
    def has_field(self) -> bool:
        """The frames carry the full-field channel."""
        return bool(self.frames) and self.frames[0].field_phi is not None

    def window_frames(self, every: int = 1) -> list[SensorFrame]:
        """The frames of the identification window (every ``every``-th)."""
        t0 = self.frames[0].t + self.window_start_s - 1e-9
        inside = [f for f in self.frames if f.t >= t0]
        return inside[::every]

    def describe(self) -> dict[str, Any]:
        """For the calibration file."""
        return {
            "run_id": self.run_id,
            "path": str(self.path),
            "program": str(self.program.get("kind", "?")),
            "replayed": self.replayed,
            "frames": len(self.frames),
            "window_start_s": self.window_start_s,
        }


@dataclass
class Identification:
    """What the estimator found (full field or contact face)."""

    channel: str
    force_source: str
    theta_online: np.ndarray | None
    theta: np.ndarray
    halfwidth: np.ndarray
    statistical_halfwidth: np.ndarray
    systematic: np.ndarray
    pe: PEReport | None
    history_t: np.ndarray
    history_theta: np.ndarray
    history_error: np.ndarray
    identified: np.ndarray
    identifiability: str
    notes: list[str]
    batch: BatchResult | None = None
    face: FaceFit | None = None
    noise_var: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)
    layer_mm: float | None = None
    """The contact layer's thickness ``h`` (contact-layer reading), mm; None otherwise."""
    layer_halfwidth: float = math.nan
    layer: LayerFit | None = None
    field_noise_share: float = 0.0
    """The largest share of a row's energy that the full field's declared noise makes up
    (errors in variables, :func:`field_noise_share`); 0 for a noise-free field."""


@dataclass
class CalibrationResult:
    """The outcome of ``calibrate``."""

    material: Material
    runs: list[RunData]
    ident: Identification
    trustworthy: bool
    verdict: list[str]
    true_theta: np.ndarray | None
    calibration_path: Path | None
    calibration_written: bool
    log_path: Path | None
    figure_path: Path | None
    timings: dict[str, float]
    previous_calibration: Path | None = None
    """Where the calibration that was at :attr:`calibration_path` before is kept."""

    def report_lines(self) -> list[str]:
        """The printed report."""
        ident = self.ident
        out = [
            f"calibrate {self.material.name}: {len(self.runs)} run(s) stacked "
            f"({sum(r.replayed for r in self.runs)} replayed)"
        ]
        for r in self.runs:
            tag = "replayed" if r.replayed else "recorded"
            out.append(f"  {tag}: {r.program.get('kind', '?'):<9} {r.path}")
        out.append(f"channel: {_channel_text(ident)}")
        out.append(f"identifiability: {ident.identifiability}")
        if ident.pe is not None:
            pe = ident.pe
            out.append(
                f"persistent excitation (normalised ∫ψψᵀ, columns scaled to unit RMS, "
                f"{pe.duration_s:.3g} s): λ_min = {pe.min_eig:.3g}, "
                f"condition = {pe.condition:.3g} → "
                + ("PE" if pe.persistent else "NOT persistently exciting")
            )
        if ident.face is not None:
            f = ident.face
            out.append(
                "local identifiability (output-error Jacobian in log θ): singular values "
                + ", ".join(f"{s:.3g}" for s in f.singular_values)
                + f"; condition {f.condition:.3g}"
            )
        label = (
            "θ̂ (face fit)"
            if ident.channel == "face"
            else "θ̂ (GN fit)"
            if ident.layer is not None
            else "θ̂ (batch LS)"
        )
        head = f"{'':<8}{label:>14} {'± 95 %':>11} {'rel':>7}"
        if ident.theta_online is not None:
            head += f" {'θ̂ online':>12}"
        if self.true_theta is not None:
            head += f" {'true (sim)':>12} {'error':>8}"
        good = self.trustworthy
        out.append(head if good else head + "   [NOT TRUSTWORTHY]")
        for i, name in enumerate(PARAM_NAMES):
            th, hw = ident.theta[i], ident.halfwidth[i]
            rel = hw / abs(th) if th != 0 else math.inf
            mark = "" if ident.identified[i] else "  (not identified)"
            if ident.identified[i]:
                line = f"{name:<8}{th:>14.5g} {hw:>11.3g} {rel:>7.1%}"
            else:
                line = f"{name:<8}{'—':>14} {'—':>11} {'—':>7}"
            if ident.theta_online is not None:
                line += f" {ident.theta_online[i]:>12.5g}"
            if self.true_theta is not None:
                tt = self.true_theta[i]
                err = f"{(th - tt) / abs(tt):>+8.2%}" if ident.identified[i] else f"{'—':>8}"
                line += f" {tt:>12.5g} {err}"
            out.append(line + mark)
        if ident.layer_mm is not None:
            line = (
                f"{'h':<8}{ident.layer_mm:>14.5g} {ident.layer_halfwidth:>11.3g} "
                f"{ident.layer_halfwidth / abs(ident.layer_mm):>7.1%}"
            )
            true_h = next((r.true_layer_mm for r in self.runs if r.true_layer_mm), None)
            if self.true_theta is not None and true_h is not None:
                line += " " * (13 if ident.theta_online is not None else 0)
                line += f" {true_h:>12.5g} {(ident.layer_mm - true_h) / true_h:>+8.2%}"
            out.append(line + "  (contact layer, mm)")
        out.append("units: ε mm²/s, a1 mm³/(N·s), a2 mm³/N, λ 1/s")
        out.extend(ident.notes)
        out.extend(self.verdict)
        if self.calibration_written:
            out.append(f"calibration file: {self.calibration_path}")
            if self.previous_calibration is not None:
                out.append(f"previous calibration kept as {self.previous_calibration}")
        elif self.calibration_path is not None:
            out.append(
                f"no calibration file written (the existing one, if any, is unchanged): "
                f"{self.calibration_path}"
            )
        if self.log_path is not None:
            out.append(f"θ̂(t) log: {self.log_path}")
        if self.figure_path is not None:
            out.append(f"figure: {self.figure_path}")
        return out

    def summary(self) -> dict[str, Any]:
        """Plain data (``--json``)."""
        ident = self.ident
        return {
            "material": self.material.name,
            "channel": ident.channel,
            "force_source": ident.force_source,
            "theta": dict(zip(PARAM_NAMES, ident.theta.tolist(), strict=True)),
            "halfwidth_95": dict(zip(PARAM_NAMES, ident.halfwidth.tolist(), strict=True)),
            "theta_online": None
            if ident.theta_online is None
            else dict(zip(PARAM_NAMES, ident.theta_online.tolist(), strict=True)),
            "true_theta": None
            if self.true_theta is None
            else dict(zip(PARAM_NAMES, self.true_theta.tolist(), strict=True)),
            "pe": None if ident.pe is None else ident.pe.to_dict(),
            "identifiability": ident.identifiability,
            "identified": [bool(v) for v in ident.identified],
            "contact_layer_mm": ident.layer_mm,
            "contact_layer_halfwidth_95": None if ident.layer_mm is None else ident.layer_halfwidth,
            "trustworthy": self.trustworthy,
            "verdict": self.verdict,
            "runs": [r.describe() for r in self.runs],
            "calibration_file": str(self.calibration_path) if self.calibration_written else None,
            "previous_calibration": None
            if self.previous_calibration is None
            else str(self.previous_calibration),
            "log": None if self.log_path is None else str(self.log_path),
            "figure": None if self.figure_path is None else str(self.figure_path),
        }

    @property
    def failure(self) -> str:
        """One line for the exit when the estimate is not trustworthy."""
        if not self.verdict:
            return "estimate not trustworthy"
        return " ".join(s.strip() for s in self.verdict)


def _channel_text(ident: Identification) -> str:
    if ident.channel == "field":
        src = (
            "taxel forces (the fingertip)"
            if ident.force_source == "taxels"
            else "the field channel's face traction (simulator ground truth)"
        )
        return f"full field (φ on every grid node, a camera/DIC or the simulator), force from {src}"
    return "contact face only (taxel forces and compressions, what a real fingertip gives)"


# ---- validation -------------------------------------------------------------------------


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
    with RunRecorder(path, meta, station=info) as rec:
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


# ---- identification ---------------------------------------------------------------------


def _same_grid(a: Grid, b: Grid) -> bool:
    return a.describe() == b.describe()


def _field_regressor(
    runs: Sequence[RunData], force_source: str, noise_var: float, gate_n: float | None
) -> FieldRegressor:
    grid = runs[0].grid
    weights = (
        SensorModel(runs[0].layout, grid).force_weights() if force_source == "taxels" else None
    )
    return FieldRegressor(
        grid,
        force_source,  # type: ignore[arg-type]
        weights,
        force_noise_var=noise_var if force_source == "taxels" and noise_var > 0 else None,
        gate_n=gate_n,
    )


def _full_field(
    runs: Sequence[RunData],
    force_source: str,
    filter_rate: float,
    block_s: float,
    every: int,
    noise_var: float,
    gate_n: float | None = None,
) -> tuple[AdaptiveObserver, BatchResult]:
    reg = _field_regressor(runs, force_source, noise_var, gate_n)
    obs = AdaptiveObserver(reg, rate=filter_rate)
    windows, samples = _field_samples(runs, reg, every)
    for w, s in zip(windows, samples, strict=True):
        obs.add_block(s[0], w[0].t)
    k_max = max(len(w) for w in windows)
    for k in range(1, k_max):
        obs.step([(b, w[k].t, samples[b][k]) for b, w in enumerate(windows) if k < len(w)])
    return obs, batch_least_squares(obs.steps, block_s=block_s)


def identify(
    runs: Sequence[RunData],
    material: Material,
    channel: str = "auto",
    force_source: str = "taxels",
    filter_rate: float = DEFAULT_FILTER_RATE,
    block_s: float = DEFAULT_BLOCK_S,
    fingertip: FingertipParams | None = None,
) -> Identification:
    """Estimate θ from stacked runs (no I/O).

    ``fingertip``: the preset the runs were recorded with; its linear dynamics (skin
    creep, crosstalk) are inverted on the taxel forces before anything else
    (identification/fingertip_inverse.py).

    Raises
    ------
    CalibrationError
        Runs on different grids, a field channel asked of runs without it, too little data.
    InputError
        A noisy full field (declared ``field_noise_mm`` > 0) under the face-traction
        reading, whose linear observer has no correction for it.
    """
    if not runs:
        raise CalibrationError("no runs to identify from")
    grid = runs[0].grid
    for r in runs[1:]:
        if not _same_grid(r.grid, grid):
            raise CalibrationError(
                f"{r.path}: recorded on the grid {r.grid.describe()}, the other runs on "
                f"{grid.describe()}; stacking needs one grid"
            )
    has_field = all(r.has_field for r in runs)
    if channel == "auto":
        channel = "field" if has_field else "face"
    if channel == "field" and not has_field:
        missing = next(r for r in runs if not r.has_field)
        raise CalibrationError(
            f"{missing.path}: no full-field channel in this run; use --channel face"
        )
    if channel == "field" and material.contact_layer_mm is None and field_noise_variance(runs) > 0:
        # the linear observer's rows have no errors-in-variables term for a noisy field;
        # uncorrected, 1 µm makes θ̂ ~90 % low (docs/calibration.md §10)
        raise InputError(
            "a noisy full field (field noise > 0) needs the contact-layer reading: the "
            "face-traction reading's observer has no field-noise correction"
        )
    forces = [np.array([f.taxel_force for f in r.window_frames()]) for r in runs]
    active = [np.array([f.activated for f in r.window_frames()]) for r in runs]
    if any(f.shape[0] < 10 for f in forces):
        raise CalibrationError("a run has fewer than 10 frames in its identification window")
    noise_var = estimate_taxel_noise(np.concatenate(forces), np.concatenate(active))
    gate_n = None
    if fingertip is not None:
        runs, noise_var = _invert_fingertip(runs, fingertip, noise_var)
        gate_n = _identification_gate(noise_var, fingertip)
    timings: dict[str, float] = {}
    if channel == "field" and material.contact_layer_mm is not None:
        ident = _identify_field_layer(
            runs, force_source, filter_rate, block_s, noise_var, timings, gate_n
        )
    elif channel == "field":
        ident = _identify_field(runs, force_source, filter_rate, block_s, noise_var, timings)
    else:
        ident = _identify_face(runs, material, noise_var, block_s, timings)
    if fingertip is not None:
        ident.notes.append(_fingertip_note(fingertip))
    return ident


def _fingertip_note(tip: FingertipParams) -> str:
    """What the estimator did with the fingertip's dynamics (docs/calibration.md §10)."""
    inverted = []
    if tip.creep_fraction > 0:
        inverted.append(f"skin creep ({tip.creep_fraction:.0%} over {tip.creep_tau_s:g} s)")
    if tip.crosstalk > 0:
        inverted.append(f"crosstalk ({tip.crosstalk:.0%} per neighbour)")
    done = " and ".join(inverted) + " inverted on the taxel forces; " if inverted else ""
    return (
        f"fingertip {tip.name}: {done}latency, jitter and dropped frames taken from the "
        "frames' sampling stamps; offsets tared"
        + (
            f"; drift ({tip.drift_n_per_sqrt_s:g} N/√s) not modelled"
            if tip.drift_n_per_sqrt_s
            else ""
        )
    )


_GATE_SIGMAS = 4.0


def _identification_gate(noise_var: float, fingertip: FingertipParams) -> float:
    """Where the full field's rows read a tared taxel as unloaded, N: four standard
    deviations of its reading noise (an unloaded taxel passes that in 6·10⁻⁵ of its
    frames), or the fingertip's activation threshold when that is lower.

    The activation threshold is a contact-detection setting (0.05 N on px6ax-realistic);
    gating the rows there truncates the contact's rim, which cost a2 its interval
    (±21 % against ±8 % at 0.02 N, docs/calibration.md §10). Tared readings are signed,
    so a lower gate adds no clipped-noise bias; no gate at all lets the drift of the
    unloaded taxels into the rows as uncorrected errors in variables (measured: a1
    −1.0 % against ±0.3 %).
    """
    return min(fingertip.threshold_n, _GATE_SIGMAS * math.sqrt(max(noise_var, 0.0)))


def _invert_fingertip(
    runs: Sequence[RunData], fingertip: FingertipParams, noise_var: float
) -> tuple[list[RunData], float]:
    """The runs with the fingertip's creep and crosstalk undone on every frame, and the
    reading noise's variance after that (measured on the readings themselves, where it
    is white; the unmixing's gain applied, the creep's inverse has unit gain where the
    regression filters work)."""
    inverse = FingertipInverse(fingertip, runs[0].layout)
    if not inverse.active:
        return list(runs), noise_var
    # replayed runs are taken as they were recorded: their log's fingertip may not be
    # this one (docs/calibration.md §10)
    out = [
        r if r.replayed else dataclasses.replace(r, frames=inverse.correct(r.frames)) for r in runs
    ]
    return out, noise_var * inverse.noise_gain()


def _identify_field(
    runs: Sequence[RunData],
    force_source: str,
    filter_rate: float,
    block_s: float,
    noise_var: float,
    timings: dict[str, float],
) -> Identification:
    t0 = time.perf_counter()
    obs, res = _full_field(runs, force_source, filter_rate, block_s, 1, noise_var)
    timings["observer_and_batch_s"] = time.perf_counter() - t0
    # the same on every other frame: the O(T²) sampling bias (batch.py)
    _, half = _full_field(runs, force_source, filter_rate, block_s, 2, noise_var)
    statistical = res.halfwidth.copy()
    systematic = discretisation_error(res.theta, half.theta)
    if force_source == "taxels":
        # the gate reads a taxel below its threshold as 0: a fit with twice the threshold
        # shows what the truncation of small forces (and the quantisation near it) costs
        gate = 2.0 * max(r.threshold_n for r in runs)
        _, gated = _full_field(runs, force_source, filter_rate, block_s, 1, noise_var, gate)
        systematic = systematic + np.abs(res.theta - gated.theta)
    combine_discretisation(res, systematic)
    noise_gram = np.tensordot(res.weights, _noise_sum(obs), axes=1)
    duration = max(r.window_frames()[-1].t - r.window_frames()[0].t for r in runs)
    pe = pe_report(
        res.gramian, noise_gram, duration_s=duration, alive=live_columns(obs.acc["gram"])
    )
    t, th, err = obs.history.arrays()
    src = "taxels" if force_source == "taxels" else "field"
    identifiability = (
        "all four parameters (every grid node is a row: ε, λ from all of them, a1, a2 from "
        "the contact-face rows where the force acts)"
    )
    notes = _field_notes(
        src, noise_var, "the regressor's", res.n_blocks, block_s, res.dof, "|θ̂(T) − θ̂(2T)|/3"
    )
    return Identification(
        channel="field",
        force_source=src,
        theta_online=obs.theta_hat.copy(),
        theta=res.theta.copy(),
        halfwidth=res.halfwidth.copy(),
        statistical_halfwidth=statistical,
        systematic=res.discretisation.copy(),
        pe=pe,
        history_t=t,
        history_theta=th,
        history_error=err,
        identified=res.excited.copy(),
        identifiability=identifiability,
        notes=notes,
        batch=res,
        noise_var=noise_var,
        timings=timings,
    )


_ONLINE_EVERY_S = 0.05
_LAYER_MIN_T2 = 9.0


def _add_steps(a: LayerStep, b: LayerStep) -> LayerStep:
    return LayerStep(
        a.block,
        b.t,
        a.dt + b.dt,
        a.inner + b.inner,
        a.face + b.face,
        a.noise + b.noise,
        a.rows + b.rows,
        a.inner_noise + b.inner_noise,
        a.face_noise + b.face_noise,
    )


def field_noise_variance(runs: Sequence[RunData]) -> float:
    """Variance of the full field's noise per node and frame, mm², as the stations declare
    it (a camera's or DIC's specification; the simulator's ``--field-noise``).

    Declared, not estimated: the fourth difference in time (:func:`measured_field_noise`)
    of a noise-free field at 60 Hz is not zero (a 2 Hz multisine of 0.5 mm leaves
    ``(ωT)⁴A`` ≈ 1 µm), and subtracting that as noise would bias the fit.
    """
    return max((r.field_noise_mm**2 for r in runs), default=0.0)


def measured_field_noise(runs: Sequence[RunData]) -> float:
    """The field noise's standard deviation read off the data, mm: the fourth difference
    in time of every node's φ (regressor.estimate_taxel_noise), pooled over nodes and
    runs — a check of the declared level, reported beside it."""
    series = [
        np.array([np.asarray(f.field_phi, dtype=float).ravel() for f in r.window_frames()])
        for r in runs
    ]
    pooled = [estimate_taxel_noise(x) for x in series if x.shape[0] >= 5]
    return math.sqrt(float(np.mean(pooled))) if pooled else 0.0



FIELD_NOISE_SHARE_MAX = 0.5
"""Largest share of a row's energy the declared full-field noise may make up.

Beyond it the errors-in-variables correction subtracts more than it leaves, and the
coverage studies of docs/calibration.md §10 found intervals that miss the truth by
far (silicone-60a at 1 µm: −98 % ± 1 %); at 0.1 µm the share was 0.01 (nano-foam) to
0.20 (silicone-60a) and every interval covered."""


def _raise_if_noise_swamps(runs: Sequence[RunData], when: str, exc: CalibrationError) -> None:
    """Name the declared full-field noise as the cause when it left no rows to fit."""
    declared = math.sqrt(field_noise_variance(runs))
    if declared > 0:
        raise CalibrationError(
            f"{when} the declared full-field noise (σ = {declared:.3g} mm) swamps the "
            f"interior rows ({exc}); record a stiller field, larger deformations, longer "
            "runs or a faster camera"
        ) from None


def field_noise_share(steps: Sequence[LayerStep]) -> float:
    """The largest share of a row's energy that the declared full-field noise makes up.

    For each diagonal entry of the accumulated interior and face Gramians (the rows'
    signals ``Y, D, P`` and the face's), the expected noise part (``inner_noise``,
    ``face_noise``, errors in variables) over the raw sum. Near 0 the correction is a
    small adjustment; near 1 the rows are mostly noise and the corrected Gramian is a
    difference of two nearly equal numbers, so the fit and its intervals are not to be
    trusted (:data:`FIELD_NOISE_SHARE_MAX`).
    """
    if not steps:
        return 0.0
    shares = []
    for raw, noise in (
        (sum(s.inner for s in steps), sum(s.inner_noise for s in steps)),
        (sum(s.face for s in steps), sum(s.face_noise for s in steps)),
    ):
        d_raw, d_noise = np.diag(raw), np.diag(noise)
        ok = d_raw > 0
        if ok.any():
            shares.append(float(np.max(d_noise[ok] / d_raw[ok])))
    return max(shares, default=0.0)


def _field_samples(
    runs: Sequence[RunData], reg: FieldRegressor, every: int
) -> tuple[list[list[SensorFrame]], list[list[Any]]]:
    windows = [r.window_frames(every) for r in runs]
    samples = [[reg.sample(f) for f in w] for w in windows]
    for r, s in zip(runs, samples, strict=True):
        if r.window_start_s == 0.0:
            # A run starts at rest: the force there is 0, whatever the taxels' noise reads.
            # (Its noisy reading would enter ψ₃'s initial-condition term, which weighs it
            # by τe^{−L′τ} for seconds.)
            first = s[0]
            s[0] = type(first)(
                first.phi,
                np.zeros_like(first.force),
                None if first.noise_var is None else np.zeros_like(first.force),
            )
    return windows, samples


def _layer_full_field(
    runs: Sequence[RunData],
    force_source: str,
    filter_rate: float,
    block_s: float,
    every: int,
    noise_var: float,
    gate_n: float | None = None,
    online: bool = False,
) -> tuple[LayerFit, list[LayerStep], tuple[np.ndarray, np.ndarray]]:
    """The contact-layer reading's fit (layer_fit.py), with θ̂(t) when ``online``."""
    grid = runs[0].grid
    reg = _field_regressor(runs, force_source, noise_var, gate_n)
    windows, samples = _field_samples(runs, reg, every)
    field_var = field_noise_variance(runs)
    blocks = [
        LayerRowBlock(reg, filter_rate, s[0], b, field_noise_var=field_var)
        for b, s in enumerate(samples)
    ]
    steps: list[LayerStep] = []
    hist_t: list[float] = []
    hist: list[np.ndarray] = []
    theta: np.ndarray | None = None
    total: LayerStep | None = None
    next_t = _ONLINE_EVERY_S
    k_max = max(len(w) for w in windows)
    for k in range(1, k_max):
        for b, w in enumerate(windows):
            if k < len(w):
                step = blocks[b].advance(w[k].t - w[0].t, samples[b][k])
                steps.append(step)
                if online:
                    total = step if total is None else _add_steps(total, step)
        now = max(blk.elapsed for blk in blocks)
        if online and total is not None and now >= next_t - 1e-9:
            next_t += _ONLINE_EVERY_S
            try:
                theta = fit_layer_sums(total, grid.hx, theta)
            except (CalibrationError, np.linalg.LinAlgError, ValueError):
                continue  # not excited yet
            hist_t.append(now)
            hist.append(theta.copy())
    fit = fit_layer(steps, grid.hx, block_s)
    return fit, steps, (np.asarray(hist_t), np.array(hist).reshape(-1, 5))


def _identify_field_layer(
    runs: Sequence[RunData],
    force_source: str,
    filter_rate: float,
    block_s: float,
    noise_var: float,
    timings: dict[str, float],
    gate_n: float | None = None,
) -> Identification:
    """Full field under the contact-layer reading: θ and the layer ``h`` (layer_fit.py).

    ``gate_n``: read a taxel at or below this force as unloaded (default: the frames'
    activation flags); the intervals' gate term compares with twice the gate.
    """
    t0 = time.perf_counter()
    try:
        fit, steps, (hist_t, hist) = _layer_full_field(
            runs, force_source, filter_rate, block_s, 1, noise_var, gate_n, online=True
        )
    except CalibrationError as exc:
        _raise_if_noise_swamps(runs, "at the frame rate", exc)
        raise
    timings["layer_fit_s"] = time.perf_counter() - t0
    try:
        half, _, _ = _layer_full_field(
            runs, force_source, filter_rate, block_s, 2, noise_var, gate_n
        )
        third, _, _ = _layer_full_field(
            runs, force_source, filter_rate, block_s, 3, noise_var, gate_n
        )
    except CalibrationError as exc:
        # with fewer frames the noise's share of the interior Gramian grows until the
        # corrected Gramian is no longer positive: the sampling term cannot be read
        _raise_if_noise_swamps(
            runs, "no sampling term: at a half or a third of the frame rate", exc
        )
        raise
    statistical = fit.halfwidth.copy()
    # the layer's mode is faster than a 60 Hz frame rate: the sampling bias's order is
    # read off three rates instead of assumed to be two (batch.sampling_error)
    systematic = sampling_error(fit.theta, half.theta, third.theta)
    if force_source == "taxels":
        gate = 2.0 * (max(r.threshold_n for r in runs) if gate_n is None else gate_n)
        gated, _, _ = _layer_full_field(
            runs, force_source, filter_rate, block_s, 1, noise_var, gate
        )
        systematic = systematic + np.abs(fit.theta - gated.theta)
    halfwidth = statistical + systematic
    # PE of θ with h fitted beside it: the Schur complement of h in the information
    info = fit.information
    schur = info[:4, :4] - np.outer(info[:4, 4], info[4, :4]) / max(info[4, 4], 1e-300)
    duration = max(r.window_frames()[-1].t - r.window_frames()[0].t for r in runs)
    # a parameter counts as excited when the data tell it from zero: its t-statistic
    # squared (θ̂/se)² plays the column SNR of the linear rows, at least 3² (an estimate
    # within three standard errors of 0 carries nothing but noise; how well the excited
    # ones are determined is the intervals' verdict); se from the block sandwich, or per
    # sample interval when there are too few blocks
    var = np.diag(fit.covariance)[:4]
    # per-interval blocks ignore the filter's memory (~order/L′ s): inflate by the
    # intervals in one memory length, the effective count of correlated samples
    frames_per_s = max(len(r.window_frames()) for r in runs) / max(
        max(r.window_frames()[-1].t - r.window_frames()[0].t for r in runs), 1e-9
    )
    memory = max(2.0 / filter_rate * frames_per_s, 1.0)
    var = np.where(np.isfinite(var), var, memory * np.diag(fit.step_covariance)[:4])
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = np.where(var > 0, fit.theta[:4] ** 2 / var, np.inf)
    snr = np.where(np.isfinite(snr) | (var > 0), snr, 0.0)
    noise_gram = np.diag(np.diag(schur) / np.where(snr > 0, snr, 1e-300))
    pe = pe_report(
        schur,
        noise_gram,
        min_snr=_LAYER_MIN_T2,
        duration_s=duration,
        alive=np.ones(4, dtype=bool),
    )
    src = "taxels" if force_source == "taxels" else "field"
    notes = _field_notes(
        src,
        noise_var,
        "the face rows'",
        fit.n_blocks,
        block_s,
        fit.dof,
        "|θ̂(T) − θ̂(2T)|/(2^p − 1), its order p read off the rates T, 2T, 3T",
    )
    if gate_n is not None and src == "taxels":
        notes.append(
            f"taxels gated at {gate_n:.3g} N (four standard deviations of the tared "
            "reading noise), not at the fingertip's activation threshold, a contact-"
            "detection setting that would truncate the contact's rim"
        )
    declared = math.sqrt(field_noise_variance(runs))
    if declared > 0:
        notes.append(
            f"full-field noise: σ = {declared:.3g} mm per node and frame as declared "
            f"(the data's fourth differences read {measured_field_noise(runs):.3g} mm), "
            "removed from the rows' Gramians: errors-in-variables correction"
        )
    notes.append(
        "contact-layer reading: the interior rows give ε, λ; the face rows, bilinear in "
        "θ, give a1, a2 and the layer h (Gauss–Newton on the rows' Gramians, "
        "docs/model.md §8)"
    )
    err = np.tile(fit.residual_rms, (max(hist_t.size, 1), 1))
    return Identification(
        channel="field",
        force_source=src,
        theta_online=hist[-1, :4].copy() if hist.size else None,
        theta=fit.theta[:4].copy(),
        halfwidth=halfwidth[:4],
        statistical_halfwidth=statistical[:4],
        systematic=systematic[:4],
        pe=pe,
        history_t=hist_t if hist_t.size else np.array([0.0]),
        history_theta=hist[:, :4] if hist.size else fit.theta[None, :4],
        history_error=err,
        identified=np.ones(4, dtype=bool),
        identifiability=(
            "all four parameters and the contact layer h (ε, λ from every node below the "
            "face, a1, a2, h from the contact-face rows where the force acts)"
        ),
        notes=notes,
        noise_var=noise_var,
        timings=timings,
        layer_mm=float(fit.theta[4]),
        layer_halfwidth=float(halfwidth[4]),
        layer=fit,
        field_noise_share=field_noise_share(steps),
    )


def _field_notes(
    src: str,
    noise_var: float,
    gramian: str,
    n_blocks: int,
    block_s: float,
    dof: int,
    sampling: str,
) -> list[str]:
    """The full field's notes on the force noise and on what its intervals contain."""
    notes = []
    if src == "taxels":
        notes.append(
            f"force noise from the data: σ = {math.sqrt(noise_var):.3g} N per taxel "
            f"(removed from {gramian} Gramian: errors-in-variables correction)"
            if noise_var > 0
            else "force noise from the data: none detected"
        )
    gate = " and the taxel-gate term |θ̂(gate) − θ̂(2·gate)|" if src == "taxels" else ""
    notes.append(
        f"95 % intervals: block-sandwich covariance over {n_blocks} blocks of {block_s:g} s "
        f"(t, {dof} dof) plus the sampling term {sampling}{gate}"
    )
    return notes


def _noise_sum(obs: AdaptiveObserver) -> np.ndarray:
    return obs.acc["noise"]


def _identify_face(
    runs: Sequence[RunData],
    material: Material,
    noise_var: float,
    block_s: float,
    timings: dict[str, float],
) -> Identification:
    grid = runs[0].grid
    layered = material.contact_layer_mm is not None
    plant = LayerModalPlant(grid) if layered else ModalPlant(grid)
    sensor = SensorModel(runs[0].layout, grid)
    dw = sensor.displacement_weights().toarray()
    taxels = np.flatnonzero(np.abs(dw).sum(axis=1) > 0)
    start = material.theta.to_array() * _FACE_START_FACTORS
    if layered:
        start = np.append(start, material.contact_layer_mm * _FACE_START_LAYER)
    weights = sensor.force_weights()
    gate = max(r.threshold_n for r in runs)
    # The taxels see the traction only through their cells: below the taxel scale it
    # must be assumed, and the fit depends on that assumption. Two equally defensible
    # reconstructions are each fitted and bias-corrected, and their difference is a
    # model-discrepancy term of the intervals (docs/calibration.md §5, §6). Face-traction
    # reading: Tikhonov smoothings a factor 100 apart, θ̂ their mean. Contact-layer
    # reading, where the face answers the traction locally: a compact contact pressure
    # (θ̂) and the smooth inverse (docs/model.md §8).
    reconstructions: list[Any]
    if layered:
        reconstructions = [
            functools.partial(compact_traction, force_weights=weights, grid=grid),
            traction_inverse(weights, grid, alpha=_FACE_SMOOTHING[1]),
        ]
    else:
        reconstructions = [traction_inverse(weights, grid, alpha=a) for a in _FACE_SMOOTHING]
    fits, corrected, biases = [], [], []
    t0 = time.perf_counter()
    for inverse in reconstructions:
        data = [
            face_data(r.frames, plant, inverse, taxels, r.window_start_s, noise_var) for r in runs
        ]
        fit = fit_face(plant, dw[taxels], data, start, block_s=block_s)
        # a parametric bootstrap of the taxel round trip estimates the bias it causes
        bias = reconstruction_bias(
            plant, dw[taxels], data, fit.theta, weights, inverse, gate, block_s
        )
        fits.append(fit)
        biases.append(np.abs(bias))
        corrected.append(fit.theta - bias)
    timings["face_fit_s"] = time.perf_counter() - t0
    main = fits[0]
    theta = corrected[0] if layered else 0.5 * (corrected[0] + corrected[1])
    discrepancy = np.abs(corrected[0] - corrected[1])
    statistical = np.maximum(fits[0].halfwidth, fits[1].halfwidth)
    systematic = np.maximum(biases[0], biases[1]) + discrepancy
    halfwidth = statistical + systematic
    t = np.array([0.0])
    identified = np.ones(theta.size, dtype=bool)
    notes = [
        "contact face only: θ̂ from an output-error fit of the observer's PDE copy (its "
        "modes, driven by the taxel forces) to the taxel compressions; the layer below the "
        "face comes from the copy",
        f"force noise from the data: σ = {math.sqrt(noise_var):.3g} N per taxel "
        "(forces projected on their signal subspace before use)",
        "θ̂: mean of two fits with differently smoothed traction reconstructions "
        f"(α = {_FACE_SMOOTHING[0]:g}, {_FACE_SMOOTHING[1]:g}), each corrected for its "
        "reconstruction bias (a parametric bootstrap of the taxel round trip); 95 % "
        "intervals: block-sandwich covariance of the fit plus that bias plus the "
        "traction-model term |θ̂(α₁) − θ̂(α₂)|",
    ]
    if main.all_identified:
        identifiability = (
            "all four parameters"
            + (" and the contact layer h" if layered else "")
            + ", from the lateral shape and the dynamics of the face response (smallest "
            "singular value "
            f"{main.singular_values[-1] / main.singular_values[0]:.2g} of the largest)"
        )
    else:
        good = main.identified_combinations()
        bad = main.unidentified_combinations()
        identifiability = (
            "only combinations: identified "
            + ", ".join(good)
            + "; not identified "
            + ", ".join(bad)
        )
        # a parameter is identified when it has no weight in an unidentified direction
        for v, ok in zip(main.directions, main.identified, strict=True):
            if not ok:
                identified &= np.abs(v) < 0.1
    if layered:
        notes[2] = (
            "contact-layer reading: the PDE copy carries the layer (its thickness h fitted "
            "beside θ); θ̂ from the traction of a compact contact p0(1 − r²/a²)^m fitted "
            f"to the taxel forces, beside a smooth reconstruction (α = {_FACE_SMOOTHING[1]:g}),"
            " each corrected for its reconstruction bias (a parametric bootstrap of the "
            "taxel round trip); 95 % intervals: block-sandwich covariance of the fit plus "
            "that bias plus the traction-model term |θ̂(compact) − θ̂(smooth)|"
        )
    return Identification(
        channel="face",
        force_source="taxels",
        theta_online=None,
        theta=theta[:4],
        halfwidth=halfwidth[:4],
        statistical_halfwidth=statistical[:4],
        systematic=systematic[:4],
        pe=None,
        history_t=t,
        history_theta=theta[None, :4],
        history_error=np.array([[main.residual_rms]]),
        identified=identified[:4],
        identifiability=identifiability,
        notes=notes,
        face=main,
        noise_var=noise_var,
        timings=timings,
        layer_mm=float(theta[4]) if layered else None,
        layer_halfwidth=float(halfwidth[4]) if layered else math.nan,
    )


_MEASURED_DRIFT_N_PER_SQRT_S = 0.001
"""The largest baseline drift whose cost the coverage studies measured inside the
intervals (px6ax-realistic's; docs/calibration.md §10)."""


def _unmodelled_sensor_effects(tip: Any, runs: Sequence[RunData] = ()) -> list[str]:
    """The fingertip's effects that the estimators do not model and whose cost no study
    has measured inside the intervals.

    Modelled: skin creep and crosstalk are inverted (fingertip_inverse.py); latency,
    jitter and dropped frames are uneven sample times, taken from the frames' stamps;
    the offsets are tared; noise and quantisation are the regressors' noise model. Not
    modelled: the baseline's drift (measured to cost nothing beyond the intervals up to
    :data:`_MEASURED_DRIFT_N_PER_SQRT_S`) and saturation, which no linear operation
    undoes (named when a reading of these runs comes within a baseline of full scale).
    """
    out = []
    if tip.drift_n_per_sqrt_s > _MEASURED_DRIFT_N_PER_SQRT_S:
        out.append(
            f"baseline drift ({tip.drift_n_per_sqrt_s:g} N/√s, beyond the "
            f"{_MEASURED_DRIFT_N_PER_SQRT_S:g} N/√s whose cost was measured)"
        )
    peak = max(
        (float(np.max(f.taxel_force)) for r in runs if not r.replayed for f in r.frames),
        default=-math.inf,
    )
    if peak + tip.offset_mean_n + 3.0 * tip.offset_sd_n >= tip.saturation_n:
        out.append(
            f"saturation (a taxel read {peak:.3g} N, within its baseline of the "
            f"{tip.saturation_n:g} N full scale)"
        )
    return out


def _verdict(ident: Identification, rel_tol: float) -> tuple[bool, list[str]]:
    lines: list[str] = []
    ok = True
    if ident.field_noise_share > FIELD_NOISE_SHARE_MAX:
        ok = False
        lines.append(
            f"the full field is too noisy: its declared noise makes up "
            f"{ident.field_noise_share:.0%} of a row's energy (at most "
            f"{FIELD_NOISE_SHARE_MAX:.0%}), so the errors-in-variables correction dominates "
            "the fit and its intervals; record a stiller field, larger deformations or "
            "longer runs"
        )
    if ident.pe is not None and not ident.pe.persistent:
        ok = False
        lines.append("the data are NOT persistently exciting:")
        lines.extend("  " + s for s in diagnose(ident.pe, ident.theta))
    rel = np.where(
        ident.theta != 0, ident.halfwidth / np.maximum(np.abs(ident.theta), 1e-300), np.inf
    )
    wide = [PARAM_NAMES[i] for i in range(4) if not rel[i] <= rel_tol]
    blocks = (
        ident.layer.n_blocks
        if ident.layer is not None
        else ident.batch.n_blocks
        if ident.batch is not None
        else None
    )
    if ok and blocks is not None and not np.all(np.isfinite(ident.halfwidth)):
        ok = False
        n_par = 5 if ident.layer is not None else 4
        lines.append(
            f"no 95 % interval: the block-sandwich covariance needs more time blocks than "
            f"parameters ({blocks} blocks for {n_par}); record longer or more runs"
        )
    elif wide and ok:
        ok = False
        lines.append(
            f"θ̂ is not determined to {rel_tol:.0%}: the 95 % interval of "
            + ", ".join(wide)
            + " is wider"
        )
        if ident.pe is not None:
            weak = _weakest_relative(ident)
            lines.extend("  " + s for s in diagnose(ident.pe, ident.theta, weak))
    if ident.channel == "face" and not ident.identified.all():
        ok = False
        lines.append("the contact face does not identify every parameter: " + ident.identifiability)
    return ok, lines


def _weakest_relative(ident: Identification) -> np.ndarray | None:
    """Least determined direction of the relative covariance, in normalised units."""
    b = ident.batch
    if b is None or ident.pe is None or not np.all(np.isfinite(b.covariance)):
        return None
    d = np.maximum(np.abs(ident.theta), 1e-300)
    rel_cov = b.covariance / np.outer(d, d)
    _, v = np.linalg.eigh(0.5 * (rel_cov + rel_cov.T))
    w = v[:, -1] / d * np.maximum(ident.pe.column_rms, 1e-300)  # to normalised units
    return w


# ---- outputs ----------------------------------------------------------------------------


def _figure(
    result_ident: Identification,
    reference: np.ndarray,
    title: str,
    reference_layer: float | None = None,
) -> bytes:
    """The report figure as PNG bytes (off-screen).

    Full field: θ̂(t) converging and the estimator's error over time. Contact face (one
    estimate, no history): θ̂ against the reference with its 95 % intervals, and the
    singular values that say what the face identifies.
    """
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ident = result_ident
    fig = Figure(figsize=(8.0, 6.0), dpi=100)
    FigureCanvasAgg(fig)
    labels = ["ε", "a1", "a2", "λ"]
    theta, half, ref = list(ident.theta), list(ident.halfwidth), list(reference)
    if ident.layer_mm is not None:
        labels.append("h")
        theta.append(ident.layer_mm)
        half.append(ident.layer_halfwidth)
        ref.append(reference_layer if reference_layer else ident.layer_mm)
    t, th, err = ident.history_t, ident.history_theta, ident.history_error
    if th.shape[0] > 1:
        ax1, ax2 = fig.subplots(2, 1, sharex=True)
        rel = np.abs(th / np.asarray(reference)[None, :] - 1.0)
        for i in range(4):
            ax1.semilogy(t, np.maximum(rel[:, i], 1e-6), label=labels[i])
        ax1.axhline(0.01, color="k", lw=0.6, ls="--")
        ax1.set_ylabel("|θ̂(t)/θ_ref − 1|")
        ax1.legend(loc="upper right", ncol=4, fontsize=8)
        err = np.atleast_2d(err.T).T
        names = ("rows below the face", "force rows (taxel noise)")
        for j in range(err.shape[1]):
            ax2.semilogy(t, np.maximum(err[:, j], 1e-12), label=names[j] if j < 2 else None)
        ax2.set_ylabel(
            "fit residual RMS / signal RMS"
            if ident.layer is not None
            else "observer error RMS / signal RMS"
        )
        ax2.legend(loc="lower right", fontsize=8)
        ax2.set_xlabel("time in the window, s")
    else:
        ax1, ax2 = fig.subplots(2, 1)
        x = np.arange(len(labels))
        rel = np.asarray(theta) / np.asarray(ref) - 1.0
        rel_half = np.asarray(half) / np.abs(np.asarray(ref))
        ax1.errorbar(x, rel, yerr=rel_half, fmt="o", capsize=4)
        ax1.axhline(0.0, color="k", lw=0.6)
        ax1.set_xticks(x, labels)
        ax1.set_ylabel("θ̂/θ_ref − 1, 95 % interval")
        ax1.set_xlabel("parameter")
        if ident.face is not None:
            sv = ident.face.singular_values / ident.face.singular_values[0]
            ax2.bar(np.arange(sv.size), np.maximum(sv, 1e-12))
            ax2.set_yscale("log")
            ax2.axhline(1e-3, color="k", lw=0.6, ls="--")
            ax2.set_xticks(np.arange(sv.size), [f"s{i + 1}" for i in range(sv.size)])
            ax2.set_ylabel("singular value / largest")
            ax2.set_xlabel(
                "directions of the output-error Jacobian in log θ (below the dashed line: "
                "not identified)",
                fontsize=8,
            )
        else:
            ax2.set_axis_off()
            fig.delaxes(ax2)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _write_log(
    path: Path, result: CalibrationResult, png: bytes | None, meta: dict[str, Any]
) -> None:
    ident = result.ident
    cov = None
    if ident.batch is not None and np.all(np.isfinite(ident.batch.covariance)):
        cov = ident.batch.covariance
    pe_min = ident.pe.min_eig if ident.pe is not None else math.nan
    with RunRecorder(path, meta) as rec:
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
        rec.add_metadata("catchctl.calibration", result.summary())
        if png is not None:
            rec.add_attachment(schemas.REPORT_ATTACHMENT, png, "image/png")


def _run_excitations(
    cfg: CalibrateConfig,
    material: Material,
    station: Station,
    want_field: bool,
    cal_path: Path,
) -> list[RunData]:
    """Run ``cfg.runs`` excitation programs in turn on ``station``, each to its own log."""
    runs: list[RunData] = []
    kinds = cfg.programs or DEFAULT_SEQUENCE
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + f"{time.time_ns() % 10**6:06d}"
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
    _validate(cfg)
    t_start = time.perf_counter()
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
    channel = cfg.channel
    if channel == "field" and any(not r.has_field for r in replays):
        bad = next(r for r in replays if not r.has_field)
        raise InputError(f"{bad.path}: no full-field channel in this run; use --channel face")
    want_field = channel == "field" or (channel == "auto" and all(r.has_field for r in replays))
    runs: list[RunData] = []
    timings: dict[str, float] = {}
    if cfg.runs > 0:
        sim_cfg = SimulatorConfig(
            field_channel=want_field,
            frame_rate_hz=cfg.frame_rate_hz,
            noise_n=cfg.noise_n,
            displacement_noise_mm=cfg.displacement_noise_mm,
            quantum_n=cfg.quantum_n,
            seed=cfg.seed,
            **(
                {}
                if cfg.lateral_spacing_mm is None
                else {"lateral_spacing_mm": cfg.lateral_spacing_mm}
            ),
            **({} if cfg.depth_cells is None else {"depth_cells": cfg.depth_cells}),
            fingertip=tip,
            field_noise_mm=cfg.field_noise_mm,
        )
        device = SimulatedStation(material, sim_cfg)
        for r in replays:
            if not _same_grid(r.grid, device.grid):
                raise InputError(
                    f"{r.path}: recorded on the grid {r.grid.describe()}, the simulator "
                    f"uses {device.grid.describe()}; stacking needs one grid"
                )
        station = guarded(device, material)
        t0 = time.perf_counter()
        runs.extend(_run_excitations(cfg, material, station, want_field, cal_path))
        timings["runs_s"] = time.perf_counter() - t0
    runs.extend(replays)
    t0 = time.perf_counter()
    try:
        ident = identify(
            runs, material, channel, cfg.force_source, cfg.filter_rate, cfg.block_s, tip
        )
    except KeyboardInterrupt as exc:
        exc.add_note(
            f"calibrate interrupted while identifying: {len(runs)} complete run log(s) are "
            f"in {cfg.out}; no calibration file written ({cal_path} is unchanged)"
        )
        raise
    timings["identify_s"] = time.perf_counter() - t0
    trustworthy, verdict = _verdict(ident, cfg.rel_tol)
    if tip is not None and cfg.runs > 0:
        unmodelled = _unmodelled_sensor_effects(tip, runs)
        if unmodelled:
            trustworthy = False
            verdict.append(
                f"the fingertip ({tip.name}) has "
                + ", ".join(unmodelled)
                + ": the estimator does not model it, and its cost to θ̂ is not in the "
                "intervals (docs/calibration.md §10)"
            )
    true = next((r.true_theta for r in runs if r.true_theta), None)
    true_theta = None if true is None else np.array([float(true[k]) for k in PARAM_NAMES])
    cal_id = (
        f"calibrate-{material.name}-"
        + time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        + (f"{time.time_ns() % 10**6:06d}")
    )
    cal_dir = Path(cfg.out) / cal_id
    cal_dir.mkdir(parents=True, exist_ok=True)
    result = CalibrationResult(
        material=material,
        runs=runs,
        ident=ident,
        trustworthy=trustworthy,
        verdict=verdict,
        true_theta=true_theta,
        calibration_path=cal_path,
        calibration_written=False,
        log_path=cal_dir / "calibration.mcap",
        figure_path=None,
        timings=timings,
    )
    png = None
    if cfg.figure:
        ref = true_theta if true_theta is not None else ident.theta
        label = "true θ (simulator)" if true_theta is not None else "final θ̂"
        true_h = next((r.true_layer_mm for r in runs if r.true_layer_mm), None)
        what = "θ̂(t)" if ident.channel == "field" else "θ̂"
        png = _figure(
            ident,
            ref,
            f"{material.name}: {what} relative to {label}; channel {ident.channel}",
            true_h if true_theta is not None else None,
        )
        result.figure_path = atomic_write_bytes(cal_dir / "report.png", png)
    meta = {
        "kind": "calibration-result",
        "run_id": cal_id,
        "material": material.name,
        "device": cfg.device,
        "channel": ident.channel,
        "true_theta": true,
        "command_line": list(cfg.command_line),
    }
    _write_log(result.log_path, result, png, meta)  # type: ignore[arg-type]
    if trustworthy or cfg.force:
        try:
            theta_hat = Theta.from_array(ident.theta)
        except MaterialError as exc:  # a non-physical estimate (e.g. a2 < 0) is not stored
            raise CalibrationError(
                f"the estimate is not a valid θ ({exc}); nothing written"
            ) from None
        record = CalibrationRecord(
            material=material.name,
            theta=theta_hat,
            halfwidth=dict(zip(PARAM_NAMES, ident.halfwidth.tolist(), strict=True)),
            trustworthy=trustworthy,
            channel=ident.channel,
            force_source=ident.force_source,
            estimator=(
                "Gauss–Newton on the contact-layer reading's interior and face rows "
                "(group-weighted, errors-in-variables corrected), θ̂(t) online beside it"
                if ident.channel == "field" and ident.layer_mm is not None
                else "batch least squares (group-weighted, errors-in-variables corrected) on "
                "the stacked rows; adaptive observer beside it"
                if ident.channel == "field"
                else "output-error fit of the PDE copy to the contact face"
            ),
            identifiability=ident.identifiability,
            pe=ident.pe.to_dict()
            if ident.pe is not None
            else {
                "jacobian_singular_values": ident.face.singular_values.tolist()
                if ident.face is not None
                else [],
            },
            runs=[r.describe() for r in runs],
            software_version=catchctl.__version__,
            created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            theta_online=None
            if ident.theta_online is None
            else dict(zip(PARAM_NAMES, ident.theta_online.tolist(), strict=True)),
            extra={"calibration_log": str(result.log_path), "verdict": verdict},
            contact_layer_mm=ident.layer_mm,
        )
        # the previous calibration is kept, never silently replaced (calibration_file.py)
        with deferred_signals():
            result.previous_calibration = keep_previous(cal_path)
            write_calibration(cal_path, record)
        result.calibration_written = True
    timings["total_s"] = time.perf_counter() - t_start
    return result
