"""The dry-run's wall-time estimate, measured on the spot rather than guessed.

A guess from constants goes stale with every change of the plant and on every machine
(issue 13: a batch estimated at ~1:04 took 5:08). :func:`measure_plan` instead runs, in a
temporary folder that is removed afterwards, short versions of the plan's own runs with
the plan's own settings through the batch's own task (:func:`~catchctl.batch.tasks.
execute_run`): for the first material of each kind two lengths, which separate the cost
of a run's set-up and report from its cost per second of station time, then one length
for every other material. Each run of the plan costs ``fixed + per_second(material) ·
duration`` (a calibration: the fixed cost once per excitation run). The plan's
analysis is timed on the probes' own press logs, on one and on all of them, which
separates its fixed cost (imports, figures, statistics) from its cost per log: the
analysis of the small test batch had been estimated at 3.6 s from a constant and took
0.8 s (2026-12-24), which put the whole estimate at twice the batch.

The probes are timed in CPU seconds, which measure a run's own work whatever else the
machine does; a batch run's wall time is that work divided by the share of a core its
worker gets when the workers and the machine's other load share the cores
(:func:`core_share`); that load is measured too, from the share of a core the probes
themselves got (their CPU time over their wall time). Then :meth:`Plan.expected_wall_s`
schedules the runs on the workers.

Checked on a 2-core machine shared with other work, 2026-12-16: ``protocols/table2.toml``
estimated ~2:15, ran 2:34, and estimated ~1:17, ran 1:20 (less other load);
``protocols/calibration.toml`` estimated ~38 s, ran 42 s.

Only simulated runs are measured: a hardware run takes its station time, and a replay
would need the replayed logs (both keep :func:`~catchctl.batch.plan.estimate_wall_s`).
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from catchctl.batch.plan import Plan, RunSpec
from catchctl.batch.warm import WORKER_MODULES

__all__ = ["PROBE_S", "Measurement", "core_share", "measure_plan", "with_measured_estimates"]

PROBE_S = {"press": (0.5, 2.0), "calibrate": (1.0, 3.0)}
"""Station seconds of the two probe lengths of each kind (calibrate: one excitation)."""


def core_share(jobs: int, cores: int, other_load: float) -> float:
    """The fraction of a core each of ``jobs`` busy workers gets.

    ``jobs`` workers and ``other_load`` other runnable processes share ``cores`` cores
    evenly; a worker never gets more than one core.
    """
    return min(1.0, cores / max(1e-9, jobs + max(0.0, other_load)))


@dataclasses.dataclass(frozen=True)
class Measurement:
    """What the probes found: CPU seconds of work, and the machine's other load.

    CPU time (of this process, every thread) measures a run's own work whatever else the
    machine is doing; the wall time of a batch run is that work divided by the share of
    a core its worker gets (:func:`core_share`), which the load of the machine's other
    processes sets.

    Attributes
    ----------
    fixed_s : dict
        Kind → CPU time of a run's set-up, report and files (a calibration: per
        excitation run, whose data are fitted one by one), s.
    per_s : dict
        (kind, material) → CPU time per second of station time, s/s.
    startup_s : float
        The first run of a process costs this much more (imports, first figure), s.
    other_load : float
        Runnable processes of others during the measurement (:func:`_other_load`).
    cores : int
        The CPUs this process may use.
    probing_s : float
        Wall time the measurement itself took, s.
    analyze_s : tuple of float or None
        CPU time of the analysis: fixed, and per press log it reads, s (timed on the
        probes' own logs); None when the plan has no analysis or no probe log.
    """

    fixed_s: dict[str, float]
    per_s: dict[tuple[str, str], float]
    startup_s: float
    other_load: float
    cores: int
    probing_s: float
    analyze_s: tuple[float, float] | None = None

    def run_wall_s(self, run: RunSpec, jobs: int) -> float | None:
        """Estimated wall time of ``run`` on one of ``jobs`` workers, or None if unmeasured."""
        if run.kind == "analyze":
            if self.analyze_s is None:
                return None
            fixed, per_log = self.analyze_s
            # the analysis runs last, alone
            cpu = fixed + per_log * len(run.params.get("inputs", ()))
            return cpu / core_share(1, self.cores, self.other_load)
        key = (run.kind, str(run.material))
        if key not in self.per_s:
            return None
        # a calibration pays its fixed cost (the fit of a run's data) once per excitation
        # run: the probes run one
        times = int(run.params.get("runs", 1)) if run.kind == "calibrate" else 1
        cpu = times * self.fixed_s[run.kind] + self.per_s[key] * run.duration_s
        return cpu / core_share(jobs, self.cores, self.other_load)

    def startup_wall_s(self, jobs: int) -> float:
        """A worker's start-up (imports) as wall time."""
        return self.startup_s / core_share(jobs, self.cores, self.other_load)


def _probe_spec(run: RunSpec, out: Path, n: int, length_s: float) -> dict[str, Any]:
    from catchctl.batch.tasks import with_config

    spec = run.to_dict(out)
    spec["run_id"] = f"probe-{n}-{run.run_id}"
    p = dict(spec["params"])
    if run.kind == "press":
        p["duration_s"] = length_s
        p["sample_times_s"] = [length_s]
        # the probe's own calibration would be too short to trust: θ from the library
        # costs the press the same
        p["calibration"] = "library"
    else:
        p["duration_s"] = length_s
        p["runs"] = 1
    spec["params"] = p
    spec["duration_s"] = length_s
    return with_config(spec)


def _timed(spec: dict[str, Any]) -> float:
    """CPU seconds the run took (a probe too short to calibrate still did all the work)."""
    from catchctl.batch.tasks import execute_run

    t0 = time.process_time()
    result = execute_run(spec)
    if result["status"] == "interrupted":
        raise KeyboardInterrupt
    return time.process_time() - t0


def measure_plan(plan: Plan, echo: Callable[[str], None] | None = None) -> Measurement:
    """Time short versions of the plan's simulated runs (see the module docstring).

    ``echo`` gets one line saying what is being measured.
    """
    firsts: dict[tuple[str, str], RunSpec] = {}
    for r in plan.runs:
        if r.kind in PROBE_S and plan.device == "sim":
            firsts.setdefault((r.kind, str(r.material)), r)
    from catchctl.batch.runner import default_jobs

    # what a batch worker has imported (warm.py), before the window the other load is read
    # off: with matplotlib imported, a press draws its report in-process, as in a worker,
    # not in a report child whose work the probe's CPU time would miss and whose wait
    # would read as other load
    for kind in dict.fromkeys(k for k, _ in firsts):
        for name in WORKER_MODULES.get(kind, ()):
            importlib.import_module(name)
    t_start = time.perf_counter()
    busy_start = _busy_jiffies()
    cores = default_jobs()
    if not firsts:
        return Measurement({}, {}, 0.0, _load_average_other(cores), cores, 0.0)
    if echo is not None:
        echo(
            f"measuring: {len(firsts)} short run(s) of this plan, one per kind and material, "
            "to estimate its wall time on this machine"
        )
    analysis = next((r for r in plan.runs if r.kind == "analyze"), None)
    fixed, per_s, startup, cpu_total, analyze_s = _probe(firsts, analysis)
    # the other load is read off the probes' own window: their CPU over their wall time,
    # and what the machine's CPU counters say the rest of it did meanwhile
    other = _other_load(
        cpu_total, time.perf_counter() - t_start, cores, _busy_cores(busy_start, cores)
    )
    # a worker is a fresh interpreter: it pays every import the probes, run in this
    # already warm process, did not (the first probe only sees what was still missing)
    startup = max(startup, _fresh_worker_cpu_s(firsts))
    return Measurement(
        fixed, per_s, startup, other, cores, time.perf_counter() - t_start, analyze_s
    )


def _probe(
    firsts: dict[tuple[str, str], RunSpec],
    analysis: RunSpec | None = None,
) -> tuple[
    dict[str, float], dict[tuple[str, str], float], float, float, tuple[float, float] | None
]:
    """Run the probes: fixed CPU s per kind, CPU s per station s per kind and material,
    the imports the first probe paid, the probes' CPU s in all, and the analysis's CPU s
    (fixed, per log) timed on the probes' press logs."""
    fixed: dict[str, float] = {}
    per_s: dict[tuple[str, str], float] = {}
    startup = 0.0
    cpu_total = 0.0
    analyze_s = None
    press_probes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="catchctl-estimate-") as tmp:
        out = Path(tmp)
        n = 0
        warm = True

        def timed(r: RunSpec, length: float) -> float:
            nonlocal n, cpu_total
            n += 1
            spec = _probe_spec(r, out, n, length)
            cpu = _timed(spec)
            cpu_total += cpu
            if r.kind == "press":
                press_probes.append(spec["run_id"])
            return cpu

        for kind, (short, long) in PROBE_S.items():
            runs = [r for (k, _), r in firsts.items() if k == kind]
            for i, r in enumerate(runs):
                if i == 0:
                    t_short = timed(r, short)
                    if warm:
                        # the first probe of the process paid the imports: time it again
                        t_again = timed(r, short)
                        startup, t_short, warm = max(0.0, t_short - t_again), t_again, False
                    t_long = timed(r, long)
                    slope = max(0.0, (t_long - t_short) / (long - short))
                    fixed[kind] = max(0.0, t_long - slope * long)
                else:
                    t_long = timed(r, long)
                per_s[(kind, str(r.material))] = max(0.0, (t_long - fixed[kind]) / long)
        if analysis is not None and press_probes:
            analyze_s, cpu = _time_analysis(analysis, out, press_probes)
            cpu_total += cpu
    return fixed, per_s, startup, cpu_total, analyze_s


