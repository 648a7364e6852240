"""``catchctl calibrate`` end to end: runs, replay, files, and bad input.

The command is registered in ``catchctl.cli`` by the lead; here it is mounted on a
throwaway typer app. Small simulator grids and 2 s runs keep it fast.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from catchctl.commands.calibrate import calibrate_cmd
from catchctl.recording.reader import open_run
from catchctl.runtime.calibration_file import read_calibration

FAST = ["--sim-spacing", "4", "--sim-depth-cells", "6", "--duration", "3"]


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    a = typer.Typer(pretty_exceptions_enable=False)
    a.command("calibrate")(calibrate_cmd)

    @a.callback()
    def _root() -> None:
        """Test app."""

    return a


def _run(app, *args):
    return CliRunner().invoke(app, ["calibrate", *args])


@pytest.fixture(scope="module")
def good(app, tmp_path_factory):
    """One successful calibration (multisine, chirp), reused by the replay tests.

    Two 3 s runs on the coarse grid determine a2 to about ±16 % under the contact-layer
    reading (the layer's rate term is small beside the bulk's), so the verdict's
    tolerance is 25 % here; the bare command's three 8 s runs reach ±9 % (docs/model.md
    §8)."""
    out = tmp_path_factory.mktemp("good")
    res = _run(app, "--out", str(out), "--runs", "2", "--json", "--rel-tol", "0.25", *FAST)
    assert res.exit_code == 0, res.output
    return out, json.loads(res.stdout)


def test_calibrate_writes_runs_log_figure_and_a_calibration_press_can_read(good):
    _, summary = good
    assert summary["material"] == "nano-foam"
    assert summary["channel"] == "field" and summary["trustworthy"]
    assert summary["pe"]["persistent"] and summary["pe"]["min_eigenvalue"] > 0
    record = read_calibration(summary["calibration_file"])
    assert record.material == "nano-foam" and record.trustworthy
    assert record.theta.to_dict() == pytest.approx(summary["theta"])
    assert record.channel == "field" and len(record.runs) == 2
    for r in summary["runs"]:
        log = open_run(r["path"])
        assert log.is_complete and log.run["kind"] == "calibration"
        assert log.run["program"]["kind"] in ("multisine", "chirp")
        assert log.message_counts["/catchctl/command/force"] > 1000
    log = open_run(summary["log"])
    assert log.message_counts["/catchctl/theta"] > 50  # θ̂(t) at 20 Hz over the 3 s window
    assert any(a.name == "report.png" for a in log.attachments)
    assert Path(summary["figure"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    true = summary["true_theta"]
    for k, v in summary["theta"].items():
        assert abs(v / true[k] - 1) < 0.05


def test_report_states_channel_pe_and_intervals(app, tmp_path):
    res = _run(app, "--out", str(tmp_path), "--runs", "1", "--program", "chirp", *FAST)
    text = res.stdout
    assert "channel: full field" in text
    assert "persistent excitation (normalised ∫ψψᵀ" in text and "λ_min" in text
    assert "± 95 %" in text and "θ̂ online" in text
    assert "identifiability:" in text


def test_constant_force_is_flagged_and_writes_nothing(app, tmp_path):
    """One short creep run. Under the contact-layer reading a held force is not blind to
    a2 (the creep carries γ = a2/a1), but 3 s give three 1 s blocks for five parameters:
    no interval, so nothing is written (the traction reading's "a2 unexcited" case is in
    test_identification_requirements)."""
    res = _run(app, "--out", str(tmp_path), "--runs", "1", "--program", "constant", *FAST)
    assert res.exit_code == 4
    assert "no 95 % interval" in res.stdout and "record longer or more runs" in res.stdout
    assert "NOT TRUSTWORTHY" in res.stdout
    assert not list(tmp_path.glob("calibration-*.toml"))


def test_replayed_runs_make_a_constant_run_pe(app, good, tmp_path):
    _, summary = good
    replays = [a for r in summary["runs"] for a in ("--replay", r["path"])]
    res = _run(
        app,
        "--out",
        str(tmp_path),
        "--runs",
        "1",
        "--program",
        "constant",
        "--json",
        "--rel-tol",
        "0.25",  # as the replayed runs' own calibration (the fixture)
        *replays,
        *FAST,
    )
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["pe"]["persistent"] and s["trustworthy"]
    assert sum(r["replayed"] for r in s["runs"]) == 2
    for k, v in s["theta"].items():
        assert abs(v - s["true_theta"][k]) <= s["halfwidth_95"][k], k


def test_force_writes_an_untrustworthy_file(app, tmp_path):
    res = _run(
        app, "--out", str(tmp_path), "--runs", "1", "--program", "constant", "--force", *FAST
    )
    assert res.exit_code == 0
    (path,) = tmp_path.glob("calibration-*.toml")
    assert read_calibration(path).trustworthy is False


def _existing(tmp_path: Path) -> tuple[Path, bytes]:
    path = tmp_path / "calibration-nano-foam.toml"
    path.write_bytes(b"previous calibration\n")
    return path, path.read_bytes()


@pytest.mark.parametrize(
    ("case", "code", "message"),
    [
        ("missing", 3, "no such log file"),
        ("truncated", 3, "truncated"),
        ("other-material", 2, "not 'silicone-40a'"),
        ("not-mcap", 3, "not an MCAP file"),
    ],
)
def test_bad_replays_fail_with_one_line_and_touch_nothing(app, good, tmp_path, case, code, message):
    _, summary = good
    src = Path(summary["runs"][0]["path"])
    bad = tmp_path / "bad.mcap"
    material = "nano-foam"
    if case == "truncated":
        data = src.read_bytes()
        bad.write_bytes(data[: len(data) * 2 // 3])
    elif case == "not-mcap":
        bad.write_text("hello")
    elif case == "other-material":
        shutil.copy(src, bad)
        material = "silicone-40a"
    existing, before = _existing(tmp_path)
    if material != "nano-foam":
        existing = tmp_path / f"calibration-{material}.toml"
        existing.write_bytes(before)
    target = str(tmp_path / "missing.mcap") if case == "missing" else str(bad)
    res = _run(app, "--out", str(tmp_path), "--material", material, "--replay", target, *FAST)
    assert res.exit_code == code, res.output
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("catchctl: error:") and message in err[0]
    assert existing.read_bytes() == before
    assert not list(tmp_path.glob("cal-*")), "no run may start before the replays are checked"


def test_interrupted_run_leaves_the_calibration_alone(app, tmp_path, monkeypatch):
    existing, before = _existing(tmp_path)
    import catchctl.runtime.calibrate as cal

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cal, "run_excitation", interrupted)
    res = _run(app, "--out", str(tmp_path), *FAST)
    assert res.exit_code == 130
    assert existing.read_bytes() == before
    (log,) = tmp_path.glob("cal-*/run.mcap")
    assert "interrupted" in (open_run(log).stop_reason or "")


def test_a_failed_write_never_leaves_a_half_file(app, tmp_path, monkeypatch):
    existing, before = _existing(tmp_path)

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    res = _run(app, "--out", str(tmp_path), "--runs", "1", "--program", "chirp", *FAST)
    assert res.exit_code != 0
    assert existing.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".calibration")]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--device", "hardware"], "only the simulator"),
        (["--runs", "0"], "nothing to calibrate"),
        (["--channel", "camera"], "--channel"),
        (["--program", "sawtooth"], "unknown program"),
        (["--material", "unobtainium"], "unknown material"),
        (["--duration", "0.5"], "--duration must be a finite number in [1, 3600] s, got 0.5"),
    ],
)
def test_bad_options_fail_with_one_line(app, tmp_path, args, message):
    res = _run(app, "--out", str(tmp_path), *args)
    assert res.exit_code == 2, res.output
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not list(tmp_path.iterdir())


def test_contact_face_channel_says_so(app, good, tmp_path):
    _, summary = good
    replays = [a for r in summary["runs"] for a in ("--replay", r["path"])]
    res = _run(
        app, "--out", str(tmp_path), "--runs", "0", "--channel", "face", "--json", *replays, *FAST
    )
    s = json.loads(res.stdout)
    assert s["channel"] == "face"
    assert s["identifiability"].startswith(("all four parameters", "only combinations"))
    # two 3 s runs on a coarse grid: a rough estimate, but inside its stated interval; λ
    # only sets the layer's 2 % relaxed share, which the face barely sees (model.md §8)
    for k, v in s["theta"].items():
        if k != "lambda":
            assert abs(v / s["true_theta"][k] - 1) < 0.15, k
        assert abs(v - s["true_theta"][k]) <= s["halfwidth_95"][k], k
    assert s["contact_layer_mm"] > 0


def test_a_new_calibration_keeps_the_previous_one_and_says_so(app, good, tmp_path):
    """Never silently overwritten: the previous file stays, renamed with its time."""
    _, summary = good
    cal = tmp_path / "calibration-nano-foam.toml"
    shutil.copy2(summary["calibration_file"], cal)
    previous = cal.read_bytes()
    replays = [arg for r in summary["runs"] for arg in ("--replay", r["path"])]
    res = _run(
        app, "--out", str(tmp_path), "--runs", "0", "--no-figure", "--rel-tol", "0.25", *replays
    )
    assert res.exit_code == 0, res.output
    [kept] = [p for p in tmp_path.glob("calibration-nano-foam.*.toml")]
    assert f"previous calibration kept as {kept}" in res.stdout
    assert kept.read_bytes() == previous
    assert cal.read_bytes() != previous and read_calibration(cal).trustworthy


def test_an_unknown_fingertip_is_one_line_and_exit_2(app, tmp_path):
    res = _run(app, "--out", str(tmp_path), "--fingertip", "no-such-tip", *FAST)
    assert res.exit_code == 2
    assert "unknown fingertip preset 'no-such-tip'" in res.output
    assert not list(tmp_path.iterdir())


def test_the_sensor_effects_the_estimator_does_not_model_are_named():
    """Creep and crosstalk are inverted, latency, jitter and drops are in the stamps:
    none is named. A drift beyond the measured one and a reading near full scale are."""
    import dataclasses

    import numpy as np

    from catchctl.identification.verdict import unmodelled_sensor_effects
    from catchctl.sensing.presets import load_fingertip

    for name in ("white-noise", "ideal", "px6ax-realistic"):
        assert unmodelled_sensor_effects(load_fingertip(name)) == []
    tip = load_fingertip("px6ax-realistic")
    drifting = dataclasses.replace(tip, drift_n_per_sqrt_s=0.01)
    assert "baseline drift (0.01 N/√s" in " ".join(unmodelled_sensor_effects(drifting))

    class _Frame:
        taxel_force = np.array([0.0, tip.saturation_n - tip.offset_mean_n])

    class _Run:
        replayed = False
        frames = (_Frame(),)

    assert "saturation" in " ".join(unmodelled_sensor_effects(tip, [_Run()]))


def test_a_realistic_fingertip_run_blames_nothing_it_models(app, tmp_path):
    """px6ax-realistic on the full field: with the fingertip's creep and crosstalk
    inverted the 95 % intervals hold the simulator's θ and h (measured uninverted: a1
    +2.7 % against ±1.4 % on the default calibration); the run is not trustworthy only
    because its intervals are wider than 10 %, and it says that, not that the fingertip
    is unmodelled. Nothing is written."""
    res = _run(app, "--out", str(tmp_path), "--fingertip", "px6ax-realistic", "--json", *FAST)
    assert res.exit_code == 4
    summary = json.loads(res.stdout)
    assert not summary["trustworthy"]
    verdict = " ".join(summary["verdict"])
    assert "is wider" in verdict and "the fingertip (" not in verdict
    for name, true in summary["true_theta"].items():
        assert abs(summary["theta"][name] - true) <= summary["halfwidth_95"][name], name
    from catchctl.materials import load_catalogue

    h = load_catalogue().get("nano-foam").contact_layer_mm
    assert abs(summary["contact_layer_mm"] - h) <= summary["contact_layer_halfwidth_95"]
    assert not list(tmp_path.glob("calibration-*.toml"))


def _result(true_theta, online):
    """A CalibrationResult of hand-set numbers (no run): θ̂ 10 % above the truth."""
    import numpy as np

    from catchctl.identification.result import Identification
    from catchctl.materials import load_catalogue
    from catchctl.runtime.calibrate_result import CalibrationResult

    mat = load_catalogue().get("nano-foam")
    truth = mat.theta.to_array()
    theta = 1.1 * truth
    ident = Identification(
        channel="field",
        force_source="taxels",
        theta_online=None if online is None else online * truth,
        theta=theta,
        halfwidth=0.05 * np.abs(theta),
        statistical_halfwidth=0.05 * np.abs(theta),
        systematic=np.zeros(4),
        pe=None,
        history_t=np.array([0.0]),
        history_theta=theta[None, :],
        history_error=np.array([[0.0]]),
        identified=np.array([True, True, False, True]),
        identifiability="test",
        notes=[],
    )
    return CalibrationResult(
        material=mat,
        runs=[],
        ident=ident,
        trustworthy=False,
        verdict=["v"],
        true_theta=truth if true_theta else None,
        calibration_path=None,
        calibration_written=False,
        log_path=None,
        figure_path=None,
        timings={},
    )


@pytest.mark.parametrize(("true_theta", "online"), [(True, 1.2), (False, None)])
def test_the_result_as_a_table_agrees_with_its_dict(true_theta, online):
    """to_pandas: one row per θ name, the same numbers as to_dict; the relative columns
    are what θ̂ = 1.1 θ with a ±5 % interval makes them (10 % error, 5 % half-width).
    """
    import numpy as np

    from catchctl.model.material import Theta

    result = _result(true_theta, online)
    d, df = result.to_dict(), result.to_pandas()
    assert list(df.index) == list(Theta.NAMES) == list(d["theta"])
    assert df["estimate"].to_dict() == d["theta"]
    assert df["halfwidth_95"].to_dict() == d["halfwidth_95"]
    assert df["identified"].tolist() == d["identified"]
    assert np.allclose(df["relative_halfwidth"], 0.05)
    if true_theta:
        assert df["true"].to_dict() == d["true_theta"]
        # (1.1 θ − θ)/|θ|: +10 %, and −10 % for λ < 0
        assert np.allclose(df["error"], 0.1 * np.sign(df["true"]))
        assert np.allclose(df["online"] / df["true"], online)
    else:
        assert d["true_theta"] is None and d["theta_online"] is None
        assert df[["true", "error", "online"]].isna().all().all()
