"""``catchctl analyze``: logs of short simulated presses → Table II, ANOVA, figures.

Every number that analyze reports is checked against a recomputation that does not use
``catchctl.analysis.logs``: the full topic arrays read with ``open_run(...).frame_arrays``
and ``read_topic_arrays``, fed to ``sample_metrics``, and the values press wrote into
each run's ``summary.json`` from its in-memory arrays. The ANOVA with two sample times
is checked against the paired t-test it must equal (F = t²).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import typer
from mcap.writer import Writer
from scipy import stats
from typer.testing import CliRunner

from catchctl.analysis.logs import RunRecord, read_run
from catchctl.analysis.run_metrics import RunArrays, sample_metrics
from catchctl.commands.analyze import analyze_cmd
from catchctl.recording import schemas
from catchctl.recording.reader import open_run
from catchctl.recording.writer import RunRecorder
from catchctl.runtime.press import PressConfig, run_press

TIMES = (1.0, 2.0)
MATERIALS = ("nano-foam", "silicone-40a")
SEEDS = (1, 2, 3)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

app = typer.Typer()


@app.callback()
def _root() -> None:
    """Test app: analyze as a subcommand, as the real CLI registers it."""


app.command("analyze")(analyze_cmd)
runner = CliRunner()


def _invoke(*args: str):
    return runner.invoke(app, ["analyze", *args])


def _write_raw_mcap(path: Path, run: dict[str, str] | None) -> None:
    """An MCAP file that catchctl did not write (optionally with a catchctl.run record)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        if run is not None:
            w.add_metadata(schemas.METADATA_RUN, run)
        w.finish()


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Six short presses (2 materials × 3 seeds), one stopped by safety, one short run,
    and files analyze must skip."""
    root = tmp_path_factory.mktemp("analyze")
    main = root / "results"
    runs = {}
    for material in MATERIALS:
        for seed in SEEDS:
            res = run_press(
                PressConfig(material=material, duration_s=2.5, sample_times_s=TIMES, seed=seed,
                            out=main, run_id=f"{material}-s{seed}")
            )  # fmt: skip
            runs[(material, seed)] = res.run_dir
    # nano-foam's maximum force is 15 N: a step aimed at exactly 15 N overshoots it by a
    # few hundredths of a newton and the guard stops the press
    stopped = run_press(
        PressConfig(material="nano-foam", target_force_n=15.0, duration_s=2.5,
                    sample_times_s=TIMES, seed=9, out=main, run_id="nano-foam-overload")
    )  # fmt: skip
    # a fourth nano-foam trial that ends before the second sample time
    short = run_press(
        PressConfig(material="nano-foam", duration_s=1.5, sample_times_s=TIMES, seed=4,
                    out=root / "short", run_id="nano-foam-s4-short")
    )  # fmt: skip

    log = runs[("nano-foam", 1)] / "run.mcap"
    data = log.read_bytes()
    junk = {
        "not-mcap": main / "junk" / "notes.mcap",
        "truncated": main / "crashed" / "run.mcap",
        "calibration": main / "calib" / "run.mcap",
        "schema": main / "future" / "run.mcap",
        "foreign": main / "foreign" / "run.mcap",
    }
    junk["not-mcap"].parent.mkdir()
    junk["not-mcap"].write_text("lab notes, not a log\n")
    junk["truncated"].parent.mkdir()
    junk["truncated"].write_bytes(data[: len(data) // 2])
    junk["calibration"].parent.mkdir()
    with RunRecorder(junk["calibration"], {"kind": "calibration", "material": "nano-foam"}):
        pass
    _write_raw_mcap(junk["schema"], {"schema_version": "2", "start_ns": "0", "kind": '"press"'})
    _write_raw_mcap(junk["foreign"], None)
    # a closed log whose summary was cut: it still holds catchctl.end, read by a scan
    cut = root / "cut" / "nano-foam-s1" / "run.mcap"
    cut.parent.mkdir(parents=True)
    cut.write_bytes(data[:-40])
    return SimpleNamespace(
        root=root, main=main, runs=runs, stopped=stopped, short=short, junk=junk, cut=cut
    )


def _recompute(log_path: Path, times=TIMES) -> list[dict]:
    """sample_metrics on the full topic arrays, read with the reader's public API."""
    log = open_run(log_path)
    fa = log.frame_arrays()
    ref = log.read_topic_arrays(
        schemas.TOPIC_REFERENCE, ["t", "target_force", "point_deformation", "point_activated"]
    )
    assert np.array_equal(ref["t"], fa["t"])  # one reference per frame, same stamps
    taxels = log.station["taxels"]
    run = RunArrays(
        frame_t=fa["t"],
        force_n=fa["resultant_force"],
        taxel_displacement_mm=fa["taxel_displacement"],
        activated=fa["activated"],
        target_force_n=ref["target_force"],
        reference_displacement_mm=ref["point_deformation"],
        reference_activated=ref["point_activated"],
        taxel_yz_mm=np.asarray(taxels["positions_mm"], dtype=float),
        taxel_index=np.asarray(taxels["indices"]),
    )
    return sample_metrics(run, times)


