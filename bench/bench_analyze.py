"""Benchmark of ``catchctl analyze`` (issue 5): 500 press logs read and analysed.

Run from the repository root::

    python bench/bench_analyze.py                 # 500 logs, 3 timed runs
    python bench/bench_analyze.py --runs 100      # smaller study
    python bench/bench_analyze.py --logs ./logs500   # keep / reuse the logs

What it does
------------
1. Writes ``--runs`` synthetic but valid press logs with
   :class:`catchctl.recording.writer.RunRecorder` (not 500 presses, which would take an
   hour): 17 s at 60 Hz (1021 frames of the simulator's 127-taxel layout), one
   ``/catchctl/reference`` message per frame, and the controller topics at 100 Hz
   (depth command, tracking error, controller state) as ``press`` logs them. The
   ``catchctl.run`` record has the keys of a real press log: one short press is run
   first and its record is the template. Five of the paper's materials, equal numbers
   of trials, seeds 1…n. The force rises to the target with a seeded time constant and
   noise; taxel compressions follow the fingertip heights, so CDE is not zero.
2. Times ``run_study`` (the whole of ``catchctl analyze``: find, read, Table II,
   ANOVA, post-hoc, report, the three figures, JSON) ``--repeats`` times with the
   default reader processes, and once in a single process; reports the median, the
   cost per run and whether the 30 s goal is met.

Unlike the other benchmarks this one is **not** pinned to one core: spreading the
reading over processes is what is measured. BLAS pools are limited to one thread each.
Raw numbers go to ``bench/out/analyze.json``.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"  # before numpy is imported

import argparse  # noqa: E402
import concurrent.futures  # noqa: E402
import datetime as _dt  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

MATERIALS = ("silicone-40a", "silicone-60a", "nano-foam", "ceramic-plate", "glass-tube")
FRAME_HZ = 60.0
CONTROL_LOG_HZ = 100.0
DURATION_S = 17.0
GOAL_S = 30.0
_RESERVED = {"schema_version", "catchctl_version", "units", "unit_system", "start_ns", "topics"}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def press_template(tmp: Path) -> dict[str, Any]:
    """The ``catchctl.run`` record of a real (short) press, minus the recorder's keys."""
    from catchctl.recording.reader import open_run
    from catchctl.runtime.press import PressConfig, run_press

    res = run_press(
        PressConfig(material="nano-foam", duration_s=0.3, sample_times_s=(0.2,), out=tmp,
                    run_id="template")
    )  # fmt: skip
    run = open_run(res.run_dir / "run.mcap").run
    return {k: v for k, v in run.items() if k not in _RESERVED}


@functools.cache
def _station(material: str):
    from catchctl.materials import resolve_material
    from catchctl.model.templates import parse_template
    from catchctl.runtime.stations import make_station

    m = resolve_material(material)
    return m, make_station("sim", m, parse_template("sphere:13")).info


