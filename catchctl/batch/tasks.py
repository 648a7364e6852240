"""One run of a plan as a pure task: a spec dict in, a result dict out.

:func:`execute_run` is what a local worker process and a Dask worker both call, with the
same JSON-able spec (:meth:`catchctl.batch.protocol.RunSpec.to_dict`), so a run's result
depends on its spec only: the same seed gives the same numbers wherever it runs. It never
raises for a run that goes wrong: the result says ``failed`` and why, and the batch goes
on. When a run finishes it writes the folder's marker ``batch.json`` last, atomically:
that file is what makes the run complete for ``--resume`` (:mod:`catchctl.batch.state`).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from catchctl.batch.state import MARKER
from catchctl.core.files import atomic_write_text
from catchctl.core.options import from_data, protocol_keys, to_data
from catchctl.errors import CatchctlError
from catchctl.runtime.calibrate_config import CalibrateConfig
from catchctl.runtime.press_config import PressConfig
from catchctl.runtime.signals import in_finalizer, redeliver

__all__ = [
    "calibrate_config",
    "calibration_file",
    "execute_run",
    "press_config",
    "with_config",
    "worker_init",
]

_INTERRUPT = {"active": False, "raised": False}


def _on_sigint(signum: int, frame: Any) -> None:
    # A worker idle between runs ignores Ctrl-C (the batch process decides what happens);
    # a worker in a run gets one KeyboardInterrupt, which the run loop turns into a
    # retract and a recorded stop; a second Ctrl-C does not cut the retract short.
    if _INTERRUPT["active"] and not _INTERRUPT["raised"]:
        if in_finalizer(frame):
            # raised in a __del__ the interrupt would be printed as "Exception ignored"
            # and lost, and the run would go on to its end
            redeliver(signum)
            return
        _INTERRUPT["raised"] = True
        raise KeyboardInterrupt


def worker_init() -> None:
    """Initializer of the local worker processes: Ctrl-C handling, off-screen plotting."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    signal.signal(signal.SIGINT, _on_sigint)


@contextlib.contextmanager
def _running() -> Iterator[None]:
    _INTERRUPT["active"], _INTERRUPT["raised"] = True, False
    try:
        yield
    finally:
        _INTERRUPT["active"] = False


def calibration_file(out: Path, material: str) -> Path:
    """Where the batch keeps a material's calibration file."""
    return out / f"calibrate-{material}" / "calibration.toml"


class _Interrupted(Exception):
    """A run that ended by Ctrl-C: incomplete, to be done again on --resume."""


def _settings(cls: Any, params: dict[str, Any]) -> dict[str, Any]:
    """The plan's settings that are protocol keys of config class ``cls``."""
    return {
        k: tuple(v) if isinstance(v, list) else v
        for k, v in params.items()
        if k in protocol_keys(cls)
    }


def _files(spec: dict[str, Any]) -> tuple[Path, ...]:
    return tuple(Path(f) for f in spec["files"].get("material_files") or ())


def _command_line(spec: dict[str, Any]) -> tuple[str, ...]:
    return ("catchctl", "batch", str(spec.get("protocol", "")))


def press_config(spec: dict[str, Any]) -> PressConfig:
    """The :class:`PressConfig` of a press spec: its settings, identity and files."""
    p, files, out = spec["params"], spec["files"], Path(spec["out"])
    replay = None
    if p["device"] == "replay":
        replay = Path(files["replay_from"]) / spec["run_id"] / "run.mcap"
    return PressConfig(
        material=spec["material"],
        seed=spec["seed"],
        device=p["device"],
        out=out,
        run_id=spec["run_id"],
        calibration=calibration_file(out, spec["material"])
        if p["calibration"] == "batch"
        else None,
        station_file=Path(files["station"]) if files.get("station") else None,
        replay=replay,
        material_files=_files(spec),
        command_line=_command_line(spec),
        # the log's catchctl.run record then says which trial and condition this was
        extra_metadata={
            "trial": spec["trial"],
            "condition": spec["condition"],
            "batch": spec.get("batch"),
        },
        **_settings(PressConfig, p),
    )


def calibrate_config(spec: dict[str, Any]) -> CalibrateConfig:
    """The :class:`CalibrateConfig` of a calibration spec: its settings, identity, files."""
    out = Path(spec["out"])
    return CalibrateConfig(
        material=spec["material"],
        device=spec["params"]["device"],
        seed=spec["seed"],
        # calibrate names its own sub-folders (time-stamped); the batch's unit is run_dir
        out=out / spec["run_id"],
        calibration_file=calibration_file(out, spec["material"]),
        material_files=_files(spec),
        command_line=_command_line(spec),
        **_settings(CalibrateConfig, spec["params"]),
    )


_CONFIGS: dict[str, Callable[[dict[str, Any]], Any]] = {
    "press": press_config,
    "calibrate": calibrate_config,
}


def with_config(spec: dict[str, Any]) -> dict[str, Any]:
    """``spec`` with its run's config as data (``"config"``: ``to_data(cfg)``), what a
    worker rebuilds the config from; an analysis has none."""
    if spec["kind"] in _CONFIGS:
        spec["config"] = to_data(_CONFIGS[spec["kind"]](spec))
    return spec


def _press(spec: dict[str, Any], out: Path) -> dict[str, Any]:
    from catchctl.runtime.press import run_press

    result = run_press(from_data(PressConfig, spec["config"]))
    if result.outcome.interrupted:
        raise _Interrupted(result.outcome.stop_reason or "interrupted")
    return {
        "stop_reason": result.stop_reason,
        "completed": result.completed,
        "samples": result.samples,
        "warnings": list(result.warnings),
        "outputs": ["run.mcap", "report.png", "summary.json"],
    }


