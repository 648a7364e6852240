"""Benchmark of start-up (issue 14): ``catchctl --help`` and refused options, before/after.

Run from the repository root::

    python bench/bench_startup.py [--repeats 9] [--press]

Every case is a fresh process (what a user waits for), timed wall-clock from spawn to
exit; the cases run interleaved, round by round, so that the machine's other load falls
on all of them alike. Reported: median and IQR over ``--repeats`` rounds.

"Before" cases reproduce the code paths this issue replaced, still callable here:

- ``--help`` before: the package read its version with :mod:`importlib.metadata` at
  import (now on first use); the case does that read, then runs the same ``--help``.
- a refused ``press`` option before: the CLI imported :mod:`catchctl.runtime.press`
  (numpy, scipy, mcap, rosbags, the plant) and only then checked the options; the case
  imports it and calls ``run_press`` with the bad option, which refuses it with the
  same message. After: ``catchctl press --seed -1``, which checks the options first.

``--press`` adds a whole ``catchctl press --material foam`` (17 s simulated) and its
import share (``python -c "import catchctl.runtime.press"``); it takes a minute or two.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["CASES", "main", "time_case"]

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
_console = shutil.which("catchctl", path=str(Path(PY).parent))
CLI = [_console] if _console else [PY, "-m", "catchctl.cli"]

_OLD_VERSION_READ = "import importlib.metadata as m; m.version('catchctl'); "
_OLD_HELP = (
    _OLD_VERSION_READ
    + "import sys; sys.argv = ['catchctl', '--help']; from catchctl.cli import main; main()"
)
_OLD_REFUSED_PRESS = (
    _OLD_VERSION_READ + "import sys\n"
    "from catchctl.runtime.press import PressConfig, run_press\n"
    "from catchctl.errors import CatchctlError\n"
    "try:\n    run_press(PressConfig(seed=-1))\n"
    "except CatchctlError as exc:\n"
    "    print(f'catchctl: error: {exc}', file=sys.stderr); sys.exit(exc.exit_code)\n"
)

CASES: dict[str, list[str]] = {
    "python -c pass (the interpreter alone)": [PY, "-c", "pass"],
    "import catchctl.cli": [PY, "-c", "import catchctl.cli"],
    "catchctl --help, before": [PY, "-c", _OLD_HELP],
    "catchctl --help": [*CLI, "--help"],
    "catchctl --version": [*CLI, "--version"],
    "catchctl press --help": [*CLI, "press", "--help"],
    "catchctl calibrate --help": [*CLI, "calibrate", "--help"],
    "catchctl press --seed -1, before": [PY, "-c", _OLD_REFUSED_PRESS],
    "catchctl press --seed -1": [*CLI, "press", "--seed", "-1"],
}
"""Label: command line. A label ending in ", before" is the old path of the next one."""

PRESS_CASES: dict[str, list[str]] = {
    "import catchctl.runtime.press": [PY, "-c", "import catchctl.runtime.press"],
    "catchctl press --material foam (17 s)": [
        *CLI, "press", "--material", "foam", "--run-id", "bench", "--out", "{tmp}",
    ],
}  # fmt: skip


def time_case(argv: list[str], cwd: Path) -> float:
    """Wall time of one process, s (output discarded)."""
    env = {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "120"}
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "n/a"
    rev = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    return (
        f"{dt.date.today().isoformat()}, {os.cpu_count()} cores ({cpu}), load average {load} "
        f"at the end, Python {platform.python_version()}, catchctl {rev or 'unknown'}"
    )


def main(argv: list[str] | None = None) -> None:
    """Time the cases and print a Markdown table with the before/after ratios."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9, help="rounds (default 9)")
    ap.add_argument("--press", action="store_true", help="also a whole 17 s press (slow)")
    args = ap.parse_args(argv)
    cases = dict(CASES)
    if args.press:
        cases.update(PRESS_CASES)
    times: dict[str, list[float]] = {k: [] for k in cases}
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
        for cmd in cases.values():  # warm the file cache, untimed
            time_case([c.replace("{tmp}", tmp) for c in cmd], cwd)
            shutil.rmtree(cwd / "bench", ignore_errors=True)
        for r in range(args.repeats):
            print(f"round {r + 1}/{args.repeats}", file=sys.stderr)
            for label, cmd in cases.items():
                times[label].append(time_case([c.replace("{tmp}", tmp) for c in cmd], cwd))
                shutil.rmtree(cwd / "bench", ignore_errors=True)
    print("| case | median wall, s | IQR, s | after / before |")
    print("|---|---|---|---|")
    before: float | None = None
    for label, ts in times.items():
        med = statistics.median(ts)
        q = statistics.quantiles(ts, n=4) if len(ts) > 1 else [med, med, med]
        ratio = ""
        if label.endswith(", before"):
            before = med
        elif before is not None:
            ratio = f"{med / before:.2f}"
            before = None
        print(f"| `{label}` | {med:.3f} | {q[0]:.3f}–{q[2]:.3f} | {ratio} |")
    print()
    print(f"{args.repeats} rounds; {_machine()}")


if __name__ == "__main__":
    main()
