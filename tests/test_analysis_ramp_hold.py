"""The ramp-and-hold fit against an SLS integrated independently (eq. general1D)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from catchctl.analysis.ramp_hold import fit_ramp_hold


def _sls_force(k: float, beta: float, gamma: float, ramp: float, t: np.ndarray) -> np.ndarray:
    """f + γ ḟ = k φ + β φ̇ under φ = min(t/ramp, 1), integrated with Radau."""

    def rhs(s, f):
        phi = min(s / ramp, 1.0)
        rate = 1.0 / ramp if s < ramp else 0.0
        return [(k * phi + beta * rate - f[0]) / gamma]

    sol = solve_ivp(rhs, (0, t[-1]), [0.0], t_eval=t, method="Radau", rtol=1e-10, atol=1e-12,
                    max_step=ramp / 20)  # fmt: skip
    return sol.y[0]


def test_fit_recovers_the_relaxation_time_and_ratio_of_an_sls():
    k, beta, gamma, ramp = 2.0, 3.0, 0.5, 0.05  # E0 = β/γ = 6, E∞ = k = 2
    t = np.linspace(0.0, 4.0, 2001)
    fit = fit_ramp_hold(t, _sls_force(k, beta, gamma, ramp, t), ramp)
    assert fit.tau_s == pytest.approx(gamma, rel=1e-4)
    assert fit.ratio == pytest.approx(k * gamma / beta, rel=1e-4)
    assert fit.end == pytest.approx(k, rel=1e-3)


def test_too_short_a_hold_is_refused():
    with pytest.raises(ValueError, match="fewer than 3"):
        fit_ramp_hold(np.array([0.0, 0.01, 0.05]), np.array([0.0, 1.0, 2.0]), 0.05)
