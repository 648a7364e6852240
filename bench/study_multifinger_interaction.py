"""How much two fingertips on one sample feel each other (issue 15; docs/control.md §7).

Run from the repository root::

    python bench/study_multifinger_interaction.py [--materials nano-foam,silicone-40a]

Two 13 mm spheres (the default fingertip: its pad's rim at 13 mm, so 26 mm apart the
rims touch) on the y axis at ±s/2, on the quasi-static plant (``scheme="static"``, the
library's θ and contact layer, the material's own thickness, 2 mm sideways, 12 depth
cells). The library's samples are 40 × 40 mm, too small for two pads far apart, so the
face here is 160 × 40 mm (y × z); the last column repeats the touching case on the
library's own 40 × 40 mm face.

For each material and spacing it prints one Markdown row:

* ``F alone``: the force a sphere gets at the depth ``d`` that gives it 5 N at its
  position with the other lifted (so 5 N);
* ``F jointly``: the same sphere at the same depth with the other at the same depth
  beside it; the interaction is ``1 − F jointly / F alone`` (what superposition of the
  single presses overestimates by, under unilateral contact);
* the contact area alone and jointly, and how far the sum of the two single presses
  fields is from the joint field (relative 2-norm): the paper's "sum of all local ones";
* the coupled plan (:class:`catchctl.control.multi_planner.MultiFingerPlanner`) for
  5/5 N and 3/7 N: how much deeper each sphere must go than alone, and the off-diagonal
  stiffness ``∂F_1/∂d_2`` against the diagonal ``∂F_1/∂d_1``.

A second table puts a 1 N sphere beside a 10 N one (touching, nano-foam) on 2 mm and
1 mm grids: the light sphere's contact set at its own 1 N depth, alone and beside.

Raw numbers go to ``bench/out/multifinger_interaction.json``. Nothing here is a test;
tests/test_plant_multifinger.py and tests/test_control_planner.py keep shorter versions.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from catchctl.control.multi_planner import MultiFingerPlanner
from catchctl.materials import load_catalogue
from catchctl.model.fingers import FingerPlacement
from catchctl.model.grid import Grid, rectangle_grid
from catchctl.model.templates import SphereTip

__all__ = ["main"]

SPACINGS_MM = (26.0, 30.0, 36.0, 40.0, 50.0, 60.0, 80.0, 100.0)
DEFAULT_OUT = Path("bench/out/multifinger_interaction.json")


def _pair(spacing: float) -> list[FingerPlacement]:
    tip = SphereTip()
    return [FingerPlacement(tip, -spacing / 2, 0.0), FingerPlacement(tip, spacing / 2, 0.0)]


def _row(material, grid: Grid, spacing: float) -> dict[str, float]:
    """The interaction at one spacing: forces at a fixed depth, and the two plans."""
    tips = _pair(spacing)
    planner = MultiFingerPlanner(
        grid, material.theta, tips, material.limits.max_depth_mm, material.contact_layer_mm
    )
    depth = planner.plan([5.0, 0.0]).depths_mm[0]  # 5 N alone
    one = planner.state([depth, 0.0])
    two = planner.state([0.0, depth])
    both = planner.state([depth, depth])
    alone, jointly = one.forces_n[0], both.forces_n
    # the paper's "sum of all local ones": the two single presses added
    summed = one.field + two.field
    field_error = np.linalg.norm(both.field - summed) / np.linalg.norm(both.field)
    even, uneven = planner.plan([5.0, 5.0]), planner.plan([3.0, 7.0])
    k = even.stiffness_n_per_mm
    return {
        "spacing_mm": spacing,
        "depth_mm": float(depth),
        "alone_n": float(alone),
        "jointly_n": float(jointly[0]),
        "interaction": float(1.0 - jointly[0] / alone),
        "area_alone_mm2": float(one.contact_areas_mm2[0]),
        "area_jointly_mm2": float(both.contact_areas_mm2[0]),
        "field_error": float(field_error),
        "extra_depth_5_5": float(even.depths_mm[0] / even.alone_depths_mm[0] - 1.0),
        "extra_depth_3_7": [float(x) for x in uneven.depths_mm / uneven.alone_depths_mm - 1.0],
        "coupling": float(-k[0, 1] / k[0, 0]),
    }


def _uneven(material) -> list[dict]:
    """1 N beside 10 N, touching, on a 100 × 40 mm face at 2 and 1 mm: the contact set
    of the light sphere shrinks when its neighbour presses (unilateral contact)."""
    print(
        "\n| grid (mm) | 1 N sphere alone: area (mm²) | beside 10 N at the same depth: "
        "force (N), area (mm²) |\n|---|---|---|"
    )
    rows = []
    for h in (2.0, 1.0):
        grid = rectangle_grid(
            material.sample.thickness_mm, 100.0, 40.0, 12, int(100 / h) - 1, int(40 / h) - 1
        )
        planner = MultiFingerPlanner(
            grid, material.theta, _pair(26.0), material.limits.max_depth_mm,
            material.contact_layer_mm,
        )  # fmt: skip
        light = planner.plan([1.0, 0.0]).depths_mm[0]
        heavy = planner.plan([0.0, 10.0]).depths_mm[1]
        alone, beside = planner.state([light, 0.0]), planner.state([light, heavy])
        rows.append(
            {
                "lateral_mm": h,
                "alone_n": float(alone.forces_n[0]),
                "alone_area_mm2": float(alone.contact_areas_mm2[0]),
                "beside_n": float(beside.forces_n[0]),
                "beside_area_mm2": float(beside.contact_areas_mm2[0]),
            }
        )
        r = rows[-1]
        print(
            f"| {h:g} | {r['alone_area_mm2']:.0f} | {r['beside_n']:.3f}, "
            f"{r['beside_area_mm2']:.0f} |",
            flush=True,
        )
    return rows


def _pc(x: float) -> str:
    """A share in per cent, three significant digits."""
    return f"{100 * x:.3g} %"


def _machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}; load average "
        f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f}; {_dt.date.today().isoformat()}"
    )


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--materials", default="nano-foam,silicone-40a", help="comma list")
    ap.add_argument("--no-uneven", action="store_true", help="skip 1 N beside 10 N (~30 s)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON output path")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the interaction table and write the JSON; returns the exit status."""
    args = _parse(argv)
    catalogue = load_catalogue()
    results: dict[str, list[dict]] = {}
    print(
        "| material | spacing (mm) | depth for 5 N alone (mm) | F alone (N) | F jointly (N) "
        "| interaction | contact alone / jointly (mm²) | sum of single fields off by "
        "| extra depth 5/5 N | extra depth 3/7 N | −K12/K11 |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    started = time.perf_counter()
    for name in [m.strip() for m in args.materials.split(",") if m.strip()]:
        m = catalogue.get(name)
        cases = [(rectangle_grid(m.sample.thickness_mm, 160.0, 40.0, 12, 79, 19), s, "")
                 for s in SPACINGS_MM]  # fmt: skip
        cases.append((m.sample.grid(), 26.0, " (40 × 40 face)"))
        results[name] = []
        for grid, spacing, note in cases:
            r = _row(m, grid, spacing)
            r["face"] = note.strip() or "160 × 40 face"
            results[name].append(r)
            e37 = r["extra_depth_3_7"]
            print(
                f"| {name} | {spacing:g}{note} | {r['depth_mm']:.3f} | {r['alone_n']:.3f} | "
                f"{r['jointly_n']:.3f} | {_pc(r['interaction'])} | "
                f"{r['area_alone_mm2']:.0f} / {r['area_jointly_mm2']:.0f} | "
                f"{_pc(r['field_error'])} | {_pc(r['extra_depth_5_5'])} | "
                f"{_pc(e37[0])} / {_pc(e37[1])} | {r['coupling']:.2g} |",
                flush=True,
            )
    if not args.no_uneven:
        results["uneven"] = _uneven(catalogue.get("nano-foam"))
    machine = _machine()
    print(f"\nMachine: {machine}; {time.perf_counter() - started:.0f} s.")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"machine": machine, "results": results}, indent=1))
    print(f"raw numbers: {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
