"""Run a plan: local processes or a Dask cluster; resume, Ctrl-C, progress, summary.

The scheduler is a plain loop in the batch process. A run is submitted once what it
needs is complete — a press as soon as its material's calibration is there, the
analysis when every press has ended — and no more runs are in flight than there are
workers, so that the state file says truthfully which runs are running. Results come
back as dicts from :func:`catchctl.batch.tasks.execute_run`, the same function on both
backends:

- **local** (default): a :class:`concurrent.futures.ProcessPoolExecutor` with
  ``--jobs N`` processes (default: the CPUs), started by ``forkserver`` where there is
  one, else ``spawn`` (no fork of a process that may hold threads); the forkserver
  imports catchctl and compiles the plant's kernels once, and every worker inherits
  them (:mod:`catchctl.batch.warm`);
- **dask**: ``--scheduler tcp://HOST:PORT`` submits the same task to a
  ``distributed.Client`` (the optional extra ``dask``). Workers must see the batch
  folder at the same path.

Resume (:mod:`catchctl.batch.state`): complete runs are skipped, incomplete folders are
moved aside and their runs done again, nothing complete is written into. A run that
fails is recorded with its reason and the batch goes on; a run that needed it is
``blocked``. Ctrl-C (or SIGTERM) submits nothing more, lets the running runs stop
(a press retracts and records its stop), writes the state and the summary, and the
command exits 130; a second Ctrl-C kills the workers.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from catchctl.batch.config import MAX_JOBS
from catchctl.batch.plan import Plan, RunSpec
from catchctl.batch.state import (
    BatchState,
    batch_lock,
    check_run,
    move_aside,
)
from catchctl.batch.tasks import execute_run, with_config, worker_init
from catchctl.batch.warm import environment, start_warm_forkserver
from catchctl.core.names import BLAS_THREAD_VARIABLES
from catchctl.core.progress import RunsProgress
from catchctl.errors import EXIT_FAILED_RUNS, EXIT_INTERRUPTED, DeviceError, InputError
from catchctl.runtime.checks import check_int
from catchctl.runtime.outputs import check_output_dir

__all__ = ["BatchOutcome", "default_jobs", "run_batch"]

TERMINAL = ("done", "skipped", "failed", "blocked", "interrupted")
COUNTED = (*TERMINAL, "pending")
GRACE_S = 30.0
"""After Ctrl-C, how long running runs get to stop before their workers are killed."""
_TICK_S = 0.5


def default_jobs() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


@dataclass
class BatchOutcome:
    """How a batch went.

    Attributes
    ----------
    plan : Plan
    status : dict
        Run id → final status (see :class:`~catchctl.batch.state.BatchState`).
    results : dict
        Run id → the result dict of the runs that ran now.
    wall_s : float
        Wall time of this invocation, s.
    interrupted : bool
        Ended by Ctrl-C or SIGTERM.
    backend : str
        ``local (N processes)`` or ``dask (ADDRESS)``.
    analysis_dir : Path or None
        The analysis folder, when the analysis is complete.
    moved_aside : list of Path
        Incomplete folders moved aside before their runs were done again.
    """

    plan: Plan
    status: dict[str, str]
    results: dict[str, dict[str, Any]]
    wall_s: float
    interrupted: bool
    backend: str
    analysis_dir: Path | None = None
    moved_aside: list[Path] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        """Runs per final status."""
        return {s: sum(v == s for v in self.status.values()) for s in COUNTED}

    @property
    def exit_code(self) -> int:
        """0; 1 if a run failed or was blocked; 130 if interrupted."""
        if self.interrupted:
            return EXIT_INTERRUPTED
        c = self.counts()
        return EXIT_FAILED_RUNS if c["failed"] or c["blocked"] else 0

    def summary(self) -> dict[str, Any]:
        """JSON-able summary (also stored in the state file)."""
        failed = {
            k: self.results.get(k, {}).get("reason")
            for k, s in self.status.items()
            if s == "failed"
        }
        blocked = {
            k: self.results.get(k, {}).get("reason")
            for k, s in self.status.items()
            if s == "blocked"
        }
        stopped = {
            k: r.get("stop_reason")
            for k, r in self.results.items()
            if r.get("status") == "done" and r.get("stop_reason")
        }
        return {
            **self.counts(),
            "total": len(self.status),
            "wall_s": self.wall_s,
            "interrupted": self.interrupted,
            "backend": self.backend,
            "failed_runs": failed,
            "blocked_runs": blocked,
            "stopped_runs": stopped,
            "analysis": str(self.analysis_dir) if self.analysis_dir else None,
        }


# --------------------------------------------------------------------------- backends


WORKER_ENV = dict.fromkeys(BLAS_THREAD_VARIABLES, "1")
"""The local workers' environment: one BLAS thread each, as a Dask nanny gives its workers
(``distributed.nanny.pre-spawn-environ``). A BLAS product summed by more threads rounds
differently (the plant's truth moved by ~1e-14 N), so this is what makes a run bit-identical
on either backend; it also keeps ``jobs`` workers from oversubscribing the cores."""


class _Local:
    """Worker processes on this machine."""

    def __init__(self, jobs: int) -> None:
        self.slots = jobs
        self.name = f"local ({jobs} process{'es' if jobs > 1 else ''})"
        methods = multiprocessing.get_all_start_methods()
        method = "forkserver" if "forkserver" in methods else "spawn"
        self._ctx = multiprocessing.get_context(method)
        if method == "forkserver":
            # the workers fork from a server that imported and compiled once (warm.py)
            start_warm_forkserver(WORKER_ENV)
        self._pool = self._new()

    def _new(self) -> concurrent.futures.ProcessPoolExecutor:
        return concurrent.futures.ProcessPoolExecutor(
            self.slots, mp_context=self._ctx, initializer=worker_init
        )

    def submit(self, spec: dict[str, Any]) -> Any:
        # a spawned worker starts when a run is submitted, and takes the environment then
        with environment(WORKER_ENV):
            return self._pool.submit(execute_run, spec)

    def wait(self, futures: Iterable[Any], timeout: float) -> set[Any]:
        done, _ = concurrent.futures.wait(
            list(futures), timeout=timeout, return_when=concurrent.futures.FIRST_COMPLETED
        )
        return set(done)

    def result(self, future: Any) -> dict[str, Any]:
        return future.result()

    def broken(self, exc: BaseException) -> bool:
        if isinstance(exc, BrokenProcessPool):
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new()
            return True
        return False

    def _workers(self) -> list[Any]:
        # the executor keeps its processes in a private dict; without it, nothing to signal
        return list(getattr(self._pool, "_processes", {}).values() or [])

    def interrupt(self) -> None:
        for p in self._workers():
            if p.is_alive() and p.pid is not None:
                try:
                    os.kill(p.pid, signal.SIGINT)
                except OSError:
                    pass

    def kill(self, futures: Iterable[Any]) -> None:
        self._killed = True
        for p in self._workers():
            if p.is_alive():
                p.kill()

    def close(self) -> None:
        self._pool.shutdown(wait=not getattr(self, "_killed", False), cancel_futures=True)


class _Dask:
    """A ``distributed`` cluster at ``address``."""

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise InputError(
                '--scheduler needs dask and distributed: pip install -e ".[dask]" in a '
                "checkout (pip install 'catchctl[dask]' from a package index)"
            ) from None
        try:
            self._client = Client(address, timeout=10, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise DeviceError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.slots = max(1, sum(self._client.nthreads().values()))
        self.name = f"dask ({address}, {self.slots} worker thread{'s' if self.slots > 1 else ''})"

    def submit(self, spec: dict[str, Any]) -> Any:
        return self._client.submit(
            execute_run,
            spec,
            pure=False,
            key=f"catchctl-{spec['run_id']}-{spec['spec_hash'][:10]}-{time.time_ns()}",
        )

    def wait(self, futures: Iterable[Any], timeout: float) -> set[Any]:
        # distributed.wait wants a default client; this one is private to the batch
        futures = list(futures)
        deadline = time.monotonic() + timeout
        while True:
            done = {f for f in futures if f.done()}
            if done or time.monotonic() >= deadline:
                return done
            time.sleep(0.02)

    def result(self, future: Any) -> dict[str, Any]:
        return future.result()

    def broken(self, exc: BaseException) -> bool:
        return False

    def interrupt(self) -> None:
        # a running task cannot be interrupted in a Dask worker's thread: it ends on its
        # own and, being complete, is kept; nothing new is submitted
        pass

    def kill(self, futures: Iterable[Any]) -> None:
        # what has not started is dropped; a task already running cannot be stopped
        self._client.cancel(list(futures))

    def close(self) -> None:
        self._client.close()


# --------------------------------------------------------------------------- progress


def _start_detail(spec: RunSpec) -> str:
    return f"(seed {spec.seed}, ~{spec.expected_wall_s:.0f} s)"


def _detail(result: dict[str, Any]) -> str:
    wall = f"{result.get('wall_s', 0.0):.1f} s"
    if result["status"] != "done":
        return f"{wall}: {result.get('reason')}"
    if result.get("stop_reason"):
        return f"{wall}, stopped early: {result['stop_reason']}"
    samples = [s for s in result.get("samples") or [] if s.get("available")]
    if samples:
        last = samples[-1]
        return f"{wall}, at {last['t_s']:g} s FTE {last['fte_n']:.3f} N, CDE {last['cde']:.3f}"
    return wall


# --------------------------------------------------------------------------- the loop


class _Signals:
    """Ctrl-C and SIGTERM in the batch process (main thread only; elsewhere untouched).

    Until the first one, SIGTERM raises KeyboardInterrupt as Ctrl-C does. After it
    (:meth:`soften`) both only set :attr:`again`, so that a second Ctrl-C can cut the
    grace period short without breaking the writing of the state and the summary.
    """

    def __init__(self) -> None:
        self.again = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            self._old[signal.SIGTERM] = signal.signal(signal.SIGTERM, self._raise)
        return self

    @staticmethod
    def _raise(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    def _flag(self, signum: int, frame: Any) -> None:
        self.again = True

    def soften(self) -> None:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old = signal.signal(sig, self._flag)
                self._old.setdefault(sig, old)

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _classify(plan: Plan, resume: bool) -> tuple[dict[str, str], list[str]]:
    """Status of every run before anything runs: ``skipped`` (complete) or ``pending``."""
    status: dict[str, str] = {}
    existing: list[str] = []
    foreign: list[str] = []
    for r in plan.runs:
        c = check_run(r, plan.run_dir(r))
        if c.state == "foreign":
            foreign.append(r.run_id)
        if c.state != "absent":
            existing.append(r.run_id)
        status[r.run_id] = "skipped" if c.state == "complete" else "pending"
    if foreign:
        raise InputError(
            f"{plan.out}: {len(foreign)} complete run(s) were made by a protocol with other "
            f"settings (e.g. {foreign[0]}); use another --out, or the protocol they were made with"
        )
    if existing and not resume:
        raise InputError(
            f"{plan.out} holds runs of this batch already ({len(existing)} folder(s), e.g. "
            f"{existing[0]}); continue it with --resume, or choose another --out"
        )
    # the analysis is complete only if it saw exactly the presses that are complete now
    for r in plan.runs:
        if r.kind == "analyze" and status[r.run_id] == "skipped":
            if any(status[n] != "skipped" for n in r.needs):
                status[r.run_id] = "pending"
    return status, existing


def run_batch(
    plan: Plan,
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool | None = None,
    echo: Callable[[str], None] | None = None,
    argv: list[str] | None = None,
) -> BatchOutcome:
    """Run every run of ``plan`` that is not complete yet; return how it went.

    Parameters
    ----------
    plan : Plan
        From :func:`catchctl.batch.protocol.load_protocol`.
    jobs : int, optional
        Local worker processes (default: the CPUs). Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask scheduler, e.g. ``tcp://127.0.0.1:8786``.
    resume : bool
        Continue a batch folder that holds runs already (else that is an error).
    progress : bool, optional
        Live progress display (default: when stderr is a terminal); lines otherwise.
    echo : callable, optional
        Where progress lines go (default: stderr).
    argv : list of str, optional
        The command line, recorded in the state file.

    Raises
    ------
    InputError
        The folder holds runs and ``resume`` is off; complete runs of another protocol;
        another batch is running in the folder; a hardware protocol with several jobs.
    """
    t0 = time.perf_counter()
    jobs = _checked_jobs(plan, jobs, scheduler)
    check_output_dir(plan.out)
    with batch_lock(plan.out):
        status, state = _state(plan, resume)
        todo = [r for r in plan.runs if status[r.run_id] == "pending"]
        backend = _backend(todo, jobs, scheduler)
        _copy_protocol(plan)
        name = backend.name if backend else "nothing to run"
        state.begin(list(argv or sys.argv), name)
        bar = _progress(plan, todo, progress, echo)
        result = BatchOutcome(plan, status, {}, 0.0, False, name)
        with _Signals() as signals:
            try:
                if todo:
                    local_jobs = None if scheduler else backend.slots
                    _loop(plan, backend, todo, status, state, bar, result, signals, local_jobs)
            finally:
                bar.close()
                if backend is not None:
                    backend.close()
            result.analysis_dir = _analysis_dir(plan, status)
            result.wall_s = time.perf_counter() - t0
            state.finish(result.summary())
    return result


def _state(plan: Plan, resume: bool) -> tuple[dict[str, str], BatchState]:
    """Every run's status now (complete ones skipped) and the batch's state file."""
    status, _ = _classify(plan, resume)
    state = BatchState(plan, BatchState.read(plan.out) if resume else None)
    for run_id, s in status.items():
        if s == "skipped":
            state.run(run_id)["status"] = "skipped"
    return status, state


def _progress(
    plan: Plan,
    todo: list[RunSpec],
    progress: bool | None,
    echo: Callable[[str], None] | None,
) -> RunsProgress:
    """The progress display (live on a terminal), told what is complete already."""
    live = sys.stderr.isatty() if progress is None else progress
    bar = RunsProgress("batch", len(todo), live=live and bool(todo), echo=echo)
    skipped = len(plan.runs) - len(todo)
    if skipped:
        bar.note(f"{skipped} run(s) complete already: skipped")
    return bar


def _checked_jobs(plan: Plan, jobs: int | None, scheduler: str | None) -> int | None:
    """``--jobs`` checked against its range and the device (hardware: one at a time)."""
    if plan.device == "hardware" and (scheduler or (jobs or 1) > 1):
        raise InputError("a hardware protocol runs one run at a time: use --jobs 1, no --scheduler")
    if jobs is not None:
        check_int("--jobs", jobs, 1, MAX_JOBS)
    return 1 if plan.device == "hardware" else jobs


def _backend(todo: list[RunSpec], jobs: int | None, scheduler: str | None) -> Any:
    """Where the runs go: a Dask scheduler, local processes, or nowhere (nothing to do)."""
    if not todo:
        return None
    if scheduler:
        return _Dask(scheduler)
    return _Local(min(jobs or default_jobs(), max(1, len(todo))))


def _analysis_dir(plan: Plan, status: dict[str, str]) -> Path | None:
    """The analysis folder, when the analysis is complete."""
    analysis = next((r for r in plan.runs if r.kind == "analyze"), None)
    if analysis is not None and status[analysis.run_id] in ("done", "skipped"):
        return plan.run_dir(analysis)
    return None


def _copy_protocol(plan: Plan) -> None:
    from catchctl.core.files import atomic_write_text

    target = plan.out / "protocol.toml"
    if plan.text and (not target.exists() or target.read_text("utf-8") != plan.text):
        if target.exists():
            n = 1
            while (plan.out / f"protocol.{n}.toml").exists():
                n += 1
            os.rename(target, plan.out / f"protocol.{n}.toml")
        atomic_write_text(target, plan.text)


def _spec_for(
    plan: Plan, r: RunSpec, status: dict[str, str], local_jobs: int | None
) -> dict[str, Any]:
    spec = r.to_dict(plan.out)
    spec["batch"] = plan.name
    spec["protocol"] = str(plan.source)
    if r.kind == "analyze":
        spec["inputs_complete"] = [n for n in r.needs if status[n] in ("done", "skipped")]
        spec["workers"] = local_jobs or 1
    return with_config(spec)


class _Loop:
    """The scheduling loop of a batch: start what is ready, record what finishes."""

    def __init__(
        self,
        plan: Plan,
        backend: Any,
        todo: list[RunSpec],
        status: dict[str, str],
        state: BatchState,
        bar: RunsProgress,
        result: BatchOutcome,
        local_jobs: int | None,
    ) -> None:
        self.plan, self.backend, self.status, self.state = plan, backend, status, state
        self.bar, self.result, self.local_jobs = bar, result, local_jobs
        self.waiting = list(todo)
        self.inflight: dict[Any, RunSpec] = {}

    def finish(self, r: RunSpec, res: dict[str, Any]) -> None:
        s = res["status"]
        self.status[r.run_id] = s
        self.result.results[r.run_id] = res
        self.state.set(
            r.run_id,
            status=s,
            reason=res.get("reason"),
            stop_reason=res.get("stop_reason"),
            wall_s=res.get("wall_s"),
            host=res.get("host"),
        )
        self.bar.end(r.run_id, s, _detail(res))

    def block(self, r: RunSpec, why: str) -> None:
        self.waiting.remove(r)
        self.status[r.run_id] = "blocked"
        self.state.set(r.run_id, status="blocked", reason=why)
        self.result.results[r.run_id] = {"status": "blocked", "reason": why}
        self.bar.end(r.run_id, "blocked", why)

    def _ready(self, r: RunSpec) -> bool:
        """Can ``r`` start now? Blocks it (and says no) when it never can."""
        status = self.status
        needs = [status[n] for n in r.needs]
        if r.kind == "analyze":
            if any(s not in TERMINAL for s in needs):
                return False
            if not any(s in ("done", "skipped") for s in needs):
                self.block(r, "no press completed")
                return False
            return True
        bad = [n for n in r.needs if status[n] in ("failed", "blocked", "interrupted")]
        if bad:
            self.block(r, f"needs {bad[0]}, which {status[bad[0]]}")
            return False
        return all(s in ("done", "skipped") for s in needs)

    def submit_ready(self) -> None:
        for r in list(self.waiting):
            if len(self.inflight) >= self.backend.slots:
                return
            if not self._ready(r):
                continue
            self.waiting.remove(r)
            run_dir = self.plan.run_dir(r)
            if run_dir.exists():
                aside = move_aside(run_dir)
                self.result.moved_aside.append(aside)
                self.state.run(r.run_id)["moved_aside"].append(aside.name)
            rec = self.state.run(r.run_id)
            self.state.set(r.run_id, status="running", attempts=rec["attempts"] + 1)
            self.bar.start(r.run_id, _start_detail(r), r.expected_wall_s)
            spec = _spec_for(self.plan, r, self.status, self.local_jobs)
            self.inflight[self.backend.submit(spec)] = r

    def collect(self, done: set[Any]) -> None:
        for fut in done:
            r = self.inflight.pop(fut, None)
            if r is None:  # already recorded with its broken pool
                continue
            try:
                res = self.backend.result(fut)
            except Exception as exc:  # the worker died (killed, out of memory, ...)
                reason = f"the worker running it died ({type(exc).__name__}: {exc})"
                if self.backend.broken(exc):
                    # every run of the broken pool is lost: record them, go on with a new one
                    for other in list(self.inflight):
                        o = self.inflight.pop(other)
                        self.finish(o, {"run_id": o.run_id, "status": "failed", "reason": reason})
                res = {"run_id": r.run_id, "status": "failed", "reason": reason}
            self.finish(r, res)

    def run(self) -> None:
        while self.waiting or self.inflight:
            self.submit_ready()
            if not self.inflight:
                # nothing can start: what is left waits for runs that will never be done
                for r in list(self.waiting):
                    self.block(r, "what it needs did not complete")
                break
            self.collect(self.backend.wait(self.inflight, _TICK_S))
            self.bar.tick()

    def interrupt(self, signals: _Signals) -> None:
        """Ctrl-C: start nothing more, give the running runs time to stop, then kill."""
        signals.soften()
        self.result.interrupted = True
        if self.inflight:
            self.bar.note(
                "interrupted: no new runs; waiting for the running ones to stop "
                "(Ctrl-C again to kill them)"
            )
        self.backend.interrupt()
        deadline = time.monotonic() + GRACE_S
        while self.inflight and time.monotonic() < deadline and not signals.again:
            self.collect(self.backend.wait(self.inflight, _TICK_S))
        if self.inflight:
            self.backend.kill(self.inflight)
            for fut, r in list(self.inflight.items()):
                self.inflight.pop(fut)
                killed = {"status": "interrupted", "reason": "killed while running (Ctrl-C)"}
                self.finish(r, {"run_id": r.run_id, **killed})
        for r in self.waiting:
            self.state.set(r.run_id, status="pending", reason="not started (Ctrl-C)")
        self.waiting.clear()


def _loop(
    plan: Plan,
    backend: Any,
    todo: list[RunSpec],
    status: dict[str, str],
    state: BatchState,
    bar: RunsProgress,
    result: BatchOutcome,
    signals: _Signals,
    local_jobs: int | None,
) -> None:
    loop = _Loop(plan, backend, todo, status, state, bar, result, local_jobs)
    try:
        loop.run()
    except KeyboardInterrupt:
        loop.interrupt(signals)