def write_log(job: tuple[str, int, str, dict[str, Any]]) -> str:
    """One synthetic press log (see the module docstring)."""
    from catchctl.core.frames import SensorFrame
    from catchctl.recording import schemas
    from catchctl.recording.writer import RunRecorder

    material, trial, path, template = job
    m, info = _station(material)
    layout = info.taxels
    rng = np.random.default_rng(1000 * MATERIALS.index(material) + trial)
    target = m.limits.target_force_n
    tau = 0.3 * (1.0 + 0.2 * rng.standard_normal())
    heights = np.asarray(layout.heights_mm, dtype=float)
    areas = np.asarray(layout.areas_mm2, dtype=float)
    depth_star = float(np.quantile(heights, 0.15)) + 0.2
    yz = np.asarray(layout.positions_mm, dtype=float)

    def taxels(depth: float, force: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        defo = np.maximum(depth - heights, 0.0)
        w = defo * areas
        f = force * w / w.sum() if w.sum() > 0 else np.zeros_like(w)
        return f, defo.astype(np.float32), f > 0.02

    _, ref_defo, ref_act = taxels(depth_star, target)
    meta = dict(template)
    meta.update(run_id=Path(path).parent.name, material=m.name, target_force_n=target,
                seed=trial, duration_s=DURATION_S, sample_times_s=[5.0, 9.0, 13.0, 17.0],
                trial=trial, command_line=["bench_analyze.py"])  # fmt: skip
    n_frames = round(DURATION_S * FRAME_HZ) + 1
    frame_t = np.arange(n_frames) / FRAME_HZ
    control_t = np.arange(round(DURATION_S * CONTROL_LOG_HZ)) / CONTROL_LOG_HZ
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with RunRecorder(path, meta, station=info, start_ns=1_700_000_000_000_000_000) as rec:
        j = 0
        for k, t in enumerate(frame_t):
            while j < control_t.size and control_t[j] <= t:
                tc = float(control_t[j])
                depth_c = depth_star * (1.0 - np.exp(-tc / tau))
                rec.write(schemas.TOPIC_DEPTH_COMMAND, tc, depth=depth_c)
                rec.write(schemas.TOPIC_ERROR, tc, force_error=target * np.exp(-tc / tau))
                rec.write(schemas.TOPIC_CONTROLLER, tc, mode="press", commanded_depth=depth_c)
                j += 1
            rise = 1.0 - np.exp(-t / tau)
            force = target * rise + 0.02 * rng.standard_normal()
            depth = depth_star * rise + 0.005 * rng.standard_normal()
            f, defo, act = taxels(depth, force)
            rec.write_frame(SensorFrame(float(t), k, f, defo, act, float(force), float(depth)))
            rec.write(schemas.TOPIC_REFERENCE, float(t), target_force=target,
                      reference_depth=depth_star, reference_area=float(areas[ref_act].sum()),
                      point_y=yz[:, 0], point_z=yz[:, 1], point_deformation=ref_defo,
                      point_index=np.asarray(layout.indices), point_activated=ref_act)  # fmt: skip
    return path


def generate(folder: Path, n_runs: int, template: dict[str, Any], workers: int) -> float:
    jobs = []
    for i in range(n_runs):
        material = MATERIALS[i % len(MATERIALS)]
        trial = i // len(MATERIALS) + 1
        path = folder / material / f"press-{material}-t{trial:03d}" / "run.mcap"
        jobs.append((material, trial, str(path), template))
    t0 = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(workers) as pool:
        for done, _ in enumerate(pool.map(write_log, jobs, chunksize=4), start=1):
            if done % 50 == 0:
                _log(f"  wrote {done}/{n_runs} logs")
    return time.perf_counter() - t0


def time_study(folder: Path, workers: int | None, reader: str = "index") -> tuple[float, int]:
    """Seconds of ``run_study`` on ``folder``; ``reader="records"`` times the reader this
    change replaced (mcap's record parser for every log: the index path switched off,
    in this process and, by fork, in the reader processes)."""
    from catchctl.analysis import logs

    index_parts = logs._index_parts
    if reader == "records":
        logs._index_parts = lambda log, topics: None
    try:
        return _timed_study(folder, workers)
    finally:
        logs._index_parts = index_parts


def _timed_study(folder: Path, workers: int | None) -> tuple[float, int]:
    from catchctl.analysis.metrics import SAMPLE_TIMES_S
    from catchctl.analysis.study import run_study

    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        study, _, _files = run_study([folder], SAMPLE_TIMES_S, out, figures=True, as_json=True,
                                    workers=workers)  # fmt: skip
        dt = time.perf_counter() - t0
    assert not study.skipped, study.skipped[:3]
    return dt, len(study.runs)


def time_cli(folder: Path) -> float:
    """The command in a fresh interpreter: imports and start-up included."""
    code = (
        "import typer, sys\n"
        "from catchctl.commands.analyze import analyze_cmd\n"
        "app = typer.Typer()\n"
        "app.command()(analyze_cmd)\n"
        "sys.argv = ['analyze', *sys.argv[1:]]\n"
        "app()\n"
    )
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code, str(folder), "--out", out, "--json"],
                       check=True, stdout=subprocess.DEVNULL)  # fmt: skip
        return time.perf_counter() - t0


