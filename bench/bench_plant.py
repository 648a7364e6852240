"""Benchmark of the built-in plant (issue 2): step time, real-time factor, py-pde comparison.

Run from the repository root::

    python bench/bench_plant.py            # full run, ~1–3 min
    python bench/bench_plant.py --quick    # smoke run, fewer repetitions

It prints Markdown tables to stdout and writes the raw numbers to ``bench/out/plant.json``.

What it measures
----------------
1. Plant step time (:class:`catchctl.model.plant.ViscoelasticPlant`, BDF2, dt = 1 ms) on
   the default grid (nano-foam, ``sample.grid()``) and on a grid 4× finer
   (``sample.grid(lateral_spacing_mm=2/√2, depth_cells=24)``: lateral spacing /√2, depth
   cells ×2, i.e. 4× the nodes), in three modes: force in (``step_traction``), position
   in with a sphere held at a fixed depth, and position in with the sphere ramping up and
   down at 10 mm/s (active set changing). Every step is timed on its own with
   ``time.perf_counter``; medians and IQR are reported (the machine is shared and noisy),
   and the simulated seconds per wall second at 1 kHz are ``1 ms / median step``.
2. The same open-loop linear problem ``φ_t = εΔφ + λφ`` (φ = 0 at x = 0 and on the
   lateral faces, no flux at x = δ), started from a separable analytic mode, integrated
   to ``T`` by the plant (traction 0) and by py-pde's solvers on a grid of the same node
   count; errors against the analytic solution and wall times side by side.

Numerical libraries are limited to one thread (``OMP/OPENBLAS/MKL/NUMBA_NUM_THREADS=1``,
set here before numpy is imported) and the process is pinned to one core with
``os.sched_setaffinity`` where the OS allows it. Python's garbage collector is paused
inside timed loops (as :mod:`timeit` does).

py-pde is the optional extra ``bench`` (``pip install -e '.[bench]'``); without it the
script stops with a message.
"""

from __future__ import annotations

import os

_THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)
# Must happen before numpy (and its BLAS) is imported: the pools are sized at load time.
for _name in _THREAD_VARIABLES:
    os.environ[_name] = "1"

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import gc  # noqa: E402
import importlib.metadata  # noqa: E402
import importlib.util  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from baseline import BASELINE, BaselineError, load_module  # noqa: E402

from catchctl.materials.catalogue import load_catalogue  # noqa: E402
from catchctl.model.grid import Grid  # noqa: E402
from catchctl.model.material import Theta  # noqa: E402
from catchctl.model.plant import ViscoelasticPlant  # noqa: E402
from catchctl.model.templates import SphereTip  # noqa: E402

__all__ = ["main"]

MATERIAL = "nano-foam"
DT = 1e-3  # the 1 kHz control step, s
REAL_TIME_GOAL = 20.0  # simulated seconds per wall second on the default grid, one core
SPHERE = SphereTip(radius_mm=13.0, footprint_mm=13.0)
HOLD_DEPTH_MM = 2.5  # ~37 face nodes in contact on the default grid (2 mm spacing)
RAMP_DEPTHS_MM = (1.5, 2.5)  # triangle between these depths …
RAMP_SPEED_MM_S = 10.0  # … at the paper's mid pressing speed (2–20 mm/s)
TRACTION_RESULTANT_N = 8.0  # nano-foam's target force, spread as a Gaussian patch
TRACTION_SIGMA_MM = 4.0
MODE = (1, 2, 3)  # (n, m, p) of the analytic mode; asymmetric so a swapped axis shows
T_END = 0.1  # open-loop horizon, s
CATCHCTL = "catchctl ViscoelasticPlant, BDF2, dt 1 ms"
CATCHCTL_AT = "catchctl ViscoelasticPlant, BDF2, dt"
LONGER_STEPS_S = (0.002, 0.005, 0.01, 0.02)
"""Longer steps of the open-loop runs (those that divide the horizon), s."""
DEFAULT_OUT = Path(__file__).resolve().parent / "out" / "plant.json"
PYPDE_SOLVERS = ("euler", "implicit", "rk45", "rk45-loose", "bdf-sparse")
PYPDE_OPTIONAL = ("crank-nicolson", "bdf-dense")
SCIPY_RTOL, SCIPY_ATOL = 1e-6, 1e-9  # tight, so the time error is far below the grid's


class BenchError(RuntimeError):
    """A benchmark precondition that fails (an unavailable core, a solver stopping early)."""


