"""Benchmark of press (issue 4): one control step, and the 17 s press end to end.

Run from the repository root::

    python bench/bench_press.py [--repeats 3]

1. One control step on the default grid (nano-foam): the observer's share per step (it
   steps once per 60 Hz frame, so its cost is spread over ~16.7 steps), the planner,
   the admittance filter and the backstepping law, timed one by one with
   ``time.perf_counter``; medians over thousands of steps.
2. ``catchctl press --material nano-foam`` (17 s, sim) end to end including the MCAP log,
   the report and the summary: wall time, median of ``--repeats`` runs, and the
   real-time factor ``17 s / wall``; and the same without the plant (the simulator's share
   measured by timing its ``wait_until``).

3. The run loop's own cost per 1 kHz step (the engine and the press plan, with press's
   subscribers and a 100 Hz log) on a station and a controller that cost nothing: what
   a change to the loop adds or saves, apart from the plant and the controller.

Numerical libraries run on one thread; the process is pinned to one core where allowed.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import argparse  # noqa: E402
import gc  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


def _pin() -> None:
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass


def control_step(n_steps: int = 5000) -> dict[str, float]:
    """Median µs per 1 kHz control step, by part."""
    from catchctl.control.gains import AdmittanceGains
    from catchctl.control.press_controller import PressController, PressTargets, force_profile
    from catchctl.materials import load_catalogue
    from catchctl.model.templates import SphereTip

    foam = load_catalogue().get("nano-foam")
    ctl = PressController(
        foam.sample.grid(),
        foam.theta,
        SphereTip(),
        AdmittanceGains(0.2, 0.5),
        PressTargets(force_profile("step", 8.0), 8.0, foam.limits.max_depth_mm),
        contact_layer_mm=foam.contact_layer_mm,
    )
    ctl.reset()
    frame_period = 1 / 60
    gc.disable()
    try:
        obs = []
        for k in range(300):
            t0 = time.perf_counter()
            ctl.on_frame(k * frame_period, 8.0, 1.0)
            obs.append(time.perf_counter() - t0)
        steps = []
        for k in range(n_steps):
            t0 = time.perf_counter()
            ctl.step(1.0 + k * 1e-3)
            steps.append(time.perf_counter() - t0)
    finally:
        gc.enable()
    per_frame = statistics.median(obs) * 1e6
    per_step = statistics.median(steps) * 1e6
    return {
        "observer_per_frame_us": per_frame,
        "observer_per_step_us": per_frame * 60 / 1000,
        "planner_admittance_backstepping_per_step_us": per_step,
        "control_step_total_us": per_step + per_frame * 60 / 1000,
    }


class _NullStation:
    """A station that costs nothing: a frame every 17th read (60 Hz at 1 kHz)."""

    def __init__(self) -> None:
        from types import SimpleNamespace

        self.clock, self.reads = 0.0, 0
        self._frame = SimpleNamespace(t=0.0, resultant_force=1.0, ee_depth=0.5)

    def stage(self) -> None: ...

    def unstage(self) -> None: ...

    def stop(self) -> None: ...

    def now(self) -> float:
        return self.clock

    def wait_until(self, t: float) -> None:
        self.clock = t

    def command(self, cmd: object) -> None: ...

    def read_frame(self) -> object:
        self.reads += 1
        return self._frame if self.reads % 17 == 0 else None


def loop_overhead(rounds: int = 20, duration_s: float = 3.0) -> dict[str, float]:
    """µs per 1 kHz step of the run loop itself (engine and press plan, as press runs
    them: two subscribers, the log at 100 Hz), on a station and controller that cost
    nothing; the minimum over ``rounds``."""
    from types import SimpleNamespace

    from catchctl.runtime.run_loop import run_press_loop

    out = SimpleNamespace(t=0.0, command_depth_mm=0.0)
    controller = SimpleNamespace(
        reset=lambda: None, on_frame=lambda t, f, d: None, step=lambda t: out
    )
    log = SimpleNamespace(write_frame=lambda frame: None)
    controls: list[object] = []
    writer = SimpleNamespace(on_control=lambda o: None)
    trace = SimpleNamespace(on_frame=lambda f: None, on_control=controls.append)
    subscribers = [writer, trace]
    times = []
    gc.disable()
    try:
        for _ in range(rounds):
            t0 = time.perf_counter()
            run_press_loop(
                _NullStation(), controller, duration_s, subscribers, record_every=10, recorder=log
            )
            times.append((time.perf_counter() - t0) / (duration_s * 1000) * 1e6)
    finally:
        gc.enable()
    return {"run_loop_overhead_per_step_us": min(times)}


def press_end_to_end(repeats: int) -> dict[str, float]:
    """Wall time of the default 17 s press, with logging, report and summary."""
    from catchctl.devices.simulator import SimulatedStation
    from catchctl.runtime.press import PressConfig, run_press

    walls, plant = [], []
    original = SimulatedStation.wait_until
    spent = [0.0]

    def timed(self, t):
        t0 = time.perf_counter()
        original(self, t)
        spent[0] += time.perf_counter() - t0

    SimulatedStation.wait_until = timed  # type: ignore[method-assign]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(repeats):
                spent[0] = 0.0
                t0 = time.perf_counter()
                run_press(PressConfig(material="nano-foam", out=Path(tmp), run_id=f"r{r}"))
                walls.append(time.perf_counter() - t0)
                plant.append(spent[0])
    finally:
        SimulatedStation.wait_until = original  # type: ignore[method-assign]
    wall = statistics.median(walls)
    return {
        "wall_s_median": wall,
        "wall_s_all": walls,
        "real_time_factor": 17.0 / wall,
        "simulator_s_median": statistics.median(plant),
        "everything_but_simulator_s": wall - statistics.median(plant),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    _pin()
    step = control_step()
    loop = loop_overhead()
    e2e = press_end_to_end(args.repeats)
    print("| quantity | value |\n|---|---|")
    for k, v in {**step, **loop, **e2e}.items():
        if isinstance(v, list):
            v = ", ".join(f"{x:.2f}" for x in v)
            print(f"| {k} | {v} |")
        else:
            print(f"| {k} | {v:.3f} |")
    print(f"numpy {np.__version__}, {os.cpu_count()} cores visible, pinned to one")


if __name__ == "__main__":
    main()
