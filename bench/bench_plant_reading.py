"""Plant step time of the contact-layer reading against the superseded traction reading.

Issue 10 allows the new reading's step to be at most 20 % slower than the old one's. Both
are timed here in one process, interleaved, on the default nano-foam grid (BDF2, 1 ms):

* ``indent-hold``: the 13 mm sphere held at 1 mm (one active set);
* ``indent-ramp``: the sphere ramping 0 → 1.5 → 0 mm at 10 mm/s (the set changes; BDF2
  restarts at the ramp's corners);
* ``force``: a 4 mm pressure patch holding 5 N.

``--baseline REV`` (a git revision, extracted into a temporary folder) or
``--baseline-src DIR`` (a folder holding a catchctl copy, e.g. a ``git worktree``) times
that code's traction step as a third column, so "today's step" is the old code itself
(``bench/baseline.py`` imports it beside this checkout's)::

    python bench/bench_plant_reading.py --baseline <commit>

``--previous REV`` or ``--previous-src DIR`` adds the code before a change to the plant,
in both readings, so a speed-up is measured beside what it replaced in the same run.

Medians over all timed steps (``--rounds`` × ``--steps`` per mode; the machine is shared:
quote medians), the columns taking turns of ``--block`` steps so that they share the
machine's other load; numerical libraries limited to one thread, as in ``bench_plant.py``.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import gc  # noqa: E402
import importlib  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
from baseline import Baseline, BaselineError, add_arguments, from_args  # noqa: E402

_MODULES = {
    "load_catalogue": ("catchctl.materials", "load_catalogue"),
    "ViscoelasticPlant": ("catchctl.model.plant", "ViscoelasticPlant"),
    "SphereTip": ("catchctl.model.templates", "SphereTip"),
    "force_patch": ("catchctl.devices.simulator", "force_patch"),
}


def _modes(cc: dict[str, object], reading: str) -> dict[str, Callable[[], Callable[[int], None]]]:
    """Factories of per-step callables for one catchctl copy and reading."""
    load_catalogue = cc["load_catalogue"]
    plant_cls, sphere, patch_fn = cc["ViscoelasticPlant"], cc["SphereTip"], cc["force_patch"]
    try:
        foam = load_catalogue(reading=reading).get("nano-foam")  # type: ignore[operator]
        layer = foam.contact_layer_mm
    except TypeError:  # a copy from before the reading existed
        foam, layer = load_catalogue().get("nano-foam"), None  # type: ignore[operator]
    grid = foam.sample.grid()
    tip = sphere(13.0, footprint_mm=13.0)  # type: ignore[operator]

    def plant():
        if layer is None:
            return plant_cls(grid, foam.theta, 1e-3, "bdf2")  # type: ignore[operator]
        return plant_cls(grid, foam.theta, 1e-3, "bdf2", contact_layer_mm=layer)  # type: ignore[operator]

    def hold():
        p = plant()
        return lambda k: p.step_indent(1.0, tip)

    def ramp():
        p = plant()
        return lambda k: p.step_indent(1.5 - abs(1.5 - 0.01 * (k % 300)), tip)

    def force():
        p = plant()
        y, z = grid.face_coordinates()
        q = 5.0 * patch_fn(y, z, 4.0, grid.cell_area)  # type: ignore[operator]
        return lambda k: p.step_traction(q)

    return {"indent-hold": hold, "indent-ramp": ramp, "force": force}


def _import_copy(baseline: Baseline | None) -> dict[str, object]:
    """What :func:`_modes` needs, from this checkout (None) or from a baseline's copy."""
    names = {module for module, _ in _MODULES.values()}
    if baseline is None:
        mods = {name: importlib.import_module(name) for name in names}
    else:
        mods = baseline.import_package(*names)
    return {key: getattr(mods[module], attr) for key, (module, attr) in _MODULES.items()}