def _is_png(path: Path) -> bool:
    import matplotlib.image

    if path.read_bytes()[:8] != PNG_MAGIC:
        return False
    img = matplotlib.image.imread(path)
    return img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100


@pytest.fixture(scope="module")
def analysed(study):
    out = study.root / "analysis-main"
    result = _invoke(str(study.main), "--at", "1,2", "--out", str(out), "--json",
                     "--workers", "1")  # fmt: skip
    assert result.exit_code == 0, result.output + result.stderr
    return SimpleNamespace(result=result, out=out, data=json.loads(result.stdout))


def test_tables_equal_a_recomputation_from_the_logs_and_press_summaries(study, analysed):
    out = analysed.out
    for name in ("table2.csv", "table2.md", "table2.json", "analysis.json", "metrics.csv",
                 "anova.csv", "posthoc.csv", "report.md"):  # fmt: skip
        assert (out / name).is_file(), name
    metrics = pd.read_csv(out / "metrics.csv")
    table = json.loads((out / "table2.json").read_text())
    for material in MATERIALS:
        per_run = {}
        for seed in SEEDS:
            run_dir = study.runs[(material, seed)]
            direct = _recompute(run_dir / "run.mcap")
            summary = json.loads((run_dir / "summary.json").read_text())["samples"]
            mine = metrics[metrics["run_id"] == f"{material}-s{seed}"].sort_values("t_s")
            assert list(mine["trial"]) == [seed] * len(TIMES)  # trials follow the seeds
            for row_d, row_s, (_, row_m) in zip(direct, summary, mine.iterrows(), strict=True):
                assert row_d["available"] and row_m["available"]
                for key_m, key in (("fte_N", "fte_n"), ("cde", "cde"),
                                   ("cde_dist_mm", "cde_dist_mm"),
                                   ("cde_area_mm2", "cde_area_mm2")):  # fmt: skip
                    assert row_m[key_m] == pytest.approx(row_d[key], rel=1e-12, abs=1e-15)
                    assert row_m[key_m] == pytest.approx(row_s[key], abs=1e-9)
            per_run[seed] = direct
        for q, key in (("fte_N", "fte_n"), ("cde", "cde"), ("cde_dist_mm", "cde_dist_mm"),
                       ("cde_area_mm2", "cde_area_mm2")):  # fmt: skip
            for j, cell in enumerate(table["materials"][material][q]):
                vals = np.array([per_run[s][j][key] for s in SEEDS])
                assert cell["t_s"] == TIMES[j]
                assert cell["n"] == len(SEEDS)  # the stopped nano-foam run is not in
                assert cell["mean"] == pytest.approx(vals.mean(), rel=1e-12, abs=1e-15)
                assert cell["sd"] == pytest.approx(vals.std(ddof=1), rel=1e-9, abs=1e-15)
    # the markdown table prints the same means
    md = (out / "table2.md").read_text()
    assert f"{table['materials']['nano-foam']['fte_N'][0]['mean']:.2f} ±" in md


