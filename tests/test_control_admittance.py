"""Admittance gains and filter: analytic responses, frequency response, passivity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import eigvals

from catchctl.control.admittance import AdmittanceFilter
from catchctl.control.gains import AdmittanceGains, inner_loop_coefficients, parse_gains
from catchctl.errors import GainError, InputError

A1, A2 = 0.8, 0.3  # mm/(N s), mm/N
GAINS = AdmittanceGains(0.5, 0.2)  # pole p = 2.5 1/s; G(0) = 1.6, G(inf) = 1.5 mm/N


def analytic_step(t, a1, a2, l1, l2):
    """Inverse Laplace of G(s)/s."""
    return a1 / l1 + (a2 / l2 - a1 / l1) * np.exp(-l1 / l2 * t)


def analytic_ramp(t, a1, a2, l1, l2):
    """Inverse Laplace of G(s)/s², by partial fractions of (a1 + a2 s)/(s²(λ1 + λ2 s))."""
    p = l1 / l2
    return a1 / l1 * t + (a2 / l1 - a1 / (l1 * p)) * (1 - np.exp(-p * t))


def assert_close_to_scale(y, ref):
    # 1e-12 relative to the response's scale: the recursion builds E^k, whose rounding
    # grows like k·eps, so a transient that has decayed 100-fold is not matched to 1e-12
    # of its own (tiny) value.
    np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-12 * abs(ref).max())


def run(filt, u):
    filt.reset()
    return np.array([filt.step(v) for v in u])


@pytest.mark.parametrize("gains", [GAINS, AdmittanceGains(3.0, 0.9), AdmittanceGains(0.01, 0.05)])
@pytest.mark.parametrize("a1,a2", [(A1, A2), (2.0, 0.01), (0.05, 1.0)])
def test_zoh_step_response_is_exact(gains, a1, a2):
    dt = 1e-3
    t = dt * np.arange(3000)
    y = run(AdmittanceFilter(a1, a2, gains, dt, hold="zoh"), np.ones_like(t))
    ref = analytic_step(t, a1, a2, gains.lambda1, gains.lambda2)
    assert_close_to_scale(y, ref)


@pytest.mark.parametrize("gains", [GAINS, AdmittanceGains(3.0, 0.9), AdmittanceGains(0.01, 0.05)])
@pytest.mark.parametrize("a1,a2", [(A1, A2), (2.0, 0.01), (0.05, 1.0)])
def test_foh_step_and_ramp_responses_are_exact(gains, a1, a2):
    # A ramp is piecewise linear, so FOH must reproduce it exactly; a step (constant from
    # the first sample on, at rest before) too.
    dt = 1e-3
    t = dt * np.arange(3000)
    filt = AdmittanceFilter(a1, a2, gains, dt, hold="foh")
    l1, l2 = gains.lambda1, gains.lambda2
    assert_close_to_scale(run(filt, np.ones_like(t)), analytic_step(t, a1, a2, l1, l2))
    assert_close_to_scale(run(filt, t), analytic_ramp(t, a1, a2, l1, l2))


def test_zoh_is_not_exact_for_a_ramp():
    # Guards the previous test: the two holds really differ.
    dt = 1e-2
    t = dt * np.arange(500)
    y = run(AdmittanceFilter(A1, A2, GAINS, dt, hold="zoh"), t)
    ref = analytic_ramp(t, A1, A2, GAINS.lambda1, GAINS.lambda2)
    assert abs(y - ref).max() > 1e-4


def sinusoid_gain_error(hold, dt, omega):
    """|H_fit − G(jω)|/|G(jω)| from a least-squares fit of the steady-state output."""
    t = dt * np.arange(round(40.0 / dt))  # 100 filter time constants
    y = run(AdmittanceFilter(A1, A2, GAINS, dt, hold=hold), np.sin(omega * t))
    late = t > 20.0
    basis = np.column_stack([np.sin(omega * t[late]), np.cos(omega * t[late])])
    (cs, cc), *_ = np.linalg.lstsq(basis, y[late], rcond=None)
    fitted = complex(cs, cc)  # y = Re(H e^{jωt})/j-form: A sin + B cos = Im(H e^{jωt})
    s = 1j * omega
    exact = (A1 + A2 * s) / (GAINS.lambda1 + GAINS.lambda2 * s)
    return abs(fitted - exact) / abs(exact), fitted, exact


@pytest.mark.parametrize("hold,order", [("zoh", 1.0), ("foh", 2.0)])
def test_sinusoid_steady_state_converges_at_the_hold_order(hold, order):
    omega = 2.0
    dts = [0.04, 0.02, 0.01, 0.005]
    errs = [sinusoid_gain_error(hold, dt, omega)[0] for dt in dts]
    rate = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert rate == pytest.approx(order, abs=0.15)
    _, fitted, exact = sinusoid_gain_error(hold, 1e-3, omega)
    tol = 1e-4 if hold == "zoh" else 1e-7
    assert abs(fitted) == pytest.approx(abs(exact), rel=tol)
    assert np.angle(fitted) == pytest.approx(np.angle(exact), abs=tol)


positive = st.floats(1e-3, 1e3)
valid_l2 = st.floats(1e-3, 0.999)


@settings(max_examples=200, deadline=None, database=None)
@given(a1=positive, a2=positive, l1=positive, l2=valid_l2, omega=st.floats(0.0, 1e4))
def test_realisation_is_positive_real(a1, a2, l1, l2, omega):
    filt = AdmittanceFilter(a1, a2, AdmittanceGains(l1, l2), 1e-3)
    g = filt.transfer(1j * omega)
    paper_re = (a1 * l1 + a2 * l2 * omega**2) / (l1**2 + l2**2 * omega**2)  # paper, Sec. V
    # Feedthrough + lag cancel where a1/λ1 << a2/λ2: compare on the scale of the parts.
    scale = a1 / l1 + a2 / l2
    assert g.real == pytest.approx(paper_re, rel=1e-9, abs=1e-13 * scale)
    direct = (a1 + a2 * 1j * omega) / (l1 + l2 * 1j * omega)
    assert abs(g - direct) <= 1e-9 * abs(direct) + 1e-13 * scale
    assert g.real > 0


def discrete_response(filt, z):
    return filt.feedthrough + (filt._b_prev + filt._b_new * z) / (z - filt._decay)


@settings(max_examples=200, deadline=None, database=None)
@given(a1=positive, a2=positive, l1=positive, l2=valid_l2, dt=st.floats(1e-4, 10.0))
def test_foh_discretisation_stays_passive_for_every_step(a1, a2, l1, l2, dt):
    # The image of the unit circle is a circle symmetric about the real axis, so its
    # leftmost point is H(1) or H(−1); docs/control.md shows both are > 0 for FOH.
    filt = AdmittanceFilter(a1, a2, AdmittanceGains(l1, l2), dt, hold="foh")
    z = np.exp(1j * np.linspace(0.0, np.pi, 721))
    h = discrete_response(filt, z)
    assert np.all(h.real > 0)
    scale = a1 / l1 + a2 / l2
    # H(1) = D + g/(1 − e^{−p dt}): the rounding of the feedthrough–lag cancellation is
    # amplified by 1/(1 − e^{−p dt}), large when dt·λ1/λ2 is small
    conditioning = 1.0 / (1.0 - filt._decay)
    assert discrete_response(filt, 1.0).real == pytest.approx(
        a1 / l1, rel=1e-9, abs=1e-14 * scale * conditioning
    )


def test_zoh_discretisation_can_lose_passivity():
    # ZOH: H(−1) = a2/λ2 − (a1/λ1 − a2/λ2) tanh(p dt/2) < 0 for a large step.
    filt = AdmittanceFilter(2.0, 0.01, AdmittanceGains(0.5, 0.5), 1.0, hold="zoh")
    p = 1.0
    predicted = 0.01 / 0.5 - (2.0 / 0.5 - 0.01 / 0.5) * math.tanh(p * 1.0 / 2)
    assert discrete_response(filt, -1.0).real == pytest.approx(predicted, rel=1e-12)
    assert predicted < 0


def test_correction_pushes_deeper_when_force_is_below_target():
    filt = AdmittanceFilter(A1, A2, GAINS, 1e-3)
    # Measured force 1 N below target: positive error, positive (deeper) correction.
    assert all(filt.step(1.0) > 0 for _ in range(100))
    assert filt.state > 0
    filt.reset()
    assert filt.state == 0.0
    assert filt.step(0.0) == 0.0


@pytest.mark.parametrize(
    "l1,l2,condition",
    [
        (0.5, 1.0, "lambda2 < 1"),
        (0.5, 1.5, "lambda2 < 1"),
        (0.0, 0.2, "lambda1 > 0"),
        (-1.0, 0.2, "lambda1 > 0"),
        (0.5, 0.0, "lambda2 > 0"),
        (0.5, -0.1, "lambda2 > 0"),
        (math.nan, 0.2, "finite"),
        (0.5, math.inf, "finite"),
    ],
)
def test_invalid_gains_refused_naming_the_condition(l1, l2, condition):
    with pytest.raises(GainError, match=condition) as info:
        AdmittanceGains(l1, l2)
    assert "\n" not in str(info.value)
    assert isinstance(info.value, InputError)


def test_gain_error_names_the_violated_principle():
    with pytest.raises(GainError, match="inner-loop reduction"):
        AdmittanceGains(0.5, 1.0)
    with pytest.raises(GainError, match="passivity"):
        AdmittanceGains(-0.5, 0.5)


def test_parse_gains():
    assert parse_gains("0.5,0.2") == AdmittanceGains(0.5, 0.2)
    assert parse_gains(" 1e-1 , 0.9 ") == AdmittanceGains(0.1, 0.9)
    for bad in ["0.5", "0.5,0.2,0.1", "a,b", "0.5;0.2", "", "0.5,"]:
        with pytest.raises(GainError, match="--gains"):
            parse_gains(bad)
    with pytest.raises(GainError, match="lambda2 < 1"):
        parse_gains("0.5,1.2")


@pytest.mark.parametrize("mu", [0.0, 0.1, 3.0])
def test_inner_loop_coefficients_give_the_coupled_modal_rate(mu):
    # Mode φ_e, f_e ∝ e^{σt} with Δ → −μ: the error PDE (paper eq. 3dpdeerror) and the
    # admittance law (eq. f2d) as a generalised eigenproblem A v = σ B v, v = (φ, f).
    eps, lam, a1, a2 = 0.7, -1.3, 0.8, 0.3
    gains = AdmittanceGains(0.5, 0.2)
    a = np.array([[-eps * mu + lam, a1], [-gains.lambda1, a1]])
    b = np.array([[1.0, -a2], [gains.lambda2, -a2]])
    sigmas = eigvals(a, b)
    eps_star, lam_star = inner_loop_coefficients(eps, lam, gains)
    assert np.min(abs(sigmas - (lam_star - eps_star * mu))) < 1e-12
    assert eps_star > eps


def test_filter_refuses_bad_arguments():
    for a1, a2, dt in [(0.0, 0.1, 1e-3), (0.1, -0.1, 1e-3), (0.1, 0.1, 0.0), (math.nan, 0.1, 1)]:
        with pytest.raises(InputError):
            AdmittanceFilter(a1, a2, GAINS, dt)
    with pytest.raises(InputError, match="hold"):
        AdmittanceFilter(A1, A2, GAINS, 1e-3, hold="tustin")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="finite"):
        AdmittanceFilter(A1, A2, GAINS, 1e-3).step(math.nan)
    with pytest.raises(InputError):
        inner_loop_coefficients(0.0, 1.0, GAINS)


def test_a_frozen_step_keeps_the_lag_state_and_the_next_step_integrates_again():
    """Anti-windup (the press holds it while the depth is rate-limited): a frozen sample
    leaves the lag state alone, outputs D u + x, and integration resumes after it."""
    gains = AdmittanceGains(0.2, 0.5)
    free = AdmittanceFilter(0.05, 0.01, gains, 1e-3, hold="zoh")
    frozen = AdmittanceFilter(0.05, 0.01, gains, 1e-3, hold="zoh")
    for u in (1.0, 2.0, 3.0):
        free.step(u)
        frozen.step(u)
    x = frozen.state
    assert frozen.step_frozen(5.0) == pytest.approx(frozen.feedthrough * 5.0 + x, abs=0)
    assert frozen.state == x
    # after the frozen sample the lag integrates the last input as a normal step would
    free_next, frozen_next = free.step(5.0), frozen.step(5.0)
    assert frozen.state == pytest.approx(frozen._decay * x + frozen._b_prev * 5.0, rel=1e-15)
    assert free_next != frozen_next
