"""What ``catchctl calibrate`` prints: the report (or the JSON summary) and its warning.

The calibration itself (catchctl/runtime/calibrate.py) prints nothing; the command hands
its :class:`~catchctl.runtime.calibrate_result.CalibrationResult` here. The report goes
to stdout, the ``--force`` warning to stderr.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import typer

from catchctl.core.names import PARAM_NAMES

if TYPE_CHECKING:  # the numerics are imported only when a calibration has run
    from catchctl.identification.result import Identification
    from catchctl.runtime.calibrate_result import CalibrationResult

__all__ = ["echo_calibrate", "echo_default_material", "report_lines"]


def echo_default_material(default: str, echo: Callable[..., None] = typer.echo) -> None:
    """Say which material a calibrate without ``--material`` calibrates."""
    echo(f"material: {default} (default; choose with --material)")


def echo_calibrate(
    result: CalibrationResult,
    as_json: bool,
    forced: bool,
    echo: Callable[..., None] = typer.echo,
) -> None:
    """Print the report (or ``--json`` summary), and the warning of a forced write.

    Parameters
    ----------
    result : CalibrationResult
    as_json : bool
        The summary as JSON instead of the report.
    forced : bool
        ``--force``: an untrustworthy estimate was written (and is warned of).
    echo : callable
        ``echo(text, err=False)``.
    """
    if as_json:
        echo(json.dumps(result.to_dict(), indent=2, default=float))
    else:
        for line in report_lines(result):
            echo(line)
    if not result.trustworthy and forced:
        echo("catchctl: warning: calibration written with trustworthy = false (--force)", err=True)


def report_lines(result: CalibrationResult) -> list[str]:
    """The printed report of a :class:`~catchctl.runtime.calibrate_result.CalibrationResult`."""
    ident = result.ident
    out = [
        f"calibrate {result.material.name}: {len(result.runs)} run(s) stacked "
        f"({sum(r.replayed for r in result.runs)} replayed)"
    ]
    for r in result.runs:
        tag = "replayed" if r.replayed else "recorded"
        out.append(f"  {tag}: {r.program.get('kind', '?'):<9} {r.path}")
    out.append(f"channel: {channel_text(ident)}")
    out.append(f"identifiability: {ident.identifiability}")
    out.extend(_excitation_lines(ident))
    out.extend(_theta_table(result))
    out.append("units: ε mm²/s, a1 mm³/(N·s), a2 mm³/N, λ 1/s")
    out.extend(ident.notes)
    out.extend(result.verdict)
    out.extend(_file_lines(result))
    return out


def channel_text(ident: Identification) -> str:
    """What the channel and the force source are, in words."""
    if ident.channel == "field":
        src = (
            "taxel forces (the fingertip)"
            if ident.force_source == "taxels"
            else "the field channel's face traction (simulator ground truth)"
        )
        return f"full field (φ on every grid node, a camera/DIC or the simulator), force from {src}"
    return "contact face only (taxel forces and compressions, what a real fingertip gives)"


def _excitation_lines(ident: Identification) -> list[str]:
    """Persistent excitation (full field) or local identifiability (contact face)."""
    out = []
    if ident.pe is not None:
        pe = ident.pe
        out.append(
            f"persistent excitation (normalised ∫ψψᵀ, columns scaled to unit RMS, "
            f"{pe.duration_s:.3g} s): λ_min = {pe.min_eig:.3g}, "
            f"condition = {pe.condition:.3g} → "
            + ("PE" if pe.persistent else "NOT persistently exciting")
        )
    if ident.face is not None:
        f = ident.face
        out.append(
            "local identifiability (output-error Jacobian in log θ): singular values "
            + ", ".join(f"{s:.3g}" for s in f.singular_values)
            + f"; condition {f.condition:.3g}"
        )
    return out


def _theta_table(result: CalibrationResult) -> list[str]:
    """θ̂ with its 95 % intervals (and online, true, error columns when there are any)."""
    ident, true = result.ident, result.true_theta
    label = (
        "θ̂ (face fit)"
        if ident.channel == "face"
        else "θ̂ (GN fit)"
        if ident.layer is not None
        else "θ̂ (batch LS)"
    )
    head = f"{'':<8}{label:>14} {'± 95 %':>11} {'rel':>7}"
    if ident.theta_online is not None:
        head += f" {'θ̂ online':>12}"
    if true is not None:
        head += f" {'true (sim)':>12} {'error':>8}"
    out = [head if result.trustworthy else head + "   [NOT TRUSTWORTHY]"]
    for i, name in enumerate(PARAM_NAMES):
        th, hw = ident.theta[i], ident.halfwidth[i]
        rel = hw / abs(th) if th != 0 else math.inf
        mark = "" if ident.identified[i] else "  (not identified)"
        if ident.identified[i]:
            line = f"{name:<8}{th:>14.5g} {hw:>11.3g} {rel:>7.1%}"
        else:
            line = f"{name:<8}{'—':>14} {'—':>11} {'—':>7}"
        if ident.theta_online is not None:
            line += f" {ident.theta_online[i]:>12.5g}"
        if true is not None:
            tt = true[i]
            err = f"{(th - tt) / abs(tt):>+8.2%}" if ident.identified[i] else f"{'—':>8}"
            line += f" {tt:>12.5g} {err}"
        out.append(line + mark)
    if ident.layer_mm is not None:
        out.append(_layer_line(result))
    return out


def _layer_line(result: CalibrationResult) -> str:
    """The contact layer's row of the table."""
    ident = result.ident
    line = (
        f"{'h':<8}{ident.layer_mm:>14.5g} {ident.layer_halfwidth:>11.3g} "
        f"{ident.layer_halfwidth / abs(ident.layer_mm):>7.1%}"
    )
    true_h = result.true_layer_mm
    if result.true_theta is not None and true_h is not None:
        line += " " * (13 if ident.theta_online is not None else 0)
        line += f" {true_h:>12.5g} {(ident.layer_mm - true_h) / true_h:>+8.2%}"
    return line + "  (contact layer, mm)"


def _file_lines(result: CalibrationResult) -> list[str]:
    """Where the calibration file, the θ̂ log and the figure are (or that none was written)."""
    out = []
    if result.calibration_written:
        out.append(f"calibration file: {result.calibration_path}")
        if result.previous_calibration is not None:
            out.append(f"previous calibration kept as {result.previous_calibration}")
    elif result.calibration_path is not None:
        out.append(
            f"no calibration file written (the existing one, if any, is unchanged): "
            f"{result.calibration_path}"
        )
    if result.log_path is not None:
        out.append(f"θ̂(t) log: {result.log_path}")
    if result.figure_path is not None:
        out.append(f"figure: {result.figure_path}")
    return out
