"""The ``catchctl`` command line: thin typer commands over importable functions.

Every user error is a :class:`catchctl.errors.CatchctlError`; :func:`_run` turns it into
one line on stderr and the error's exit code, so no command shows a traceback for bad
input.
"""

from __future__ import annotations

import os
import sys
from typing import Annotated, Any

import typer

import catchctl
from catchctl.commands.common import user_errors
from catchctl.commands.help import CatchctlGroup, command_kwargs, examples
from catchctl.commands.options import config_command, config_from_cli, flag
from catchctl.core.defaults import DEFAULT_MATERIAL
from catchctl.core.names import BLAS_THREAD_VARIABLES
from catchctl.core.shutdown import skip_final_collection
from catchctl.errors import (
    CatchctlError,
    DeviceError,
)
from catchctl.runtime.config_checks import check_ranges
from catchctl.runtime.devices_config import DevicesCheckConfig
from catchctl.runtime.materials_config import MaterialsConfig
from catchctl.runtime.press_config import PressConfig
from catchctl.runtime.simulate_config import SimulateConfig, check_simulate_config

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


def _materials(values: dict[str, Any], as_json: bool) -> None:
    """List the material library with θ = (ε, a1, a2, λ) and the safe limits."""
    from catchctl.commands.materials_output import echo_materials
    from catchctl.materials import load_catalogue

    cfg = config_from_cli(MaterialsConfig, values)
    echo_materials(load_catalogue(list(cfg.material_files)), as_json)


materials_cmd = app.command(
    "materials", **command_kwargs("catchctl materials", "catchctl materials --json")
)(
    user_errors(
        config_command(
            MaterialsConfig,
            _materials,
            extra=[(flag("as_json", "--json", "Print JSON."), "material_files")],
        )
    )
)


def _simulate(values: dict[str, Any], as_json: bool) -> None:
    """Open-loop ramp-and-hold press on the built-in plant: watch the material relax or creep.

    With --indent-mm the fingertip ramps to the depth and holds it: the force relaxes.
    With --force-n the force ramps and holds: the indentation creeps.
    """
    cfg = config_from_cli(SimulateConfig, values, progress=not as_json)
    check_simulate_config(cfg)  # before the numerics are imported (~0.9 s)
    from catchctl.runtime.simulate import simulate

    result = simulate(**cfg.simulate_kwargs())
    from catchctl.commands.simulate_output import echo_simulation

    echo_simulation(result, cfg.every_s, as_json)


simulate_cmd = app.command(
    "simulate",
    **command_kwargs(
        "catchctl simulate --material foam --indent-mm 2 --duration 5",
        "catchctl simulate --material silicone-40a --force-n 8 --duration 10 --json",
    ),
)(
    user_errors(
        config_command(
            SimulateConfig,
            _simulate,
            extra=[(flag("as_json", "--json", "Print JSON."), "material_files")],
        )
    )
)


_JSON_SUMMARY = flag("as_json", "--json", "Print the summary as JSON.")


def _press(values: dict[str, Any], as_json: bool) -> None:
    """Press with the dual-loop controller; log to MCAP; report FTE and CDE.

    Writes OUT/RUN-ID/ with run.mcap, report.png and summary.json. Ctrl-C, SIGTERM and
    SIGHUP retract, close the log and write the summary (exit 130, 143, 129).
    """
    from catchctl.runtime.press_config import check_press_config

    if values["material"] is None and not as_json:
        from catchctl.commands.press_output import echo_default_material

        echo_default_material(values["device"], DEFAULT_MATERIAL)
    cfg = config_from_cli(PressConfig, values, progress=True, command_line=tuple(sys.argv))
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


press_cmd = app.command(
    "press",
    **command_kwargs(
        "catchctl press --material foam",
        "catchctl press --material foam --calibration results/calibration-nano-foam.toml "
        "--target-force 6 --run-id foam-6n",
    ),
)(user_errors(config_command(PressConfig, _press, extra=[(_JSON_SUMMARY, "material_files")])))


devices_app = typer.Typer(
    help="Check the devices of a station.",
    cls=CatchctlGroup,
    epilog=examples("catchctl devices check --station station.toml"),
    no_args_is_help=True,
)
app.add_typer(devices_app, name="devices")


def _devices_check(values: dict[str, Any]) -> None:
    """Connect, read a few frames, report rates and health; move nothing unless --move."""
    from catchctl.commands.devices_output import health_report_text
    from catchctl.devices.hardware import check_station, require_hardware_sdks
    from catchctl.devices.station_config import load_station_config

    cfg = config_from_cli(DevicesCheckConfig, values)
    check_ranges(cfg)
    config = load_station_config(cfg.station)
    require_hardware_sdks("devices check", config)
    report = check_station(config, cfg.frames, cfg.move)
    typer.echo(health_report_text(report))
    if not report.ok:
        raise typer.Exit(DeviceError.exit_code)


devices_check_cmd = devices_app.command(
    "check",
    **command_kwargs(
        "catchctl devices check --station station.toml",
        "catchctl devices check --station station.toml --frames 120 --move",
    ),
)(user_errors(config_command(DevicesCheckConfig, _devices_check)))


def _register_commands() -> None:
    """Commands that live in :mod:`catchctl.commands` (imported lazily inside each)."""
    from catchctl.commands.analyze import EXAMPLES as ANALYZE
    from catchctl.commands.analyze import analyze_cmd
    from catchctl.commands.batch import EXAMPLES as BATCH
    from catchctl.commands.batch import batch_cmd
    from catchctl.commands.calibrate import EXAMPLES as CALIBRATE
    from catchctl.commands.calibrate import calibrate_cmd
    from catchctl.commands.layout import EXAMPLES as LAYOUT
    from catchctl.commands.layout import layout_cmd
    from catchctl.commands.rig import rig_app

    app.command("calibrate", **command_kwargs(*CALIBRATE))(calibrate_cmd)
    app.command("analyze", **command_kwargs(*ANALYZE))(analyze_cmd)
    app.command("batch", **command_kwargs(*BATCH))(batch_cmd)
    app.command("layout", **command_kwargs(*LAYOUT))(layout_cmd)
    app.add_typer(rig_app, name="rig")


_register_commands()


def main() -> None:
    """Console entry point."""
    # before numpy is imported (nothing is, until a command needs it): the pools are
    # sized when the BLAS library loads; batch workers inherit the setting. catchctl's
    # matrices are a few hundred numbers a side, too small for BLAS to gain from threads,
    # and an idle pool's spinning cost a press ~0.5 s of CPU (docs/benchmarks.md)
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    skip_final_collection()
    try:
        app()
    except CatchctlError as exc:  # errors raised outside a command (e.g. callbacks)
        typer.echo(f"catchctl: error: {exc}", err=True)
        sys.exit(exc.exit_code)


if __name__ == "__main__":  # pragma: no cover
    main()
