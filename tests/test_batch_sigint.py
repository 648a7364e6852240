"""A batch worker's Ctrl-C (batch/tasks.py): one interrupt per run, never lost in a finalizer.

The handler is called directly with the frame a signal would have interrupted; sending
the signal again is replaced by a recorder, so nothing here signals the test process.
"""

from __future__ import annotations

import signal
import sys

import pytest

from catchctl.batch import tasks
from catchctl.runtime.signals import in_finalizer


@pytest.fixture
def redelivered(monkeypatch):
    sent: list[int] = []
    monkeypatch.setattr(tasks, "redeliver", lambda signum: sent.append(signum))
    return sent


def test_a_worker_between_runs_ignores_it(redelivered):
    assert tasks._on_sigint(signal.SIGINT, sys._getframe()) is None
    assert redelivered == []


def test_a_run_gets_one_interrupt(redelivered):
    with tasks._running():
        with pytest.raises(KeyboardInterrupt):
            tasks._on_sigint(signal.SIGINT, sys._getframe())
        tasks._on_sigint(signal.SIGINT, sys._getframe())  # a second one: the retract goes on
    assert redelivered == []


def test_an_interrupt_inside_a_finalizer_comes_again_after_it(redelivered):
    seen: list[str] = []

    class Finalized:
        def __del__(self):
            try:
                tasks._on_sigint(signal.SIGINT, sys._getframe())
                seen.append("returned")
            except KeyboardInterrupt:  # would be printed as "Exception ignored", and lost
                seen.append("raised")

    with tasks._running():
        obj = Finalized()
        del obj
        assert seen == ["returned"]
        assert redelivered == [signal.SIGINT]
        # the signal sent again arrives outside the finalizer: now the run stops
        with pytest.raises(KeyboardInterrupt):
            tasks._on_sigint(signal.SIGINT, sys._getframe())


def test_the_finalizer_check_looks_up_the_whole_stack():
    def inner():
        return in_finalizer(sys._getframe())

    class Finalized:
        result = None

        def __del__(self):
            Finalized.result = inner()

    obj = Finalized()
    del obj
    assert Finalized.result is True
    assert inner() is False