def _copy_modes(baseline: Baseline, reading: str) -> dict[str, Callable[[], Callable[[int], None]]]:
    """:func:`_modes` of a baseline's copy, built, and building their plants, with the
    copy's catchctl active: its catalogue reads its own package data, its plant imports
    its own kernels (``bench/baseline.py``, ``Baseline.active``)."""
    cc = _import_copy(baseline)
    with baseline.active():
        modes = _modes(cc, reading)

    def inside(factory: Callable[[], Callable[[int], None]]) -> Callable[[int], None]:
        with baseline.active():
            return factory()

    return {mode: (lambda f=f: inside(f)) for mode, f in modes.items()}


def _time_together(
    steps: dict[str, Callable[[int], None]], n: int, block: int, warm: int = 200
) -> dict[str, list[float]]:
    """Per-step times, s, of every column's stepper, taken in turns of ``block`` steps.

    The machine is shared and its other load changes within a second: timing one column
    after the other let a busy spell land on one column only (ratios of 0.8 to 1.3 for
    the same code in runs a minute apart). Turns of a few milliseconds give every column
    the same spells.
    """
    for step in steps.values():
        for k in range(warm):
            step(k)
    samples: dict[str, list[float]] = {col: [] for col in steps}
    clock = time.perf_counter
    gc.disable()
    try:
        for start in range(warm, warm + n, block):
            for col, step in steps.items():
                out = samples[col]
                for k in range(start, min(start + block, warm + n)):
                    t0 = clock()
                    step(k)
                    out.append(clock() - t0)
    finally:
        gc.enable()
    return samples


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000, help="timed steps per mode and round")
    ap.add_argument("--rounds", type=int, default=3, help="rounds, each with new plants")
    ap.add_argument("--block", type=int, default=50, help="steps per turn of each column")
    add_arguments(ap, default=None, what="another catchctl, its traction step timed too")
    add_arguments(ap, default=None, prefix="previous", what="the code before a change to the plant")
    args = ap.parse_args(argv)
    columns: dict[str, dict[str, Callable[[], Callable[[int], None]]]] = {}
    try:
        baseline, previous = from_args(args), from_args(args, "previous")
        if baseline is not None:
            columns["before (baseline copy)"] = _copy_modes(baseline, "traction")
        if previous is not None:
            columns["previous traction"] = _copy_modes(previous, "traction")
            columns["previous contact-layer"] = _copy_modes(previous, "contact-layer")
    except BaselineError as exc:
        sys.exit(f"bench_plant_reading: {exc}")
    here = _import_copy(None)
    columns["traction (superseded)"] = _modes(here, "traction")
    columns["contact-layer"] = _modes(here, "contact-layer")
    results: dict[str, dict[str, list[float]]] = {c: {} for c in columns}  # all steps
    load_before = os.getloadavg()[0]  # the machine is shared: say how busy it was
    for _ in range(args.rounds):
        for mode in ("indent-hold", "indent-ramp", "force"):
            steppers = {col: modes[mode]() for col, modes in columns.items()}
            for col, times in _time_together(steppers, args.steps, args.block).items():
                results[col].setdefault(mode, []).extend(times)
    print(
        f"# plant step, median µs ({_dt.date.today()}, {platform.node() and 'this machine'}: "
        f"{os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}; "
        f"1-min load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after)"
    )
    first = next(iter(columns))
    ratios = [c for c in columns if c.endswith("contact-layer")]
    print("| mode | " + " | ".join(columns) + "".join(f" | {c} / {first}" for c in ratios) + " |")
    print("|---|" + "---|" * (len(columns) + len(ratios)))
    for mode in ("indent-hold", "indent-ramp", "force"):
        med = {c: 1e6 * float(np.median(results[c][mode])) for c in columns}
        cells = " | ".join(f"{med[c]:.0f}" for c in columns)
        cells += "".join(f" | {med[c] / med[first]:.2f}" for c in ratios)
        print(f"| {mode} | {cells} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
