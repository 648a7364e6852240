"""What ``catchctl calibrate`` is asked to do, and the checks of it that need no numerics.

:class:`CalibrateConfig` is the one place a calibrate option is defined: its fields'
:func:`~catchctl.core.options.option` metadata builds the command's typer options
(``catchctl calibrate --help``), the range checks (:func:`check_calibrate_config`) and
a batch protocol's ``[calibrate]`` keys. This module imports nothing heavy, so that
``--help`` and a protocol check stay fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from catchctl.core.defaults import BLOCK_S, CONTROL_DT_S, DEFAULT_MATERIAL, FILTER_RATE_PER_S
from catchctl.core.names import (
    CHANNELS,
    DEFAULT_EXCITATION_SEQUENCE,
    EXCITATION_KINDS,
    FORCE_SOURCES,
)
from catchctl.core.options import Key, option
from catchctl.errors import InputError, OutputError
from catchctl.runtime.checks import SEED_MAX, check_float
from catchctl.runtime.config_checks import check_ranges
from catchctl.runtime.live_options import (
    check_live,
    live_address_option,
    live_allow_remote_option,
    live_option,
)
from catchctl.runtime.outputs import check_output_dir

__all__ = [
    "MAX_RUNS",
    "CalibrateConfig",
    "check_calibrate_config",
    "check_calibrate_outputs",
]

MAX_RUNS = 100
"""Most excitation programs in one calibrate."""
_NOISE_MAX = 10.0
"""Largest simulated noise sd (N or mm): far above any sensor's."""


