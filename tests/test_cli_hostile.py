"""Every way a user can get it wrong (issue 13): the real CLI, in a subprocess, per bad input.

Each row of :data:`ROWS` runs ``python -m catchctl.cli ARGS`` in a sandbox folder of its
own and asserts: the exit code; no traceback; the message names the culprit; and no file
in the sandbox changed — the bad inputs are all refused before any work, so nothing may
be written anywhere, neither in the intended output folder nor outside it (``--run-id
../../escape`` would land in the sandbox, outside ``--out``). The rows run concurrently
in one thread pool (two subprocesses at a time, the machine's cores), so the table costs
the time of its slowest rows, not their sum.

The signal tests below start a real press and a real calibrate, wait for their first
progress line, and send SIGTERM or SIGHUP.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import hashlib
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from catchctl.recording.reader import open_run

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_STATION = REPO / "docs" / "station.example.toml"
TABLE2 = REPO / "protocols" / "table2.toml"
HARDWARE_SDKS_MISSING = any(
    importlib.util.find_spec(m) is None for m in ("paxini_sdk", "Robotic_Arm")
)

BIG_THETA = """\
name = "big"
theta = { epsilon = 1e300, a1 = 30.0, a2 = 24.0, lambda = -0.5 }
sample = { cross_section = "rectangle", width_mm = 40.0, height_mm = 40.0, thickness_mm = 30.0 }
limits = { max_force_n = 15.0, max_depth_mm = 20.0, target_force_n = 8.0 }
"""
BIG_MECHANICS = """\
name = "big-e"
mechanics = { youngs_modulus_mpa = 1e300, poisson = 0.2, relaxation_time_s = 0.8, \
relaxed_ratio = 0.4 }
sample = { cross_section = "rectangle", width_mm = 40.0, height_mm = 40.0, thickness_mm = 30.0 }
limits = { max_force_n = 15.0, max_depth_mm = 20.0, target_force_n = 8.0 }
"""
# within the ranges, but the boundary kernel cannot take it on the sample's depth grid; its
# γ = a2/a1 is 1 µs so that the contact layer can relax (−λγ = 0.1 < 1): a longer lag is
# refused earlier, by the layer's own check (tests/test_materials.py)
FAST_DECAY = """\
name = "fast-decay"
theta = { epsilon = 1.0, a1 = 30.0, a2 = 3e-5, lambda = -1e5 }
sample = { cross_section = "rectangle", width_mm = 40.0, height_mm = 40.0, thickness_mm = 30.0 }
limits = { max_force_n = 15.0, max_depth_mm = 20.0, target_force_n = 8.0 }
"""
BIG_CALIBRATION = """\
kind = "catchctl.calibration"
schema = 1
material = "nano-foam"
trustworthy = true
[theta]
epsilon = 15.0
a1 = 1e300
a2 = 24.0
lambda = -0.5
"""


def _sandbox(root: Path) -> None:
    """What every row finds in its folder: a file, an empty folder, bad input files."""
    (root / "afile").write_text("not a folder\n")
    (root / "empty").mkdir()
    (root / "work").mkdir()
    (root / "big.toml").write_text(BIG_THETA)
    (root / "big-e.toml").write_text(BIG_MECHANICS)
    (root / "big-cal.toml").write_text(BIG_CALIBRATION)
    (root / "fast-decay.toml").write_text(FAST_DECAY)
    (root / "notalog.mcap").write_text("lab notes, not a log\n")
    (root / "bad-protocol.toml").write_text('name = "bad"\nmaterials = ["foam"]\ncolour = 3\n')


@dataclasses.dataclass(frozen=True)
class Row:
    """One bad input: the arguments, the exit code, what the message must name."""

    id: str
    args: tuple[str, ...]
    code: int
    names: tuple[str, ...]
    absent: tuple[str, ...] = ()
    usage: bool = False
    """A click usage error (boxed, several lines) rather than catchctl's one line."""
    skip: str = ""

    @property
    def slow(self) -> bool:
        """Handled before issue 13 already: in the slow tier, to keep the default tier fast."""
        return self.id in SLOW


