"""Benchmark of press (issues 4 and 14): one control step, and the 17 s press end to end.

Run from the repository root::

    python bench/bench_press.py [--repeats 3] [--steps 5000] [--no-baseline]

1. One control step on the default grid (nano-foam, the contact-layer reading): the
   field observer's update per 60 Hz frame (its share per 1 kHz step is 60/1000 of it)
   and the rest of a step (planner, admittance filter, backstepping law, rate limit),
   each timed with ``time.perf_counter``. The controller before issue 14 (``BASELINE``,
   read from git with its observer, planner and plant) runs beside it, frame by frame,
   on the same inputs; their depth commands are compared.
2. ``run_press`` of ``catchctl press --material nano-foam`` (17 s simulated, in-process)
   end to end with the MCAP log, the report and the summary: wall time, median of
   ``--repeats`` runs, the real-time factor ``17 s / wall``, and the shares of the
   simulator (its ``wait_until``: the plant at 1 kHz and the sensor model), the
   controller (``on_frame`` + ``step``) and the rest. The "before" press runs the old
   plant in the simulator and the old controller, alternating with the new one.

4. ``--parts``: the press report and the MCAP log, before and after, in one process
   (:func:`report_and_log`): the report of one press drawn by ``analysis/press_report.py``
   as it was at :data:`PARTS_BASE` and as it is (alternating, CPU time, and whether the
   pixels are the same), and the messages of one press written by
   ``recording/writer.py`` at :data:`PARTS_BASE` and now (the calls of a real press
   replayed into both, alternating; CPU time, and whether the messages are the same
   bytes). ``--parts-only`` runs this section alone (about a minute).

3. The run loop's own cost per 1 kHz step (the engine and the press plan, with press's
   subscribers and a 100 Hz log) on a station and a controller that cost nothing: what
   a change to the loop adds or saves, apart from the plant and the controller.

Numerical libraries run on one thread; the process is pinned to one core where allowed.
Medians and IQR; the machine line (date, load average, versions) is printed at the end.
"""

from __future__ import annotations

import os

for _name in (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "NUMBA_NUM_THREADS",
):
    os.environ[_name] = "1"

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from baseline import BASELINE, BaselineError, baseline_modules, load_module  # noqa: E402
from bench_plant import machine_info, pin_to_one_core, summarise  # noqa: E402

__all__ = ["main"]

DEFAULT_OUT = Path(__file__).resolve().parent / "out" / "press.json"
PARTS_BASE = "68991bb"
"""The tree before the report and log changes of issue 14 (2026-12-24)."""
PRESS_S = 17.0
FRAME_S = 1 / 60


def _controllers(versions: dict[str, Any]) -> dict[str, Any]:
    from catchctl.control.gains import AdmittanceGains
    from catchctl.materials import load_catalogue
    from catchctl.model.templates import SphereTip

    foam = load_catalogue().get("nano-foam")
    out = {}
    for name, mod in versions.items():
        ctl = mod.PressController(
            foam.sample.grid(),
            foam.theta,
            SphereTip(),
            AdmittanceGains(0.2, 0.5),
            mod.PressTargets(mod.force_profile("step", 8.0), 8.0, foam.limits.max_depth_mm),
            contact_layer_mm=foam.contact_layer_mm,
        )
        ctl.reset()
        out[name] = ctl
    return out


def control_step(versions: dict[str, Any], frames: int) -> dict[str, Any]:
    """µs per frame (observer) and per step (the rest), every version in turn."""
    ctls = _controllers(versions)
    per_frame = round(FRAME_S / 1e-3)
    obs = {k: np.empty(frames) for k in ctls}
    steps = {k: np.empty(frames * per_frame) for k in ctls}
    commands = {k: np.empty(frames * per_frame) for k in ctls}
    clock = time.perf_counter
    gc.disable()
    try:
        for f in range(frames):
            # a press: the tip goes in at 2 mm/s to 2 mm, the force approaches 8 N
            depth, force = min(2.0, 2.0 * f * FRAME_S), 8.0 * (1 - math.exp(-f / 120))
            for k, c in ctls.items():
                t0 = clock()
                c.on_frame(f * FRAME_S, force, depth)
                obs[k][f] = clock() - t0
                for s in range(per_frame):
                    i = f * per_frame + s
                    t0 = clock()
                    out = c.step(f * FRAME_S + s * 1e-3)
                    steps[k][i] = clock() - t0
                    commands[k][i] = out.command_depth_mm
    finally:
        gc.enable()
    result: dict[str, Any] = {}
    for k in ctls:
        o, s = summarise(obs[k]), summarise(steps[k])
        result[k] = {
            "observer_per_frame": o,
            "step_without_observer": s,
            "control_step_total_us": s["median_us"] + o["median_us"] * FRAME_S / 1e-3 / 1000,
        }
    if "before" in ctls:
        diff = np.abs(commands["before"] - commands["after"]).max()
        result["max_command_difference_mm"] = float(diff)
    return result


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