@dataclass(frozen=True)
class CalibrateConfig:
    """Everything ``calibrate`` needs; the CLI builds one from its options.

    Attributes
    ----------
    material : str
        Material name, alias or TOML file.
    runs : int
        Excitation programs to run now (0: replayed data only).
    replay : tuple of Path
        Recorded runs to stack with the new ones.
    programs : tuple of str
        Kinds to run, in turn (default
        :data:`~catchctl.core.names.DEFAULT_EXCITATION_SEQUENCE`).
    device : str
        ``"sim"`` (the only station that takes force commands).
    out : Path
        Results folder.
    calibration_file : Path or None
        Where to write the calibration (default ``<out>/calibration-<material>.toml``).
    channel : {"auto", "field", "face"}
        Full field, contact face only, or the field when every run has it.
    force_source : {"taxels", "field"}
        Full-field channel: the force from the taxels (what a rig measures) or from the
        field channel's traction (the simulator's ground truth).
    duration_s : float
        Length of each excitation, s.
    frame_rate_hz : float
        Simulator frame rate (60: the fingertip's; faster for an idealised camera).
    noise_n, displacement_noise_mm, quantum_n : float
        Simulated taxel noise (N), displacement noise (mm) and force resolution (N).
    seed : int
        Seed of the simulated noise and of the step programs.
    field_noise_mm : float
        Noise of the simulated full field (a camera/DIC), mm per node and frame.
    fingertip : str or None
        A fingertip preset (name or TOML) for the simulator; None: the idealised sensor
        of ``noise_n``, ``quantum_n`` and ``displacement_noise_mm``.
    rel_tol : float
        Largest 95 % half-width, relative to the value, of a trustworthy estimate.
    force : bool
        Write the calibration file even when the data do not determine θ
        (``trustworthy = false``).
    lateral_spacing_mm, depth_cells : float, int, optional
        Simulator grid (default: the sample's default grid, 2 mm and 12 cells).
    figure : bool
        Draw ``report.png``.
    material_files : tuple of Path
        Extra material files.
    live, live_address, live_allow_remote : bool, str or None, bool
        Publish the runs on a Foxglove WebSocket server (``--live``), where
        (``HOST:PORT``, None: the default; implies live), and whether a non-loopback
        address is allowed (:mod:`catchctl.runtime.live_options`).
    filter_rate : float
        The regressor filter's pole ``L′``, 1/s.
    block_s : float
        Time blocks of the covariance, s.
    progress : bool
        Progress bar on stderr.
    command_line : tuple of str
        The command that asked for it (recorded in the logs).
    """

    material: str = option(
        DEFAULT_MATERIAL,
        help="Material name, alias or TOML file.",
        show_default=DEFAULT_MATERIAL,
        metavar="NAME",
        cli_default=None,
    )
    runs: int = option(
        3,
        help="Excitation programs to run now, 0 to 100 (0: replayed data only).",
        metavar="N",
        lo=0,
        hi=MAX_RUNS,
        protocol=Key("int", lo=1, doc="Excitation runs per material, stacked (historical replay)."),
    )
    replay: tuple[Path, ...] = option(
        (),
        help="A recorded run.mcap to stack with the new runs (repeatable).",
        metavar="FILE",
    )
    programs: tuple[str, ...] = option(
        (),
        cli="--program",
        help="Excitation kind(s), used in turn: constant, step, ramp, multisine, chirp "
        "(repeatable).",
        show_default=", ".join(DEFAULT_EXCITATION_SEQUENCE),
        metavar="KIND",
        choices=EXCITATION_KINDS,
        protocol=Key(
            "strings",
            check=lambda xs: len(xs) > 0,
            doc="Excitation kinds, used in turn; absent: calibrate's default sequence "
            f"({', '.join(DEFAULT_EXCITATION_SEQUENCE)}).",
        ),
    )
    device: str = option("sim", help="Station: sim (the built-in plant).", metavar="DEVICE")
    out: Path = option(Path("results"), help="Results folder.", metavar="DIR")
    calibration_file: Path | None = option(
        None,
        help="Where to write the calibration; a calibration there already is kept beside "
        "it, renamed with its time.",
        show_default="OUT/calibration-MATERIAL.toml",
        metavar="FILE",
    )
    channel: str = option(
        "auto",
        help="field (full field: φ on every node), face (the contact face alone, what a "
        "fingertip gives) or auto (field when every run has it).",
        metavar="CHANNEL",
        choices=CHANNELS,
        protocol=Key(
            "str",
            doc="field: φ on every node (simulator, camera/DIC); face: the contact face "
            "alone (a fingertip); auto: field when every run has it.",
        ),
    )
    force_source: str = option(
        "taxels",
        help="Full field: force from the taxels (as on a rig) or from the field channel "
        "(simulator ground truth).",
        metavar="SOURCE",
        choices=FORCE_SOURCES,
        protocol=Key(
            "str",
            doc="Full field: the force from the taxels (as on a rig) or from the field "
            "channel (the simulator's ground truth).",
        ),
    )
    duration_s: float = option(
        8.0,
        cli="--duration",
        help="Length of each excitation, s (1 to 3600).",
        metavar="S",
        unit="s",
        lo=1.0,
        hi=3600.0,
        protocol=Key("number", doc="Length of each excitation run, s of station time."),
    )
    frame_rate_hz: float = option(
        60.0,
        cli="--frame-rate",
        help="Simulated frame rate, Hz (0 < HZ <= 1000).",
        metavar="HZ",
        unit="Hz",
        lo=0.0,
        lo_open=True,
        hi=1.0 / CONTROL_DT_S,
        why="the plant rate",
    )
    noise_n: float = option(
        0.005,
        help="Simulated taxel force noise sd, N (0 to 10).",
        metavar="N",
        unit="N",
        lo=0.0,
        hi=_NOISE_MAX,
        protocol=Key("number", doc="Simulated taxel force noise sd, N."),
    )
    displacement_noise_mm: float = option(
        0.0,
        cli="--displacement-noise",
        help="Simulated taxel displacement noise sd, mm (0 to 10).",
        metavar="MM",
        unit="mm",
        lo=0.0,
        hi=_NOISE_MAX,
    )
    seed: int = option(
        0,
        help="Seed of the simulated noise and the steps (0 to 4294967295).",
        metavar="N",
        lo=0,
        hi=SEED_MAX,
    )
    field_noise_mm: float = option(
        0.0,
        cli="--field-noise",
        help="Simulated full-field (camera/DIC) noise sd per node and frame, mm (0 to 10).",
        metavar="MM",
        unit="mm",
        lo=0.0,
        hi=_NOISE_MAX,
    )
    fingertip: str | None = option(
        None,
        help="Simulated fingertip: a preset's name or its TOML file (replaces --noise-n "
        "and --displacement-noise; default: that idealised sensor).",
        metavar="PRESET",
    )
    rel_tol: float = option(
        0.1,
        help="Largest relative 95 % half-width of a trusted θ̂ (0 < X <= 10).",
        metavar="X",
        lo=0.0,
        lo_open=True,
        hi=10.0,
        protocol=Key("number", doc="Largest relative 95 % half-width of a trusted θ̂."),
    )
    force: bool = option(
        False,
        help="Write the calibration file even when θ is not determined "
        "(marked trustworthy = false).",
        protocol=Key(
            "bool",
            doc="Write the calibration file even when θ̂ is not trustworthy (marked "
            "trustworthy = false); else such a calibration fails.",
        ),
    )
    lateral_spacing_mm: float | None = option(
        None,
        cli="--sim-spacing",
        help="Simulator grid: lateral spacing, mm (0.5 to 20).",
        show_default="2",
        metavar="MM",
        unit="mm",
        lo=0.5,
        hi=20.0,
    )
    depth_cells: int | None = option(
        None,
        cli="--sim-depth-cells",
        help="Simulator grid: depth cells (2 to 200).",
        show_default="12",
        metavar="N",
        lo=2,
        hi=200,
    )
    figure: bool = option(
        True,
        cli="--no-figure",
        help="Do not draw the PNG.",
        negate=True,
        protocol=Key("bool", doc="Draw each calibration's report.png."),
    )
    material_files: tuple[Path, ...] = option(
        (), cli="--material-file", help="Extra material TOML file(s).", metavar="FILE"
    )
    live: bool = live_option()
    live_address: str | None = live_address_option()
    live_allow_remote: bool = live_allow_remote_option()
    quantum_n: float = 0.01
    filter_rate: float = FILTER_RATE_PER_S
    block_s: float = BLOCK_S
    progress: bool = False
    command_line: tuple[str, ...] = ()


