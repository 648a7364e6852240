"""Benchmark of ``catchctl batch`` (issue 6): the full ``table2`` protocol, end to end.

Run from the repository root::

    python bench/bench_batch.py                  # table2 on 2 processes
    python bench/bench_batch.py --jobs 1 --protocol protocols/gain_sweep.toml

It runs the protocol exactly as ``catchctl batch PROTOCOL --jobs N`` does
(:func:`catchctl.batch.runner.run_batch`) into a fresh folder, times the whole batch
(wall clock, ``time.perf_counter``) and each stage from the runs' own start and end
times: the calibrations, the presses, the analysis, and the gaps (worker start-up,
scheduling). It prints Markdown tables and writes the raw numbers to
``bench/out/batch.json``. The goal of issue 6: the full ``table2`` protocol on 2 cores
in under 2 minutes.

Unlike ``bench_plant.py`` nothing is pinned or limited to one thread: the point is the
wall time a user gets from the command on the cores given. The batch folder is deleted
afterwards unless ``--keep``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _machine() -> dict[str, object]:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "catchctl"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        rev += "+dirty" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        rev = "unknown"
    return {
        "date": _dt.date.today().isoformat(),
        "cpu": cpu,
        "nproc": os.cpu_count(),
        "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "catchctl_revision": rev,
    }


def _stage(results: dict[str, dict], kind: str, t0: float) -> dict[str, float] | None:
    mine = [r for r in results.values() if r.get("kind") == kind and "started" in r]
    if not mine:
        return None
    walls = [r["wall_s"] for r in mine]
    return {
        "runs": len(mine),
        "start_s": min(r["started"] for r in mine) - t0,
        "end_s": max(r["finished"] for r in mine) - t0,
        "span_s": max(r["finished"] for r in mine) - min(r["started"] for r in mine),
        "run_wall_median_s": statistics.median(walls),
        "run_wall_min_s": min(walls),
        "run_wall_max_s": max(walls),
        "run_wall_sum_s": sum(walls),
    }


# One fresh batch process: a 2-worker local backend, then the first run of each worker (a
# 0.5 s press of the protocol, θ from the library); WARM=0 starts the workers as before
# the warm forkserver (each imports and loads or compiles the kernels itself).
_STARTUP_PROBE = """
import json, os, sys, tempfile, time
t0 = time.perf_counter()
from pathlib import Path
from catchctl.batch import runner
from catchctl.batch.protocol import load_protocol
from catchctl.batch.tasks import with_config
if os.environ.get("WARM") == "0":
    runner.start_warm_forkserver = lambda: None
out = Path(tempfile.mkdtemp())
plan = load_protocol(sys.argv[1], out=out)
specs = []
for i, r in enumerate([r for r in plan.runs if r.kind == "press"][:2]):
    spec = r.to_dict(out)
    spec["params"] = {**spec["params"], "duration_s": 0.5, "sample_times_s": [0.5],
                      "calibration": "library"}
    specs.append(with_config(spec))
backend = runner._Local(2)
futures = [backend.submit(spec) for spec in specs]
results = [f.result() for f in futures]
backend.close()
print(json.dumps({"wall_s": time.perf_counter() - t0,
                  "runs_s": [r["wall_s"] for r in results],
                  "status": [r["status"] for r in results]}))