def _timed(
    cls: type, names: tuple[str, ...], spent: dict[str, float], bucket: str
) -> dict[str, Any]:
    """Wrap methods of ``cls`` so that their wall time adds up in ``spent[bucket]``;
    returns the originals, to be put back."""
    saved = {n: getattr(cls, n) for n in names}

    def wrap(fn: Any) -> Any:
        def inner(self: Any, *a: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(self, *a)
            finally:
                spent[bucket] += time.perf_counter() - t0

        return inner

    for n, fn in saved.items():
        setattr(cls, n, wrap(fn))
    return saved


def press_end_to_end(versions: dict[str, Any], repeats: int) -> dict[str, Any]:
    """Wall time of the default 17 s press with log, report and summary, by share."""
    import catchctl.devices.simulator as simulator
    import catchctl.runtime.press as press
    from catchctl.runtime.press import PressConfig, run_press

    spent = {"simulator": 0.0, "controller": 0.0}

    def timed(cls: type, names: tuple[str, ...], bucket: str) -> dict[str, Any]:
        return _timed(cls, names, spent, bucket)

    original = {"plant": simulator.ViscoelasticPlant, "controller": press.PressController}
    runs: dict[str, dict[str, list[float]]] = {
        k: {"wall": [], "simulator": [], "controller": []} for k in versions
    }
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            for name, (plant_cls, ctl_cls) in versions.items():
                simulator.ViscoelasticPlant = plant_cls
                press.PressController = ctl_cls
                saved_sim = timed(simulator.SimulatedStation, ("wait_until",), "simulator")
                saved_ctl = timed(ctl_cls, ("on_frame", "step"), "controller")
                spent.update(simulator=0.0, controller=0.0)
                try:
                    t0 = time.perf_counter()
                    run_press(PressConfig(material="nano-foam", out=Path(tmp), run_id=f"{name}{r}"))
                    runs[name]["wall"].append(time.perf_counter() - t0)
                finally:
                    for n, fn in saved_sim.items():
                        setattr(simulator.SimulatedStation, n, fn)
                    for n, fn in saved_ctl.items():
                        setattr(ctl_cls, n, fn)
                    simulator.ViscoelasticPlant = original["plant"]
                    press.PressController = original["controller"]
                runs[name]["simulator"].append(spent["simulator"])
                runs[name]["controller"].append(spent["controller"])
    out = {}
    for name, r in runs.items():
        wall = statistics.median(r["wall"])
        sim, ctl = statistics.median(r["simulator"]), statistics.median(r["controller"])
        out[name] = {
            "wall_s_median": wall,
            "wall_s_all": r["wall"],
            "real_time_factor": PRESS_S / wall,
            "simulator_s": sim,
            "controller_s": ctl,
            "rest_s": wall - sim - ctl,
            "loop_real_time_factor": PRESS_S / (sim + ctl),
        }
    return out


def _capture_press(tmp: Path) -> tuple[list[tuple[str, tuple, dict]], Any, Any, Any]:
    """One 17 s press in-process, keeping its report's inputs and its recorder calls."""
    import catchctl.analysis.press_report as report
    from catchctl.recording import writer
    from catchctl.runtime.press import PressConfig, run_press

    calls: list[tuple[str, tuple, dict]] = []
    kept: dict[str, Any] = {}
    saved = {n: getattr(writer.RunRecorder, n) for n in ("__init__", "write_frame", "write")}
    render = report.render_press_report

    def spy(name: str) -> Any:
        def inner(self: Any, *a: Any, **k: Any) -> Any:
            calls.append((name, a, k))
            return saved[name](self, *a, **k)

        return inner

    def keep_report(*a: Any) -> bytes:
        kept["report"] = a
        return render(*a)

    for n in saved:
        setattr(writer.RunRecorder, n, spy(n))
    report.render_press_report = keep_report
    try:
        run_press(PressConfig(material="nano-foam", out=tmp, run_id="capture", progress=False))
    finally:
        for n, fn in saved.items():
            setattr(writer.RunRecorder, n, fn)
        report.render_press_report = render
    return calls, kept["report"], report, writer


def _replay(writer_module: Any, calls: list, path: Path) -> tuple[float, list[bytes]]:
    """CPU seconds to write the captured calls into a new log, and its messages' bytes."""
    from mcap.reader import make_reader

    (_, init_args, init_kw), rest = calls[0], calls[1:]
    path.unlink(missing_ok=True)
    t0 = time.thread_time()
    # the log file is ours, and so is the epoch: both versions stamp the same times
    kw = {**init_kw, "start_ns": 1_800_000_000 * 10**9}
    rec = writer_module.RunRecorder(path, *init_args[1:], **kw)
    for name, a, k in rest:
        getattr(rec, name)(*a, **k)
    rec.close()
    cpu = time.thread_time() - t0
    with path.open("rb") as fh:
        data = [bytes(m.data) for _, _, m in make_reader(fh).iter_messages(log_time_order=False)]
    return cpu, data


def report_and_log(rounds: int) -> dict[str, Any]:
    """The report and the log of one press, :data:`PARTS_BASE` against now (CPU s)."""
    import io

    from PIL import Image

    with tempfile.TemporaryDirectory() as tmp:
        calls, args, new_report, new_writer = _capture_press(Path(tmp))
        old_report = load_module(PARTS_BASE, "catchctl/analysis/press_report.py")
        old_writer = load_module(PARTS_BASE, "catchctl/recording/writer.py")
        cpu: dict[str, list[float]] = {k: [] for k in ("report_before", "report_after",
                                                      "log_before", "log_after")}  # fmt: skip
        pngs: dict[str, bytes] = {}
        logs: dict[str, list[bytes]] = {}
        # each timed call starts from a collected heap: the other version's garbage
        # would otherwise be collected, and billed, inside the next call
        for _ in range(rounds):
            for tag, rep in (("before", old_report), ("after", new_report)):
                gc.collect()
                t0 = time.thread_time()
                pngs[tag] = rep.render_press_report(*args)
                cpu[f"report_{tag}"].append(time.thread_time() - t0)
        for _ in range(rounds):
            for tag, wri in (("before", old_writer), ("after", new_writer)):
                gc.collect()
                c, logs[tag] = _replay(wri, calls, Path(tmp) / f"{tag}.mcap")
                cpu[f"log_{tag}"].append(c)
    pixels = {k: np.asarray(Image.open(io.BytesIO(v))) for k, v in pngs.items()}
    out: dict[str, Any] = {k: statistics.median(v) for k, v in cpu.items()}
    out.update(
        rounds=rounds,
        all=cpu,
        messages=len(logs["after"]),
        same_pixels=bool(np.array_equal(pixels["before"], pixels["after"])),
        png_bytes={k: len(v) for k, v in pngs.items()},
        same_messages=logs["before"] == logs["after"],
    )
    return out


def _parts_markdown(parts: dict[str, Any]) -> str:
    def row(label: str, key: str) -> str:
        b, a = parts[f"{key}_before"], parts[f"{key}_after"]
        return f"| {label} | {b:.3f} | {a:.3f} | {a / b:.2f} |"

    return "\n".join([
        f"| one press's (CPU s, median of {parts['rounds']}) | before ({PARTS_BASE}) | after "
        "| after ÷ before |",
        "|---|---:|---:|---:|",
        row("report PNG (render_press_report)", "report"),
        row(f"MCAP log ({parts['messages']} messages, RunRecorder)", "log"),
        "",
        f"Same pixels: {parts['same_pixels']} (PNG {parts['png_bytes']['before']} → "
        f"{parts['png_bytes']['after']} bytes); same message bytes: {parts['same_messages']}.",
    ])  # fmt: skip


def _markdown(step: dict[str, Any], e2e: dict[str, Any]) -> str:
    lines = [
        "| quantity | " + " | ".join(k for k in step if k in e2e) + " |",
        "|---|" + "---:|" * len([k for k in step if k in e2e]),
    ]
    names = [k for k in step if k in e2e]

    def row(label: str, values: list[str]) -> None:
        lines.append(f"| {label} | " + " | ".join(values) + " |")

    def us(s: dict[str, float]) -> str:
        return f"{s['median_us']:.2f} ({s['q1_us']:.2f}–{s['q3_us']:.2f})"

    row(
        "observer update per frame, µs, median (IQR)",
        [us(step[k]["observer_per_frame"]) for k in names],
    )
    row(
        "rest of a control step, µs, median (IQR)",
        [us(step[k]["step_without_observer"]) for k in names],
    )
    row(
        "control step in all, µs (rest + observer × 60/1000)",
        [f"{step[k]['control_step_total_us']:.2f}" for k in names],
    )
    row("17 s press, wall s (median)", [f"{e2e[k]['wall_s_median']:.2f}" for k in names])
    row("real-time factor", [f"{e2e[k]['real_time_factor']:.1f}×" for k in names])
    row("of which simulator s", [f"{e2e[k]['simulator_s']:.2f}" for k in names])
    row("of which controller s", [f"{e2e[k]['controller_s']:.2f}" for k in names])
    row("of which the rest s (log, report, setup)", [f"{e2e[k]['rest_s']:.2f}" for k in names])
    row(
        "simulator + controller real-time factor",
        [f"{e2e[k]['loop_real_time_factor']:.1f}×" for k in names],
    )
    return "\n".join(lines)  # fmt: skip


def _parts_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--parts", action="store_true", help="also the report and the log")
    parser.add_argument("--parts-only", action="store_true", help="only the report and log")
    parser.add_argument("--parts-rounds", type=int, default=7, help="rounds of --parts")


def _run_parts(args: argparse.Namespace, info: dict[str, Any]) -> None:
    """The ``--parts`` section: print its table; alone, with the machine line and JSON."""
    print("[report and log]", file=sys.stderr, flush=True)
    parts = report_and_log(args.parts_rounds)
    print(_parts_markdown(parts))
    if not args.parts_only:
        return
    info["load_average_end"] = os.getloadavg()
    out = args.out.with_name("press_parts.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": info, "parts": parts}, indent=1) + "\n")
    la0, la1 = info["load_average_start"], info["load_average_end"]
    print(
        f"\nMachine: {info['cpu_model']}, nproc {info['nproc']}, pinned to CPU "
        f"{info['pinned_cpu']}; load average {la0[0]:.1f} → {la1[0]:.1f}; "
        f"catchctl {info['catchctl_revision']}; {info['date_utc']}. Raw: {out}"
    )