def test_anova_with_two_times_equals_the_paired_t_test(study, analysed):
    """With two levels the RM-ANOVA's F is the square of the paired t statistic, and p
    is the same; the Holm-adjusted post-hoc p of the only pair is that p too."""
    anova = analysed.data["anova"]["within"]
    for material in MATERIALS:
        direct = [_recompute(study.runs[(material, s)] / "run.mcap") for s in SEEDS]
        a = np.array([d[0]["fte_n"] for d in direct])
        b = np.array([d[1]["fte_n"] for d in direct])
        t = stats.ttest_rel(a, b)
        effect = anova[material]["fte_N"]["effects"][0]
        assert effect["F"] == pytest.approx(t.statistic**2, rel=1e-9)
        assert effect["p"] == pytest.approx(t.pvalue, rel=1e-9)
        assert (effect["df_num"], effect["df_den"]) == (1, len(SEEDS) - 1)
        assert anova[material]["fte_N"]["subject"].startswith("trial")
        post = analysed.data["posthoc"][material]["fte_N"]["comparisons"]
        assert len(post) == 1 and post[0]["p_holm"] == pytest.approx(t.pvalue, rel=1e-9)
    mixed = analysed.data["anova"]["mixed"]["fte_N"]
    assert [e["effect"] for e in mixed["effects"]] == ["material", "t_s", "material:t_s"]
    assert mixed["n_subjects"] == 2 * len(SEEDS)
    report = (analysed.out / "report.md").read_text()
    assert "Subject" in report and "sphericity" in report.lower()


def test_skipped_files_get_one_line_each_and_the_stopped_run_is_kept_apart(study, analysed):
    err = analysed.result.stderr
    expected = {
        "not-mcap": "not an MCAP file",
        "truncated": "truncated",
        "calibration": "calibration run, not a press",
        "schema": "schema version 2",
        "foreign": "not a catchctl log",
    }
    for key, reason in expected.items():
        lines = [ln for ln in err.splitlines() if ln.startswith(f"skipped: {study.junk[key]}: ")]
        assert len(lines) == 1, err
        assert reason in lines[0]
    assert len([ln for ln in err.splitlines() if ln.startswith("skipped: ")]) == len(expected)

    summary = json.loads((study.stopped.run_dir / "summary.json").read_text())
    assert summary["stop_reason"] and not summary["completed"]
    [stopped] = analysed.data["stopped"]
    assert stopped["stop_reason"] == summary["stop_reason"]
    assert stopped["path"] == str(study.stopped.run_dir / "run.mcap")
    assert f"kept apart: {study.stopped.run_dir / 'run.mcap'}" in err
    assert "nano-foam-overload" not in {r["run_id"] for r in analysed.data["runs"]}
    assert "nano-foam-overload" in (analysed.out / "report.md").read_text()


def test_figures_are_png_files(analysed):
    for name in ("fte_cde_vs_time.png", "force_traces.png", "contact_area.png"):
        assert _is_png(analysed.out / name), name


def test_a_missing_sample_time_is_reported_as_dropped_not_a_crash(study):
    """A fourth nano-foam trial ended at 1.5 s: it has no t = 2 s. The table keeps its
    t = 1 s value (n = 4 there, 3 at 2 s); the ANOVA drops the trial and says so."""
    out = study.root / "analysis-unbalanced"
    result = _invoke(str(study.main), str(study.short.run_dir), "--at", "1,2", "--out", str(out),
                     "--json", "--no-figures", "--workers", "1")  # fmt: skip
    assert result.exit_code == 0, result.output + result.stderr
    notes = [ln for ln in result.stderr.splitlines() if ln.startswith("note: nano-foam: trial 4")]
    assert len(notes) == 1, result.stderr
    assert "no frame at t = 2 s (the run ended at 1.5 s)" in notes[0]
    assert "dropped from the time ANOVA of nano-foam" in notes[0]
    assert "material × time ANOVA" in notes[0]
    data = json.loads(result.stdout)
    cells = data["table"]["materials"]["nano-foam"]["fte_N"]
    assert [c["n"] for c in cells] == [4, 3]
    short_fte = _recompute(study.short.run_dir / "run.mcap")[0]["fte_n"]
    full = [_recompute(study.runs[("nano-foam", s)] / "run.mcap")[0]["fte_n"] for s in SEEDS]
    assert cells[0]["mean"] == pytest.approx(np.mean([*full, short_fte]), rel=1e-12)
    res = data["anova"]["within"]["nano-foam"]["fte_N"]
    assert res["n_subjects"] == 3
    assert res["dropped"] == [{"subject": [4], "missing": [2.0]}]
    assert not list(out.glob("*.png"))  # --no-figures


