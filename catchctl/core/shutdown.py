"""A command's process ends without the interpreter's last garbage collection.

When a CPython process exits, after the :mod:`atexit` handlers, the interpreter clears
its modules and runs the garbage collector over what is left. A process that has
stepped a plant holds numba's loaded kernels and llvmlite's objects, scipy, typer and
the run's own arrays, and that last collection walks all of them: on this project's
2-core machine (AMD EPYC, 2026-12-24, load below 1) a ``catchctl press`` process spent
0.42 s between its last :mod:`atexit` handler and its exit, 0.06 s with the heap frozen
first (``bench/bench_exit.py``; docs/benchmarks.md, issue 14's seventh part).

:func:`skip_final_collection` freezes the heap (:func:`gc.freeze`) as the very last
:mod:`atexit` handler. Nothing is lost by it: every other handler has run (the
libraries' own and :class:`tempfile.TemporaryDirectory`'s clean-up), the standard
streams are still flushed by the interpreter, and the objects left
uncollected are those in reference cycles, whose finalizers CPython does not promise to
run at exit anyway. catchctl's files are closed and renamed in place when written
(:mod:`catchctl.core.files`), never by a finalizer.
"""

from __future__ import annotations

import atexit
import gc

__all__ = ["skip_final_collection"]

_registered = False


def skip_final_collection() -> None:
    """Freeze the heap when the process exits, after every other :mod:`atexit` handler.

    Call it first thing in a process's entry point: :mod:`atexit` runs its handlers
    last-registered first, so one registered before any library's runs after them all.
    Calling it again does nothing.
    """
    global _registered
    if not _registered:
        atexit.register(gc.freeze)
        _registered = True