def main(argv: list[str] | None = None) -> int:
    """Run, print the table and the machine line, write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="whole presses per version")
    parser.add_argument("--frames", type=int, default=600, help="frames of the control step")
    parser.add_argument("--cpu", type=int, default=None, help="core to pin to (last allowed)")
    parser.add_argument("--no-baseline", action="store_true", help=f"skip {BASELINE}")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON output path")
    _parts_arguments(parser)
    args = parser.parse_args(argv)
    pinned = pin_to_one_core(args.cpu)
    info = machine_info(pinned)
    info["load_average_start"] = os.getloadavg()
    if args.parts or args.parts_only:
        _run_parts(args, info)
        if args.parts_only:
            return 0
    from catchctl.control import press_controller
    from catchctl.model.plant import ViscoelasticPlant

    ctl_versions: dict[str, Any] = {"after": press_controller}
    press_versions: dict[str, Any] = {
        "after": (ViscoelasticPlant, press_controller.PressController)
    }
    if not args.no_baseline:
        try:
            old = baseline_modules()
        except BaselineError as exc:
            sys.exit(f"bench_press: {exc} (run with --no-baseline)")
        ctl_versions = {"before": old["press_controller"], **ctl_versions}
        press_versions = {
            "before": (old["plant"].ViscoelasticPlant, old["press_controller"].PressController),
            **press_versions,
        }
    print("[control step]", file=sys.stderr, flush=True)
    step = control_step(ctl_versions, args.frames)
    print("[17 s press]", file=sys.stderr, flush=True)
    e2e = press_end_to_end(press_versions, args.repeats)
    print("[run loop overhead]", file=sys.stderr, flush=True)
    loop = loop_overhead()
    info["load_average_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps({"machine": info, "control_step": step, "loop": loop, "press": e2e}, indent=1)
        + "\n"
    )
    print(_markdown(step, e2e))
    print(f"\nRun loop alone: {loop['run_loop_overhead_per_step_us']:.2f} µs per step.")
    if "max_command_difference_mm" in step:
        print(f"\nBefore and after commanded depths differ by at most "
              f"{step['max_command_difference_mm']:.1e} mm over the control-step run.")  # fmt: skip
    la0, la1 = info["load_average_start"], info["load_average_end"]
    print(
        f"\nMachine: {info['cpu_model']}, nproc {info['nproc']}, pinned to CPU "
        f"{info['pinned_cpu']}; load average {la0[0]:.1f} at the start, {la1[0]:.1f} at the "
        f"end; Python {info['python']}, numpy {info['numpy']}, numba {info['numba']}; "
        f"catchctl {info['catchctl_revision']}; {info['date_utc']}. Raw numbers: {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
