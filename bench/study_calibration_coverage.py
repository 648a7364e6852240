"""Coverage studies of calibrate's 95 % intervals (issue 11; docs/calibration.md §10).

Run from the repository root::

    python bench/study_calibration_coverage.py field-noise [--reps 20] [--noise-mm 0.001]
    python bench/study_calibration_coverage.py fingertip [--reps 20] [--preset px6ax-realistic]

``field-noise``
    The full-field channel (force from the taxels) with a camera/DIC noise of
    ``--noise-mm`` per node and frame. Each material's three excitations (multisine,
    chirp, step; coarse grid) are simulated once, noise-free; every repetition then
    samples that trajectory with its own seed, as the simulator does: white taxel noise
    (0.005 N) and 0.01 N resolution (SensorModel) and white noise on every node of the
    field, declared to the estimator as the station would.
``fingertip``
    The contact-face channel (``--channel field``: the full field) on the fingertip
    preset: every repetition is a complete simulated calibration (SimulatedStation with
    the preset and its own seed: baselines, drift, noise, clock jitter and drops all
    drawn anew), identified with the preset's linear dynamics inverted
    (identification/fingertip_inverse.py).
``ablate``
    One seed, one calibration per variant of the preset (:data:`ABLATIONS`), and the
    preset as is identified without the inverse: what each effect costs.

For each material the script prints one Markdown row: the largest error, the mean 95 %
half-width and the coverage of ε, a1, a2, λ and h (the share of repetitions whose
interval holds the simulator's value), and writes the raw numbers as JSON to
``bench/out/``. Nothing here is a test: the slow tier keeps shorter versions.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from catchctl.devices.simulator import SimulatedStation, SimulatorConfig
from catchctl.errors import CalibrationError
from catchctl.identification.excitation import make_program
from catchctl.identification.orchestrate import identify
from catchctl.identification.run_data import RunData
from catchctl.identification.verdict import verdict
from catchctl.materials import load_catalogue
from catchctl.runtime.calibrate import run_excitation
from catchctl.sensing.presets import load_fingertip
from catchctl.sensing.sensor_model import SensorModel

COARSE = {"lateral_spacing_mm": 4.0, "depth_cells": 6}
SOFT = ("nano-foam", "silicone-40a", "silicone-60a")
KINDS = ("multisine", "chirp", "step")
NAMES = ("ε", "a1", "a2", "λ", "h")


def _run_data(i, program, frames, station, mat, field_noise_mm=0.0):
    return RunData(
        f"run-{i}-{program.kind}",
        None,  # type: ignore[arg-type]
        program.describe(),
        False,
        frames,
        program.window_start_s,
        station.grid,
        station.info.taxels,
        tuple(station.info.channels),
        mat.theta.to_dict(),
        threshold_n=station.fingertip_params.threshold_n,
        true_layer_mm=mat.contact_layer_mm,
        field_noise_mm=field_noise_mm,
    )


def _score(ident, mat):
    true = np.append(mat.theta.to_array(), mat.contact_layer_mm)
    est = np.append(ident.theta, ident.layer_mm)
    half = np.append(ident.halfwidth, ident.layer_halfwidth)
    trustworthy, _ = verdict(ident, 0.1)  # calibrate's default tolerance
    return {
        "trustworthy": bool(trustworthy),
        "error": (est / true - 1).tolist(),
        "halfwidth": (half / np.abs(true)).tolist(),
        "covered": (np.abs(est - true) <= half).tolist(),
        "field_noise_share": ident.field_noise_share,
    }


def _identify_or_fail(runs, mat, channel, tip=None):
    """One repetition's score, or its failure (a CalibrationError is an outcome too)."""
    try:
        ident = identify(runs, mat, channel, "taxels", fingertip=tip)
    except CalibrationError as err:
        return {"failed": str(err)}
    return _score(ident, mat)


def field_noise_reps(name, reps, noise_mm, duration):
    """Full field with camera noise: one clean simulation, ``reps`` noisy samplings."""
    mat = load_catalogue().get(name)
    cfg = SimulatorConfig(field_channel=True, quantum_n=0.0, **COARSE)
    station = SimulatedStation(mat, cfg)
    clean = []
    for i, kind in enumerate(KINDS):
        program = make_program(kind, mat, duration, 60.0, seed=i)
        clean.append((program, run_excitation(station, program)))
    mask = station.grid.mask
    out = []
    for seed in range(reps):
        rng = np.random.default_rng([seed, 0x46])
        sensor = SensorModel(
            station.info.taxels,
            station.grid,
            noise_n=0.005,
            quantum_n=0.01,
            rate_hz=60.0,
            field_channel=True,
        )
        runs = []
        for i, (program, frames) in enumerate(clean):
            noisy = []
            for f in frames:
                phi = f.field_phi + rng.normal(0.0, noise_mm, f.field_phi.shape) * mask
                noisy.append(
                    sensor.sample(
                        f.t,
                        f.seq,
                        f.field_phi[-1],
                        f.field_force,
                        f.ee_depth,
                        field_phi=phi,
                        rng=rng,
                    )
                )
            runs.append(_run_data(i, program, noisy, station, mat, noise_mm))
        out.append(_identify_or_fail(runs, mat, "field"))
        print(json.dumps({"material": name, "seed": seed, **out[-1]}), file=sys.stderr, flush=True)
    return out


