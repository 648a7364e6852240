"""The outer (admittance) loop: the passive filter G(s) = (a1 + a2 s)/(λ1 + λ2 s).

The paper's admittance law (eq. f2d) ``a1 f_e + a2 ḟ_e = λ1 φ_e + λ2 φ̇_e`` is realised
here as a filter from the force error to a correction of the deformation reference,
``Φ(s) = G(s) F_e(s)`` with zero initial conditions, never by differentiating the force.

Realisation
-----------
Split G into a direct feedthrough and a first-order lag::

    G(s) = D + b / (λ1 + λ2 s),   D = a2/λ2,   b = a1 − a2 λ1/λ2,

so with ``p = λ1/λ2`` (> 0 for valid gains) and ``g = b/λ2`` the state-space form is
``ẋ = −p x + g u``, ``y = D u + x`` (u: force error, y: correction). Over one step
``h = dt`` the lag is integrated exactly for the chosen input hold:

- ``"zoh"`` (input constant on [t_k, t_k+1)): ``x_{k+1} = E x_k + Γ0 u_k``;
- ``"foh"`` (input linear between samples): ``x_{k+1} = E x_k + (Γ0 − Γ1) u_k + Γ1 u_{k+1}``;

with ``E = exp(−p h)``, ``Γ0 = g (1 − E)/p`` and ``Γ1 = g ∫₀^h e^{−p(h−τ)} τ/h dτ =
g [(1 − E)/p − (1 − E(1 + p h))/(p² h)]``. Both FOH and ZOH are causal: the sample
``y_k = D u_k + x_k`` only needs inputs up to ``u_k``. The coefficients are read off the
matrix exponential of the augmented system (Van Loan), which avoids the cancellation in
``1 − E(1 + p h)`` at the small ``p h`` of a 1 kHz loop.

Sign and units
--------------
``u = F_target − F_measured`` (N) and the output is added to the reference deformation
(mm): when the measured force is below target the reference is pushed deeper (G(0) =
a1/λ1 > 0 and G(∞) = a2/λ2 > 0). The filter takes resultant-level coefficients: a1 in
mm/(N·s) and a2 in mm/N (λ1 in 1/s, λ2 dimensionless), so that G is a compliance in
mm/N. The caller maps the PDE's per-area a1 (mm³/(N·s)) and a2 (mm³/N) to that level
(e.g. through the planner's quasi-static compliance or the contact area); this module
uses the two numbers it is given.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from scipy.linalg import expm

from catchctl.control.gains import AdmittanceGains
from catchctl.errors import InputError

__all__ = ["AdmittanceFilter"]


class AdmittanceFilter:
    """Discrete realisation of the admittance filter G(s) (paper eq. f2d, Lemma 2).

    Parameters
    ----------
    a1 : float
        Resultant-level static compliance coefficient, mm/(N·s); > 0.
    a2 : float
        Resultant-level Maxwell (force-rate) coefficient, mm/N; >= 0.
    gains : AdmittanceGains
        Validated (λ1, λ2).
    dt : float
        Sample period, s (> 0).
    hold : {"foh", "zoh"}
        Input reconstruction between samples the lag is integrated exactly for:
        piecewise linear (second-order accurate for smooth inputs) or piecewise
        constant (exact when the force error really is held, first order otherwise).

    Notes
    -----
    ``step(u_k)`` returns ``y_k ≈ (G * u)(t_k)`` in mm for ``u_k = F_target − F_measured``
    in N; add it to the planner's reference deformation.
    """

    def __init__(
        self,
        a1: float,
        a2: float,
        gains: AdmittanceGains,
        dt: float,
        hold: Literal["foh", "zoh"] = "foh",
    ) -> None:
        if not isinstance(gains, AdmittanceGains):
            raise TypeError("gains must be an AdmittanceGains")
        if not (math.isfinite(a1) and a1 > 0):
            raise InputError(f"admittance coefficient a1 must be a positive number, got {a1!r}")
        if not (math.isfinite(a2) and a2 >= 0):
            raise InputError(f"admittance coefficient a2 must be a number >= 0, got {a2!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise InputError(f"filter time step dt must be a positive number, got {dt!r}")
        if hold not in ("foh", "zoh"):
            raise InputError(f"filter hold must be 'foh' or 'zoh', got {hold!r}")
        self.a1 = float(a1)
        self.a2 = float(a2)
        self.gains = gains
        self.dt = float(dt)
        self.hold = hold
        lam1, lam2 = gains.lambda1, gains.lambda2
        self.feedthrough = self.a2 / lam2
        self.pole = -lam1 / lam2
        self.lag_gain = (self.a1 - self.a2 * lam1 / lam2) / lam2
        # Van Loan block: its first row is [E, Γ0, Γ1] for ẋ = −p x + g u, u linear in τ.
        block = np.array(
            [[self.pole * self.dt, self.lag_gain * self.dt, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]
        )
        decay, gamma0, gamma1 = expm(block)[0]
        self._decay = float(decay)
        if hold == "zoh":
            self._b_prev, self._b_new = float(gamma0), 0.0
        else:
            self._b_prev, self._b_new = float(gamma0 - gamma1), float(gamma1)
        self.reset()

    def reset(self) -> None:
        """Return to rest: zero lag state, no previous input."""
        self._x = 0.0
        self._u_prev: float | None = None

    @property
    def state(self) -> float:
        """Lag part of the last output, ``x(t_k) = y_k − D u_k``, mm (0 at rest)."""
        return self._x

    def transfer(self, s: complex | np.ndarray) -> complex | np.ndarray:
        """Continuous G(s) of this realisation, ``D + g/(s + p)``, mm/N."""
        return self.feedthrough + self.lag_gain / (s - self.pole)

    def step(self, force_error: float) -> float:
        """Advance one sample.

        Parameters
        ----------
        force_error : float
            ``F_target − F_measured`` at this sample, N.

        Returns
        -------
        float
            Correction to add to the reference deformation, mm.
        """
        u = float(force_error)
        if not math.isfinite(u):
            raise InputError(f"admittance filter input must be finite, got {force_error!r}")
        if self._u_prev is not None:
            self._x = self._decay * self._x + self._b_prev * self._u_prev + self._b_new * u
        self._u_prev = u
        return self.feedthrough * u + self._x

    def step_frozen(self, force_error: float) -> float:
        """The output for this sample without integrating the last interval (anti-windup).

        For a sample where the actuator could not follow the previous output (the depth
        rate limit): the lag state stays where it was, so the force error of a motion the
        fingertip is still making is not stored up in it.

        Parameters
        ----------
        force_error : float
            ``F_target − F_measured`` at this sample, N.

        Returns
        -------
        float
            Correction to add to the reference deformation, mm.
        """
        u = float(force_error)
        if not math.isfinite(u):
            raise InputError(f"admittance filter input must be finite, got {force_error!r}")
        self._u_prev = u
        return self.feedthrough * u + self._x
