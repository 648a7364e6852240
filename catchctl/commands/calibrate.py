"""``catchctl calibrate``: estimate θ = (ε, a1, a2, λ) with the paper's adaptive observer.

Registered in :mod:`catchctl.cli` as ``app.command("calibrate")(calibrate_cmd)``. The work
is :func:`catchctl.runtime.calibrate.calibrate`; this module only parses options and
prints. User documentation: ``docs/calibration.md``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from catchctl.commands.common import user_errors
from catchctl.errors import CalibrationError

__all__ = ["EXAMPLES", "calibrate_cmd"]

DEFAULT_MATERIAL = "nano-foam"
EXAMPLES = (
    "catchctl calibrate",
    "catchctl calibrate --material foam --runs 2 --duration 6 --out results/",
)


@user_errors
def calibrate_cmd(
    material: Annotated[
        str | None,
        typer.Option(
            help="Material name, alias or TOML file.",
            show_default=DEFAULT_MATERIAL,
            metavar="NAME",
        ),
    ] = None,
    runs: Annotated[
        int,
        typer.Option(
            help="Excitation programs to run now, 0 to 100 (0: replayed data only).",
            metavar="N",
        ),
    ] = 3,
    replay: Annotated[
        list[Path] | None,
        typer.Option(
            help="A recorded run.mcap to stack with the new runs (repeatable).", metavar="FILE"
        ),
    ] = None,
    program: Annotated[
        list[str] | None,
        typer.Option(
            help="Excitation kind(s), used in turn: constant, step, ramp, multisine, chirp "
            "(repeatable).",
            show_default="multisine, chirp, step, ramp",
            metavar="KIND",
        ),
    ] = None,
    device: Annotated[
        str, typer.Option(help="Station: sim (the built-in plant).", metavar="DEVICE")
    ] = "sim",
    out: Annotated[Path, typer.Option(help="Results folder.", metavar="DIR")] = Path("results"),
    calibration_file: Annotated[
        Path | None,
        typer.Option(
            "--calibration-file",
            help="Where to write the calibration; a calibration there already is kept "
            "beside it, renamed with its time.",
            show_default="OUT/calibration-MATERIAL.toml",
            metavar="FILE",
        ),
    ] = None,
    channel: Annotated[
        str,
        typer.Option(
            help="field (full field: φ on every node), face (the contact face alone, what a "
            "fingertip gives) or auto (field when every run has it).",
            metavar="CHANNEL",
        ),
    ] = "auto",
    force_source: Annotated[
        str,
        typer.Option(
            "--force-source",
            help="Full field: force from the taxels (as on a rig) or from the field channel "
            "(simulator ground truth).",
            metavar="SOURCE",
        ),
    ] = "taxels",
    duration: Annotated[
        float, typer.Option(help="Length of each excitation, s (1 to 3600).", metavar="S")
    ] = 8.0,
    frame_rate: Annotated[
        float,
        typer.Option(
            "--frame-rate", help="Simulated frame rate, Hz (0 < HZ <= 1000).", metavar="HZ"
        ),
    ] = 60.0,
    noise_n: Annotated[
        float,
        typer.Option("--noise-n", help="Simulated taxel force noise sd, N (0 to 10).", metavar="N"),
    ] = 0.005,
    displacement_noise: Annotated[
        float,
        typer.Option(
            "--displacement-noise",
            help="Simulated taxel displacement noise sd, mm (0 to 10).",
            metavar="MM",
        ),
    ] = 0.0,
    seed: Annotated[
        int,
        typer.Option(
            help="Seed of the simulated noise and the steps (0 to 4294967295).", metavar="N"
        ),
    ] = 0,
    field_noise: Annotated[
        float,
        typer.Option(
            "--field-noise",
            help="Simulated full-field (camera/DIC) noise sd per node and frame, mm (0 to 10).",
            metavar="MM",
        ),
    ] = 0.0,
    fingertip: Annotated[
        str | None,
        typer.Option(
            "--fingertip",
            help="Simulated fingertip: a preset's name or its TOML file (replaces --noise-n "
            "and --displacement-noise; default: that idealised sensor).",
            metavar="PRESET",
        ),
    ] = None,
    rel_tol: Annotated[
        float,
        typer.Option(
            "--rel-tol",
            help="Largest relative 95 % half-width of a trusted θ̂ (0 < X <= 10).",
            metavar="X",
        ),
    ] = 0.1,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Write the calibration file even when θ is not determined "
            "(marked trustworthy = false).",
        ),
    ] = False,
    sim_spacing: Annotated[
        float | None,
        typer.Option(
            "--sim-spacing",
            help="Simulator grid: lateral spacing, mm (0.5 to 20).",
            show_default="2",
            metavar="MM",
        ),
    ] = None,
    sim_depth_cells: Annotated[
        int | None,
        typer.Option(
            "--sim-depth-cells",
            help="Simulator grid: depth cells (2 to 200).",
            show_default="12",
            metavar="N",
        ),
    ] = None,
    no_figure: Annotated[bool, typer.Option("--no-figure", help="Do not draw the PNG.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    material_file: Annotated[
        list[Path] | None,
        typer.Option("--material-file", help="Extra material TOML file(s).", metavar="FILE"),
    ] = None,
) -> None:
    """Run excitations, replay recorded runs, estimate θ online and by batch least squares.

    Prints θ̂ with 95 % intervals and the persistent-excitation figures, says which
    channel was used and what it identifies, draws OUT/CAL-ID/report.png, logs θ̂(t) to
    OUT/CAL-ID/calibration.mcap and writes the calibration file that press --calibration
    reads. When the data do not determine θ it says which direction is unexcited and
    which excitation would fix it, writes no calibration file (unless --force) and exits
    with code 4. Ctrl-C, SIGTERM and SIGHUP retract and close the log of the run in
    progress and write no calibration file (exit 130, 143, 129).
    """
    from catchctl.runtime.calibrate import CalibrateConfig, calibrate
    from catchctl.runtime.signals import terminate_like_interrupt

    name = material or DEFAULT_MATERIAL
    if material is None and not as_json:
        typer.echo(f"material: {DEFAULT_MATERIAL} (default; choose with --material)")
    cfg = CalibrateConfig(
        material=name,
        runs=runs,
        programs=tuple(program or ()),
        replay=tuple(replay or ()),
        device=device,
        out=out,
        calibration_file=calibration_file,
        channel=channel,
        force_source=force_source,
        duration_s=duration,
        frame_rate_hz=frame_rate,
        noise_n=noise_n,
        displacement_noise_mm=displacement_noise,
        seed=seed,
        force=force,
        rel_tol=rel_tol,
        figure=not no_figure,
        lateral_spacing_mm=sim_spacing,
        depth_cells=sim_depth_cells,
        progress=True,
        material_files=tuple(material_file or ()),
        command_line=tuple(sys.argv),
        fingertip=fingertip,
        field_noise_mm=field_noise,
    )
    with terminate_like_interrupt():
        result = calibrate(cfg)
    if as_json:
        typer.echo(json.dumps(result.summary(), indent=2, default=float))
    else:
        for line in result.report_lines():
            typer.echo(line)
    if not result.trustworthy:
        if force:
            typer.echo(
                "catchctl: warning: calibration written with trustworthy = false (--force)",
                err=True,
            )
            return
        raise CalibrationError(result.failure)