def fingertip_reps(name, reps, preset, duration, first_seed=0, channel="face"):
    """``channel`` on a fingertip preset: ``reps`` complete simulated calibrations."""
    mat = load_catalogue().get(name)
    tip = load_fingertip(preset)
    out = []
    for seed in range(first_seed, first_seed + reps):
        cfg = SimulatorConfig(fingertip=tip, seed=seed, field_channel=channel == "field", **COARSE)
        station = SimulatedStation(mat, cfg)
        runs = []
        for i, kind in enumerate(KINDS):
            program = make_program(kind, mat, duration, tip.rate_hz, seed=seed + i)
            runs.append(_run_data(i, program, run_excitation(station, program), station, mat))
        out.append(_identify_or_fail(runs, mat, channel, tip))
        print(json.dumps({"material": name, "seed": seed, **out[-1]}), file=sys.stderr, flush=True)
    return out


ABLATIONS = {
    "preset as is": {},
    "no drift": {"drift_n_per_sqrt_s": 0.0},
    "threshold 0.02 N": {"threshold_n": 0.02},
    "no drift, no drops, no jitter": {
        "drift_n_per_sqrt_s": 0.0,
        "drop_probability": 0.0,
        "jitter_s": 0.0,
    },
}
"""Variants of the preset whose difference from it is one effect's cost (``ablate``)."""


def ablate(name, preset, channel, grid, duration, seed):
    """One calibration per variant of the preset, the same seed: what each effect costs,
    and the preset as is without the inverse (``fingertip=None``: the raw readings)."""
    mat = load_catalogue().get(name)
    base = load_fingertip(preset)
    rows = {}
    for label, change in ABLATIONS.items():
        tip = dataclasses.replace(base, **change)
        cfg = SimulatorConfig(fingertip=tip, seed=seed, field_channel=channel == "field", **grid)
        station = SimulatedStation(mat, cfg)
        runs = []
        for i, kind in enumerate(KINDS):
            program = make_program(kind, mat, duration, tip.rate_hz, seed=seed + i)
            runs.append(_run_data(i, program, run_excitation(station, program), station, mat))
        variants = [(label, tip)] + ([("preset as is, not inverted", None)] if not change else [])
        for what, inverse in variants:
            rows[what] = _identify_or_fail(runs, mat, channel, inverse)
            print(f"{name} {what}: {rows[what]}", file=sys.stderr)
    return rows


def _row(name, results):
    failed = sum("failed" in r for r in results)
    results = [r for r in results if "failed" not in r]
    if not results:
        return f"| {name} | every repetition failed | | | 0 |"
    err = np.abs(np.array([r["error"] for r in results]))
    half = np.array([r["halfwidth"] for r in results])
    cov = np.array([r["covered"] for r in results], dtype=float)

    def fmt(v, scale=100):
        return " / ".join(f"{scale * x:.3g}" for x in v)

    trusted = sum(r["trustworthy"] for r in results)
    return (
        f"| {name} | {fmt(err.max(axis=0))} % | {fmt(half.mean(axis=0))} % | "
        f"{fmt(cov.mean(axis=0), 100)} % | {trusted} of {len(results) + failed} |"
        + (f" {failed} of {failed + len(results)} failed: no estimate" if failed else "")
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", choices=("field-noise", "fingertip", "ablate"))
    ap.add_argument("--channel", default=None, help="field or face (ablate: field)")
    ap.add_argument("--grid", default="coarse", choices=("coarse", "default"))
    ap.add_argument("--seed", type=int, default=0, help="ablate: the seed")
    ap.add_argument("--first-seed", type=int, default=0, help="fingertip: seeds from here")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--noise-mm", type=float, default=0.001)
    ap.add_argument("--preset", default="px6ax-realistic")
    ap.add_argument("--duration", type=float, default=None, help="s per run")
    ap.add_argument("--materials", nargs="*", default=list(SOFT))
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    duration = a.duration or (3.0 if a.study == "field-noise" else 4.0)
    t0 = time.perf_counter()
    if a.study == "ablate":
        grid = COARSE if a.grid == "coarse" else {}
        print("| variant | error ε / a1 / a2 / λ / h | 95 % half-width | covered | trusted |")
        print("|---|---|---|---|---|")
        for name in a.materials:
            for label, r in ablate(
                name, a.preset, a.channel or "field", grid, a.duration or 8.0, a.seed
            ).items():
                if "failed" in r:
                    print(f"| {name}, {label} | failed: {r['failed']} | | | |")
                    continue
                e = " / ".join(f"{100 * x:+.2f}" for x in r["error"])
                h = " / ".join(f"{100 * x:.2g}" for x in r["halfwidth"])
                c = "".join("y" if x else "n" for x in r["covered"])
                print(f"| {name}, {label} | {e} % | {h} % | {c} | {r['trustworthy']} |")
        return
    table = {}
    print(
        f"| material | max error {' / '.join(NAMES)} | mean 95 % half-width | coverage "
        "| trustworthy at 10 % |"
    )
    print("|---|---|---|---|---|")
    for name in a.materials:
        t1 = time.perf_counter()
        if a.study == "field-noise":
            res = field_noise_reps(name, a.reps, a.noise_mm, duration)
        else:
            channel = a.channel or "face"
            res = fingertip_reps(name, a.reps, a.preset, duration, a.first_seed, channel)
        table[name] = {"reps": res, "wall_s": time.perf_counter() - t1}
        print(_row(name, res), flush=True)
    wall = time.perf_counter() - t0
    print(
        f"\n{a.study}, {a.reps} repetitions, 3 × {duration:g} s runs, coarse grid; "
        f"{wall:.0f} s wall time on {platform.node() and 'this machine'} "
        f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})"
    )
    out = a.out or Path("bench/out") / f"coverage-{a.study}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    params = dataclasses.asdict(a) if dataclasses.is_dataclass(a) else vars(a)
    out.write_text(json.dumps({"args": {k: str(v) for k, v in params.items()}, "table": table}))


if __name__ == "__main__":
    main()
