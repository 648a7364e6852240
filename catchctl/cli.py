"""The ``catchctl`` command line: thin typer commands over importable functions.

Every user error is a :class:`catchctl.errors.CatchctlError`; :func:`_run` turns it into
one line on stderr and the error's exit code, so no command shows a traceback for bad
input.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

import catchctl
from catchctl.commands.common import user_errors
from catchctl.commands.help import CatchctlGroup, command_kwargs, examples
from catchctl.errors import (
    CatchctlError,
    DeviceError,
)

__all__ = ["app", "main", "user_errors"]

app = typer.Typer(
    name="catchctl",
    cls=CatchctlGroup,
    help="Experiment runner for compliant robotic pressing of viscoelastic objects "
    "(CATCH-FORM-3D). Units: mm, N, s.",
    epilog=examples(
        "catchctl calibrate",
        "catchctl press --material foam",
        "catchctl analyze results/",
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

MaterialFiles = Annotated[
    list[Path] | None,
    typer.Option(
        "--material-file",
        help="Extra material TOML file(s); their materials join the library.",
        metavar="FILE",
    ),
]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"catchctl {catchctl.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show version.")
    ] = False,
) -> None:
    """Experiment runner for compliant robotic pressing of viscoelastic objects."""


@app.command("materials", **command_kwargs("catchctl materials", "catchctl materials --json"))
@user_errors
def materials_cmd(
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    material_file: MaterialFiles = None,
) -> None:
    """List the material library with θ = (ε, a1, a2, λ) and the safe limits."""
    from catchctl.materials import load_catalogue

    cat = load_catalogue(material_file or [])
    rows = []
    for m in cat.materials.values():
        rows.append(
            {
                "name": m.name,
                "aliases": list(m.aliases),
                "description": m.description,
                "theta": m.theta.as_dict(),
                "face_stiffness_n_mm3": m.face_stiffness,
                "max_force_n": m.limits.max_force_n,
                "max_depth_mm": m.limits.max_depth_mm,
                "target_force_n": m.limits.target_force_n,
                "sample_mm": [m.sample.width_mm, m.sample.height_mm, m.sample.thickness_mm],
                "source": m.source,
            }
        )
    if as_json:
        typer.echo(json.dumps({"units": _units(), "materials": rows}, indent=2))
        return
    head = (
        f"{'material':<15} {'eps mm2/s':>10} {'a1':>10} {'a2':>10} {'lambda 1/s':>10} "
        f"{'K N/mm3':>9} {'Fmax N':>7} {'dmax mm':>8} {'F* N':>5}  aliases"
    )
    typer.echo(head)
    for r in rows:
        th = r["theta"]
        typer.echo(
            f"{r['name']:<15} {th['epsilon']:>10.4g} {th['a1']:>10.4g} {th['a2']:>10.4g} "
            f"{th['lambda']:>10.4g} {r['face_stiffness_n_mm3']:>9.4g} {r['max_force_n']:>7.3g} "
            f"{r['max_depth_mm']:>8.3g} {r['target_force_n']:>5.3g}  {', '.join(r['aliases'])}"
        )
    typer.echo("units: mm, N, s (a1 in mm^3/(N s), a2 in mm^3/N, K = static face stiffness)")


def _units() -> dict[str, str]:
    from catchctl.units import UNITS

    return UNITS


@app.command(
    "simulate",
    **command_kwargs(
        "catchctl simulate --material foam --indent-mm 2 --duration 5",
        "catchctl simulate --material silicone-40a --force-n 8 --duration 10 --json",
    ),
)
@user_errors
def simulate_cmd(
    material: Annotated[str, typer.Option(help="Material name, alias or TOML file.")],
    duration: Annotated[float, typer.Option(help="Duration, s.")] = 10.0,
    indent_mm: Annotated[
        float | None, typer.Option("--indent-mm", help="Ramp-and-hold indentation depth, mm.")
    ] = None,
    force_n: Annotated[
        float | None,
        typer.Option("--force-n", help="Ramp-and-hold force instead of a depth (creep), N."),
    ] = None,
    ramp_s: Annotated[float, typer.Option("--ramp-s", help="Ramp time, s.")] = 1.0,
    template: Annotated[
        str, typer.Option(help="Fingertip: sphere:R, flat[:R] or cylinder:R (mm).")
    ] = "sphere:13",
    every: Annotated[float, typer.Option(help="Print a row every this many s.")] = 0.5,
    seed: Annotated[int, typer.Option(help="Seed of the sensor noise.")] = 0,
    noise_n: Annotated[
        float | None,
        typer.Option("--noise-n", help="Taxel force noise sd, N.", show_default="0"),
    ] = None,
    fingertip: Annotated[
        str | None,
        typer.Option(help="Fingertip preset (ideal, white-noise, px6ax-realistic, …) or file."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    material_file: MaterialFiles = None,
    reading: Annotated[
        str,
        typer.Option(
            help="How the contact force enters the PDE: contact-layer (docs/model.md §1) or "
            "traction (the superseded face-traction reading)."
        ),
        # a literal, not model.material.DEFAULT_READING: help must not import the numerics
        # (tests/test_cli_startup.py); test_cli_help checks the two agree
    ] = "contact-layer",
) -> None:
    """Open-loop ramp-and-hold press on the built-in plant: watch the material relax or creep.

    With --indent-mm the fingertip ramps to the depth and holds it: the force relaxes.
    With --force-n the force ramps and holds: the indentation creeps.
    """
    from catchctl.runtime.checks import SEED_MAX, check_float, check_int
    from catchctl.runtime.simulate import simulate

    check_float("--every", every, 0.0, 3600.0, lo_open=True, unit="s")
    check_int("--seed", seed, 0, SEED_MAX)
    result = simulate(
        material=material,
        duration_s=duration,
        indent_mm=indent_mm,
        force_n=force_n,
        ramp_s=ramp_s,
        template=template,
        seed=seed,
        noise_n=noise_n,
        material_files=material_file or [],
        progress=not as_json,
        reading=reading,
        fingertip=fingertip,
    )
    from catchctl.commands.simulate_output import echo_simulation

    echo_simulation(result, every, as_json)


@app.command(
    "press",
    **command_kwargs(
        "catchctl press --material foam",
        "catchctl press --material foam --calibration results/calibration-nano-foam.toml "
        "--target-force 6 --run-id foam-6n",
    ),
)
@user_errors
def press_cmd(
    material: Annotated[
        str | None,
        typer.Option(
            help="Material name, alias (foam = nano-foam) or TOML file; a replay's own "
            "material with --device replay.",
            show_default="nano-foam",
            metavar="NAME",
        ),
    ] = None,
    target_force: Annotated[
        float | None,
        typer.Option(
            "--target-force",
            help="Target resultant force, N; at most the material's maximum force.",
            show_default="the material's target force",
            metavar="N",
        ),
    ] = None,
    profile: Annotated[
        str, typer.Option(help="Target force profile: step, ramp or sine.", metavar="KIND")
    ] = "step",
    duration: Annotated[
        float, typer.Option(help="Duration, s (0 < S <= 3600).", metavar="S")
    ] = 17.0,
    template: Annotated[
        str,
        typer.Option(help="Fingertip: sphere:R, flat[:R] or cylinder:R (mm).", metavar="SHAPE"),
    ] = "sphere:13",
    gains: Annotated[
        str, typer.Option(help="Admittance gains λ1,λ2 (λ1 > 0, 0 < λ2 < 1).", metavar="L1,L2")
    ] = "0.2,0.5",
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="Calibration file from catchctl calibrate (θ̂).",
            show_default="θ from the material library",
            metavar="FILE",
        ),
    ] = None,
    seed: Annotated[
        int, typer.Option(help="Seed of the simulated sensor noise (0 to 4294967295).", metavar="N")
    ] = 0,
    device: Annotated[
        str, typer.Option(help="sim (built-in plant), hardware or replay.", metavar="DEVICE")
    ] = "sim",
    station: Annotated[
        Path | None,
        typer.Option(help="Station file, needed by --device hardware.", metavar="FILE"),
    ] = None,
    replay: Annotated[
        Path | None, typer.Option(help="run.mcap, needed by --device replay.", metavar="FILE")
    ] = None,
    out: Annotated[Path, typer.Option(help="Results folder.", metavar="DIR")] = Path("results"),
    run_id: Annotated[
        str | None,
        typer.Option(
            "--run-id",
            help="Name of the run folder inside --out (one folder name, no path).",
            show_default="press-MATERIAL-UTC-TIME-sSEED",
            metavar="NAME",
        ),
    ] = None,
    noise_n: Annotated[
        float | None,
        typer.Option(
            "--noise-n",
            help="Simulated taxel force noise sd, N (0 to 10).",
            # a "[default: ...]" written into the help is eaten as rich markup
            show_default="the preset's",
            metavar="N",
        ),
    ] = None,
    fingertip: Annotated[
        str, typer.Option(help="Simulated fingertip: a preset's name or its TOML file.")
    ] = "white-noise",
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    material_file: MaterialFiles = None,
) -> None:
    """Press with the dual-loop controller; log to MCAP; report FTE and CDE.

    Writes OUT/RUN-ID/ with run.mcap, report.png and summary.json. Ctrl-C, SIGTERM and
    SIGHUP retract, close the log and write the summary (exit 130, 143, 129).
    """
    from catchctl.runtime.press_config import DEFAULT_MATERIAL, PressConfig, check_press_config

    if material is None and not as_json:
        from catchctl.commands.press_output import echo_default_material

        echo_default_material(device, DEFAULT_MATERIAL)
    cfg = PressConfig(
        material=material,
        target_force_n=target_force,
        profile=profile,
        duration_s=duration,
        template=template,
        gains=gains,
        calibration=calibration,
        seed=seed,
        device=device,
        out=out,
        run_id=run_id,
        noise_n=noise_n,
        fingertip=fingertip,
        material_files=tuple(material_file or ()),
        station_file=station,
        replay=replay,
        progress=True,
        command_line=tuple(sys.argv),
    )
    # the checks that need no numerics come before the numerics are imported (~0.5 s),
    # so that bad options are answered at once; run_press repeats them (it is also
    # called from Python), which costs microseconds
    check_press_config(cfg)
    from catchctl.runtime.press import run_press
    from catchctl.runtime.signals import terminate_like_interrupt

    with terminate_like_interrupt():
        result = run_press(cfg)
    from catchctl.commands.press_output import echo_press

    code = echo_press(result, as_json)
    if code:
        raise typer.Exit(code)


devices_app = typer.Typer(
    help="Check the devices of a station.",
    cls=CatchctlGroup,
    epilog=examples("catchctl devices check --station station.toml"),
    no_args_is_help=True,
)
app.add_typer(devices_app, name="devices")


@devices_app.command(
    "check",
    **command_kwargs(
        "catchctl devices check --station station.toml",
        "catchctl devices check --station station.toml --frames 120 --move",
    ),
)
@user_errors
def devices_check_cmd(
    station: Annotated[
        Path,
        typer.Option(
            help="Station file (ports, arm address, limits); see docs/station.example.toml.",
            metavar="FILE",
            show_default=False,
        ),
    ],
    frames: Annotated[
        int, typer.Option(help="Tactile frames to read (1 to 100000).", metavar="N")
    ] = 60,
    move: Annotated[
        bool, typer.Option("--move", help="Also move the arm (a short approach and retract).")
    ] = False,
) -> None:
    """Connect, read a few frames, report rates and health; move nothing unless --move."""
    from catchctl.devices.hardware import check_station, require_hardware_sdks
    from catchctl.devices.station_config import load_station_config
    from catchctl.runtime.checks import check_int

    check_int("--frames", frames, 1, 100_000)
    config = load_station_config(station)
    require_hardware_sdks("devices check")
    report = check_station(config, frames, move)
    typer.echo(report.render())
    if not report.ok:
        raise typer.Exit(DeviceError.exit_code)


def _register_commands() -> None:
    """Commands that live in :mod:`catchctl.commands` (imported lazily inside each)."""
    from catchctl.commands.analyze import EXAMPLES as ANALYZE
    from catchctl.commands.analyze import analyze_cmd
    from catchctl.commands.batch import EXAMPLES as BATCH
    from catchctl.commands.batch import batch_cmd
    from catchctl.commands.calibrate import EXAMPLES as CALIBRATE
    from catchctl.commands.calibrate import calibrate_cmd

    app.command("calibrate", **command_kwargs(*CALIBRATE))(calibrate_cmd)
    app.command("analyze", **command_kwargs(*ANALYZE))(analyze_cmd)
    app.command("batch", **command_kwargs(*BATCH))(batch_cmd)


_register_commands()


def main() -> None:
    """Console entry point."""
    try:
        app()
    except CatchctlError as exc:  # errors raised outside a command (e.g. callbacks)
        typer.echo(f"catchctl: error: {exc}", err=True)
        sys.exit(exc.exit_code)


if __name__ == "__main__":  # pragma: no cover
    main()
