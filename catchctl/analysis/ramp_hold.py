"""What a materials scientist reads off a ramp-and-hold test: peak, relaxed value, and the
standard linear solid (paper eq. general1D) fitted to the whole curve.

A held depth: the force relaxes from its peak with the relaxation time τ towards
``E∞/E0`` of its instantaneous value. A held force: the depth creeps with the retardation
time ``τ/(E∞/E0)`` from its instantaneous value. The fitted model is the SLS's response
to the same linear ramp, so a finite ramp does not bias τ or the ratio. Pure numerics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

__all__ = ["RampHoldFit", "fit_ramp_hold", "sls_ramp_response"]


def sls_ramp_response(
    t: np.ndarray, final: float, instant: float, tau: float, ramp_s: float
) -> np.ndarray:
    """Response of an SLS to a unit-amplitude linear ramp of ``ramp_s`` then a hold.

    The step response ``final + (instant − final) e^{−t/τ}`` convolved with the ramp's
    rate (``ramp_s = 0`` is the step response itself).
    """
    t = np.asarray(t, dtype=float)
    if ramp_s <= 0:
        return np.where(t >= 0, final + (instant - final) * np.exp(-np.maximum(t, 0) / tau), 0.0)
    lo = np.maximum(t - ramp_s, 0.0)
    hi = np.maximum(t, 0.0)
    integral = final * (hi - lo) + (instant - final) * tau * (np.exp(-lo / tau) - np.exp(-hi / tau))
    return integral / ramp_s


@dataclass(frozen=True)
class RampHoldFit:
    """The SLS fitted to a ramp-and-hold curve.

    Attributes
    ----------
    peak : float
        Largest (relaxation) or first held (creep) value after the ramp.
    end : float
        Value at the end of the hold.
    instant, final : float
        The fitted SLS's instantaneous and relaxed values of the response.
    tau_s : float
        Fitted time constant: relaxation time (held depth) or retardation time (held
        force), s.
    rms : float
        RMS residual of the fit, in the response's unit.
    """

    peak: float
    end: float
    instant: float
    final: float
    tau_s: float
    rms: float

    @property
    def ratio(self) -> float:
        """``final/instant``: E∞/E0 from a relaxation, E0/E∞ from a creep."""
        return self.final / self.instant if self.instant else float("nan")


def fit_ramp_hold(t: np.ndarray, y: np.ndarray, ramp_s: float) -> RampHoldFit:
    """Fit the SLS ramp response to samples ``y(t)`` (least squares on the whole curve)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    held = y[t >= ramp_s]
    if held.size < 3:
        raise ValueError("the hold has fewer than 3 samples: nothing to fit")
    span = max(float(t[-1] - ramp_s), 1e-6)
    fit = least_squares(
        lambda p: sls_ramp_response(t, *p, ramp_s) - y,
        [held[-1], held[0], span / 5],
        bounds=([-np.inf, -np.inf, 1e-6], [np.inf, np.inf, 1e3 * span]),
    )
    final, instant, tau = (float(v) for v in fit.x)
    peak = float(held.max() if held[0] >= held[-1] else held[0])
    rms = float(np.sqrt(np.mean(fit.fun**2)))
    return RampHoldFit(peak, float(held[-1]), instant, final, tau, rms)
