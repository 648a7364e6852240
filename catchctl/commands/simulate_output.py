"""What ``catchctl simulate`` prints: the header, the decimated table and the fit.

The simulation (catchctl/runtime/simulate.py) prints nothing; the command hands its
result here. With ``--json`` the same content is one JSON document
(:meth:`~catchctl.runtime.simulate.SimulationResult.to_json`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import typer

__all__ = ["echo_simulation", "fit_line", "header_line"]


def header_line(result: Any) -> str:
    """One line saying what ran."""
    unit = "mm" if result.mode == "indent" else "N"
    return (
        f"# {result.material.name}: open-loop ramp-and-hold, {result.mode} {result.level:g} "
        f"{unit}, template {result.template}, fingertip {result.fingertip}; force_n from the "
        "taxels, hull_area_mm2 = convex hull of the activated taxels, subtaxel_area_mm2 = "
        "sub-taxel estimate, true_* = the plant's truth (mm, N, s)"
    )


def fit_line(result: Any) -> str:
    """Peak, relaxed value and the fitted SLS beside the material's stated values."""
    fit = result.fit()
    if fit is None:
        return "# the hold is too short to fit a relaxation"
    mech = result.material.mechanics
    reading = result.material.reading
    if result.mode == "indent":
        stated = (
            f" (stated: τ = {mech.relaxation_time_s:.3g} s, E∞/E0 = {mech.relaxed_ratio:.3g})"
            if mech is not None
            else ""
        )
        return (
            f"# held depth: peak {fit.peak:.4g} N, end {fit.end:.4g} N; SLS fit: relaxation "
            f"time {fit.tau_s:.3g} s, E∞/E0 {fit.ratio:.3g}{stated}; reading {reading}"
        )
    stated = (
        f" (stated: {mech.relaxation_time_s / mech.relaxed_ratio:.3g} s, {mech.relaxed_ratio:.3g})"
        if mech is not None
        else ""
    )
    return (
        f"# held force: depth {fit.peak:.4g} mm after the ramp, {fit.end:.4g} mm at the end; "
        f"SLS fit: retardation time {fit.tau_s:.3g} s, instantaneous/final compliance "
        f"{1 / fit.ratio:.3g}{stated}; reading {reading}"
    )


def echo_simulation(
    result: Any, every_s: float, as_json: bool, echo: Callable[[str], None] = typer.echo
) -> None:
    """Print a simulation: a row every ``every_s`` seconds, or the JSON document."""
    if as_json:
        echo(json.dumps(result.to_json(every_s), indent=2))
        return
    table = result.table(every_s)
    echo(header_line(result))
    echo(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    echo(fit_line(result))