def check_calibrate_config(cfg: CalibrateConfig) -> None:
    """The checks of a calibrate that need no material, no logs and no numerics.

    Raises
    ------
    InputError
        One line naming the option and what is allowed.
    """
    if cfg.device != "sim" and cfg.runs > 0:
        raise InputError(
            f"--device {cfg.device}: calibrate drives force programs, which only the "
            "simulator accepts in this version (use --device sim, or --runs 0 with --replay)"
        )
    check_ranges(cfg)
    check_float("--quantum", cfg.quantum_n, 0.0, _NOISE_MAX, unit="N")
    if cfg.runs == 0 and not cfg.replay:
        raise InputError("nothing to calibrate from: give --runs N >= 1 or --replay RUN.mcap")
    if cfg.channel not in CHANNELS:
        raise InputError(f"--channel must be one of {', '.join(CHANNELS)}, got {cfg.channel!r}")
    if cfg.force_source not in FORCE_SOURCES:
        raise InputError(
            f"--force-source must be {' or '.join(FORCE_SOURCES)}, got {cfg.force_source!r}"
        )
    for k in cfg.programs:
        if k not in EXCITATION_KINDS:
            raise InputError(f"unknown program {k!r}; use one of {', '.join(EXCITATION_KINDS)}")


def check_calibrate_outputs(cfg: CalibrateConfig, cal_path: Path) -> None:
    """Can the results folder and the calibration file be written, and the live server
    listen? Before anything runs."""
    check_output_dir(cfg.out)
    if cal_path.is_dir():
        raise OutputError(f"--calibration-file {cal_path}: is a folder, not a file")
    check_output_dir(cal_path.parent, option="--calibration-file")
    check_live(cfg)
