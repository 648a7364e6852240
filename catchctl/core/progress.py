"""Progress on stderr: one implementation for press, calibrate, simulate and analyze.

On a terminal a transient rich bar; anywhere else (a batch log, CI) plain timestamped
lines, at most one every few seconds of wall time, so the run is seen to advance without
a live display's control codes. The run engine advances it from station time
(``catchctl.runtime.engine.run_plan``); a command that runs several plans in turn
(calibrate's excitations) starts a segment for each, and the bar counts them all;
analyze counts the logs it has read (:meth:`Progress.advance`). A batch, whose runs go
on in parallel in other processes, shows an overall bar and one per running run
(:class:`RunsProgress`).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Any

__all__ = ["Progress", "ProgressLines", "RunsProgress", "stamp"]


def stamp() -> str:
    """The UTC time of a progress line, ``2026-12-16T15:04:05Z``."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _rich_bar(*columns: Any, auto_refresh: bool = True) -> Any:
    """A transient rich progress display on stderr, started (rich imported only here: a
    process whose stderr is not a terminal never loads it)."""
    from rich.console import Console
    from rich.progress import Progress as RichProgress

    bar = RichProgress(
        *columns, console=Console(stderr=True), transient=True, auto_refresh=auto_refresh
    )
    bar.start()
    return bar


class ProgressLines:
    """Progress as plain timestamped lines, for a stderr that is not a terminal.

    A line at the start, then at most one every ``every_s`` of wall time, and one at the
    end: a batch log or CI sees the run advance without a live display's control codes.
    """

    def __init__(
        self,
        label: str,
        total: float,
        unit: str = "s of station time",
        every_s: float = 5.0,
        echo: Callable[[str], None] | None = None,
    ) -> None:
        self.label, self.total, self.unit, self.every_s = label, total, unit, every_s
        self._echo = echo or _to_stderr
        self._t0 = time.monotonic()
        self._last = -math.inf

    def line(self, text: str) -> None:
        """One timestamped line."""
        self._echo(f"{stamp()} {self.label}: {text}")

    def update(self, done: float, force: bool = False) -> None:
        """Report ``done`` of the total if ``every_s`` has passed since the last line."""
        now = time.monotonic()
        if force or now - self._last >= self.every_s:
            self._last = now
            self.line(f"{done:.4g} of {self.total:.4g} {self.unit} ({now - self._t0:.1f} s wall)")


