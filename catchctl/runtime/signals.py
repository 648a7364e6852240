"""SIGTERM and SIGHUP on a standalone press or calibrate: unwind as Ctrl-C does.

By default Python dies of SIGTERM at once: no retract, a log the recorder never closed,
no summary. Inside :func:`terminate_like_interrupt` both signals raise
:class:`~catchctl.errors.Terminated` (a :class:`KeyboardInterrupt`) in the main thread,
so the run loop retracts and records the stop exactly as for Ctrl-C, and the command
exits with 128 + the signal number (143, 129). Only the first signal unwinds; later ones
are noted and ignored, so that a second ``kill`` cannot cut the retract or the writing
of the log short. Inside :func:`deferred_signals` (writing the report and the summary)
a signal is held until the block ends. A signal that arrives while a finalizer runs is
sent again once it has returned (:func:`in_finalizer`, :func:`redeliver`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator
from typing import Any

from catchctl.errors import Terminated

__all__ = [
    "HANDLED",
    "deferred_signals",
    "in_finalizer",
    "redeliver",
    "terminate_like_interrupt",
]

HANDLED = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s)
"""The signals handled like Ctrl-C (SIGHUP does not exist on Windows)."""


class _State:
    active = False
    raised = False
    deferring = 0
    pending: int | None = None


_state = _State()


def _handler(signum: int, frame: Any) -> None:
    if _state.raised or _state.deferring:
        if _state.pending is None and not _state.raised:
            _state.pending = signum
        return
    if in_finalizer(frame):
        redeliver(signum)
        return
    _state.raised = True
    raise Terminated(signum)


def in_finalizer(frame: Any) -> bool:
    """Whether ``frame`` (the code a signal interrupted) runs inside a ``__del__``.

    An exception raised there (llvmlite's finalizers run whenever numba loads a kernel)
    is printed as "Exception ignored" and dropped: a signal handler that raises once
    must not spend its one raise there.
    """
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def redeliver(signum: int, delay_s: float = 0.005) -> None:
    """Send ``signum`` to this process again after ``delay_s`` (past the finalizer)."""
    timer = threading.Timer(delay_s, os.kill, (os.getpid(), signum))
    timer.daemon = True
    timer.start()


def _interrupt(signum: int, frame: Any) -> None:
    """Python's own Ctrl-C (a :class:`KeyboardInterrupt` every time), except inside a
    finalizer, where it would be dropped: there it comes again after the finalizer."""
    if in_finalizer(frame):
        redeliver(signum)
        return
    raise KeyboardInterrupt


@contextlib.contextmanager
def terminate_like_interrupt() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`Terminated` inside the block (main thread only);
    Ctrl-C raises :class:`KeyboardInterrupt` as Python's default handler does, but is
    not lost in a finalizer."""
    if threading.current_thread() is not threading.main_thread() or _state.active:
        yield
        return
    old = {s: signal.signal(s, _handler) for s in HANDLED}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        old[signal.SIGINT] = signal.signal(signal.SIGINT, _interrupt)
    _state.active, _state.raised, _state.deferring, _state.pending = True, False, 0, None
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        _state.active = False


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Hold SIGTERM and SIGHUP while the block runs; raise :class:`Terminated` after it.

    Outside :func:`terminate_like_interrupt` this does nothing.
    """
    if not _state.active:
        yield
        return
    _state.deferring += 1
    try:
        yield
    finally:
        _state.deferring -= 1
    if not _state.deferring and _state.pending is not None:
        signum, _state.pending = _state.pending, None
        _state.raised = True
        raise Terminated(signum)
