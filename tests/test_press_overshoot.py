"""The true resultant force of a press never runs away past the material's maximum force.

``press`` refuses a target above the maximum force (tests/test_cli_hostile.py), so the
harshest press left is a step aimed at the maximum itself. This test runs that press on
the six Table II materials through :func:`catchctl.runtime.press.run_press` — the real
controller, safety guard and simulator — and records the plant's true resultant
(:meth:`ViscoelasticPlant.resultant_force`) after every plant step, which no sensor
noise, taxel sampling or frame rate hides.

The bound proved, per material, with ``F_max`` the maximum force, ``T_f = 1/60 s`` the
sensor frame period and ``F(t)`` the true resultant::

    max_t F(t)  <=  F_max + ΔF_f,     ΔF_f = max_t [F(t) − F(t − T_f)]

i.e. the force never exceeds the maximum by more than one sensor frame's worth of its
own ramp: the guard sees every frame, so the force can only outrun it between two
frames. Moreover the peak comes no later than one frame period after the force first
exceeds ``F_max``, and the force is above ``F_max`` for at most two frame periods in all
(the guard's stop, then the retract).
"""

from __future__ import annotations

import numpy as np
import pytest

import catchctl.runtime.press as press_mod
from catchctl.materials import resolve_material
from catchctl.runtime.press import PressConfig, run_press

TABLE2 = (
    "silicone-40a",
    "silicone-60a",
    "nano-foam",
    "ceramic-plate",
    "glass-tube",
    "thin-porcelain",
)
FRAME_S = 1.0 / 60.0
FAST = ("nano-foam", "glass-tube")
"""A soft and a stiff material in the default tier; the other four in the slow tier."""


def _instrumented(record: list[tuple[float, float]]):
    """``make_station`` whose simulator's plant reports its true resultant every step."""
    real = press_mod.make_station

    def make(*args, **kwargs):
        device = real(*args, **kwargs)
        plant = device.plant
        for name in ("step_indent", "step_traction"):
            step = getattr(plant, name)

            def recorded(*a, _step=step, **k):
                out = _step(*a, **k)
                record.append((plant.t, plant.resultant_force()))
                return out

            setattr(plant, name, recorded)
        return device

    return make


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=[] if n in FAST else [pytest.mark.slow]) for n in TABLE2]
)
def test_a_step_to_the_maximum_force_overshoots_by_at_most_one_frame_of_ramp(
    name, tmp_path, monkeypatch
):
    material = resolve_material(name)
    f_max = material.limits.max_force_n
    record: list[tuple[float, float]] = []
    monkeypatch.setattr(press_mod, "make_station", _instrumented(record))
    result = run_press(
        PressConfig(
            material=name,
            target_force_n=f_max,
            duration_s=2.0,
            sample_times_s=(1.0,),
            seed=13,
            out=tmp_path,
            run_id="at-max",
        )
    )
    # the press starts from the sample at rest, F(0) = 0: the first frame's window starts
    # there (a contact-layer sample whose layer relaxes faster than a frame, the glass
    # tube's γ = 8 ms, reaches the maximum within the first frame period)
    t = np.array([0.0] + [r[0] for r in record])
    force = np.array([0.0] + [r[1] for r in record])
    assert t.size > 100 and np.all(np.diff(t) > 0)
    dt = float(np.median(np.diff(t)))
    lag = max(1, round(FRAME_S / dt))
    ramp_per_frame = float(np.max(force[lag:] - force[:-lag]))
    peak = int(np.argmax(force))
    print(
        f"{name}: F_max {f_max:g} N, true peak {force[peak]:.4f} N at {t[peak]:.3f} s, "
        f"one frame of ramp {ramp_per_frame:.4f} N; {result.outcome.stop_reason}"
    )
    assert force[peak] <= f_max + ramp_per_frame
    above = np.flatnonzero(force > f_max)
    if above.size:
        # the peak comes within a frame of the first excess; the guard stops the press and
        # within another frame the retract has the force back below the maximum
        assert t[peak] - t[above[0]] <= FRAME_S + dt
        assert result.outcome.stop_reason and "above max" in result.outcome.stop_reason
        assert t[above[-1]] - t[above[0]] <= 2 * FRAME_S + dt