SLOW = frozenset(
    {
        "press-seed-not-int", "press-target-nan", "press-target-zero", "press-duration-inf",
        "press-duration-negative", "press-noise-negative", "press-run-id-empty",
        "press-run-id-dotdot", "press-out-under-a-file", "press-mechanics-1e300",
        "press-calibration-missing", "press-unknown-material", "press-gains-garbage",
        "press-profile", "press-template", "press-replay-without-log", "press-device-unknown",
        "press-sine-peak-above-max", "devices-check-frames", "calibrate-runs",
        "calibrate-nothing", "calibrate-duration", "calibrate-frame-rate", "calibrate-rel-tol",
        "calibrate-replay-not-a-log", "calibrate-channel", "analyze-missing-path",
        "analyze-no-runs", "analyze-workers", "analyze-times", "batch-missing-protocol",
        "batch-bad-protocol", "batch-jobs", "simulate-seed",
    }
)  # fmt: skip


def _rows() -> list[Row]:
    sysfs = "/sys/catchctl-hostile-out"
    rows = [
        # press: numbers out of range
        Row("press-seed-negative", ("press", "--seed", "-1"), 2, ("--seed", "0 to 4294967295")),
        Row("press-seed-not-int", ("press", "--seed", "abc"), 2, ("--seed",), usage=True),
        Row("press-target-inf", ("press", "--target-force", "inf"), 2, ("--target-force", "15")),
        Row("press-target-nan", ("press", "--target-force", "nan"), 2, ("--target-force", "nan")),
        Row(
            "press-target-zero", ("press", "--target-force", "0"), 2, ("--target-force", "(0, 15]")
        ),
        Row(
            "press-target-above-max",
            ("press", "--material", "foam", "--target-force", "1e9"),
            2,
            ("--target-force", "maximum force of nano-foam", "15"),
        ),
        Row(
            "press-sine-peak-above-max",
            ("press", "--profile", "sine", "--target-force", "14.5"),
            2,
            ("15.95 N", "maximum force of nano-foam (15 N)"),
        ),
        Row("press-duration-negative", ("press", "--duration", "-5"), 2, ("--duration", "3600")),
        Row("press-duration-inf", ("press", "--duration", "inf"), 2, ("--duration", "inf")),
        Row("press-noise-negative", ("press", "--noise-n", "-0.1"), 2, ("--noise-n", "[0, 10]")),
        # press: where it writes
        Row(
            "press-run-id-escape",
            ("press", "--out", "work/out", "--run-id", "../../escape"),
            2,
            ("--run-id", "../../escape"),
        ),
        Row(
            "press-run-id-absolute",
            ("press", "--out", "work/out", "--run-id", "{sandbox}/abs-escape"),
            2,
            ("--run-id", "abs-escape"),
        ),
        Row("press-run-id-separator", ("press", "--run-id", "a/b"), 2, ("--run-id", "'a/b'")),
        Row("press-run-id-empty", ("press", "--run-id", ""), 2, ("--run-id", "''")),
        Row("press-run-id-dotdot", ("press", "--run-id", ".."), 2, ("--run-id", "'..'")),
        Row("press-out-is-a-file", ("press", "--out", "afile"), 2, ("afile", "not a folder")),
        Row("press-out-under-a-file", ("press", "--out", "afile/sub"), 2, ("afile", "a file")),
        Row(
            "press-out-cannot-be-created",
            ("press", "--out", sysfs),
            2,
            (sysfs, "cannot create"),
            skip="" if Path("/sys").is_dir() and os.name == "posix" else "no /sys here",
        ),
        # press: bad files and names
        Row(
            "press-theta-1e300",
            ("press", "--material", "big.toml"),
            2,
            ("big.toml", "theta.epsilon", "1e+300"),
            absent=("refine the depth grid",),
        ),
        Row(
            "press-theta-uncontrollable",
            ("press", "--material", "fast-decay.toml"),
            2,
            ("fast-decay.toml [fast-decay] theta", "lambda = -100000"),
            absent=("refine the depth grid",),
        ),
        Row(
            "press-mechanics-1e300",
            ("press", "--material", "big-e.toml"),
            2,
            ("big-e.toml", "youngs_modulus_mpa"),
        ),
        Row(
            "press-calibration-1e300",
            ("press", "--calibration", "big-cal.toml"),
            2,
            ("big-cal.toml", "a1"),
        ),
        Row(
            "press-calibration-missing",
            ("press", "--calibration", "missing.toml"),
            2,
            ("missing.toml",),
        ),
        Row("press-unknown-material", ("press", "--material", "nosuch"), 2, ("nosuch",)),
        Row(
            "press-gains-lambda2",
            ("press", "--gains", "0.2,1.5"),
            2,
            ("lambda2",),
            absent=("paper eq", "3dpde"),
        ),
        Row("press-gains-garbage", ("press", "--gains", "fast"), 2, ("fast",)),
        Row("press-profile", ("press", "--profile", "square"), 2, ("square",)),
        Row("press-template", ("press", "--template", "cube:3"), 2, ("cube",)),
        Row("press-replay-without-log", ("press", "--device", "replay"), 2, ("--replay",)),
        Row("press-device-unknown", ("press", "--device", "robot"), 2, ("robot",)),
        Row(
            "press-hardware-extra-missing",
            ("press", "--device", "hardware", "--station", str(EXAMPLE_STATION)),
            5,
            ('pip install -e ".[hardware]"', "--device hardware"),
            skip="" if HARDWARE_SDKS_MISSING else "the hardware SDKs are installed",
        ),
        Row(
            "devices-check-extra-missing",
            ("devices", "check", "--station", str(EXAMPLE_STATION)),
            5,
            ('pip install -e ".[hardware]"', "devices check"),
            absent=("--device hardware",),
            skip="" if HARDWARE_SDKS_MISSING else "the hardware SDKs are installed",
        ),
        Row(
            "devices-check-frames",
            ("devices", "check", "--station", str(EXAMPLE_STATION), "--frames", "0"),
            2,
            ("--frames", "1 to 100000"),
        ),
        # calibrate
        Row("calibrate-seed", ("calibrate", "--seed", "-3"), 2, ("--seed", "0 to 4294967295")),
        Row("calibrate-runs", ("calibrate", "--runs", "-1"), 2, ("--runs", "0 to 100")),
        Row("calibrate-nothing", ("calibrate", "--runs", "0"), 2, ("--runs", "--replay")),
        Row(
            "calibrate-duration", ("calibrate", "--duration", "0.5"), 2, ("--duration", "[1, 3600]")
        ),
        Row(
            "calibrate-frame-rate",
            ("calibrate", "--frame-rate", "5000"),
            2,
            ("--frame-rate", "1000"),
        ),
        Row("calibrate-rel-tol", ("calibrate", "--rel-tol", "nan"), 2, ("--rel-tol",)),
        Row(
            "calibrate-out-is-a-file", ("calibrate", "--out", "afile"), 2, ("afile", "not a folder")
        ),
        Row(
            "calibrate-calibration-file-is-a-folder",
            ("calibrate", "--calibration-file", "empty"),
            2,
            ("--calibration-file", "empty", "folder"),
        ),
        Row(
            "calibrate-replay-not-a-log",
            ("calibrate", "--runs", "0", "--replay", "notalog.mcap"),
            3,
            ("notalog.mcap",),
        ),
        Row(
            "calibrate-theta-1e300",
            ("calibrate", "--material", "big.toml"),
            2,
            ("big.toml", "epsilon"),
        ),
        Row("calibrate-channel", ("calibrate", "--channel", "eyes"), 2, ("--channel", "eyes")),
        # analyze
        Row("analyze-missing-path", ("analyze", "nosuch-folder"), 2, ("nosuch-folder",)),
        Row("analyze-no-runs", ("analyze", "empty"), 2, ("empty", "no completed press run")),
        Row("analyze-out-is-a-file", ("analyze", "empty", "--out", "afile"), 2, ("afile",)),
        Row("analyze-workers", ("analyze", "empty", "--workers", "0"), 2, ("--workers", "1 to 64")),
        Row("analyze-times", ("analyze", "empty", "--at", "5,x"), 2, ("x",)),
        # batch
        Row("batch-missing-protocol", ("batch", "nosuch.toml"), 2, ("nosuch.toml",)),
        Row(
            "batch-bad-protocol", ("batch", "bad-protocol.toml"), 2, ("bad-protocol.toml", "colour")
        ),
        Row("batch-out-is-a-file", ("batch", str(TABLE2), "--out", "afile"), 2, ("afile",)),
        Row(
            "batch-jobs",
            ("batch", str(TABLE2), "--jobs", "0", "--out", "work/b"),
            2,
            ("--jobs", "1 to 256"),
        ),
        Row(
            "batch-scheduler-unreachable",
            ("batch", str(TABLE2), "--scheduler", "tcp://127.0.0.1:1", "--out", "work/b"),
            5,
            ("tcp://127.0.0.1:1",),
        ),
        # simulate
        Row(
            "simulate-depth-beyond-safe",
            ("simulate", "--material", "foam", "--indent-mm", "1e9", "--duration", "1"),
            2,
            ("--indent-mm", "safe depth of nano-foam"),
        ),
        Row(
            "simulate-seed",
            ("simulate", "--material", "foam", "--force-n", "1", "--duration", "1", "--seed", "-1"),
            2,
            ("--seed",),
        ),
    ]
    return rows


