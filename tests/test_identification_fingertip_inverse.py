"""The inverse of the fingertip's linear dynamics (identification/fingertip_inverse.py).

References independent of the inverse: the simulator's own fingertip model driven
forward (its inverse must give back what went in), the creep's closed-form step response
as a continuous LTI system, and a Monte Carlo of unmixed white noise.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from catchctl.identification.fingertip_inverse import FingertipInverse
from catchctl.sensing.fingertip import Fingertip
from catchctl.sensing.layout import load_m2826_layout
from catchctl.sensing.presets import load_fingertip

LAYOUT = load_m2826_layout()


def _linear_only(**change):
    """px6ax-realistic's creep and crosstalk, without its noise and nonlinear stage."""
    tip = load_fingertip("px6ax-realistic")
    quiet = {
        "noise_n": 0.0,
        "quantum_n": 0.0,
        "offset_mean_n": 0.0,
        "offset_sd_n": 0.0,
        "drift_n_per_sqrt_s": 0.0,
        "saturation_n": math.inf,
    }
    return dataclasses.replace(tip, **{**quiet, **change})


def _read_through(tip, times, forces):
    """Tared readings of the simulator's fingertip model at the sampling instants."""
    ft = Fingertip(tip, LAYOUT)
    ft.power_up_and_tare(None)
    prev, out = 0.0, []
    for t, f in zip(times, forces, strict=True):
        out.append(ft.read(f, t - prev))
        prev = t
    return np.array(out)


def _loads(seed, frames=300, rate=60.0, jitter_s=0.001):
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / rate + np.r_[0.0, rng.normal(0.0, jitter_s, frames - 1)]
    shape = rng.uniform(0.0, 1.0, LAYOUT.count)
    # smooth, from rest: a run starts at rest
    f = (0.5 - 0.5 * np.cos(2 * np.pi * 1.3 * t))[:, None] * shape[None, :]
    return t, f


def test_the_inverse_gives_back_the_forces_the_fingertip_model_read():
    """Creep and crosstalk, jittered sampling instants: exact to rounding."""
    tip = _linear_only()
    t, f = _loads(1)
    readings = _read_through(tip, t, f)
    assert np.abs(readings - f).max() > 0.05  # the effects are not small
    got = FingertipInverse(tip, LAYOUT).forces(t, readings)
    np.testing.assert_allclose(got, f, rtol=0, atol=1e-12)


def test_dropped_frames_cost_a_second_order_error():
    """A lost frame still stepped the skin's lag; taking its force on the line between its
    neighbours leaves an error that falls ~4× per halving of the frame period."""
    tip = _linear_only()
    errors = []
    for rate in (60.0, 120.0):
        t, f = _loads(2, frames=int(5 * rate), rate=rate, jitter_s=0.0)
        readings = _read_through(dataclasses.replace(tip, rate_hz=rate), t, f)
        keep = np.random.default_rng(3).random(t.size) > 0.1
        keep[0] = True
        inverse = FingertipInverse(dataclasses.replace(tip, rate_hz=rate), LAYOUT)
        got = inverse.forces(t[keep], readings[keep])
        errors.append(np.abs(got - f[keep]).max())
    assert errors[0] < 1e-3 * f.max()
    assert errors[0] / errors[1] > 3.0, errors


def test_the_creep_inverse_has_the_continuous_step_response():
    """H(s) = (1 − β) + β/(1 + τs), so a unit step of the skin's output needs the force
    H⁻¹ step = 1 + β/(1 − β) · exp(−t/((1 − β)τ)); sampled at 10 kHz the exact
    discrete recursion agrees to O(Δt)."""
    tip = _linear_only(crosstalk=0.0, rate_hz=10_000.0, latency_s=0.0, jitter_s=0.0)
    beta, tau = tip.creep_fraction, tip.creep_tau_s
    t = np.arange(0, 20_000) / tip.rate_hz
    skin = np.ones((t.size, 1))
    skin[0] = 0.0
    got = FingertipInverse(tip, LAYOUT).decreep(t, skin)[1:, 0]
    want = 1.0 + beta / (1.0 - beta) * np.exp(-t[1:] / ((1.0 - beta) * tau))
    np.testing.assert_allclose(got, want, atol=5e-4)


def test_noise_gain_is_the_variance_ratio_of_unmixed_white_noise():
    tip = _linear_only(creep_fraction=0.0)
    inverse = FingertipInverse(tip, LAYOUT)
    noise = np.random.default_rng(4).normal(0.0, 1.0, (20_000, LAYOUT.count))
    measured = inverse.unmix(noise).var(axis=0).mean()
    assert measured == pytest.approx(inverse.noise_gain(), rel=0.02)
    assert inverse.noise_gain() > 1.1  # the 2 % crosstalk's unmixing is not free


def test_a_fingertip_without_dynamics_is_left_alone():
    tip = load_fingertip("white-noise")
    inverse = FingertipInverse(tip, LAYOUT)
    assert not inverse.active and inverse.noise_gain() == 1.0
