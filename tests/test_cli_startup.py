"""Start-up (issue 14): the CLI imports nothing heavy until a command needs it.

A property, not a timing: each case runs in a fresh interpreter and lists the heavy
libraries in ``sys.modules`` afterwards. The timings themselves are in
``bench/bench_startup.py`` and docs/benchmarks.md.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

HEAVY = (
    "matplotlib",
    "statsmodels",
    "pandas",
    "scipy",
    "rosbags",
    "mcap",
    "dask",
    "distributed",
)
"""Never needed to show help or to refuse an option."""
NUMERICS = ("numpy", *HEAVY)

_PROBE = """
import json, sys
argv, watched = json.loads(sys.argv[1]), set(json.loads(sys.argv[2]))
code = None
if argv is None:
    import catchctl.cli
else:
    sys.argv = ["catchctl", *argv]
    from catchctl.cli import main
    try:
        main()
    except SystemExit as exc:
        code = exc.code
loaded = sorted({m.split(".")[0] for m in sys.modules} & watched)
print(json.dumps({"code": code, "loaded": loaded}), file=sys.__stderr__)
"""


def _probe(argv: list[str] | None, tmp_path) -> dict:
    """Exit code and heavy top-level packages imported by ``catchctl ARGV`` (None: import)."""
    env = {**os.environ, "COLUMNS": "200"}
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(argv), json.dumps(NUMERICS)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return json.loads(proc.stderr.strip().splitlines()[-1])


def test_importing_the_cli_imports_no_numerics(tmp_path):
    assert _probe(None, tmp_path)["loaded"] == []


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["--version"],
        ["press", "--help"],
        ["calibrate", "--help"],
        ["analyze", "--help"],
        ["batch", "--help"],
        ["simulate", "--help"],
        ["materials", "--help"],
        ["devices", "check", "--help"],
    ],
    ids=" ".join,
)
def test_help_imports_no_numerics(argv, tmp_path):
    out = _probe(argv, tmp_path)
    assert out["code"] in (0, None)
    assert out["loaded"] == []


@pytest.mark.parametrize(
    "argv",
    [
        ["press", "--seed", "-1"],
        ["press", "--duration", "inf"],
        ["press", "--run-id", "../escape"],
        ["press", "--out", "afile"],
        ["press", "--fingertip", "nosuch"],
    ],
    ids=" ".join,
)
def test_a_refused_press_option_imports_no_numerics(argv, tmp_path):
    (tmp_path / "afile").write_text("not a folder\n")
    out = _probe(argv, tmp_path)
    assert out["code"] == 2
    assert out["loaded"] == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.parametrize(
    "argv",
    [
        ["calibrate", "--runs", "500"],
        ["calibrate", "--frame-rate", "5000"],
        ["calibrate", "--channel", "both"],
        ["simulate", "--material", "foam", "--indent-mm", "1", "--duration", "-1"],
        ["simulate", "--material", "foam", "--force-n", "1", "--every", "0"],
    ],
    ids=" ".join,
)
def test_a_refused_calibrate_or_simulate_option_imports_no_numerics(argv, tmp_path):
    """Their configs' checks (runtime/calibrate_config.py, simulate_config.py) come first."""
    out = _probe(argv, tmp_path)
    assert out["code"] == 2
    assert out["loaded"] == []
    assert list(tmp_path.iterdir()) == []


_THREADS_PROBE = """
import json, os, sys
sys.argv = ["catchctl", "--version"]
from catchctl import cli
from catchctl.core.names import BLAS_THREAD_VARIABLES
try:
    cli.main()
except SystemExit:
    pass
print(json.dumps({n: os.environ.get(n) for n in BLAS_THREAD_VARIABLES}))
print(json.dumps("numpy" in sys.modules))
"""


@pytest.mark.parametrize("given", [None, "3"])
def test_blas_pools_default_to_one_thread_and_a_users_setting_stays(given):
    """The CLI sizes the BLAS pools before numpy loads, and only where the user did not."""
    env = {k: v for k, v in os.environ.items() if k not in _THREAD_NAMES}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run(
        [sys.executable, "-c", _THREADS_PROBE],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    values, numpy_loaded = json.loads(out[-2]), json.loads(out[-1])
    assert values == {
        "OPENBLAS_NUM_THREADS": given or "1",
        "MKL_NUM_THREADS": "1",
        "OMP_NUM_THREADS": "1",
    }
    assert not numpy_loaded  # so the setting reaches the BLAS library when it loads


_THREAD_NAMES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS")