# -- environment -------------------------------------------------------------------------
def pin_to_one_core(cpu: int | None) -> int | None:
    """Pin this process to ``cpu`` (default: the last allowed core); None if unsupported."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    allowed = sorted(os.sched_getaffinity(0))
    chosen = allowed[-1] if cpu is None else cpu
    if chosen not in allowed:
        raise BenchError(f"--cpu {chosen} is not available to this process (allowed {allowed})")
    os.sched_setaffinity(0, {chosen})
    return chosen


def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (or platform's guess elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def source_revision() -> str:
    """Git commit of the checkout, with ``+dirty`` when catchctl/ has uncommitted changes."""
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "catchctl"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def machine_info(pinned: int | None) -> dict[str, Any]:
    """Date, machine and library versions for the record."""
    return {
        "catchctl_revision": source_revision(),
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "nproc": os.cpu_count(),
        "cpu_model": cpu_model(),
        "pinned_cpu": pinned,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": _version("scipy"),
        "py-pde": _version("py-pde"),
        "numba": _version("numba"),
        "catchctl": _version("catchctl"),
        "threads": {v: os.environ.get(v) for v in _THREAD_VARIABLES},
    }


# -- statistics --------------------------------------------------------------------------
def summarise(seconds: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Median, quartiles, IQR, 99th percentile and mean of timings, in µs."""
    us = np.asarray(seconds, dtype=float) * 1e6
    q1, med, q3, p99 = np.percentile(us, [25, 50, 75, 99])
    return {
        "n": int(us.size),
        "median_us": float(med),
        "q1_us": float(q1),
        "q3_us": float(q3),
        "iqr_us": float(q3 - q1),
        "p99_us": float(p99),
        "mean_us": float(us.mean()),
    }


def time_each(calls: Sequence[Callable[[], object]]) -> tuple[np.ndarray, list[object]]:
    """Wall time of each call, s, with the garbage collector paused, and what each returned."""
    out = np.empty(len(calls))
    results: list[object] = [None] * len(calls)
    clock = time.perf_counter
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for i, call in enumerate(calls):
            t0 = clock()
            results[i] = call()
            out[i] = clock() - t0
    finally:
        if was_enabled:
            gc.enable()
    return out, results


# -- grids ------------------------------------------------------------------------------
READINGS = ("contact-layer", "traction")
"""The two readings of the catalogue: the default (contact layer) and the face traction."""


def benchmark_grids(reading: str) -> tuple[Theta, float | None, dict[str, Grid]]:
    """θ and contact layer of the material in ``reading``, its default grid and the 4× finer."""
    material = load_catalogue(reading=reading).get(MATERIAL)
    sample = material.sample
    default = sample.grid()
    # 4× the nodes: lateral spacing 2 mm → 2/√2 mm (19 → 27 nodes a side), depth cells ×2.
    fine = sample.grid(lateral_spacing_mm=2.0 / math.sqrt(2.0), depth_cells=2 * default.nx)
    return material.theta, material.contact_layer_mm, {"default": default, "4x finer": fine}


def grid_label(grid: Grid) -> str:
    """``nx×ny×nz (nodes)`` with the spacings."""
    return (
        f"{grid.nx}×{grid.ny}×{grid.nz} = {grid.n_nodes} nodes "
        f"(hx {grid.hx:.3g} mm, hy = hz {grid.hy:.3g} mm)"
    )


# -- 1. plant step time ------------------------------------------------------------------
def _gaussian_traction(grid: Grid) -> np.ndarray:
    y, z = grid.face_coordinates()
    shape = np.exp(-(y**2 + z**2) / (2 * TRACTION_SIGMA_MM**2)) * grid.mask
    return TRACTION_RESULTANT_N * shape / (shape.sum() * grid.cell_area)


def _ramp_depths(n_steps: int) -> np.ndarray:
    lo, hi = RAMP_DEPTHS_MM
    half = max(1, round((hi - lo) / (RAMP_SPEED_MM_S * DT)))
    up = np.linspace(lo, hi, half, endpoint=False)
    cycle = np.concatenate([up, hi - (up - lo)])
    return np.resize(cycle, n_steps)


def _interleaved(
    plants: dict[str, Any], step: Callable[[Any, int], object], n_steps: int
) -> dict[str, tuple[np.ndarray, list[object]]]:
    """Time ``step(plant, k)`` for every plant, taking turns step by step (same load)."""
    times = {name: np.empty(n_steps) for name in plants}
    results: dict[str, list[object]] = {name: [None] * n_steps for name in plants}
    clock = time.perf_counter
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for k in range(n_steps):
            for name, plant in plants.items():
                t0 = clock()
                results[name][k] = step(plant, k)
                times[name][k] = clock() - t0
    finally:
        if was_enabled:
            gc.enable()
    return {name: (times[name], results[name]) for name in plants}


