"""What ``catchctl materials`` prints: the library as a table or as JSON."""

from __future__ import annotations

import json
from typing import Any

import typer

from catchctl.units import UNITS

__all__ = ["echo_materials", "material_rows"]


def material_rows(catalogue: Any) -> list[dict[str, Any]]:
    """One row per material: θ, the static face stiffness, the safe limits, the sample."""
    return [
        {
            "name": m.name,
            "aliases": list(m.aliases),
            "description": m.description,
            "theta": m.theta.to_dict(),
            "face_stiffness_n_mm3": m.face_stiffness,
            "max_force_n": m.limits.max_force_n,
            "max_depth_mm": m.limits.max_depth_mm,
            "target_force_n": m.limits.target_force_n,
            "sample_mm": [m.sample.width_mm, m.sample.height_mm, m.sample.thickness_mm],
            "source": m.source,
        }
        for m in catalogue.materials.values()
    ]


def echo_materials(catalogue: Any, as_json: bool) -> None:
    """Print the library (``--json``: with the unit system)."""
    rows = material_rows(catalogue)
    if as_json:
        typer.echo(json.dumps({"units": UNITS, "materials": rows}, indent=2))
        return
    typer.echo(
        f"{'material':<15} {'eps mm2/s':>10} {'a1':>10} {'a2':>10} {'lambda 1/s':>10} "
        f"{'K N/mm3':>9} {'Fmax N':>7} {'dmax mm':>8} {'F* N':>5}  aliases"
    )
    for r in rows:
        th = r["theta"]
        typer.echo(
            f"{r['name']:<15} {th['epsilon']:>10.4g} {th['a1']:>10.4g} {th['a2']:>10.4g} "
            f"{th['lambda']:>10.4g} {r['face_stiffness_n_mm3']:>9.4g} {r['max_force_n']:>7.3g} "
            f"{r['max_depth_mm']:>8.3g} {r['target_force_n']:>5.3g}  {', '.join(r['aliases'])}"
        )
    typer.echo("units: mm, N, s (a1 in mm^3/(N s), a2 in mm^3/N, K = static face stiffness)")
