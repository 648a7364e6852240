"""The first commands: materials and simulate, and their handling of bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from catchctl.cli import app

runner = CliRunner()


def test_materials_lists_every_material_with_theta_and_limits():
    result = runner.invoke(app, ["materials", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["units"]["length"] == "mm"
    names = [m["name"] for m in data["materials"]]
    assert "nano-foam" in names and "thin-porcelain" in names
    foam = next(m for m in data["materials"] if m["name"] == "nano-foam")
    assert set(foam["theta"]) == {"epsilon", "a1", "a2", "lambda"}
    assert foam["max_depth_mm"] == 20.0
    text = runner.invoke(app, ["materials"])
    assert text.exit_code == 0 and "silicone-60a" in text.output


def test_simulate_shows_the_face_settling_under_a_held_force():
    """Force in, ramp and hold: the force holds and the face creeps in like a solid.

    Under the contact-layer reading (docs/model.md §1) a held force's indentation only
    grows, each half second by less than the one before (the creep of a standard linear
    solid is a sum of decaying exponentials with positive weights), onto a limit that
    is Hertz's depth for the relaxed modulus, ``d = (9F²/(16 R E*²))^(1/3)``, less the
    11–14 % the finite bonded block stiffens a sphere contact by (§1, "Statics").
    """
    result = runner.invoke(
        app,
        ["simulate", "--material", "foam", "--force-n", "6", "--duration", "3", "--json"],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["reading"] == "contact-layer"
    rows = data["rows"]
    assert all(abs(r["force_n"] - 6.0) < 0.05 for r in rows if r["t_s"] >= 1.0)
    after_ramp = np.array([r["max_compression_mm"] for r in rows if r["t_s"] >= 1.0])
    steps = np.diff(after_ramp)
    assert np.all(steps > 0) and np.all(np.diff(steps) < 0)
    estar = 0.5 / (1 - 0.2**2)  # Table I: E = 0.5 MPa, ν = 0.2
    hertz = (9 * 6.0**2 / (16 * 13.0 * estar**2)) ** (1 / 3)
    limit = data["fit"]["final"]
    assert after_ramp[-1] < limit < hertz
    assert limit == pytest.approx(hertz * 1.12 ** (-2 / 3), rel=0.05)


def test_simulate_indentation_prints_force_and_area():
    result = runner.invoke(
        app, ["simulate", "--material", "silicone-40a", "--indent-mm", "0.5", "--duration", "2"]
    )
    assert result.exit_code == 0, result.output
    assert "force_n" in result.output and "hull_area_mm2" in result.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["simulate", "--material", "jelly", "--indent-mm", "1"], "known: silicone-40a"),
        (["simulate", "--material", "foam", "--indent-mm", "25"], "safe depth"),
        (["simulate", "--material", "glass", "--force-n", "50"], "maximum force"),
        (["simulate", "--material", "foam", "--indent-mm", "1", "--duration", "0"], "duration"),
        (["simulate", "--material", "foam"], "exactly one"),
        (["simulate", "--material", "foam", "--indent-mm", "1", "--template", "cone"], "template"),
    ],
)
def test_bad_input_is_one_line_and_non_zero(args, needle):
    result = runner.invoke(app, args)
    assert result.exit_code != 0
    err = result.stderr if result.stderr else result.output
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert needle in lines[0]
    assert "Traceback" not in err


def test_console_script_reports_bad_material_file_without_traceback(tmp_path):
    bad = tmp_path / "soft.toml"
    bad.write_text(
        'name = "soft"\n'
        "mechanics = { youngs_modulus_mpa = 1.0, poisson = 0.55, relaxation_time_s = 0.2 }\n"
        'sample = { cross_section = "rectangle", width_mm = 30, height_mm = 30, '
        "thickness_mm = 10 }\n"
        "limits = { max_force_n = 10, max_depth_mm = 2 }\n"
    )
    command = ["simulate", "--material", str(bad), "--indent-mm", "1"]
    proc = subprocess.run(
        [sys.executable, "-m", "catchctl.cli", *command],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0
    assert "Poisson" in proc.stderr
