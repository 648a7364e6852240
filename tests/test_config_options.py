"""Configs define the CLI and the protocol (issue 12): one field, one option, one key.

Each command's config dataclass is the one place an option lives; these tests check the
properties that make that true: a field added to :class:`PressConfig` is a command-line
option, a range check and a protocol key with no other edit; a config survives the trip
to a batch worker as data; every default shown is the config's and within its range;
the name lists and defaults have one definition.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from catchctl.batch import schema, tasks
from catchctl.batch.config import BatchConfig
from catchctl.batch.schema import Checker, ProtocolError, protocol_fields
from catchctl.commands.options import cli_parameters, config_command, config_from_cli, flag
from catchctl.core import defaults, names
from catchctl.core.options import Key, from_data, option, options, protocol_keys, to_data
from catchctl.errors import InputError
from catchctl.runtime.analyze_config import AnalyzeConfig
from catchctl.runtime.calibrate_config import CalibrateConfig, check_calibrate_config
from catchctl.runtime.config_checks import check_ranges
from catchctl.runtime.devices_config import DevicesCheckConfig
from catchctl.runtime.materials_config import MaterialsConfig
from catchctl.runtime.press_config import PressConfig
from catchctl.runtime.simulate_config import SimulateConfig

CONFIGS = (PressConfig, CalibrateConfig)
"""The configs a batch worker receives."""
COMMANDS = (
    *CONFIGS,
    SimulateConfig,
    AnalyzeConfig,
    BatchConfig,
    DevicesCheckConfig,
    MaterialsConfig,
)
"""The configs that define a command's options."""


@dataclass(frozen=True)
class DwellPressConfig(PressConfig):
    """PressConfig with one option more: what adding a press option is."""

    dwell_s: float = option(
        0.0,
        help="Dwell at the surface before the press, s (0 to 60).",
        metavar="S",
        unit="s",
        lo=0.0,
        hi=60.0,
        protocol=Key("number", doc="Dwell before each press, s."),
    )


def _app(cls: type, seen: list) -> typer.Typer:
    def body(values: dict, as_json: bool) -> None:
        seen.append(config_from_cli(cls, values))

    app = typer.Typer()
    app.command()(config_command(cls, body, extra=[(flag("as_json", "--json", "JSON."), None)]))
    return app


def test_a_new_press_field_is_an_option_a_range_check_and_a_protocol_key() -> None:
    seen: list = []
    app = _app(DwellPressConfig, seen)
    runner = CliRunner()
    assert "--dwell-s" in runner.invoke(app, ["--help"], env={"COLUMNS": "200"}).output
    result = runner.invoke(app, ["--dwell-s", "2.5", "--target-force", "4"])
    assert result.exit_code == 0, result.output
    cfg = seen[-1]
    assert (cfg.dwell_s, cfg.target_force_n) == (2.5, 4.0)
    with pytest.raises(InputError, match=r"--dwell-s must be a finite number in \[0, 60\] s"):
        check_ranges(dataclasses.replace(cfg, dwell_s=61.0))

    fields = protocol_fields(DwellPressConfig)
    assert list(fields)[: len(schema.PRESS_FIELDS)] == list(schema.PRESS_FIELDS)
    key = fields["dwell_s"]
    assert (key.kind, key.default, key.allowed) == ("number", 0.0, "a number >= 0 and <= 60 (s)")
    check = Checker("p.toml")
    assert check.table("press", {"dwell_s": 3}, fields)["dwell_s"] == 3.0
    with pytest.raises(ProtocolError, match=r"\[press\] dwell_s = 90 is not allowed"):
        check.table("press", {"dwell_s": 90}, fields)


