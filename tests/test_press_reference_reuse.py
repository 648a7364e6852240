"""press's per-frame reference (catchctl/runtime/press.py, ``_Trace``): a target held
from one frame to the next reuses the last plan, and what is kept equals planning every
frame afresh."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from catchctl.runtime.press import _Trace
from catchctl.sensing.layout import load_m2826_layout


class _Planner:
    def __init__(self, n: int) -> None:
        self.calls = 0
        self.n = n

    def plan(self, force: float) -> SimpleNamespace:
        self.calls += 1
        face = np.full((4, 4), 0.01 * force)
        contact = face > 0.05
        return SimpleNamespace(face=face, face_traction=2 * face, contact=contact, depth_mm=force)


class _Sensor:
    threshold_n = 0.05
    grid = SimpleNamespace(mask=np.ones((4, 4), dtype=bool), cell_area=0.25)

    def __init__(self, n: int) -> None:
        self.n = n

    def taxel_forces(self, t: np.ndarray) -> np.ndarray:
        return np.full(self.n, t.sum() / 16)

    def taxel_displacements(self, phi: np.ndarray) -> np.ndarray:
        return np.full(self.n, phi.mean())


def _trace(profile) -> tuple[_Trace, _Planner]:
    layout = load_m2826_layout()
    planner = _Planner(layout.count)
    controller = SimpleNamespace(targets=SimpleNamespace(profile=profile), planner=planner)
    return _Trace(layout, controller, _Sensor(layout.count)), planner  # type: ignore[arg-type]


def test_a_held_target_reuses_the_plan_and_keeps_the_same_reference():
    times = np.arange(40) / 60.0
    ramp = lambda t: min(8.0, 20.0 * t)  # noqa: E731 - a step profile's ramp and plateau
    held, planner = _trace(ramp)
    for t in times:
        held.on_frame(SimpleNamespace(t=float(t)))
    distinct = len({ramp(t) for t in times})
    assert planner.calls == distinct < times.size
    for k, t in enumerate(times):  # a fresh trace per frame: planned from scratch
        fresh, _ = _trace(ramp)
        fresh.on_frame(SimpleNamespace(t=float(t)))
        (a, b) = held.reference[k], fresh.reference[0]
        assert a[0] == b[0] and a[3] == b[3]
        for x, y in zip(a[1:3] + a[4:], b[1:3] + b[4:], strict=True):
            np.testing.assert_array_equal(x, y)
