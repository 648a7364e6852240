"""A run holds BLAS to one thread: the same rounding in the terminal, a batch and a cluster."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS, the one numba's kernels call)
from threadpoolctl import threadpool_info, threadpool_limits

from catchctl.runtime.blas import single_blas_thread


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


@single_blas_thread
def _inside(fail: bool = False) -> list[int]:
    if fail:
        raise RuntimeError("a run that fails")
    return _blas_threads()


def test_a_run_sees_one_blas_thread_in_every_library_and_the_limit_is_lifted_after():
    if not _blas_threads():
        pytest.skip("no BLAS library that threadpoolctl can control")
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        assert _inside() == [1] * len(before)
        assert _blas_threads() == before
        with pytest.raises(RuntimeError):
            _inside(fail=True)
        assert _blas_threads() == before


def test_a_product_gives_the_same_bits_whatever_the_limit_outside():
    rng = np.random.default_rng(3)
    a, x = rng.standard_normal((400, 3000)), rng.standard_normal(3000)

    @single_blas_thread
    def product() -> np.ndarray:
        return a @ x

    with threadpool_limits(limits=1, user_api="blas"):
        one = product()
    with threadpool_limits(limits=2, user_api="blas"):
        two = product()
    assert np.array_equal(one, two)
