"""The press loop: the press controller's plan run by the engine at 1 kHz.

Multi-rate: every control step reads the newest sensor frame if one arrived (60 Hz on
the fingertip), lets the controller compute a command, sends it, and advances the
station to the next step (the simulator integrates its plant there, a real rig sleeps).
The plan is :func:`~catchctl.runtime.plans.press_plan`; staging, the safety stop,
Ctrl-C, the retract and the subscribers are the engine's (:mod:`catchctl.runtime.engine`),
the same as for every other run.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from catchctl.control.press_controller import ControlOutput, PressController
from catchctl.core.defaults import CONTROL_DT_S
from catchctl.core.frames import SensorFrame
from catchctl.devices.protocol import Station
from catchctl.runtime.engine import RunOutcome, run_plan
from catchctl.runtime.plans import press_plan

__all__ = ["Subscriber", "run_press_loop"]


class Subscriber(Protocol):
    """Something that watches a press: every hook is optional."""

    def on_frame(self, frame: SensorFrame) -> None:
        """A new sensor frame."""

    def on_control(self, output: ControlOutput) -> None:
        """A control step's output (the command that was sent)."""

    def on_end(self, outcome: RunOutcome) -> None:
        """The run ended (always called)."""


def run_press_loop(
    station: Station,
    controller: PressController,
    duration_s: float,
    subscribers: Sequence[Any] = (),
    control_dt_s: float = CONTROL_DT_S,
    *,
    record_every: int = 1,
    recorder: Any = None,
    progress: Any = None,
) -> RunOutcome:
    """Run ``controller`` on ``station`` for ``duration_s`` of station time.

    The station is staged here and always stopped (retract) and unstaged, whatever
    happens; a :class:`SafetyStop`, a device error or Ctrl-C becomes the outcome's
    ``stop_reason`` instead of propagating, after a short stretch of frames has been
    recorded. Errors that are bugs propagate after the station is stopped. Subscribers'
    ``on_control`` sees every ``record_every``-th step's output (steps 0, n, 2n, ...);
    frames go to ``recorder`` and progress to ``progress`` (engine.run_plan).

    Raises
    ------
    InputError
        A duration that is not a finite number > 0 (nothing was started).
    """
    plan = press_plan(controller, duration_s, control_dt_s, record_every)
    return run_plan(plan, station, subscribers=subscribers, recorder=recorder, progress=progress)
