"""How long a ``catchctl press`` process takes to exit after its work (issue 14).

Run from the repository root::

    python bench/bench_exit.py [--repeats 5] [--duration 17]

Each round runs ``catchctl press --material foam --duration D`` twice in fresh processes,
in turn: as the CLI is (``catchctl.core.shutdown.skip_final_collection``: the heap frozen
as the last exit handler) and with that call disabled (the interpreter's final garbage
collection runs, as before issue 14's seventh part). A probe registers an :mod:`atexit`
handler before the CLI does, so it runs after every other handler and writes the time;
the parent takes the time when the process has ended. Their difference is the
interpreter's finalization. Reported: medians over the rounds of that exit time and of
the whole process (spawn to exit), and the ratio. Nothing is pinned: the report's child
draws on the other core, as in a user's press.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import atexit, sys, time
atexit.register(lambda: sys.stderr.write(f"EXIT-PROBE {time.time():.6f}\\n"))
import catchctl.cli as cli
if sys.argv[1] == "without":
    cli.skip_final_collection = lambda: None
sys.argv = ["catchctl", *sys.argv[2:]]
cli.main()
"""


def _one(case: str, out: Path, duration: float) -> tuple[float, float]:
    """(exit time, whole process) of one press process, s."""
    argv = ["press", "--material", "foam", "--duration", str(duration), "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.time()
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, case, *argv],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    t1 = time.time()
    if proc.returncode != 0:
        raise SystemExit(f"bench_exit: the press failed ({case}): {proc.stderr[-300:]}")
    probe = [ln for ln in proc.stderr.splitlines() if ln.startswith("EXIT-PROBE ")]
    if not probe:
        raise SystemExit("bench_exit: the exit probe did not run")
    return t1 - float(probe[-1].split()[1]), t1 - t0


def main(argv: list[str] | None = None) -> int:
    """Print the table and the machine line; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="rounds (default 5)")
    ap.add_argument("--duration", type=float, default=17.0, help="station time, s")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    cases = ("with", "without")
    times: dict[str, list[tuple[float, float]]] = {c: [] for c in cases}
    with tempfile.TemporaryDirectory() as tmp:
        _one("with", Path(tmp) / "warm", args.duration)  # numba's cache filled
        for r in range(args.repeats):
            for case in cases if r % 2 == 0 else cases[::-1]:
                times[case].append(_one(case, Path(tmp) / f"{case}{r}", args.duration))
                print(f"[round {r + 1}] {case}: exit {times[case][-1][0]:.3f} s", file=sys.stderr)
    med = {c: [statistics.median(x[i] for x in times[c]) for i in (0, 1)] for c in cases}
    print("| `catchctl press --material foam` | exit after the last handler, s | whole, s |")
    print("|---|---:|---:|")
    labels = {"without": "final collection (before)", "with": "heap frozen at exit (now)"}
    for case in ("without", "with"):
        ex, whole = med[case]
        print(f"| {labels[case]} | {ex:.3f} | {whole:.2f} |")
    print(f"| now ÷ before | {med['with'][0] / med['without'][0]:.2f} | "
          f"{med['with'][1] / med['without'][1]:.2f} |")  # fmt: skip
    from bench_plant import cpu_model

    print(
        f"\n{args.repeats} rounds, medians; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{os.cpu_count()} cores ({cpu_model()}), not pinned, Python "
        f"{sys.version.split()[0]}; load average {load0:.1f} at the start, "
        f"{os.getloadavg()[0]:.1f} at the end."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
