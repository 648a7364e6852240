"""Draw a press report in a process of its own, started when the press starts.

Importing matplotlib (~0.4 s of CPU) and drawing the report (~0.35 s) are most of what a
single ``catchctl press`` process does after its run loop. :class:`ReportWorker` starts
a child Python at once, which imports :mod:`catchctl.analysis.press_report` while the
press runs (on another core, if the machine has one free), then waits for the trace;
:meth:`ReportWorker.render` sends it and returns the PNG bytes — the same bytes
:func:`~catchctl.analysis.press_report.render_press_report` returns in-process.
:meth:`~ReportWorker.submit` and :meth:`~ReportWorker.result` split that call, so that
the press can close its log and write its summary while the child draws.

Nothing is lost if the child cannot help: when it failed to start, died, or does not
answer within :data:`TIMEOUT_S`, :meth:`~ReportWorker.render` draws in this process. The
child runs in a session of its own, so a Ctrl-C or a signal to the press's process group
does not reach it (the press decides what an interrupt does, and still writes the report
after one); it exits when its input closes, so a press killed with -9 leaves no child
behind. A process that has matplotlib imported already (a batch worker forked from the
warm server, ``catchctl.batch.warm``) gains nothing from a child, and a press on a real
device must not share its cores with one while the device's clock runs:
:func:`start_report_worker` then returns a worker that draws in-process.

What is known when the press starts goes to the child at once, as a :class:`ReportPlan`
(the number of taxel maps): while the press runs, the child builds the figure's panels,
titles and labels and renders them once
(:class:`~catchctl.analysis.press_report.ReportFigure`), so that after the run loop only
the data's artists are drawn.

The wire format is private to this module: two pickles in (the plan, then the trace and
the arguments), each after its length as 8 bytes little-endian, and the PNG's length (8
bytes little-endian) and the PNG out.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from catchctl.analysis.press_trace import PressTrace
from catchctl.core.defaults import SAMPLE_TIMES_S

__all__ = ["TIMEOUT_S", "ReportPlan", "ReportWorker", "serve", "start_report_worker"]

Traces = PressTrace | tuple[Sequence[PressTrace], Sequence[str]]

TIMEOUT_S = 120.0
"""How long :meth:`ReportWorker.render` waits for the child before drawing itself, s."""

_CHILD = "from catchctl.analysis.report_worker import serve; serve()"


@dataclass(frozen=True)
class ReportPlan:
    """What the child can prepare before the press's data arrive.

    Attributes
    ----------
    n_maps : int or None
        The single-fingertip report's number of taxel maps (sample times): the child
        builds that figure's static parts. None: nothing to build (several fingertips).
    """

    n_maps: int | None = None


def _render_here(
    trace: Traces,
    title: str,
    theta: Mapping[str, float],
    sample_times: Sequence[float],
    stop_reason: str | None,
    figure: Any = None,
) -> bytes:
    """The PNG; ``figure`` a prepared :class:`~catchctl.analysis.press_report.ReportFigure`
    (used if it fits the request)."""
    from catchctl.analysis.press_report import render_multi_press_report, render_press_report

    if isinstance(trace, tuple):  # several fingertips: (traces, their names)
        traces, names = trace
        return render_multi_press_report(
            traces, names, title, dict(theta), tuple(sample_times), stop_reason
        )
    if figure is not None and figure.n_maps == len(sample_times):
        return figure.draw(trace, title, dict(theta), tuple(sample_times), stop_reason)
    return render_press_report(trace, title, dict(theta), tuple(sample_times), stop_reason)


class ReportWorker:
    """A child process that draws one press report (see the module's docstring).

    Parameters
    ----------
    spawn : bool
        Start the child (True) or draw in this process when asked (False).
    plan : ReportPlan, optional
        What the child prepares while the press runs (default: nothing).
    """

    def __init__(self, spawn: bool = True, plan: ReportPlan | None = None) -> None:
        self._child: subprocess.Popen[bytes] | None = None
        self._request: tuple[Any, ...] | None = None
        if spawn:
            self._child = _start_child()
        if self._child is not None and not _send(self._child, plan, last=False):
            self._child = None

    @property
    def spawned(self) -> bool:
        """True while a child is there to draw the report."""
        return self._child is not None

    def submit(
        self,
        trace: Traces,
        title: str,
        theta: Mapping[str, float],
        sample_times: Sequence[float] = SAMPLE_TIMES_S,
        stop_reason: str | None = None,
    ) -> None:
        """Hand the report to the child and return; :meth:`result` gives its PNG.

        The arguments are those of
        :func:`~catchctl.analysis.press_report.render_press_report`; ``trace`` may also
        be several fingertips' ``(traces, names)``.
        One report per worker: the child exits after it.
        """
        if self._request is not None:
            raise RuntimeError("a ReportWorker draws one report")
        self._request = (trace, title, dict(theta), tuple(sample_times), stop_reason)
        child = self._child
        if child is not None and not _send(child, self._request, last=True):
            self._child = None

    def result(self) -> bytes:
        """The submitted report as PNG bytes, drawn by the child if it could, else here."""
        if self._request is None:
            raise RuntimeError("nothing submitted")
        child, self._child = self._child, None
        if child is not None:
            png = _receive(child)
            if png is not None:
                return png
        return _render_here(*self._request)

    def render(
        self,
        trace: Traces,
        title: str,
        theta: Mapping[str, float],
        sample_times: Sequence[float] = SAMPLE_TIMES_S,
        stop_reason: str | None = None,
    ) -> bytes:
        """The report as PNG bytes: :meth:`submit`, then :meth:`result`."""
        self.submit(trace, title, theta, sample_times, stop_reason)
        return self.result()

    def close(self) -> None:
        """Stop the child if :meth:`render` was never called (e.g. the press failed)."""
        child, self._child = self._child, None
        if child is not None:
            _stop(child)

    def __enter__(self) -> ReportWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_report_worker(plan: ReportPlan | None = None, *, real_time: bool = False) -> ReportWorker:
    """A :class:`ReportWorker` (preparing ``plan``): with a child, unless this process has
    matplotlib already or is itself a report worker's child, or the press runs in
    ``real_time`` (a rig's): the child's import and figure would take CPU from the run
    loop and the drivers while the device's clock runs, for a gain no one waits for."""
    spawn = (
        not real_time
        and "matplotlib" not in sys.modules
        and not os.environ.get("_CATCHCTL_REPORT_CHILD")
    )
    return ReportWorker(spawn=spawn, plan=plan)


def _start_child() -> subprocess.Popen[bytes] | None:
    env = dict(os.environ, _CATCHCTL_REPORT_CHILD="1")
    # the child imports the catchctl this process runs, wherever it was imported from
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    try:
        return subprocess.Popen(
            [sys.executable, "-P", "-c", _CHILD],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env=env,
            start_new_session=True,
        )
    except OSError:
        return None


def _send(child: subprocess.Popen[bytes], message: Any, last: bool) -> bool:
    """Write one message (and close the child's input after the ``last``); False (child
    stopped) on failure."""
    try:
        assert child.stdin is not None
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        child.stdin.write(len(data).to_bytes(8, "little") + data)
        child.stdin.flush()
        if last:
            child.stdin.close()
            child.stdin = None  # closed: communicate() must not flush it
    except (OSError, ValueError, pickle.PicklingError):
        _stop(child)
        return False
    return True


def _receive(child: subprocess.Popen[bytes]) -> bytes | None:
    """The child's PNG, or None if it could not draw (it is stopped then)."""
    try:
        out, _ = child.communicate(timeout=TIMEOUT_S)
    except (OSError, ValueError, subprocess.TimeoutExpired):
        _stop(child)
        return None
    if child.returncode != 0 or len(out) < 8:
        return None
    n = int.from_bytes(out[:8], "little")
    png = out[8:]
    return png if len(png) == n else None


def _stop(child: subprocess.Popen[bytes]) -> None:
    """Close the child's pipes (it exits on end of input), and kill it if it lingers."""
    try:
        if child.stdin is not None and not child.stdin.closed:
            child.stdin.close()
        child.wait(timeout=5.0)
    except (OSError, subprocess.TimeoutExpired):
        child.kill()
        child.wait()
    finally:
        if child.stdout is not None and not child.stdout.closed:
            child.stdout.close()


_END = object()  # the child's input ended before a whole message


def _read_message(stream: Any) -> Any:
    """One length-prefixed pickle from ``stream``, or :data:`_END`."""
    head = stream.read(8)
    if len(head) < 8:
        return _END
    n = int.from_bytes(head, "little")
    data = stream.read(n)
    return _END if len(data) < n else pickle.loads(data)


def _prepare(plan: ReportPlan | None) -> Any:
    """Build (and render once) the figure ``plan`` tells of; the figure, or None."""
    if plan is None or plan.n_maps is None:
        return None
    from catchctl.analysis.press_report import ReportFigure

    figure = ReportFigure(plan.n_maps)
    figure.warm_up()
    return figure


def serve() -> None:
    """The child's side: import the renderer, prepare the plan, read one request, write
    its PNG.

    Exits without output when its input ends before a request (the press stopped first).
    """
    import catchctl.analysis.press_report  # noqa: F401  (the import is the warm-up)

    stream = sys.stdin.buffer
    plan = _read_message(stream)
    if plan is _END:
        return
    figure = _prepare(plan)
    request = _read_message(stream)
    if request is _END:
        return
    png = _render_here(*request, figure=figure)
    sys.stdout.buffer.write(len(png).to_bytes(8, "little") + png)
    sys.stdout.buffer.flush()
    # the press waits for this process to end (``communicate``), and a finalising
    # interpreter with matplotlib loaded takes ~0.2 s more; a worker that has written
    # its one answer has nothing left to flush or close
    os._exit(0)