def test_parallel_reading_gives_the_same_rows(study, analysed):
    out = study.root / "analysis-parallel"
    result = _invoke(str(study.main), "--at", "1,2", "--out", str(out), "--no-figures",
                     "--workers", "2")  # fmt: skip
    assert result.exit_code == 0, result.output + result.stderr
    serial = pd.read_csv(analysed.out / "metrics.csv")
    parallel = pd.read_csv(out / "metrics.csv")
    pd.testing.assert_frame_equal(serial, parallel)


def test_a_log_with_a_cut_summary_is_read_by_a_scan_with_the_same_numbers(study):
    log = open_run(study.cut)
    assert not log.is_complete and log.end is not None  # the case under test
    record = read_run(study.cut, TIMES)
    direct = _recompute(study.runs[("nano-foam", 1)] / "run.mcap")
    for mine, ref in zip(record.samples, direct, strict=True):
        # the recomputation covers the paper's metrics; the reader adds the sub-taxel
        # and ground-truth ones
        assert {k: mine[k] for k in ref} == ref


def test_traces_are_the_frames_at_10_hz(study):
    """The figure traces hold the first frame at or after every multiple of 0.1 s."""
    path = study.runs[("silicone-40a", 2)] / "run.mcap"
    record = read_run(path, TIMES)
    fa = open_run(path).frame_arrays()
    grid = np.arange(0.0, fa["t"][-1] + 1e-9, 0.1)
    k = np.unique(np.searchsorted(fa["t"], grid - 1e-9))
    np.testing.assert_array_equal(record.trace.t, fa["t"][k])
    np.testing.assert_array_equal(record.trace.force_n, fa["resultant_force"][k])
    assert record.n_frames == fa["t"].size


def test_no_usable_run_is_one_clear_error(study):
    result = _invoke(str(study.junk["not-mcap"].parent), "--out", str(study.root / "none"))
    assert result.exit_code == 2
    # (timestamped progress lines, for a stderr that is not a terminal, aside)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip() and not ln[:4].isdigit()]
    assert lines[0].startswith("skipped: ") and "not an MCAP file" in lines[0]
    assert len(lines) == 2 and "no completed press run" in lines[1]
    assert "Traceback" not in result.output + result.stderr


@pytest.mark.parametrize("at", ["", "5,x", "5,5", "-1,2", "nan"])
def test_bad_sample_times_are_one_line(study, at):
    result = _invoke(str(study.main), "--at", at)
    assert result.exit_code == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--at" in lines[0]


def test_missing_path_is_one_line(tmp_path):
    result = _invoke(str(tmp_path / "nowhere"))
    assert result.exit_code == 2
    assert "no such file or folder" in result.stderr


def test_default_output_folder_is_inside_the_first_path(study, tmp_path):
    folder = tmp_path / "results"
    shutil.copytree(study.runs[("nano-foam", 1)], folder / "a")
    shutil.copytree(study.runs[("nano-foam", 2)], folder / "b")
    result = _invoke(str(folder), "--at", "1,2", "--no-figures")
    assert result.exit_code == 0, result.output + result.stderr
    assert (folder / "analysis" / "table2.csv").is_file()


# --------------------------------------------------------------------------- no presses