def _time_analysis(
    analysis: RunSpec, out: Path, logs: list[str]
) -> tuple[tuple[float, float], float]:
    """The plan's analysis (its figures and statistics) on one of the probes' press logs
    and on all of them: ``((fixed, per log), CPU s spent)``.

    The probes are shorter than the plan's presses: the analysis samples them at as many
    times as the plan's, spread over the shortest probe, so that it does the same work
    per log.
    """
    short = min(PROBE_S["press"])
    n_times = max(1, len(analysis.params.get("sample_times_s", ())))
    times = [round(short * (i + 1) / n_times, 6) for i in range(n_times)]

    def timed(inputs: list[str], tag: str) -> float:
        spec = analysis.to_dict(out)
        spec["run_id"] = f"probe-{tag}-{analysis.run_id}"
        spec["params"] = {**spec["params"], "inputs": inputs, "sample_times_s": times}
        spec.pop("inputs_complete", None)
        return _timed(spec)

    # the first analysis of the process pays its imports (statsmodels), as the batch's
    # does: that stays in the fixed cost, and one log is timed again for the slope
    first = timed(logs[:1], "first")
    if len(logs) < 2:
        return (first, 0.0), first
    every = timed(logs, "all")
    one = timed(logs[:1], "one")
    per_log = max(0.0, (every - one) / (len(logs) - 1))
    return (max(0.0, first - per_log), per_log), first + every + one