def test_a_new_press_field_reaches_the_batch_worker(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(tasks, "PressConfig", DwellPressConfig)
    params = {k: f.default for k, f in protocol_fields(DwellPressConfig).items()}
    params.update(device="sim", calibration="library", dwell_s=1.5, sample_times_s=[1.0, 2.0])
    spec = {
        "kind": "press",
        "run_id": "press-nano-foam-base-t1",
        "material": "nano-foam",
        "condition": "base",
        "trial": 1,
        "seed": 7,
        "params": params,
        "files": {"material_files": [], "station": None, "replay_from": None},
        "out": str(tmp_path),
    }
    data = json.loads(json.dumps(tasks.with_config(spec)["config"]))
    cfg = from_data(DwellPressConfig, data)
    assert cfg == tasks.press_config(spec)
    assert (cfg.dwell_s, cfg.sample_times_s, cfg.out) == (1.5, (1.0, 2.0), tmp_path)


@pytest.mark.parametrize("cls", CONFIGS)
def test_a_config_survives_the_trip_to_a_worker_as_data(cls: type) -> None:
    cfg = cls(
        out=Path("somewhere/else"),
        material_files=(Path("a.toml"), Path("b.toml")),
        command_line=("catchctl", "x"),
        seed=3,
    )
    data = to_data(cfg)
    assert data == json.loads(json.dumps(data))
    assert from_data(cls, data) == cfg
    assert set(data) == {f.name for f in dataclasses.fields(cls)}


@pytest.mark.parametrize("cls", COMMANDS)
def test_every_option_has_help_and_its_default_is_the_config_default(cls: type) -> None:
    params = {p.name: p for p in cli_parameters(cls)}
    for f, opt in options(cls):
        assert opt.help.strip(), f.name
        if opt.cli is None:
            assert f.name not in params
            continue
        shown = params[f.name].default
        if f.default is dataclasses.MISSING:
            assert shown is params[f.name].empty, f.name  # required
        elif opt.negate:
            assert shown is False and f.default is True, f.name
        elif shown is not None:
            assert shown == f.default, f.name


@pytest.mark.parametrize("cls", COMMANDS)
def test_defaults_are_within_their_ranges_and_names(cls: type) -> None:
    required = {f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING}
    check_ranges(cls(**dict.fromkeys(required, "nano-foam")))  # any text will do
    for f, opt in options(cls):
        if opt.choices and isinstance(f.default, str):
            assert f.default in opt.choices, f.name
    for key, fld in protocol_fields(cls).items():
        # an empty default means "absent" (calibrate's own sequence), not a given value
        if fld.check is not None and fld.default not in (None, ()):
            assert fld.check(fld.default), key


def test_calibrate_refuses_out_of_range_options_in_one_line() -> None:
    with pytest.raises(InputError, match=r"^--frame-rate must be .*\(the plant rate\)"):
        check_calibrate_config(CalibrateConfig(frame_rate_hz=5000.0))
    with pytest.raises(InputError, match=r"^--channel must be one of auto, field, face"):
        check_calibrate_config(CalibrateConfig(channel="both"))


def test_the_protocol_keys_are_the_configs_fields() -> None:
    assert set(schema.PRESS_FIELDS) == set(protocol_keys(PressConfig))
    assert set(schema.SCHEMA["calibrate"]) - {"enabled"} == set(protocol_keys(CalibrateConfig))
    assert set(schema.SCHEMA["analyze"]) - {"enabled"} == set(protocol_keys(AnalyzeConfig))
    for table in ("press", "conditions"):
        assert set(schema.PRESS_FIELDS) <= set(schema.SCHEMA[table])


def test_each_name_list_and_default_has_one_definition() -> None:
    from catchctl.control import press_controller
    from catchctl.devices import safety, simulator
    from catchctl.identification import excitation, regressor
    from catchctl.model.material import Theta
    from catchctl.runtime import calibrate_config, open_loop, stations

    assert excitation.KINDS is names.EXCITATION_KINDS
    assert excitation.DEFAULT_SEQUENCE is names.DEFAULT_EXCITATION_SEQUENCE
    assert regressor.FORCE_SOURCES is names.FORCE_SOURCES
    assert calibrate_config.CHANNELS is names.CHANNELS
    assert stations.DEVICES is names.DEVICES
    assert schema.DEVICES is names.DEVICES
    assert press_controller.PROFILES is names.PROFILES
    assert Theta.NAMES is names.PARAM_NAMES
    assert open_loop.CONTROL_DT_S == defaults.CONTROL_DT_S
    assert simulator.SimulatorConfig().dt == defaults.CONTROL_DT_S
    assert safety.SafetyLimits.__dataclass_fields__["max_speed_mm_s"].default == (
        defaults.MAX_SPEED_MM_S
    )
    assert PressConfig().sample_times_s is defaults.SAMPLE_TIMES_S