def _record(tmp: Path, material: str, seed: int, cond, fte, trial=None, cde=None):
    """A RunRecord as read_run returns it, with given FTE (and CDE) per sample time."""
    from catchctl.analysis.logs import RunRecord, RunTrace

    times = np.arange(len(fte), dtype=float) * 4.0 + 5.0
    cde = fte if cde is None else cde
    samples = [
        {"t_s": float(t), "available": True, "frame_t_s": float(t),
         "target_force_n": cond.target_force_n, "force_n": cond.target_force_n - f,
         "fte_n": float(f), "cde": float(c), "cde_dist_mm": float(c) / 0.4, "cde_area_mm2": 0.0,
         "cde_reason": ""}
        for t, f, c in zip(times, fte, cde, strict=True)
    ]  # fmt: skip
    tt = np.linspace(0.0, times[-1], 30)
    trace = RunTrace(tt, np.full(30, cond.target_force_n), np.full(30, cond.target_force_n),
                     np.full(30, 50.0), np.full(30, 52.0))  # fmt: skip
    return RunRecord(tmp / f"{material}-{seed}.mcap", f"{material}-{seed}", material, cond,
                     seed, trial, None, float(times[-1]), 100, samples, trace)  # fmt: skip


def test_groups_split_by_condition_and_trials_follow_metadata_or_seed(tmp_path):
    from catchctl.analysis.logs import Condition
    from catchctl.analysis.study import analyse

    rng = np.random.default_rng(7)
    a = Condition("step", 8.0, 0.2, 0.5)
    b = Condition("step", 6.0, 0.2, 0.5)
    fte_a = rng.uniform(0.1, 0.5, (3, 2))
    fte_b = rng.uniform(0.1, 0.5, (3, 2))
    recs = [_record(tmp_path, "nano-foam", 10 + i, a, fte_a[i], trial=t)
            for i, t in enumerate((3, 1, 2))]  # fmt: skip
    recs += [_record(tmp_path, "nano-foam", s, b, fte_b[i]) for i, s in enumerate((5, 4, 6))]
    study = analyse(recs, (5.0, 9.0))
    assert list(study.groups) == ["nano-foam-c1", "nano-foam-c2"]  # 6 N sorts before 8 N
    assert study.groups["nano-foam-c2"].condition == a
    assert study.groups["nano-foam-c2"].trials == (1, 2, 3)
    # c2 (8 N) took the recorded trial numbers, c1 (6 N) the order of the seeds 4, 5, 6
    m = study.metrics
    trial_of = dict(zip(m["run_id"], m["trial"], strict=False))
    assert [trial_of[f"nano-foam-{10 + i}"] for i in range(3)] == [3, 1, 2]
    assert [trial_of[f"nano-foam-{s}"] for s in (4, 5, 6)] == [1, 2, 3]
    assert any("pressed under 2 conditions" in n for n in study.notes)
    for label, values in (("nano-foam-c2", fte_a), ("nano-foam-c1", fte_b)):
        for j, t in enumerate((5.0, 9.0)):
            assert study.table.value(label, "fte_N", t) == pytest.approx(values[:, j].mean())
            assert study.table.value(label, "fte_N", t, "sd") == pytest.approx(
                values[:, j].std(ddof=1)
            )
        # each split group is set beside the paper's nano-foam
        assert study.table.value(label, "fte_N", 5.0, "paper_mean") == 0.43
    assert study.mixed  # two groups: material × time is run


