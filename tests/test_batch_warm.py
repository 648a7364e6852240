"""The local workers fork from a warmed forkserver: imports and kernels done once."""

from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys

import pytest

from catchctl.batch import warm

# a fresh interpreter: this test process may run a forkserver already (other batch tests)
_PROBE = """
import json, os
from catchctl.batch import warm
from catchctl.batch.runner import WORKER_ENV, _Local
backend = _Local(2)
try:
    states = [backend._pool.submit(warm.inherited).result(timeout=300) for _ in range(2)]
    worker_env = {k: backend._pool.submit(os.getenv, k).result(timeout=60) for k in WORKER_ENV}
finally:
    backend.close()
print(json.dumps({"states": states, "env": os.environ.get(warm.ENV), "parent": os.getpid(),
                  "worker_env": worker_env,
                  "parent_env": {k: os.environ.get(k) for k in WORKER_ENV}}))
"""


@pytest.mark.skipif(
    "forkserver" not in multiprocessing.get_all_start_methods(),
    reason="no forkserver here: the workers are spawned and warm themselves",
)
def test_workers_inherit_the_imports_and_compiled_kernels():
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    res = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=600, check=True,
        env=env,
    )  # fmt: skip
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["env"] is None  # the batch process's environment is left as it was
    # one BLAS thread per worker, as a Dask nanny gives: the same rounding on both backends
    assert out["worker_env"] == {k: "1" for k in out["worker_env"]}
    assert out["parent_env"] == {k: None for k in out["parent_env"]}
    expected = [m for ms in warm.WORKER_MODULES.values() for m in ms]
    for state in out["states"]:
        assert state["pid"] != out["parent"]
        assert state["modules"] == expected
        # the position-in and force-in steps both ran in the server
        assert {"spectral_contact_step", "spectral_source_step"} <= set(state["compiled_kernels"])


def test_importing_the_module_elsewhere_does_nothing():
    code = (
        "import sys; from catchctl.batch import warm;"
        "print(any(m in sys.modules for ms in warm.WORKER_MODULES.values() for m in ms))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "False"
