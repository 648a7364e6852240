"""One BLAS thread for a run, wherever it runs.

OpenBLAS splits a large enough product over its threads, and a sum split differently
rounds differently: the same press run in a process with two BLAS threads and in a batch
worker with one (a Dask nanny gives its workers one, and so does the local backend,
``catchctl.batch.runner.WORKER_ENV``) differed in the plant's true force by ~1e-14 N. A
run therefore holds every BLAS library in the process (numpy's, and scipy's, which numba's
kernels call) to one thread while it runs: the same numbers in the terminal, in a batch
and on a cluster, and on this project's 2-core machines a press also spends ~17 % less CPU
than with two threads competing for the cores (docs/benchmarks.md).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from threadpoolctl import threadpool_limits

__all__ = ["single_blas_thread"]

F = TypeVar("F", bound=Callable[..., object])


def single_blas_thread(func: F) -> F:
    """Decorate ``func`` to run with every loaded BLAS library held to one thread (the
    limits in force before are restored after, also on an exception)."""
    return threadpool_limits.wrap(limits=1, user_api="blas")(func)