def _fresh_worker_cpu_s(firsts: dict[tuple[str, str], RunSpec]) -> float:
    """CPU seconds a fresh interpreter takes to import what a batch worker runs.

    The local workers fork from a server that imported it once (``warm.py``); the
    server's warm-up delays every worker's first run by about as much.
    """
    modules = ["catchctl.batch.tasks"]
    for kind, _ in firsts:
        modules.extend(WORKER_MODULES.get(kind, ()))
    code = "import " + ", ".join(dict.fromkeys(modules))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)
    except (OSError, subprocess.SubprocessError):
        return 0.0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _load_average_other(cores: int) -> float:
    """Other runnable processes from the 1-minute load average (this one taken out)."""
    try:
        return min(float(cores), max(0.0, os.getloadavg()[0] - 1.0))
    except OSError:  # not available on this platform
        return 0.0


def _busy_jiffies() -> tuple[int, int] | None:
    """(busy, total) CPU jiffies of the whole machine so far (Linux ``/proc/stat``)."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            fields = [int(v) for v in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    return sum(fields) - idle, sum(fields)


def _busy_cores(start: tuple[int, int] | None, cores: int) -> float | None:
    """Cores' worth of CPU the whole machine used since ``start``, or None if unknown."""
    end = _busy_jiffies()
    if start is None or end is None or end[1] <= start[1]:
        return None
    return cores * (end[0] - start[0]) / (end[1] - start[1])


def _other_load(cpu_s: float, wall_s: float, cores: int, busy_cores: float | None = None) -> float:
    """The other load the probes met, from the share of a core they got.

    A single busy process that gets the fraction ``f`` of a core shares the cores with
    ``cores / f − 1`` other runnable processes. Getting a whole core only says that there
    were at most ``cores − 1``: then the machine's CPU counters over the same window
    tell how many (``busy_cores`` less the probes' own share), and only without them the
    1-minute load average, which lags: right after a heavy minute it still counts load
    that has ended (a dry run after the test suite estimated 13 s for a batch of 8.7 s).
    """
    share = cpu_s / wall_s if wall_s > 0 else 1.0
    if share < 0.9:
        return max(0.0, cores / share - 1.0)
    if busy_cores is not None:
        return min(float(cores - 1), max(0.0, busy_cores - share))
    return min(float(cores - 1), _load_average_other(cores))


def with_measured_estimates(plan: Plan, m: Measurement, jobs: int) -> Plan:
    """``plan`` with every measured run's ``expected_wall_s`` for ``jobs`` workers."""
    runs = []
    for r in plan.runs:
        wall = m.run_wall_s(r, jobs)
        runs.append(r if wall is None else dataclasses.replace(r, expected_wall_s=wall))
    return dataclasses.replace(plan, runs=tuple(runs))