def test_many_trials_and_four_times_report_what_is_not_computable(tmp_path):
    """3 trials at 4 times: Mauchly's test needs n − 1 ≥ 3; it is not computable, and the
    report says so. 15 trials of another group: the figures draw 12, without a warning."""
    from catchctl.analysis.logs import Condition
    from catchctl.analysis.study import MAX_TRACES_PER_GROUP, analyse, write_outputs

    rng = np.random.default_rng(11)
    c = Condition("step", 5.0, 0.2, 0.5)
    recs = [_record(tmp_path, "glass-tube", s, c, rng.uniform(0.1, 0.3, 4)) for s in range(3)]
    recs += [_record(tmp_path, "ceramic-plate", s, c, rng.uniform(0.1, 0.3, 4))
             for s in range(MAX_TRACES_PER_GROUP + 3)]  # fmt: skip
    study = analyse(recs, (5.0, 9.0, 13.0, 17.0))
    glass = study.anova["glass-tube"]["fte_N"]
    assert glass.effects[0].computable  # F itself exists: (k − 1, (n − 1)(k − 1)) = (3, 6)
    assert (glass.effects[0].df_num, glass.effects[0].df_den) == (3, 6)
    assert "not computable" in glass.sphericity.note
    assert np.isnan(glass.effects[0].p_gg)
    files = write_outputs(study, tmp_path / "out", figures=True, as_json=True)
    report = (tmp_path / "out" / "report.md").read_text()
    assert "not computable: error df" in report
    assert any(f"first {MAX_TRACES_PER_GROUP} trials" in n for n in study.notes)
    assert all(_is_png(f) for f in files if f.suffix == ".png")
    assert len([f for f in files if f.suffix == ".png"]) == 3
    data = json.loads((tmp_path / "out" / "analysis.json").read_text())
    assert data["groups"]["ceramic-plate"]["trials"] == MAX_TRACES_PER_GROUP + 3


def test_a_log_written_out_of_time_order_is_read_in_log_time_order(tmp_path):
    """Frames written late (allowed by the recorder) are put back in time order; this log
    has no station record, so the taxel positions come from the reference points."""
    from catchctl.core.frames import SensorFrame

    rng = np.random.default_rng(3)
    yz = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [-2.0, 0.0], [0.0, -2.0], [2.0, 2.0]])
    t = np.arange(151) / 60.0
    late = {30, 31, 90}  # written after all the others
    path = tmp_path / "shuffled.mcap"
    meta = {
        "kind": "press", "run_id": "shuffled", "material": "nano-foam", "profile": "step",
        "target_force_n": 8.0, "gains": {"lambda1": 0.2, "lambda2": 0.5}, "seed": 1,
    }  # fmt: skip
    with RunRecorder(path, meta) as rec:
        for k in [*(k for k in range(t.size) if k not in late), *sorted(late)]:
            defo = rng.uniform(0.0, 0.3, yz.shape[0]).astype(np.float32)
            act = defo > 0.1
            frame = SensorFrame(float(t[k]), k, defo * 2.0, defo, act, 8.0 + rng.normal(), 1.0)
            rec.write_frame(frame, positions_mm=yz)
            rec.write(
                schemas.TOPIC_REFERENCE, float(t[k]), target_force=8.0,
                point_y=yz[:, 0], point_z=yz[:, 1],
                point_deformation=np.full(yz.shape[0], 0.2, np.float32),
                point_index=np.arange(yz.shape[0]), point_activated=np.ones(6, bool),
            )  # fmt: skip
    record = read_run(path, (0.5, 1.0, 1.5))
    assert isinstance(record, RunRecord), record  # not skipped as "out of time order"
    assert any("reference points" in n for n in record.notes)
    log = open_run(path)
    fa = log.frame_arrays()
    assert np.all(np.diff(fa["t"]) > 0)  # the indexed reader returns log-time order
    ref = log.read_topic_arrays(
        schemas.TOPIC_REFERENCE,
        ["target_force", "point_deformation", "point_activated", "point_y", "point_z"],
    )
    run = RunArrays(
        fa["t"], fa["resultant_force"], fa["taxel_displacement"], fa["activated"],
        ref["target_force"], ref["point_deformation"], ref["point_activated"],
        np.column_stack([ref["point_y"][0], ref["point_z"][0]]).astype(float),
        np.arange(yz.shape[0]),
    )  # fmt: skip
    direct = sample_metrics(run, (0.5, 1.0, 1.5))
    assert record.samples == direct
    assert record.samples[0]["frame_t_s"] == pytest.approx(0.5)  # frame 30, written late