def _calibrate(spec: dict[str, Any], out: Path) -> dict[str, Any]:
    from catchctl.errors import CalibrationError
    from catchctl.runtime.calibrate import calibrate

    cfg = from_data(CalibrateConfig, spec["config"])
    run_dir = out / spec["run_id"]
    run_dir.mkdir(parents=True, exist_ok=False)
    target = calibration_file(out, spec["material"])
    result = calibrate(cfg)
    if not result.calibration_written:
        raise CalibrationError(result.failure)
    logs = [r.path for r in result.runs if not r.replayed]
    if result.log_path is not None:
        logs.append(result.log_path)
    summary = result.to_dict()
    return {
        "stop_reason": None,
        "theta": summary["theta"],
        "trustworthy": result.trustworthy,
        "outputs": [target.name],
        "logs": [str(Path(q).relative_to(run_dir)) for q in logs],
    }


def _analyze(spec: dict[str, Any], out: Path) -> dict[str, Any]:
    from catchctl.analysis.study import run_study

    p = spec["params"]
    if p.get("campaign"):  # a fault campaign's table (batch/fault_campaign.py)
        return _campaign(spec, out)
    inputs = [out / r / "run.mcap" for r in spec.get("inputs_complete", p["inputs"])]
    study, _, files = run_study(
        inputs,
        tuple(p["sample_times_s"]),
        out / spec["run_id"],
        figures=p["figures"],
        as_json=True,
        workers=int(spec.get("workers") or 1),
        # the protocol's [analyze] within / between / mauchly, where it sets them
        design={k: p[k] for k in ("within", "between", "mauchly") if k in p},
    )
    return {
        "stop_reason": None,
        "inputs": [i.parent.name for i in inputs],
        "outputs": [f.name for f in files],
        "groups": len(study.groups),
        "stopped": [r.run_id for r in study.stopped],
        "skipped": [str(s.path) for s in study.skipped],
        "notes": list(study.notes),
    }


def _rig_press(spec: dict[str, Any], out: Path) -> dict[str, Any]:
    from catchctl.batch.rig_task import run_rig_press

    return run_rig_press(spec, out)


def _campaign(spec: dict[str, Any], out: Path) -> dict[str, Any]:
    from catchctl.batch.campaign_rows import campaign_table

    return campaign_table(spec, out)


_RUNNERS = {
    "press": _press,
    "calibrate": _calibrate,
    "analyze": _analyze,
    "rig-press": _rig_press,
}


def execute_run(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one spec of a plan; never raises for the run's own failures.

    Parameters
    ----------
    spec : dict
        :meth:`RunSpec.to_dict` plus what the runner adds (``batch``, ``protocol``,
        ``inputs_complete`` and ``workers`` for the analysis).

    Returns
    -------
    dict
        ``run_id``, ``kind``, ``status`` (``done``, ``failed`` or ``interrupted``),
        ``reason`` (why it failed), ``stop_reason`` (a press that a safety limit
        stopped is done, with its reason), ``wall_s``, ``started`` and ``finished``
        (Unix time), ``host``, ``pid`` and what the kind reports (a press: its
        ``samples``).
    """
    t0 = time.perf_counter()
    started = time.time()
    out = Path(spec["out"])
    run_dir = out / spec["run_id"]
    result: dict[str, Any] = {
        "run_id": spec["run_id"],
        "kind": spec["kind"],
        "status": "failed",
        "reason": None,
        "stop_reason": None,
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }
    try:
        with _running():
            info = _RUNNERS[spec["kind"]](spec, out)
        result.update(info)
        result["status"] = "done"
    except (KeyboardInterrupt, _Interrupted) as exc:
        result["status"] = "interrupted"
        result["reason"] = str(exc) or "interrupted (Ctrl-C)"
    except CatchctlError as exc:
        result["reason"] = str(exc)
    except Exception as exc:  # a bug in a run must not end the batch: record it
        result["reason"] = f"{type(exc).__name__}: {exc}"
        result["traceback"] = traceback.format_exc()
    if result["status"] == "failed" and _INTERRUPT["raised"]:
        # Ctrl-C reached the run (it may have broken it on its way out): incomplete, not
        # failed; --resume does it again
        result["status"] = "interrupted"
        result["reason"] = f"interrupted (Ctrl-C); on the way out: {result['reason']}"
    result["wall_s"] = time.perf_counter() - t0
    result["started"], result["finished"] = started, time.time()
    if result["status"] == "done":
        _write_marker(spec, result, run_dir)
    return result


def _write_marker(spec: dict[str, Any], result: dict[str, Any], run_dir: Path) -> None:
    """Write the run's ``batch.json`` (what makes it complete), or mark the run failed."""
    marker = {
        "status": "done",
        "spec_hash": spec["spec_hash"],
        "run_id": spec["run_id"],
        "kind": spec["kind"],
        "material": spec["material"],
        "condition": spec["condition"],
        "trial": spec["trial"],
        "seed": spec["seed"],
        "params": spec["params"],
        "batch": spec.get("batch"),
        "stop_reason": result.get("stop_reason"),
        "outputs": result.get("outputs", []),
        "logs": result.get("logs", []),
        "inputs": result.get("inputs", []),
        "wall_s": result["wall_s"],
        "host": result["host"],
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    try:
        atomic_write_text(run_dir / MARKER, json.dumps(marker, indent=2, default=str) + "\n")
    except OSError as exc:
        result["status"], result["reason"] = "failed", f"cannot write {MARKER}: {exc}"