"""


def startup(protocol: str, repeats: int) -> dict[str, list[dict[str, float]]]:
    """Whole processes: a 2-worker pool's first two runs, warm forkserver or not.

    Interleaved, ``repeats`` rounds with numba's cache filled, then one round each with
    an empty cache (a clean install: the kernels compile).
    """
    out: dict[str, list[dict[str, float]]] = {}
    rounds = [("cached", None)] * repeats + [("empty cache", "empty")]
    for cache_name, cache in rounds:
        for warm in ("0", "1"):
            with tempfile.TemporaryDirectory() as tmp:
                env = {**os.environ, "WARM": warm, "MPLBACKEND": "Agg"}
                if cache:
                    env["NUMBA_CACHE_DIR"] = tmp
                res = subprocess.run(
                    [sys.executable, "-c", _STARTUP_PROBE, protocol],
                    env=env, capture_output=True, text=True, check=True, cwd=ROOT,
                )  # fmt: skip
            row = json.loads(res.stdout.strip().splitlines()[-1])
            row["load_1min"] = os.getloadavg()[0]
            key = f"{cache_name}, {'warm forkserver' if warm == '1' else 'before'}"
            out.setdefault(key, []).append(row)
            print(f"  {key}: {row['wall_s']:.2f} s", file=sys.stderr, flush=True)
    return out


def _print_startup(rows: dict[str, list[dict[str, float]]]) -> None:
    print("| case | processes | wall s: median (min–max) | first runs, s (median) |")
    print("|---|---:|---:|---:|")
    for key, rs in rows.items():
        walls = [r["wall_s"] for r in rs]
        runs = [x for r in rs for x in r["runs_s"]]
        print(
            f"| {key} | {len(rs)} | {statistics.median(walls):.2f} ({min(walls):.2f}–"
            f"{max(walls):.2f}) | {statistics.median(runs):.2f} |"
        )
    loads = [r["load_1min"] for rs in rows.values() for r in rs]
    print(f"\n1-minute load average {min(loads):.1f}–{max(loads):.1f}.")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--protocol", default=str(ROOT / "protocols" / "table2.toml"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--keep", action="store_true", help="keep the batch folder")
    ap.add_argument("--json", default=str(ROOT / "bench" / "out" / "batch.json"))
    ap.add_argument(
        "--startup",
        type=int,
        default=0,
        metavar="N",
        help="instead: N rounds of a fresh pool's first runs, warm forkserver or not",
    )
    args = ap.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    if args.startup:
        rows = startup(args.protocol, args.startup)
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        record = {"machine": _machine(), "startup": rows}
        Path(args.json).with_name("batch-startup.json").write_text(json.dumps(record, indent=2))
        _print_startup(rows)
        m = record["machine"]
        print(f"Machine: {m['cpu']}, nproc {m['nproc']}, Python {m['python']}, "
              f"catchctl {m['catchctl_revision']}, {m['date']}.")  # fmt: skip
        return 0

    from catchctl.batch.protocol import load_protocol
    from catchctl.batch.runner import run_batch
    from catchctl.commands.batch_output import batch_summary_text

    scratch = ROOT / "bench" / "out"
    scratch.mkdir(parents=True, exist_ok=True)  # git-ignored: absent on a clean clone
    folder = Path(tempfile.mkdtemp(prefix="batch-", dir=scratch))
    out = folder / "run"
    plan = load_protocol(args.protocol, out=out)
    estimate = plan.expected_wall_s(args.jobs)
    print(
        f"{plan.name}: {len(plan.runs)} runs, estimate {estimate:.0f} s on {args.jobs} "
        f"jobs; out {out}",
        file=sys.stderr,
    )
    t_import = time.perf_counter()
    t0_unix = time.time()
    result = run_batch(
        plan,
        jobs=args.jobs,
        progress=False,
        echo=lambda line: print(line, file=sys.stderr, flush=True),
    )
    wall = time.perf_counter() - t_import
    if result.exit_code:
        print(batch_summary_text(result), file=sys.stderr)
    stages = {k: _stage(result.results, k, t0_unix) for k in ("calibrate", "press", "analyze")}
    busy = sum(r.get("wall_s", 0.0) for r in result.results.values())
    record = {
        "machine": _machine(),
        "protocol": str(args.protocol),
        "jobs": args.jobs,
        "runs": len(plan.runs),
        "counts": result.counts(),
        "wall_s": wall,
        "estimate_s": estimate,
        "busy_s": busy,
        "parallel_efficiency": busy / (wall * args.jobs),
        "stages": stages,
        "runs_detail": {
            k: {x: r.get(x) for x in ("kind", "status", "wall_s", "started", "finished")}
            for k, r in result.results.items()
        },
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(record, indent=2) + "\n")

    m = record["machine"]
    print(f"### `{Path(args.protocol).name}` on {args.jobs} processes\n")
    print(
        "| stage | runs | from (s) | to (s) | span (s) | per run: median (min–max) s |"
        " run time summed (s) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for kind, s in stages.items():
        if s is None:
            continue
        print(
            f"| {kind} | {s['runs']} | {s['start_s']:.1f} | {s['end_s']:.1f} | "
            f"{s['span_s']:.1f} | {s['run_wall_median_s']:.2f} ({s['run_wall_min_s']:.2f}–"
            f"{s['run_wall_max_s']:.2f}) | {s['run_wall_sum_s']:.1f} |"
        )
    c = result.counts()
    efficiency = 100 * record["parallel_efficiency"]
    print(
        f"\n**Wall time {wall:.1f} s** end to end ({c['done']} done, {c['failed']} failed); "
        f"plan estimate {estimate:.0f} s; run time summed {busy:.1f} s, i.e. "
        f"{busy / wall:.2f} runs in flight on average ({efficiency:.0f} % "
        f"of {args.jobs} processes)."
    )
    print(
        f"\nMachine: {m['cpu']}, nproc {m['nproc']}, load average {m['load_average']}, "
        f"Python {m['python']}, catchctl {m['catchctl_revision']}, {m['date']}."
    )
    if not args.keep:
        shutil.rmtree(folder)
    else:
        print(f"batch folder kept: {out}", file=sys.stderr)
    return result.exit_code


if __name__ == "__main__":
    sys.exit(main())