def _revision() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "catchctl"], capture_output=True,
                               text=True, check=True).stdout.strip()  # fmt: skip
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--workers", type=int, default=None, help="reader processes (default min(4, CPUs))"
    )
    ap.add_argument(
        "--logs",
        type=Path,
        default=None,
        help="folder for the logs: reused if it holds --runs logs, else written and kept",
    )
    ap.add_argument("--out", type=Path, default=Path("bench/out/analyze.json"))
    args = ap.parse_args()

    from catchctl.analysis.logs import default_workers

    workers = args.workers or default_workers()
    tmp = Path(tempfile.mkdtemp(prefix="bench-analyze-"))
    folder = args.logs or tmp / "logs"
    try:
        existing = sorted(folder.rglob("*.mcap")) if folder.is_dir() else []
        gen_s = None
        if len(existing) != args.runs:
            if existing:
                shutil.rmtree(folder)
            _log(f"writing {args.runs} synthetic press logs into {folder} ({workers} processes)")
            gen_s = generate(folder, args.runs, press_template(tmp / "template"), workers)
            _log(f"  {gen_s:.1f} s")
        size_mb = sum(f.stat().st_size for f in folder.rglob("*.mcap")) / 1e6
        from catchctl.analysis.logs import _context

        # the old reader is switched off by a patch that only forked readers inherit
        before_workers = workers if _context().get_start_method() == "fork" else 1
        _log(
            f"timing analyze ({args.repeats}× with {workers} reader processes), each time "
            f"beside the reader it replaced ({before_workers} process(es))"
        )
        load = [os.getloadavg()[0]]
        times, before = [], []
        for i in range(args.repeats):
            dt_old, _ = time_study(folder, before_workers, reader="records")
            before.append(dt_old)
            dt, n = time_study(folder, workers)
            times.append(dt)
            load.append(os.getloadavg()[0])
            _log(f"  run {i + 1}: {dt:.2f} s for {n} runs (record parser: {dt_old:.2f} s)")
        serial, _ = time_study(folder, 1)
        _log(f"  one process: {serial:.2f} s")
        cli = time_cli(folder)
        _log(f"  command in a fresh interpreter: {cli:.2f} s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    med = statistics.median(times)
    result = {
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "nproc": os.cpu_count(),
        "cpu": _cpu_model(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "catchctl_revision": _revision(),
        "runs": args.runs,
        "frames_per_run": round(DURATION_S * FRAME_HZ) + 1,
        "logs_mb": round(size_mb, 1),
        "generate_s": gen_s,
        "workers": workers,
        "analyze_s": times,
        "analyze_median_s": med,
        "analyze_record_parser_s": before,
        "analyze_record_parser_median_s": statistics.median(before),
        "record_parser_workers": before_workers,
        "load_average_1min": load,
        "per_run_ms": 1e3 * med / args.runs,
        "single_process_s": serial,
        "cli_fresh_interpreter_s": cli,
        "goal_s": GOAL_S,
        "goal_met": med < GOAL_S,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"| runs | reader processes | analyze, median of {args.repeats} (s) | per run (ms) "
          f"| one process (s) | command incl. start-up (s) | goal < {GOAL_S:g} s |")  # fmt: skip
    print("|---:|---:|---:|---:|---:|---:|---|")
    print(f"| {args.runs} | {workers} | {med:.1f} | {result['per_run_ms']:.0f} | {serial:.1f} "
          f"| {cli:.1f} | {'met' if result['goal_met'] else 'missed'} |")  # fmt: skip
    old_med = result["analyze_record_parser_median_s"]
    print(
        f"\nbefore (mcap's record parser for every log, {before_workers} reader process(es), "
        f"interleaved with the runs above): median {old_med:.1f} s; after ÷ before "
        f"{med / old_med:.2f}"
    )
    print(
        f"\nmachine: {result['nproc']} CPUs, {result['cpu']}, Python {result['python']}; "
        f"logs {size_mb:.0f} MB; catchctl {result['catchctl_revision']}; "
        f"{result['date']}; 1-minute load average {min(load):.1f}–{max(load):.1f}"
    )


if __name__ == "__main__":
    main()