def _interleaved_cpu(
    plants: dict[str, Any], step: Callable[[Any, int], object], n_steps: int, batch: int = 50
) -> dict[str, np.ndarray]:
    """CPU time per step (``time.thread_time``) in batches of ``batch``, plants in turn.

    On an oversubscribed machine the wall clock of a step includes the time the process
    was waiting for a core; its CPU time does not (it still includes a busy sibling
    hyperthread's contention).
    """
    n_batches = max(1, n_steps // batch)
    out = {name: np.empty(n_batches) for name in plants}
    clock = time.thread_time_ns
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for b in range(n_batches):
            for name, plant in plants.items():
                t0 = clock()
                for k in range(b * batch, (b + 1) * batch):
                    step(plant, k)
                out[name][b] = (clock() - t0) * 1e-9 / batch
    finally:
        if was_enabled:
            gc.enable()
    return out


def bench_steps(
    grid: Grid,
    theta: Theta,
    layer_mm: float | None,
    n_steps: int,
    warmup: int,
    classes: dict[str, type],
) -> list[dict[str, Any]]:
    """Per-step timings of the three driving modes on ``grid``, each plant class in turn."""
    rows: list[dict[str, Any]] = []
    plants, setup = {}, {}
    for name, cls in classes.items():
        t0 = time.perf_counter()
        plants[name] = cls(grid, theta, dt=DT, scheme="bdf2", contact_layer_mm=layer_mm)
        setup[name] = time.perf_counter() - t0
    traction = _gaussian_traction(grid)
    depths = _ramp_depths(warmup + n_steps)
    modes: list[tuple[str, Callable[[Any, int], object], Callable[[Any, int], object], str]] = [
        (
            "force in (step_traction)",
            lambda p, k: p.step_traction(traction),
            lambda p, k: p.step_traction(traction),
            f"Gaussian traction, σ {TRACTION_SIGMA_MM:g} mm, {TRACTION_RESULTANT_N:g} N",
        ),
        (
            "position in, hold (step_indent)",
            lambda p, k: p.step_indent(HOLD_DEPTH_MM, SPHERE),
            lambda p, k: p.step_indent(HOLD_DEPTH_MM, SPHERE),
            f"sphere R {SPHERE.radius_mm:g} mm at {HOLD_DEPTH_MM:g} mm",
        ),
        (
            "position in, ramp (step_indent)",
            lambda p, k: p.step_indent(float(depths[k]), SPHERE),
            lambda p, k: p.step_indent(float(depths[warmup + k]), SPHERE),
            "sphere R {:g} mm, {:g}↔{:g} mm at {:g} mm/s".format(
                SPHERE.radius_mm, *RAMP_DEPTHS_MM, RAMP_SPEED_MM_S
            ),
        ),
    ]
    for mode, warm, step, note in modes:
        for p in plants.values():
            p.reset()
            for k in range(warmup):
                warm(p, k)
        timed = _interleaved(plants, step, n_steps)
        cpu = _interleaved_cpu(plants, step, n_steps)
        read_phi = _interleaved(
            plants, lambda p, k, step=step: (step(p, k), p.phi), min(n_steps, 1000)
        )
        for name, (samples, results) in timed.items():
            extra: dict[str, Any] = {}
            if mode.startswith("force"):
                extra["contact"] = float((traction[grid.mask] > 0).sum())
            else:
                contacts, iters = _contact_stats(results)
                extra.update(contact=float(np.mean(contacts)), iterations=float(np.mean(iters)))
                if "ramp" in mode:
                    extra["contact_range"] = (int(min(contacts)), int(max(contacts)))
            phi_times = read_phi[name][0]
            row = _row(grid, mode, samples, phi_times, setup[name], version=name, note=note)
            extra["cpu"] = summarise(cpu[name])
            rows.append({**row, **extra})
    return rows


def _contact_stats(results: Sequence[object]) -> tuple[np.ndarray, np.ndarray]:
    """Contact nodes and active-set iterations of each step's ContactResult."""
    contacts = np.array([int(r.active.sum()) for r in results])  # type: ignore[attr-defined]
    iters = np.array([r.iterations for r in results])  # type: ignore[attr-defined]
    return contacts, iters


def _row(
    grid: Grid,
    mode: str,
    samples: np.ndarray,
    read_phi: np.ndarray,
    setup_s: float,
    **extra: Any,
) -> dict[str, Any]:
    s = summarise(samples)
    r = summarise(read_phi)
    return {
        "grid": grid.describe(),
        "grid_label": grid_label(grid),
        "mode": mode,
        "step": s,
        "step_and_read_phi": r,
        "realtime_factor_median": DT / (s["median_us"] * 1e-6),
        "realtime_factor_mean": DT / (s["mean_us"] * 1e-6),
        "plant_setup_s": setup_s,
        "samples_us": np.round(samples * 1e6, 2).tolist(),
        **extra,
    }


# -- 2. open-loop comparison -------------------------------------------------------------
@dataclass(frozen=True)
class AnalyticMode:
    """``sin((n+½)πx/δ) sin(mπ(y+W/2)/W) sin(pπ(z+H/2)/H) exp((λ − εμ)t)``, amplitude 1 mm."""

    depth: float
    width: float
    height: float
    theta: Theta
    n: int
    m: int
    p: int

    @property
    def wavenumbers(self) -> tuple[float, float, float]:
        return (
            (self.n + 0.5) * math.pi / self.depth,
            self.m * math.pi / self.width,
            self.p * math.pi / self.height,
        )

    @property
    def rate(self) -> float:
        """Decay rate ``λ − ε μ`` (negative), 1/s."""
        mu = sum(k * k for k in self.wavenumbers)
        return self.theta.lam - self.theta.epsilon * mu

    def __call__(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, t: float) -> np.ndarray:
        kx, ky, kz = self.wavenumbers
        return (
            np.sin(kx * x)
            * np.sin(ky * (y + self.width / 2))
            * np.sin(kz * (z + self.height / 2))
            * math.exp(self.rate * t)
        )


def _errors(numeric: np.ndarray, exact: np.ndarray) -> dict[str, float]:
    e = numeric - exact
    return {"rms_error_mm": float(np.sqrt(np.mean(e**2))), "max_error_mm": float(np.abs(e).max())}


@dataclass(frozen=True)
class OpenLoopCase:
    """One open-loop problem: a material's θ (face-traction reading), a mode, a horizon."""

    material: str
    mode: tuple[int, int, int]
    t_end: float
    note: str


OPEN_LOOP_CASES = (
    OpenLoopCase("nano-foam", MODE, T_END, "not stiff: explicit Euler stable to 47.7 ms"),
    # the slowest-decaying mode of a stiff plate: e^-2 over 10 ms, explicit limit 0.06 ms
    OpenLoopCase("thin-porcelain", (0, 1, 1), 0.01, "stiff: explicit Euler stable to 0.06 ms"),
)


def openloop_catchctl(
    grid: Grid,
    theta: Theta,
    mode: AnalyticMode,
    repeats: int,
    t_end: float = T_END,
    cls: type = ViscoelasticPlant,
    label: str = "catchctl ViscoelasticPlant, BDF2, dt 1 ms",
    dt: float = DT,
) -> dict[str, Any]:
    """The plant (BDF2, step ``dt``, traction 0) from the exact mode, to ``t_end``."""
    x = grid.x[:, None, None]
    y = grid.y[None, :, None]
    z = grid.z[None, None, :]
    phi0 = mode(x, y, z, 0.0)
    phi_prev = mode(x, y, z, -dt)  # exact history: BDF2 from the first step
    n_steps = round(t_end / dt)

    def run(plant: Any) -> np.ndarray:
        plant.reset(phi0, phi_prev=phi_prev)
        for _ in range(n_steps):
            plant.step_traction(0.0)
        return plant.phi

    t0 = time.perf_counter()
    plant = cls(grid, theta, dt=dt, scheme="bdf2")
    phi = run(plant)
    setup_s = time.perf_counter() - t0
    walls, _ = time_each([lambda: run(plant)] * repeats)
    # Independent check: the sampled mode is an exact eigenvector of the discrete operator
    # (ghost-node Neumann face, Dirichlet sides), so BDF2's amplification factor on the
    # discrete eigenvalue predicts the whole error.
    kx, ky, kz = mode.wavenumbers
    mu_h = sum(
        4 / h**2 * math.sin(k * h / 2) ** 2
        for k, h in zip((kx, ky, kz), (grid.hx, grid.hy, grid.hz), strict=True)
    )
    z_h = (theta.lam - theta.epsilon * mu_h) * dt
    growth = max(np.abs(np.roots([1.5 - z_h, -2.0, 0.5])))
    peak = float(np.abs(phi0).max())
    predicted = peak * abs(growth**n_steps - math.exp(mode.rate * t_end))
    return {
        "solver": label,
        "dt_s": dt,
        "steps": n_steps,
        "setup_and_first_run_s": setup_s,
        "wall": summarise(walls),
        "walls_s": walls.tolist(),
        "predicted_max_error_mm": predicted,
        **_errors(phi, mode(x, y, z, t_end)),
    }


def _stencil_sparsity(shape: tuple[int, int, int]) -> sp.csr_matrix:
    """Pattern of the 7-point Laplacian on py-pde's C-ordered cell data."""

    def tri(n: int) -> sp.csr_matrix:
        return sp.diags([1.0, 1.0, 1.0], [-1, 0, 1], shape=(n, n), format="csr", dtype=float)

    nx, ny, nz = shape
    ix, iy, iz = (sp.identity(n, format="csr") for n in shape)
    pattern = (
        sp.kron(sp.kron(tri(nx), iy), iz)
        + sp.kron(sp.kron(ix, tri(ny)), iz)
        + sp.kron(sp.kron(ix, iy), tri(nz))
    )
    return (pattern != 0).astype(float).tocsr()


def openloop_pypde(
    grid: Grid,
    theta: Theta,
    mode: AnalyticMode,
    solvers: Sequence[str],
    repeats: int,
    t_end: float = T_END,
) -> list[dict[str, Any]]:
    """py-pde on a cell-centred grid with the same node count, one row per solver.

    The explicit Euler runs at 1 ms or, where that is unstable, at 0.9× its stability
    limit (rounded so the horizon is a whole number of steps).
    """
    import pde
    from pde.solvers.base import SolverBase

    pde.config["backend.numba.multithreading"] = "never"  # one core, like the plant
    shape = (grid.nx, grid.ny, grid.nz)
    pgrid = pde.CartesianGrid(
        [[0.0, mode.depth], [-mode.width / 2, mode.width / 2], [-mode.height / 2, mode.height / 2]],
        list(shape),
    )
    coords = pgrid.cell_coords
    xc, yc, zc = coords[..., 0], coords[..., 1], coords[..., 2]
    start = mode(xc, yc, zc, 0.0)
    exact = mode(xc, yc, zc, t_end)
    dt_euler = min(DT, t_end / math.ceil(t_end / (0.9 * explicit_stable_dt(grid, theta))))
    bc = {"x-": {"value": 0}, "x+": {"derivative": 0}, "y": {"value": 0}, "z": {"value": 0}}
    eq = pde.PDE({"phi": f"{theta.epsilon!r} * laplace(phi) + ({theta.lam!r}) * phi"}, bc=bc)
    scipy_tol = {"rtol": SCIPY_RTOL, "atol": SCIPY_ATOL}
    configs: dict[str, tuple[str, dict[str, Any], float | None, str]] = {
        "euler": (
            "euler",
            {"adaptive": False},
            dt_euler,
            f"explicit Euler, dt {dt_euler * 1e3:.3g} ms, numba",
        ),
        "rk45-loose": (
            "scipy",
            {"method": "RK45", "rtol": 1e-3, "atol": 1e-6},
            None,
            "scipy solve_ivp RK45 adaptive, rtol 0.001",
        ),
        "implicit": ("implicit", {}, DT, "implicit Euler (fixed-point), dt 1 ms, numba"),
        "crank-nicolson": ("crank-nicolson", {}, DT, "Crank–Nicolson (fixed-point), dt 1 ms"),
        "rk45": (
            "scipy",
            {"method": "RK45", **scipy_tol},
            None,
            f"scipy solve_ivp RK45 adaptive, rtol {SCIPY_RTOL:g}",
        ),
        "bdf-sparse": (
            "scipy",
            {"method": "BDF", "jac_sparsity": _stencil_sparsity(shape), **scipy_tol},
            None,
            f"scipy solve_ivp BDF + jac_sparsity, rtol {SCIPY_RTOL:g}",
        ),
        "bdf-dense": (
            "scipy",
            {"method": "BDF", **scipy_tol},
            None,
            f"scipy solve_ivp BDF, dense FD Jacobian, rtol {SCIPY_RTOL:g}",
        ),
    }
    rows = []
    for key in solvers:
        name, kwargs, dt, label = configs[key]
        t0 = time.perf_counter()
        solver = SolverBase.from_name(name, pde=eq, backend="numba", **kwargs)
        field = pde.ScalarField(pgrid, start)
        try:
            stepper = solver.make_stepper(field, dt)  # numba compilation happens here
            stepper(field, 0.0, t_end)
        except Exception as exc:  # a solver that fails is a result
            rows.append({"solver": f"py-pde {label}", "key": key, "failed": repr(exc)[:200]})
            continue
        setup_s = time.perf_counter() - t0
        state: dict[str, Any] = {}

        def run(stepper=stepper, state=state) -> None:
            f = pde.ScalarField(pgrid, start)
            t_reached = stepper(f, 0.0, t_end)
            state["field"], state["t"] = f, t_reached

        reps = 1 if key == "bdf-dense" else repeats
        walls, _ = time_each([run] * reps)
        if not math.isclose(state["t"], t_end, rel_tol=1e-9, abs_tol=1e-12):
            raise BenchError(f"py-pde {key} stopped at t = {state['t']} instead of {t_end}")
        steps = solver.info.get("steps")
        rows.append(
            {
                "solver": f"py-pde {label}",
                "key": key,
                # info["steps"] accumulates over calls: per run = total / (reps + 1)
                "steps_or_rhs_evaluations": (steps // (reps + 1)) if steps else None,
                "setup_and_first_run_s": setup_s,
                "wall": summarise(walls),
                "walls_s": walls.tolist(),
                **_errors(state["field"].data, exact),
            }
        )
    return rows


def explicit_stable_dt(grid: Grid, theta: Theta) -> float:
    """Largest stable explicit-Euler step on ``grid`` (the operator's spectral radius)."""
    radius = theta.epsilon * (4 / grid.hx**2 + 4 / grid.hy**2 + 4 / grid.hz**2) - theta.lam
    return 2.0 / radius


# -- output ------------------------------------------------------------------------------
def markdown_steps(rows: list[dict[str, Any]]) -> str:
    """Table of step times, before and after side by side (ratio = before ÷ after)."""
    head = (
        "| reading | grid | mode | version | contact nodes | active-set iters "
        "| median µs/step | IQR µs | p99 µs | before ÷ after (median) | sim s / wall s "
        "| + read φ, median µs | CPU µs/step, median (IQR) | before ÷ after (CPU) |\n"
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    )
    lines = [head]
    before = {
        (r["reading"], r["grid_name"], r["mode"]): r["step"]["median_us"]
        for r in rows
        if r["version"] == "before"
    }
    before_cpu = {
        (r["reading"], r["grid_name"], r["mode"]): r["cpu"]["median_us"]
        for r in rows
        if r["version"] == "before"
    }
    for r in rows:
        s = r["step"]
        contact = f"{r['contact']:.0f}"
        if "contact_range" in r:
            contact += " ({}–{})".format(*r["contact_range"])
        iters = f"{r['iterations']:.2f}" if "iterations" in r else "–"
        ref = before.get((r["reading"], r["grid_name"], r["mode"]))
        ratio = f"{ref / s['median_us']:.1f}×" if ref and r["version"] != "before" else ""
        c = r["cpu"]
        ref_cpu = before_cpu.get((r["reading"], r["grid_name"], r["mode"]))
        ratio_cpu = (
            f"{ref_cpu / c['median_us']:.1f}×" if ref_cpu and r["version"] != "before" else ""
        )
        g = r["grid"]
        lines.append(
            f"| {r['reading']} | {g['nx']}×{g['ny']}×{g['nz']} = {g['nodes']} "
            f"| {r['mode']} | {r['version']} | {contact} | {iters} | {s['median_us']:.1f} "
            f"| {s['iqr_us']:.1f} ({s['q1_us']:.1f}–{s['q3_us']:.1f}) | {s['p99_us']:.1f} "
            f"| {ratio} | {r['realtime_factor_median']:.0f}× "
            f"| {r['step_and_read_phi']['median_us']:.1f} "
            f"| {c['median_us']:.1f} ({c['q1_us']:.1f}–{c['q3_us']:.1f}) | {ratio_cpu} |"
        )
    return "\n".join(lines)


def markdown_scaling(rows: list[dict[str, Any]]) -> str:
    """Fine-grid ÷ default-grid step time against the node ratio, per reading and mode."""
    lines = [
        "| reading | mode | version | default µs | 4× finer µs | time ratio | node ratio |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    by = {(r["reading"], r["mode"], r["version"], r["grid_name"]): r for r in rows}
    for (reading, mode, version, grid_name), r in by.items():
        if grid_name != "default":
            continue
        fine = by.get((reading, mode, version, "4x finer"))
        if fine is None:
            continue
        a, b = r["step"]["median_us"], fine["step"]["median_us"]
        nodes = fine["grid"]["nodes"] / r["grid"]["nodes"]
        lines.append(
            f"| {reading} | {mode} | {version} | {a:.1f} | {b:.1f} | {b / a:.2f} | {nodes:.2f} |"
        )
    return "\n".join(lines)


def markdown_openloop(rows: list[dict[str, Any]]) -> str:
    """Side-by-side table of the open-loop comparison (time ÷ catchctl's, after)."""
    ref = next(r for r in rows if r["solver"].startswith("catchctl") and "before" not in r)
    head = (
        "| solver | steps / RHS evals | wall ms, median (IQR) | time ÷ catchctl "
        "| RMS error mm | max error mm | setup + 1st run s |\n"
        "|---|---:|---:|---:|---:|---:|---:|"
    )
    lines = [head]
    for r in rows:
        if "failed" in r:
            lines.append(f"| {r['solver']} | – | failed: {r['failed'][:60]} | | | | |")
            continue
        w = r["wall"]
        steps = r.get("steps", r.get("steps_or_rhs_evaluations"))
        lines.append(
            f"| {r['solver']} | {steps if steps is not None else '–'} "
            f"| {w['median_us'] / 1e3:.3f} ({w['iqr_us'] / 1e3:.3f}) "
            f"| {w['median_us'] / ref['wall']['median_us']:.2f} "
            f"| {r['rms_error_mm']:.2e} | {r['max_error_mm']:.2e} "
            f"| {r['setup_and_first_run_s']:.3g} |"
        )
    return "\n".join(lines)


def fastest_comparable(
    rows: list[dict[str, Any]],
    reference: dict[str, Any],
    slack: float = 1.5,
    prefix: str = "py-pde",
) -> dict[str, Any] | None:
    """The fastest row of the solvers named ``prefix…`` whose RMS error is within
    ``slack`` × the reference's (catchctl at 1 ms), or better."""
    ok = [
        r
        for r in rows
        if "failed" not in r
        and not r.get("before")
        and r["solver"].startswith(prefix)
        and math.isfinite(r["rms_error_mm"])
        and r["rms_error_mm"] <= slack * reference["rms_error_mm"]
    ]
    return min(ok, key=lambda r: r["wall"]["median_us"]) if ok else None


def first_call_cost() -> dict[str, dict[str, float]]:
    """Seconds (wall and CPU) of a fresh process: import the plant, build it, step it.

    Run three ways: the plant before issue 14 (no compiled code), the compiled plant
    with an empty numba cache (a clean clone's first run: everything compiles), and
    again with that cache filled (every later process).
    """
    import tempfile

    code = (
        "import time; t0 = time.perf_counter();{imp}"
        "from catchctl.materials.catalogue import load_catalogue;"
        "from catchctl.model.templates import SphereTip;"
        "m = load_catalogue().get('nano-foam');"
        "p = Plant(m.sample.grid(), m.theta, contact_layer_mm=m.contact_layer_mm);"
        "p.step_indent(1.0, SphereTip()); p.step_indent(1.0, SphereTip());"
        "p.step_traction(0.0); print(time.perf_counter() - t0, time.process_time())"
    )
    new = code.format(imp="from catchctl.model.plant import ViscoelasticPlant as Plant;")
    old = code.format(
        imp=f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r});"
        f"from baseline import load_module;"
        f"Plant = load_module({BASELINE!r}, 'catchctl/model/plant.py').ViscoelasticPlant;"
    )
    out: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for name, src in (("before", old), ("empty cache", new), ("cached", new)):
            res = subprocess.run(
                [sys.executable, "-c", src], env=env, capture_output=True, text=True, check=True
            )
            wall, cpu = res.stdout.strip().splitlines()[-1].split()
            out[name] = {"wall_s": float(wall), "cpu_s": float(cpu)}
    return out


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run)")
    ap.add_argument("--steps", type=int, default=None, help="timed steps per mode (3000)")
    ap.add_argument("--repeats", type=int, default=None, help="open-loop repetitions (15)")
    ap.add_argument("--cpu", type=int, default=None, help="core to pin to (last allowed)")
    ap.add_argument(
        "--pde-solvers",
        default=",".join(PYPDE_SOLVERS),
        help=f"comma list from {', '.join(PYPDE_SOLVERS + PYPDE_OPTIONAL)}",
    )
    ap.add_argument(
        "--no-baseline",
        action="store_true",
        help=f"skip the 'before' rows (the plant at {BASELINE}, read from git)",
    )
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON output path")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, print the tables, write the JSON; returns the exit status."""
    args = _parse(argv)
    if importlib.util.find_spec("pde") is None:
        sys.exit(
            "bench_plant: py-pde is not installed; it is needed for the comparison. "
            "Install the bench extra: pip install -e '.[bench]'  (or: pip install py-pde)"
        )
    solvers = [s.strip() for s in args.pde_solvers.split(",") if s.strip()]
    unknown = sorted(set(solvers) - set(PYPDE_SOLVERS + PYPDE_OPTIONAL))
    if unknown:
        sys.exit(f"bench_plant: unknown py-pde solver {unknown[0]!r}")
    n_steps = args.steps or (300 if args.quick else 3000)
    repeats = args.repeats or (3 if args.quick else 15)
    warmup = 50 if args.quick else 300
    try:
        pinned = pin_to_one_core(args.cpu)
    except BenchError as exc:
        sys.exit(f"bench_plant: {exc}")
    info = machine_info(pinned)
    info["load_average_start"] = os.getloadavg()
    classes: dict[str, type] = {"after": ViscoelasticPlant}
    if not args.no_baseline:
        try:
            old = load_module(BASELINE, "catchctl/model/plant.py")
        except BaselineError as exc:
            sys.exit(f"bench_plant: {exc} (run with --no-baseline)")
        classes = {"before": old.ViscoelasticPlant, "after": ViscoelasticPlant}
    t_start = time.perf_counter()

    step_rows: list[dict[str, Any]] = []
    grids: dict[str, Grid] = {}
    for reading in READINGS:
        theta, layer_mm, grids = benchmark_grids(reading)
        for name, grid in grids.items():
            print(f"[plant steps] {reading}, {name}: {grid_label(grid)}", file=sys.stderr)
            for row in bench_steps(grid, theta, layer_mm, n_steps, warmup, classes):
                row["grid_name"], row["reading"] = name, reading
                step_rows.append(row)

    catalogue = load_catalogue(reading="traction")
    open_cases = []
    for case in OPEN_LOOP_CASES:
        material = catalogue.get(case.material)
        sample, theta = material.sample, material.theta
        grid = sample.grid()
        mode = AnalyticMode(
            sample.thickness_mm, sample.width_mm, sample.height_mm, theta, *case.mode
        )
        print(f"[open loop] {case.material}: catchctl", file=sys.stderr, flush=True)
        rows = [
            openloop_catchctl(
                grid, theta, mode, repeats, case.t_end, cls=cls, label=f"{CATCHCTL} ({version})"
            )
            for version, cls in classes.items()
        ]
        for r in rows:
            if "(before)" in r["solver"]:
                r["before"] = True
        # the loop's 1 ms is not an open-loop user's only choice: BDF2 is L-stable, so the
        # plant may step as long as its error allows, as py-pde's adaptive RK45 does
        rows += [
            openloop_catchctl(
                grid, theta, mode, repeats, case.t_end, label=f"{CATCHCTL_AT} {dt * 1e3:g} ms",
                dt=dt,
            )
            for dt in LONGER_STEPS_S
            if dt < case.t_end and abs(case.t_end / dt - round(case.t_end / dt)) < 1e-9
        ]  # fmt: skip
        print(f"[open loop] {case.material}: py-pde {', '.join(solvers)}", file=sys.stderr)
        rows += openloop_pypde(grid, theta, mode, solvers, repeats, case.t_end)
        after = next(r for r in rows if r["solver"].endswith("(after)"))
        fastest = fastest_comparable(rows, after)
        fastest_own = fastest_comparable(rows, after, prefix=CATCHCTL_AT) or after
        if fastest_own["wall"]["median_us"] > after["wall"]["median_us"]:
            fastest_own = after
        open_cases.append(
            {
                "material": case.material,
                "note": case.note,
                "mode_nmp": list(case.mode),
                "T_s": case.t_end,
                "decay_rate_per_s": mode.rate,
                "explicit_euler_stable_dt_s": explicit_stable_dt(grid, theta),
                "rows": rows,
                "fastest_pypde_at_comparable_error": fastest["solver"] if fastest else None,
                "catchctl_over_fastest": (
                    after["wall"]["median_us"] / fastest["wall"]["median_us"] if fastest else None
                ),
                "fastest_catchctl_at_comparable_error": fastest_own["solver"],
                "fastest_catchctl_over_fastest": (
                    fastest_own["wall"]["median_us"] / fastest["wall"]["median_us"]
                    if fastest
                    else None
                ),
            }
        )
    print("[first call] three fresh processes", file=sys.stderr, flush=True)
    first = first_call_cost() if not args.no_baseline else {}
    elapsed = time.perf_counter() - t_start
    info["load_average_end"] = os.getloadavg()

    result = {
        "machine": info,
        "material": MATERIAL,
        "dt_s": DT,
        "grids": {k: {**g.describe(), "label": grid_label(g)} for k, g in grids.items()},
        "four_times_finer": "lateral spacing /√2 (sample.grid(2/√2 mm)), depth cells ×2",
        "baseline": None if args.no_baseline else BASELINE,
        "steps": step_rows,
        "openloop": open_cases,
        "first_call_s": first,
        "elapsed_s": elapsed,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, ensure_ascii=False) + "\n", "utf-8")

    print(f"## Plant step time ({MATERIAL}, BDF2, dt = 1 ms, one core)\n")
    print(markdown_steps(step_rows))
    print("\n### Scaling with the grid\n")
    print(markdown_scaling(step_rows))
    for case in open_cases:
        print(
            f"\n## Open loop vs py-pde: {case['material']} ({case['note']}), mode "
            f"{tuple(case['mode_nmp'])}, T = {case['T_s']:g} s, decay rate "
            f"{case['decay_rate_per_s']:.3f}/s\n"
        )
        print(markdown_openloop(case["rows"]))
        if case["fastest_pypde_at_comparable_error"]:
            print(
                f"\nFastest py-pde solver at catchctl's error or better (RMS ≤ 1.5×): "
                f"{case['fastest_pypde_at_comparable_error']}; catchctl takes "
                f"{case['catchctl_over_fastest']:.2f}× its time at dt 1 ms. Fastest catchctl "
                f"run at that error (RMS ≤ 1.5× its 1 ms error): "
                f"{case['fastest_catchctl_at_comparable_error']}, "
                f"{case['fastest_catchctl_over_fastest']:.2f}× the py-pde solver's time."
            )
    if first:
        print(
            "\nFirst call (fresh process: import, build, two contact steps, one force step): "
            + ", ".join(
                f"{k} {v['wall_s']:.2f} s wall ({v['cpu_s']:.2f} s CPU)" for k, v in first.items()
            )
        )
    la0, la1 = info["load_average_start"], info["load_average_end"]
    print(
        f"\nMachine: {info['cpu_model']}, nproc {info['nproc']}, pinned to CPU "
        f"{info['pinned_cpu']}; load average {la0[0]:.1f} at the start, {la1[0]:.1f} at the "
        f"end; Python {info['python']}, numpy {info['numpy']}, scipy {info['scipy']}, "
        f"py-pde {info['py-pde']}, numba {info['numba']}; catchctl "
        f"{info['catchctl_revision']}; {info['date_utc']}; benchmark took {elapsed:.0f} s. "
        f"Raw numbers: {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