class Progress:
    """A progress display over ``total`` (station time, s): a bar or lines.

    Parameters
    ----------
    label : str
        What runs (``press nano-foam``).
    total : float
        The station time of all its runs, s.
    unit : str
        What ``total`` counts, for the lines.
    live : bool, optional
        A rich bar (default: when stderr is a terminal), else lines.
    echo : callable, optional
        Where lines go (default: stderr).
    auto_refresh : bool
        The bar redraws itself from a thread; without it, on every update (a refresh
        thread rules out forking worker processes).
    """

    def __init__(
        self,
        label: str,
        total: float,
        unit: str = "s of station time",
        *,
        live: bool | None = None,
        echo: Callable[[str], None] | None = None,
        auto_refresh: bool = True,
    ) -> None:
        self.total = total
        self._base = 0.0
        self._done = 0.0
        self._auto_refresh = auto_refresh
        self._bar: Any = None
        self._lines: ProgressLines | None = None
        if sys.stderr.isatty() if live is None else live:
            self._bar = _rich_bar(auto_refresh=auto_refresh)
            self._task = self._bar.add_task(label, total=total)
        else:
            self._lines = ProgressLines(label, total, unit, echo=echo)
            self._lines.update(0.0, force=True)

    def segment(self, label: str) -> None:
        """A new run starts where the runs before it ended (its station time from 0)."""
        if self._bar is not None:
            self._bar.update(self._task, description=label)
        elif self._lines is not None:
            self._lines.line(f"run {label}")

    def update(self, t: float) -> None:
        """The current run has reached station time ``t``, s."""
        self._done = t
        if self._bar is not None:
            self._bar.update(self._task, completed=self._base + t)
            if not self._auto_refresh:
                self._bar.refresh()
        elif self._lines is not None:
            self._lines.update(self._base + t)

    def advance(self, amount: float = 1.0) -> None:
        """Count ``amount`` more done (a log read, ...)."""
        self.update(self._done + amount)

    def run_ended(self, duration_s: float, stop_reason: str | None = None) -> None:
        """The current run ended at ``duration_s``; the next segment counts on from its
        end (in line mode: one line saying so)."""
        if self._lines is not None:
            self._lines.line(
                f"ended at {duration_s:.4g} s of station time"
                + (f" ({stop_reason})" if stop_reason else "")
            )
        self._base += duration_s

    def note(self, text: str) -> None:
        """A timestamped line (line mode only)."""
        if self._lines is not None:
            self._lines.line(text)

    def close(self) -> None:
        """Take the bar off the terminal (safe twice)."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RunsProgress:
    """Progress of ``total`` runs that go on elsewhere (a batch's worker processes).

    On a live display an overall bar (``batch: 3/37 runs``) and one bar per running run,
    which advances with the wall time against the run's expected wall time (the runs
    report nothing while they run); its lines are printed above the bars. Otherwise each
    line goes to ``echo`` after a timestamp (:func:`stamp`). A run's start and its end
    are one line each, counted: ``[  2/37] start  RUN DETAIL``, ``[  3/37] done   RUN
    DETAIL``.

    Parameters
    ----------
    label : str
        What runs (``batch``), for the overall bar.
    total : int
        The runs to do.
    live : bool
        The live display (a terminal), else lines.
    echo : callable, optional
        Where lines go (default: stderr).
    """

    def __init__(
        self,
        label: str,
        total: int,
        *,
        live: bool,
        echo: Callable[[str], None] | None = None,
    ) -> None:
        self.label, self.total, self.finished = label, total, 0
        out = echo or _to_stderr
        # plain lines (a log file, CI) carry the time they were written
        self._echo = lambda line: out(f"{stamp()} {line}")
        self._bar: Any = None
        self._runs: dict[str, tuple[Any, float, float]] = {}
        if live:
            from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

            self._bar = _rich_bar(
                TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn()
            )
            self._overall = self._bar.add_task(self._counted(), total=max(total, 1))
            console = self._bar.console
            self._echo = lambda line: console.print(line, markup=False, highlight=False)

    def _counted(self) -> str:
        return f"{self.label}: {self.finished}/{self.total} runs"

    def start(self, name: str, detail: str, expected_s: float) -> None:
        """Run ``name`` has started; it is expected to take ``expected_s`` of wall time."""
        self._echo(f"[{self.finished:>3}/{self.total}] start  {name} {detail}")
        if self._bar is not None:
            task = self._bar.add_task(f"  {name}", total=max(expected_s, 0.1))
            self._runs[name] = (task, time.monotonic(), expected_s)

    def end(self, name: str, status: str, detail: str) -> None:
        """Run ``name`` has ended with ``status`` (``done``, ``failed``, ...)."""
        self.finished += 1
        self._echo(f"[{self.finished:>3}/{self.total}] {status:<6} {name} {detail}")
        if self._bar is not None:
            run = self._runs.pop(name, None)
            if run is not None:
                self._bar.remove_task(run[0])
            self._bar.update(self._overall, completed=self.finished, description=self._counted())

    def note(self, line: str) -> None:
        """A line of its own (timestamped when not live)."""
        self._echo(line)

    def tick(self) -> None:
        """Advance the running runs' bars to the wall time they have taken so far."""
        if self._bar is None:
            return
        now = time.monotonic()
        for task, t0, expected in self._runs.values():
            # stop short of full: a run outlasting its estimate is not done
            self._bar.update(task, completed=min(now - t0, 0.99 * max(expected, 0.1)))

    def close(self) -> None:
        """Take the display off the terminal (safe twice)."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
