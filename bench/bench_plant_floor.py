"""The plant step's floor (issue 14): its compiled arithmetic with no Python around it.

Run from the repository root::

    python bench/bench_plant_floor.py [--steps 3000] [--rounds 7] [--cpu N]

Issue 14 asks for a plant step ≥ 10× faster than the step before it (``BASELINE``). This
script measures, side by side in one process, on the default grid (nano-foam, the
default contact-layer reading, BDF2, dt 1 ms), per step:

* **before**: ``ViscoelasticPlant.step_traction`` / ``step_indent`` of ``BASELINE``
  (read from git by ``bench/baseline.py``);
* **now**: the same methods of this checkout (Python, numba's dispatch, the kernel);
* **floor**: the kernel this checkout's step calls (``spectral_source_step`` /
  ``spectral_contact_step``), called ``--steps`` times in a row *from compiled code*
  (a numba loop that flips the state ring and the layer slot as the plant does) — no
  Python, no dispatch, no bookkeeping. No step of this design can be cheaper than this
  on this machine; ``before ÷ floor`` is the largest speed-up any Python-side work
  could still reach.

The modes are those of ``bench_plant.py``: a Gaussian traction patch of 8 N (force in)
and the 13 mm sphere held at 2.5 mm (position in). The floor's last state is checked
against the same number of plant steps (they must agree to round-off: the same kernel,
the same order). Rounds alternate the three; medians of the per-round means, µs. The
process is pinned to one core and BLAS to one thread.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import argparse  # noqa: E402
import gc  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402
from baseline import BASELINE, BaselineError, load_module  # noqa: E402
from bench_plant import (  # noqa: E402
    HOLD_DEPTH_MM,
    SPHERE,
    _gaussian_traction,
    benchmark_grids,
    machine_info,
    pin_to_one_core,
)

from catchctl.model import kernels  # noqa: E402
from catchctl.model.plant import ViscoelasticPlant  # noqa: E402

__all__ = ["main"]


@nb.njit(cache=False)
def _source_steps(
    n, state, now, inv, dvec, fops, s_y, s_z, scal, flags, layer, lnow, lw, trac, trac_prev,
    q, active, work,
):  # fmt: skip
    have_free = False
    for _ in range(n):
        kernels.spectral_source_step(
            state, now, inv, dvec, fops, s_y, s_z, scal, flags, layer, lnow, lw, trac,
            trac_prev, q, active, work, have_free,
        )  # fmt: skip
        now = 1 - now
        lnow = 1 - lnow
        have_free = True
    return now, lnow


@nb.njit(cache=False)
def _contact_steps(
    n, state, now, inv, dvec, fops, s_y, s_z, scal, flags, layer, lnow, lw, trac, trac_prev,
    gap, depths, owner, reach, reach_rows, s_yr, sets, cur, fac_a, fac_b, q, work,
    have_free, resume,
):  # fmt: skip
    """Up to ``n`` steps; stops early (returning the kernel's code) when the contact set
    needs a factor not at hand, which the caller fetches as the plant would."""
    k = 0
    while k < n:
        r = kernels.spectral_contact_step(
            state, now, inv, dvec, fops, s_y, s_z, scal, flags, layer, lnow, lw, trac,
            trac_prev, gap, depths, owner, reach, reach_rows, s_yr, sets[cur],
            sets[1 - cur], fac_a, fac_b, q, work, have_free, resume,
        )  # fmt: skip
        if r < 0:
            return k, r, now, lnow, cur
        resume = 0
        cur = 1 - cur
        now = 1 - now
        lnow = 1 - lnow
        have_free = True
        k += 1
    return k, 0, now, lnow, cur


def _settled(cls: type, mode: str, warmup: int) -> Any:
    grid, theta, layer_mm = _GRID
    plant = cls(grid, theta, dt=1e-3, scheme="bdf2", contact_layer_mm=layer_mm)
    for _ in range(warmup):
        _step(plant, mode)
    return plant


def _step(plant: Any, mode: str) -> None:
    if mode == "force in":
        plant.step_traction(_TRACTION)
    else:
        plant.step_indent(HOLD_DEPTH_MM, SPHERE)


def _per_step_python(plant: Any, mode: str, n: int) -> float:
    gc.disable()
    try:
        t0 = time.perf_counter()
        for _ in range(n):
            _step(plant, mode)
        return (time.perf_counter() - t0) / n
    finally:
        gc.enable()


def _floor_args(plant: ViscoelasticPlant, mode: str) -> tuple[Any, ...]:
    """The kernel's arguments as the plant's next step would pass them (BDF2)."""
    from catchctl.model.plant import _BDF2

    st = plant._state
    kn = plant._kernel(_BDF2)
    layer, slot, trac, trac_prev = plant._kernel_inputs()
    head = (st._ring, st._now, kn.inv, st.dvec, kn.fops, st.s_y, st.s_z, kn.scal, kn.flags,
            layer, slot, kn.lw, trac, trac_prev)  # fmt: skip
    if mode == "force in":
        q = np.ascontiguousarray(_TRACTION.reshape(-1))
        return (*head, q, np.empty(q.size, dtype=bool), st.work)
    sets = np.zeros((2, plant._active.size), dtype=bool)
    sets[0] = plant._active
    return (
        *head,
        plant._gap_cache[2],
        plant._one_depth,
        plant._owner,
        plant._reach,
        plant._reach_rows,
        plant._s_yr,
        sets,
        np.empty(plant._active.size),
        st.work,
    )


def _per_step_floor(plant: ViscoelasticPlant, mode: str, n: int) -> tuple[float, np.ndarray]:
    """Seconds per step of the kernel looped in compiled code, and the state it ends in."""
    if plant._layer is None:  # pragma: no cover - the default reading has the layer
        raise SystemExit("bench_plant_floor: the floor loop flips the contact layer's slot")
    args = _floor_args(plant, mode)
    gc.disable()
    try:
        t0 = time.perf_counter()
        if mode == "force in":
            now, _ = _source_steps(n, *args)
        else:
            now = _floor_contact(plant, n, args)
        seconds = (time.perf_counter() - t0) / n
    finally:
        gc.enable()
    return seconds, plant._state._ring[now].copy()


def _floor_contact(plant: ViscoelasticPlant, n: int, args: tuple[Any, ...]) -> int:
    """:func:`_contact_steps` to ``n`` steps, fetching factors as the plant does; the
    state ring's slot it ends in."""
    from catchctl.model.plant import _BDF2

    st, c0 = plant._state, _BDF2[0]
    head, (sets, q, work) = args[:20], args[20:]
    now, lnow, cur, have_free, resume, done = args[1], args[10], 0, False, 0, 0
    while done < n:
        fac_a, fac_b = st.factors(c0)
        head = (*head[:1], now, *head[2:10], lnow, *head[11:])
        k, r, now, lnow, cur = _contact_steps(
            n - done, *head, sets, cur, fac_a, fac_b, q, work, have_free, resume
        )
        done += k
        have_free = have_free or k > 0
        if r == kernels.DIVERGED:  # pragma: no cover - PDAS converges
            raise SystemExit("bench_plant_floor: the active set did not converge")
        if r < 0:
            st.fetch_factor(c0, sets[1 - cur], plant._reach)
            resume = -r
    return now


def _check_floor(mode: str, n: int) -> float:
    """Largest difference between the floor loop's state and ``n`` plant steps, relative."""
    a = _settled(ViscoelasticPlant, mode, 300)
    b = _settled(ViscoelasticPlant, mode, 300)
    _, floor_state = _per_step_floor(a, mode, n)
    for _ in range(n):
        _step(b, mode)
    steps_state = b._state._ring[b._state._now]
    return float(np.abs(floor_state - steps_state).max() / np.abs(steps_state).max())


def main(argv: list[str] | None = None) -> int:
    """Print the table and the machine line; returns the exit status."""
    global _GRID, _TRACTION
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000, help="steps per round and case")
    ap.add_argument("--rounds", type=int, default=7, help="rounds (the three alternate)")
    ap.add_argument("--cpu", type=int, default=None, help="core to pin to (last allowed)")
    args = ap.parse_args(argv)
    pinned = pin_to_one_core(args.cpu)
    info = machine_info(pinned)
    load0 = os.getloadavg()[0]
    try:
        old = load_module(BASELINE, "catchctl/model/plant.py")
    except BaselineError as exc:
        sys.exit(f"bench_plant_floor: {exc}")
    theta, layer_mm, grids = benchmark_grids("contact-layer")
    _GRID = (grids["default"], theta, layer_mm)
    _TRACTION = _gaussian_traction(grids["default"])
    rows = []
    for mode in ("force in", "position in, hold"):
        print(f"[{mode}]", file=sys.stderr)
        deviation = _check_floor(mode, 200)
        plants = {
            "before": _settled(old.ViscoelasticPlant, mode, 300),
            "now": _settled(ViscoelasticPlant, mode, 300),
            "floor": _settled(ViscoelasticPlant, mode, 300),
        }
        _per_step_floor(plants["floor"], mode, 10)  # compile the loop
        times: dict[str, list[float]] = {k: [] for k in plants}
        for r in range(args.rounds):
            order = list(plants) if r % 2 == 0 else list(plants)[::-1]
            for name in order:
                if name == "floor":
                    plants[name] = _settled(ViscoelasticPlant, mode, 300)
                    times[name].append(_per_step_floor(plants[name], mode, args.steps)[0])
                else:
                    times[name].append(_per_step_python(plants[name], mode, args.steps))
        med = {k: statistics.median(v) * 1e6 for k, v in times.items()}
        rows.append((mode, med, deviation))
    print("| mode (default grid, contact layer) | before µs | now µs | floor µs "
          "| before ÷ now | before ÷ floor | floor vs plant steps |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|")
    for mode, med, dev in rows:
        print(f"| {mode} | {med['before']:.2f} | {med['now']:.2f} | {med['floor']:.2f} | "
              f"{med['before'] / med['now']:.2f}× | {med['before'] / med['floor']:.2f}× | "
              f"{dev:.1e} |")  # fmt: skip
    print(
        f"\nMachine: {info['cpu_model']}, nproc {os.cpu_count()}, pinned to CPU {pinned}; "
        f"load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end; "
        f"Python {sys.version.split()[0]}, numba {nb.__version__}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"{args.rounds} rounds of {args.steps} steps, medians of the rounds' means."
    )
    return 0


_GRID: tuple[Any, Any, Any]
_TRACTION: np.ndarray

if __name__ == "__main__":
    sys.exit(main())
