"""Benchmark of a live press (issue 17): the 1 kHz step time with and without clients.

Run from the repository root::

    python bench/bench_live.py [--repeats 3] [--duration 5]

Runs ``run_press`` (nano-foam, in-process) under four conditions, in turn, ``--repeats``
times each: no live server; a live server without a client; a live server with a client
that reads everything (tests/live_client.py, the protocol spoken by hand); a live server
with a client that subscribes to every channel and then never reads (a frozen app).
Each client runs in a process of its own, as a Foxglove app does. The
step time is the wall time between two consecutive ``wait_until`` calls of the station:
one 1 ms control step with everything it does, the log and the live publish included.
Median and IQR over every step of every repeat, and the mean (which carries the 60 Hz
frames' heavier steps, where the frame's messages are published); the change of each
against "no live server" in %. The issue's bound: a client, stalled or not, changes the median step
time by at most 5 %.

Numerical libraries run on one thread. The machine line (date, load average, versions)
is printed at the end; the figures move with the machine's load.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_name] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from bench_plant import machine_info, summarise  # noqa: E402

import catchctl.runtime.press as press_module  # noqa: E402
from catchctl.recording.live import LiveServer  # noqa: E402
from catchctl.runtime.press import PressConfig, run_press  # noqa: E402

__all__ = ["main"]

DEFAULT_OUT = Path(__file__).resolve().parent / "out" / "live.json"
CLIENT = Path(__file__).resolve().parents[1] / "tests" / "live_client.py"
CONDITIONS = ("no live server", "live, no client", "live, reading client", "live, stalled client")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


PUBLISH_S: list[float] = []
"""Time spent in each :meth:`LiveServer.publish` call, s (the loop's own share)."""


def _timed_publish() -> None:
    publish = LiveServer.publish

    def timed(self: LiveServer, *args: Any) -> None:
        t0 = time.perf_counter()
        publish(self, *args)
        PUBLISH_S.append(time.perf_counter() - t0)

    LiveServer.publish = timed  # type: ignore[method-assign]


def _timed_press(cfg: PressConfig) -> np.ndarray:
    """The press's step times, s: the gaps between the station's ``wait_until`` calls."""
    stamps: list[float] = []
    loop = press_module.run_press_loop

    def timed_loop(station: Any, *args: Any, **kwargs: Any) -> Any:
        inner = station.wait_until

        def wait_until(t: float) -> None:
            stamps.append(time.perf_counter())
            inner(t)

        station.wait_until = wait_until
        try:
            return loop(station, *args, **kwargs)
        finally:
            del station.wait_until

    press_module.run_press_loop = timed_loop
    try:
        result = run_press(cfg)
    finally:
        press_module.run_press_loop = loop
    assert result.completed, result.stop_reason
    return np.diff(stamps)


def _client(port: int, stall: bool) -> subprocess.Popen[str]:
    """A protocol client in a process of its own, as a Foxglove app would be."""
    cmd = [sys.executable, str(CLIENT), str(port), *(["--stall"] if stall else [])]
    return subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def _one(
    condition: str, duration: float, out: Path, k: int, publish: dict[str, list[float]]
) -> np.ndarray:
    port = _free_port()
    live = None if condition == "no live server" else f"127.0.0.1:{port}"
    client = None
    if "reading" in condition or "stalled" in condition:
        client = _client(port, stall="stalled" in condition)
        time.sleep(0.5)  # the child's interpreter starts; it connects once the server listens
    cfg = PressConfig(
        material="nano-foam",
        duration_s=duration,
        out=out,
        run_id=f"live-{k}-{condition.replace(' ', '-').replace(',', '')}",
        seed=1,
        live_address=live,
    )
    PUBLISH_S.clear()
    try:
        return _timed_press(cfg)
    finally:
        publish[condition].extend(PUBLISH_S)
        if client is not None:
            received, _ = client.communicate("", timeout=60)
            print(f"  {condition}: client received {received.strip()}", file=sys.stderr)


def main(argv: list[str] | None = None) -> None:
    """Run the conditions in turn and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=5.0, help="station time per press, s")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    steps: dict[str, list[np.ndarray]] = {c: [] for c in CONDITIONS}
    publish: dict[str, list[float]] = {c: [] for c in CONDITIONS}
    _timed_publish()
    with tempfile.TemporaryDirectory() as tmp:
        _one("no live server", 1.0, Path(tmp), -1, publish)  # compile and warm the kernels
        for k in range(args.repeats):
            for condition in CONDITIONS:
                print(f"repeat {k + 1}: {condition}", file=sys.stderr)
                steps[condition].append(_one(condition, args.duration, Path(tmp), k, publish))
    stats = {c: summarise(np.concatenate(v)) for c, v in steps.items()}
    base = stats["no live server"]["median_us"]
    mean0 = stats["no live server"]["mean_us"]
    print("| condition | median step µs | IQR µs | change of the median | mean µs | change |")
    print("| --- | --- | --- | --- | --- | --- |")
    for c, s in stats.items():
        change = 100 * (s["median_us"] / base - 1)
        mean_change = 100 * (s["mean_us"] / mean0 - 1)
        print(
            f"| {c} | {s['median_us']:.1f} | {s['iqr_us']:.1f} | {change:+.1f} % "
            f"| {s['mean_us']:.1f} | {mean_change:+.1f} % |"
        )
    print("\n| condition | publish calls per step | median µs per call | µs per step |")
    print("| --- | --- | --- | --- |")
    for c in CONDITIONS[1:]:
        n_steps = sum(v.size for v in steps[c])
        calls = np.asarray(publish[c])
        per_step = calls.sum() / n_steps * 1e6
        print(
            f"| {c} | {calls.size / n_steps:.2f} | {np.median(calls) * 1e6:.2f} | {per_step:.2f} |"
        )
    info = machine_info(None)
    info["loadavg"] = os.getloadavg()
    print(f"\nmachine: {json.dumps(info)}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    publish_stats = {c: summarise(v) for c, v in publish.items() if v}
    args.out.write_text(
        json.dumps({"stats": stats, "publish": publish_stats, "machine": info}, indent=2)
    )


if __name__ == "__main__":
    main()
