"""Run plans: what a press, an excitation and an open-loop program do, as messages.

A plan is a generator of :class:`Msg` (in the manner of bluesky's plans): it says *stage
the station, read a frame, move, record, wait until t, unstage*, and the run engine
(:func:`~catchctl.runtime.engine.run_plan`) carries each message out on a station and
sends the answer back (the frame for ``read``, None otherwise). A plan touches no
station, clock or file, so it can be run without one and read as a list of messages::

    gen = excitation_plan([1.0, 2.0], control_dt_s=1e-3)
    msg = next(gen)                 # Msg('stage')
    msg = gen.send(None)            # Msg('read'): send back a frame or None
    ...

The engine owns what every run shares: the safety guard, interrupts, progress and the
end of the log. Messages (``Msg.command``, ``Msg.args``):

``stage``
    Stage the station (the engine stops and unstages it whatever happens).
``read``
    Read the station's newest sensor frame; the answer is the frame or None.
``record``
    Hand data to the subscribers: ``(stream, *values)`` calls ``on_<stream>(*values)``
    on each (``frame``, ``control``, ``command``).
``move``
    Send a :class:`~catchctl.core.commands.DepthCommand` or ``ForceCommand``.
``wait``
    Advance the station to time ``t`` (the simulator integrates, a rig sleeps).
``unstage``
    Stop (retract) and unstage the station: the plan has ended normally.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Iterable, Sequence
from typing import Any

from catchctl.core.commands import DepthCommand, ForceCommand
from catchctl.core.defaults import CONTROL_DT_S
from catchctl.core.frames import SensorFrame
from catchctl.errors import InputError

__all__ = [
    "MOVE",
    "READ",
    "RECORD",
    "STAGE",
    "UNSTAGE",
    "WAIT",
    "Msg",
    "Plan",
    "excitation_plan",
    "messages",
    "multi_press_plan",
    "open_loop_plan",
    "plan_steps",
    "press_plan",
]

STAGE, READ, RECORD, MOVE, WAIT, UNSTAGE = "stage", "read", "record", "move", "wait", "unstage"


class Msg(tuple):
    """One instruction of a plan: ``Msg(command, *args)``.

    A plain tuple ``(command, *args)`` is the same message: the built-in plans yield plain
    tuples inside their 1 kHz loops (a ``Msg`` costs twice a tuple to build, ~0.1 µs, three
    times a step), and a plain tuple compares equal to the ``Msg`` it stands for.
    """

    __slots__ = ()

    def __new__(cls, command: str, *args: Any) -> Msg:
        return tuple.__new__(cls, (command, *args))

    @property
    def command(self) -> str:
        """``stage``, ``read``, ``record``, ``move``, ``wait`` or ``unstage``."""
        return self[0]

    @property
    def args(self) -> tuple[Any, ...]:
        """The command's arguments."""
        return tuple(self[1:])

    def __repr__(self) -> str:
        return f"Msg({', '.join(repr(x) for x in self)})"


#: A plan: yields messages (or plain tuples), receives each message's answer (a frame
#: for ``read``, else None).
Plan = Generator[Any, Any, None]

_STAGE, _READ, _UNSTAGE = Msg(STAGE), Msg(READ), Msg(UNSTAGE)


def plan_steps(duration_s: float, control_dt_s: float = CONTROL_DT_S) -> int:
    """The number of control steps in ``duration_s``.

    Raises
    ------
    InputError
        A duration that is not a finite number > 0 (checked when the plan is made, before
        anything is staged).
    """
    if not math.isfinite(duration_s) or duration_s <= 0:
        raise InputError(f"duration must be > 0 s, got {duration_s!r}")
    return round(duration_s / control_dt_s)


def press_plan(
    controller: Any,
    duration_s: float,
    control_dt_s: float = CONTROL_DT_S,
    record_every: int = 1,
) -> Plan:
    """The closed-loop press: every step feeds the newest frame to ``controller``, sends
    its depth command; every ``record_every``-th step records its output.

    Parameters
    ----------
    controller : PressController
        Anything with ``reset()``, ``on_frame(t, force, depth)`` and ``step(t)`` returning
        a :class:`~catchctl.control.press_controller.ControlOutput`.
    duration_s : float
        Station time to run, s.
    control_dt_s : float
        Control step, s.
    record_every : int
        Record the controller's output at steps 0, n, 2n, ... (press logs it at 100 Hz:
        recording only those spares the 1 kHz loop a message per step).
    """
    return _closed_loop(
        controller,
        duration_s,
        control_dt_s,
        record_every,
        feed=lambda f: controller.on_frame(f.t, f.resultant_force, f.ee_depth),
        command=lambda out: DepthCommand(out.command_depth_mm),
    )