ROWS = _rows()


def _snapshot(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` with a digest of its content."""
    snap = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        snap[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return snap


@dataclasses.dataclass
class Outcome:
    code: int
    stdout: str
    stderr: str
    before: dict[str, str]
    after: dict[str, str]
    sandbox: Path


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env["COLUMNS"] = "200"  # usage errors on one line where they can
    env.pop("PYTHONWARNINGS", None)
    return env


def _run(row: Row, sandbox: Path) -> Outcome:
    _sandbox(sandbox)
    args = [a.replace("{sandbox}", str(sandbox)) for a in row.args]
    before = _snapshot(sandbox)
    proc = subprocess.run(
        [sys.executable, "-m", "catchctl.cli", *args],
        cwd=sandbox,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    return Outcome(proc.returncode, proc.stdout, proc.stderr, before, _snapshot(sandbox), sandbox)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Outcome]:
    """Run every row of the default tier once, two at a time (the slow rows run alone)."""
    base = tmp_path_factory.mktemp("hostile")
    todo = [r for r in ROWS if not r.skip and not r.slow]
    # the unreachable scheduler waits out its 10 s connect timeout: start it first
    todo.sort(key=lambda r: "--scheduler" not in r.args)
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        futures = {}
        for r in todo:
            box = base / r.id
            box.mkdir()
            futures[r.id] = pool.submit(_run, r, box)
        return {k: f.result() for k, f in futures.items()}


def _params() -> list:
    return [pytest.param(r, id=r.id, marks=[pytest.mark.slow] if r.slow else []) for r in ROWS]


@pytest.mark.parametrize("row", _params())
def test_bad_input_is_refused_in_one_line_and_changes_nothing(row: Row, request, tmp_path):
    if row.skip:
        pytest.skip(row.skip)
    o = _run(row, tmp_path) if row.slow else request.getfixturevalue("outcomes")[row.id]
    text = o.stdout + o.stderr
    assert o.code == row.code, text
    assert "Traceback" not in text, text
    for needle in row.names:
        assert needle in text, f"{needle!r} not in {text!r}"
    for needle in row.absent:
        assert needle not in text, f"{needle!r} in {text!r}"
    if not row.usage:
        errors = [line for line in o.stderr.splitlines() if line.startswith("catchctl: error:")]
        assert len(errors) == 1, o.stderr
        assert o.stderr.strip().splitlines()[-1] == errors[0]
    changed = sorted(set(o.after.items()) ^ set(o.before.items()))
    assert not changed, f"files changed: {changed[:5]}"


def test_the_table_covers_every_command():
    """A row per command (and the issue's cases), so that none is forgotten."""
    commands = {r.args[0] for r in ROWS}
    assert commands == {"press", "calibrate", "analyze", "batch", "simulate", "devices"}
    ids = {r.id for r in ROWS}
    for needed in (
        "press-seed-negative",
        "press-target-inf",
        "press-target-above-max",
        "press-run-id-escape",
        "press-run-id-absolute",
        "press-out-is-a-file",
        "press-theta-1e300",
        "batch-scheduler-unreachable",
        "analyze-out-is-a-file",
    ):
        assert needed in ids


# ---- signals --------------------------------------------------------------------------


def _start(args: list[str], cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "catchctl.cli", *args],
        cwd=cwd,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _signal_when(
    proc: subprocess.Popen[str], ready: Callable[[str], bool], sig: int, after_s: float = 2.0
) -> str:
    """Send ``sig`` ``after_s`` after a stderr line satisfies ``ready``; return all read."""
    assert proc.stderr is not None
    seen = []
    deadline = time.monotonic() + 120
    for line in proc.stderr:
        seen.append(line)
        if ready(line):
            time.sleep(after_s)  # well inside the run loop
            proc.send_signal(sig)
            break
        assert time.monotonic() < deadline, "".join(seen)
    out, err = proc.communicate(timeout=120)
    return "".join(seen) + err + out


@pytest.mark.parametrize(
    ("sig", "code"),
    [(signal.SIGTERM, 143), pytest.param(signal.SIGHUP, 129, marks=pytest.mark.slow)],
)
def test_a_signal_on_press_retracts_closes_the_log_and_writes_the_summary(tmp_path, sig, code):
    if os.name != "posix":
        pytest.skip("POSIX signals")
    # 60 s of station time: a compiled plant presses 17 s in about a second, which a
    # signal sent at the first progress line can miss
    proc = _start(["press", "--duration", "60", "--out", "out", "--run-id", "sig"], tmp_path)
    text = _signal_when(proc, lambda line: "press nano-foam: 0 of 60" in line, sig)
    name = signal.Signals(sig).name
    assert proc.returncode == code, text
    assert "Traceback" not in text
    summary = json.loads((tmp_path / "out" / "sig" / "summary.json").read_text())
    assert summary["completed"] is False
    assert summary["stop_reason"] == f"interrupted ({name}): retracted and stopped"
    log = open_run(tmp_path / "out" / "sig" / "run.mcap")
    assert log.is_complete and name in log.stop_reason
    assert (tmp_path / "out" / "sig" / "report.png").stat().st_size > 0
    # the log goes on past the stop: the retract is recorded, the fingertip backing off
    depth = [f.ee_depth for f in log.frames()]
    assert len(depth) > 10 and depth[-1] < max(depth)


@pytest.mark.slow
def test_sigterm_on_calibrate_closes_the_run_log_and_writes_no_calibration(tmp_path):
    # a 60 s excitation takes several seconds of wall time: the signal lands inside it
    proc = _start(
        ["calibrate", "--runs", "2", "--duration", "60", "--no-figure", "--out", "out"], tmp_path
    )
    text = _signal_when(
        proc, lambda line: "calibrate: run cal-" in line, signal.SIGTERM, after_s=1.0
    )
    assert proc.returncode == 143, text
    assert "Traceback" not in text
    assert "calibrate interrupted during run 1 of 2" in text
    assert "interrupted (SIGTERM)" in text
    assert not (tmp_path / "out" / "calibration-nano-foam.toml").exists()
    [log_path] = list((tmp_path / "out").glob("cal-*/run.mcap"))
    log = open_run(log_path)
    # the one run engine words a calibrate's stop as it words a press's
    assert log.is_complete and log.stop_reason == "interrupted (SIGTERM): retracted and stopped"