def multi_press_plan(
    controller: Any,
    duration_s: float,
    control_dt_s: float = CONTROL_DT_S,
    record_every: int = 1,
) -> Plan:
    """The closed-loop press of N fingertips: :func:`press_plan` with a board frame in
    (``controller.on_frame(frame)``) and one depth command per fingertip out (``move``
    with a tuple of :class:`DepthCommand`; ``controller.step(t)`` returns one
    :class:`~catchctl.control.press_controller.ControlOutput` per fingertip).
    """
    return _closed_loop(
        controller,
        duration_s,
        control_dt_s,
        record_every,
        feed=controller.on_frame,
        command=lambda outs: tuple(DepthCommand(o.command_depth_mm) for o in outs),
    )


def _closed_loop(
    controller: Any,
    duration_s: float,
    control_dt_s: float,
    record_every: int,
    feed: Callable[[Any], None],
    command: Callable[[Any], Any],
) -> Plan:
    """The press plans' checks (made when the plan is made), then their steps."""
    if record_every < 1:
        raise InputError(f"record_every must be >= 1, got {record_every!r}")
    steps = plan_steps(duration_s, control_dt_s)
    return _closed_loop_steps(controller, steps, control_dt_s, record_every, feed, command)


def _closed_loop_steps(
    controller: Any,
    steps: int,
    control_dt_s: float,
    record_every: int,
    feed: Callable[[Any], None],
    command: Callable[[Any], Any],
) -> Plan:
    """Every step: the newest frame to ``feed``, the controller's output through
    ``command`` to the station, every ``record_every``-th output recorded."""
    yield _STAGE
    controller.reset()
    for k in range(steps):
        frame = yield _READ
        if frame is not None:
            feed(frame)
            yield (RECORD, "frame", frame)
        t_next = (k + 1) * control_dt_s
        out = controller.step(t_next)
        yield (MOVE, command(out))
        if not k % record_every:
            yield (RECORD, "control", out)
        yield (WAIT, t_next)
    yield from _last_frame()
    yield _UNSTAGE


def excitation_plan(forces: Sequence[float], control_dt_s: float = CONTROL_DT_S) -> Plan:
    """A force program, one :class:`ForceCommand` per step (calibrate's excitations).

    Parameters
    ----------
    forces : sequence of float
        The force of each step, N (``program.force`` at the end of each step).
    control_dt_s : float
        Control step, s.
    """
    return _excitation(forces, control_dt_s)


def _excitation(forces: Sequence[float], control_dt_s: float) -> Plan:
    yield _STAGE
    for k, force in enumerate(forces):
        yield from _read_and_record()
        cmd = ForceCommand(float(force))
        yield (MOVE, cmd)
        yield (RECORD, "command", k * control_dt_s, cmd)
        yield (WAIT, (k + 1) * control_dt_s)
    yield from _last_frame()
    yield _UNSTAGE


def open_loop_plan(
    program: Callable[[float], DepthCommand | ForceCommand],
    duration_s: float,
    control_dt_s: float = CONTROL_DT_S,
) -> Plan:
    """``program(t)`` commanded every step, whatever the frames say (``catchctl simulate``)."""
    return _open_loop(program, plan_steps(duration_s, control_dt_s), control_dt_s)


def _open_loop(
    program: Callable[[float], DepthCommand | ForceCommand], steps: int, control_dt_s: float
) -> Plan:
    yield _STAGE
    for k in range(steps):
        yield from _read_and_record()
        # t + dt, not (k + 1) dt: the program sees the times it always saw, to the bit
        t_next = k * control_dt_s + control_dt_s
        yield (MOVE, program(t_next))
        yield (WAIT, t_next)
    yield from _last_frame()
    yield _UNSTAGE


def _read_and_record() -> Generator[Any, Any, SensorFrame | None]:
    frame = yield _READ
    if frame is not None:
        yield (RECORD, "frame", frame)
    return frame


def _last_frame() -> Generator[Any, Any, None]:
    """The frame that arrived during the last step."""
    yield from _read_and_record()


def messages(plan: Plan, answers: Iterable[Any] | Callable[[Msg], Any] = ()) -> list[Msg]:
    """Every message of ``plan``, answering ``read`` from ``answers`` (None when they run
    out) and every other message with None: a plan read without a station."""
    answer = answers if callable(answers) else _answers(iter(answers))
    out: list[Msg] = []
    try:
        msg = next(plan)
        while True:
            msg = Msg(*msg)
            out.append(msg)
            msg = plan.send(answer(msg) if msg.command == READ else None)
    except StopIteration:
        pass
    return out


def _answers(it: Any) -> Callable[[Msg], Any]:
    return lambda msg: next(it, None)
