"""Full-field identification under the contact-layer reading (docs/model.md §1, §8).

The plant of the contact-layer reading shares the face force between the bulk (a flux,
the face node's PDE row with ``f = (2/hx) t_B``) and a layer of thickness ``h``
(eq. general1D, ``t_L + γ ṫ_L = β h (φ_t − λφ)``, ``β = 1/a1``, ``γ = a2/a1``). Below the
face nothing changed: every interior node obeys

    φ_t = ε Δφ + λ φ,                                                    (interior row)

and eliminating ``t_B = t − t_L`` at a face node gives, with ``f = (2/hx) t`` and the
layer ratio ``η = 2h/hx``,

    a1 f + a2 f_t = (1 + η)(φ_t − λφ) − εΔφ + γ (φ_tt − εΔφ_t − λφ_t).   (face row)

(``η = γ = 0`` is the face-traction reading's row ``φ_t = εΔφ + a1 f + a2 f_t + λφ``.) The
interior rows are linear in ``(ε, λ)``; the face rows are bilinear (``γε``, ``γλ``,
``ηλ``). Both are residuals ``e = bᵀc(θ)`` of a fixed basis of filtered signals ``b`` with
coefficients ``c`` that depend on ``θ = (ε, a1, a2, λ, h)``:

    interior  b = (Y, D, P),                        c = (1, −ε, −λ)
    face      b = (Φ, Φ_t, Y, D, P, Y_t, D_t),      c = (a1, a2, −(1 + η) + γλ, ε, λ(1 + η), −γ, γε)

where, with the filter chain ``F²`` of observer.py (no derivative taken, filters.py),
``Y = F²[φ_t]``, ``D = ΔF²[φ]``, ``P = F²[φ]``, ``Y_t = F²[φ_tt]``, ``D_t = ΔY``,
``Φ = F²[f]``, ``Φ_t = F²[f_t]``. So ``Σ e² dt = cᵀ G c`` with ``G = Σ bbᵀ dt`` over rows
and frames: the data enter only through a 3×3 and a 7×7 Gramian per group, accumulated
frame by frame (:class:`LayerRowBlock`), and the fit is a five-parameter Gauss–Newton
problem on them (:func:`fit_layer`) — the least-squares gain of the adaptive observer
(observer.py), applied to the reading's rows, which are no longer linear in θ.

Taxel forces enter as in regressor.py: the same linear combination ``W̄`` of the face
nodes' rows is exact, and the errors-in-variables correction of the ``(Φ, Φ_t)`` block is
the observer's noise propagation. Covariance: the block sandwich of batch.py with
``p = 5``.

Pure numerics: no I/O, no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import stats
from scipy.optimize import least_squares

from catchctl.errors import CalibrationError
from catchctl.identification.filters import FohFilter, foh_discretise
from catchctl.identification.observer import _NoisePropagator
from catchctl.identification.regressor import FieldRegressor, RegressorSample

__all__ = [
    "LayerFit",
    "LayerRowBlock",
    "LayerStep",
    "face_coefficients",
    "fit_layer",
    "fit_layer_sums",
]

_P = 5
_ORDER = 2
_MAX_WEIGHT_ITERATIONS = 20
_WEIGHT_RATIO_FLOOR = 1e-8
_RELATIVE_NOISE_FLOOR = 1e-12
_SIGNS = np.array([1.0, 1.0, 1.0, -1.0, 1.0])
_LOG_BOX = math.log(1e6)


@dataclass
class LayerStep:
    """One block's contribution over one sample interval (sums times ``dt``).

    Attributes
    ----------
    block : int
        The run.
    t : float
        Time since the run's window start, s.
    dt : float
    inner : ndarray, shape (3, 3)
        ``Σ bbᵀ dt`` of the interior rows, ``b = (Y, D, P)``.
    face : ndarray, shape (7, 7)
        ``Σ bbᵀ dt`` of the face (or taxel) rows.
    noise : ndarray, shape (2, 2)
        Expected force-noise part of ``face[:2, :2]`` (errors in variables).
    rows : ndarray, shape (2,)
        Rows per group times ``dt``.
    inner_noise, face_noise : ndarray, shapes (3, 3) and (7, 7)
        Expected part of ``inner`` and ``face`` that the full field's own noise adds
        (errors in variables; zero for a noise-free field).
    """

    block: int
    t: float
    dt: float
    inner: np.ndarray
    face: np.ndarray
    noise: np.ndarray
    rows: np.ndarray
    inner_noise: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    face_noise: np.ndarray = field(default_factory=lambda: np.zeros((7, 7)))


class _FieldNoise:
    """Covariance of white field noise through the order-2 FOH chain, at one node.

    The chain's state ``(Fφ, F²φ)``, the last sample, the first and the second sample
    move linearly in the noise samples, so their covariance ``P`` obeys
    ``P⁺ = M P Mᵀ + σ² c cᵀ`` (``M`` the FOH step, ``c`` where the new sample enters).
    The filtered signals of the rows are fixed combinations of that state
    (:meth:`combinations`); their covariance is ``eᵀ P e``.
    """

    def __init__(self, rate: float, var: float) -> None:
        self.rate, self.var = float(rate), float(var)
        self.p = np.zeros((5, 5))  # (Fφ, F²φ, x_last, x0, x1)
        self.p[2:4, 2:4] = var  # x_last is x0 at the start
        self.steps, self.elapsed, self.first_dt = 0, 0.0, 0.0

    def step(self, dt: float) -> None:
        a_d, b0, b1 = foh_discretise(self.rate, _ORDER, dt)
        m = np.zeros((5, 5))
        m[:2, :2], m[:2, 2] = a_d, b0
        m[3, 3] = 1.0
        c = np.zeros(5)
        c[:2], c[2] = b1, 1.0
        if self.steps == 0:
            c[4] = 1.0  # the new sample is x1
            self.first_dt = dt
        else:
            m[4, 4] = 1.0
        self.p = m @ self.p @ m.T + self.var * np.outer(c, c)
        self.steps += 1
        self.elapsed += dt

    def combinations(self) -> np.ndarray:
        """Rows ``e`` of ``F²[φ_t]``, ``F²φ`` and ``F²[φ_tt]`` in the state (3, 5)."""
        rate, tau = self.rate, self.elapsed
        w = tau * math.exp(-rate * tau)
        slope = w / self.first_dt
        return np.array(
            [
                [1.0, -rate, 0.0, -w, 0.0],
                [0.0, 1.0, 0.0, 0.0, 0.0],
                [
                    -2.0 * rate,
                    rate**2,
                    1.0,
                    -math.exp(-rate * tau) + slope + rate * w,
                    -slope,
                ],
            ]
        )


class LayerRowBlock:
    """Filter states of one run and its per-frame Gramians.

    Parameters
    ----------
    regressor : FieldRegressor
        Rows, Laplacian and force scaling (regressor.py); its face rows are used with the
        face law above, not with the traction reading's.
    rate : float
        Filter pole ``L′``, 1/s.
    first : RegressorSample
        The data at the window start (the filters start at rest there).
    block : int
        Index of the run.
    field_noise_var : float
        Variance of the full field's white noise per node and frame, mm² (0: exact).
    """

    def __init__(
        self,
        regressor: FieldRegressor,
        rate: float,
        first: RegressorSample,
        block: int = 0,
        field_noise_var: float = 0.0,
    ) -> None:
        self.regressor, self.rate, self.block = regressor, float(rate), int(block)
        self._phi = FohFilter(rate, first.phi, _ORDER)
        self._f = FohFilter(rate, first.force, _ORDER)
        self._phi0 = np.array(first.phi, dtype=float)
        self._slope0: np.ndarray | None = None
        self.elapsed = 0.0
        n, nf = regressor.n_rows, first.force.size
        self._rows = np.array([n - nf, nf], dtype=float)
        self._noise = None
        if first.noise_var is not None:
            self._noise = _NoisePropagator(self.rate, _ORDER, float(np.sum(first.noise_var)))
        self._field_noise = None
        if field_noise_var > 0:
            self._field_noise = _FieldNoise(self.rate, field_noise_var)
            self._spatial = regressor.noise_spatial_factors()

    def advance(self, t_elapsed: float, s: RegressorSample) -> LayerStep:
        """Move to the sample ``s`` taken ``t_elapsed`` s after the window start."""
        dt = t_elapsed - self.elapsed
        if not dt > 0:
            raise ValueError(f"samples must move forward in time (dt = {dt!r})")
        phi = np.asarray(s.phi, dtype=float)
        if self._slope0 is None:
            # the FOH interpolant's slope on the first interval: φ_t(t0+) in F²[φ_tt]
            self._slope0 = (phi - self._phi0) / dt
        self._phi.step(dt, phi)
        self._f.step(dt, s.force)
        self.elapsed = tau = float(t_elapsed)
        reg, L = self.regressor, self.rate
        decay = math.exp(-L * tau)
        p = self._phi.top
        y = self._phi.derivative()  # F²[φ_t]
        f_phi_t = phi - decay * self._phi0 - L * self._phi.lower  # F[φ_t]
        y_t = f_phi_t - tau * decay * self._slope0 - L * y  # F²[φ_tt]
        d = reg.laplacian(p)
        y_in, y_face = reg.split(y)
        d_in, d_face = reg.split(d)
        p_in, p_face = reg.split(p)
        inner = np.stack([y_in, d_in, p_in])
        face = np.stack(
            [
                self._f.top,
                self._f.derivative(),
                y_face,
                d_face,
                p_face,
                reg.split(y_t)[1],
                reg.split(reg.laplacian(y))[1],
            ]
        )
        noise = np.zeros((2, 2))
        if self._noise is not None:
            v = 0.0 if s.noise_var is None else float(np.sum(s.noise_var))
            noise = self._noise.step(dt, v) * dt
        step = LayerStep(
            self.block,
            tau,
            dt,
            (inner @ inner.T) * dt,
            (face @ face.T) * dt,
            noise,
            self._rows * dt,
        )
        if self._field_noise is not None:
            step.inner_noise, step.face_noise = self._field_noise_grams(dt)
        return step

    # (temporal combination, spatial operator: 0 identity, 1 Laplacian) of each column
    _INNER_COLUMNS = ((0, 0), (1, 1), (1, 0))  # Y, D = ΔP, P
    _FACE_COLUMNS = ((0, 0), (1, 1), (1, 0), (2, 0), (0, 1))  # Y, D, P, Y_t, D_t = ΔY

    def _field_noise_grams(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The field noise's expected share of this step's Gramians (errors in variables):
        ``dt · (e_aᵀ P e_b) · Σ_rows Σ_j S^a_ij S^b_ij`` for columns ``a, b``."""
        fn = self._field_noise
        fn.step(dt)  # type: ignore[union-attr]
        e = fn.combinations()  # type: ignore[union-attr]
        temporal = e @ fn.p @ e.T  # type: ignore[union-attr]
        out = []
        groups = ((0, self._INNER_COLUMNS, 0, 3), (1, self._FACE_COLUMNS, 2, 7))
        for group, columns, offset, size in groups:
            g = np.zeros((size, size))
            for i, (ta, sa) in enumerate(columns):
                for j, (tb, sb) in enumerate(columns):
                    g[offset + i, offset + j] = temporal[ta, tb] * self._spatial[group, sa, sb]
            out.append(g * dt)
        return out[0], out[1]


def face_coefficients(theta5: np.ndarray, hx: float) -> tuple[np.ndarray, np.ndarray]:
    """``c(θ)`` of the face rows and its Jacobian ``∂c/∂θ`` (module docstring).

    Parameters
    ----------
    theta5 : array_like
        ``(ε, a1, a2, λ, h)``; ``h`` in mm.
    hx : float
        The grid's depth spacing, mm.

    Returns
    -------
    c : ndarray, shape (7,)
    jac : ndarray, shape (7, 5)
    """
    eps, a1, a2, lam, h = (np.float64(v) for v in theta5)
    g = a2 / a1
    eta = 2.0 * h / hx
    c = np.array([a1, a2, -(1.0 + eta) + g * lam, eps, lam * (1.0 + eta), -g, g * eps])
    dg = np.array([0.0, -a2 / a1**2, 1.0 / a1, 0.0, 0.0])
    jac = np.zeros((7, 5))
    jac[0, 1] = 1.0
    jac[1, 2] = 1.0
    jac[2] = lam * dg
    jac[2, 3] += g
    jac[2, 4] = -2.0 / hx
    jac[3, 0] = 1.0
    jac[4, 3] = 1.0 + eta
    jac[4, 4] = lam * 2.0 / hx
    jac[5] = -dg
    jac[6] = eps * dg
    jac[6, 0] += g
    return c, jac


def _inner_coefficients(theta5: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = np.array([1.0, -float(theta5[0]), -float(theta5[3])])
    jac = np.zeros((3, 5))
    jac[1, 0] = -1.0
    jac[2, 3] = -1.0
    return c, jac


@dataclass
class LayerFit:
    """Least squares on the reading's rows, with the block-sandwich covariance.

    Attributes
    ----------
    theta : ndarray, shape (5,)
        ``(ε, a1, a2, λ, h)``.
    covariance : ndarray, shape (5, 5)
    halfwidth : ndarray, shape (5,)
        95 % half-widths (statistical; plus any systematic term added later).
    dof : int
        Blocks − parameters.
    n_blocks : int
    weights : ndarray, shape (2,)
        Group weights (interior, face), normalised.
    residual_rms : ndarray, shape (2,)
    information : ndarray, shape (5, 5)
        Gauss–Newton information ``Σ_g w_g Jᵀ(G − N)J`` at θ̂.
    singular_values : ndarray, shape (5,)
        Of the column-scaled information's square root: the local identifiability.
    step_covariance : ndarray, shape (5, 5)
        The sandwich with every sample interval as its own block (too narrow where the
        residuals are correlated; the fallback when there are too few time blocks).
    """

    theta: np.ndarray
    covariance: np.ndarray
    halfwidth: np.ndarray
    dof: int
    n_blocks: int
    weights: np.ndarray
    residual_rms: np.ndarray
    information: np.ndarray
    singular_values: np.ndarray
    step_covariance: np.ndarray

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors (block sandwich)."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))


def _psd_root(g: np.ndarray) -> np.ndarray:
    """``R`` with ``RᵀR = g`` (``g`` clipped to PSD): ``cᵀgc = |Rc|²``."""
    g = 0.5 * (g + g.T)
    mu, v = np.linalg.eigh(g)
    return (v * np.sqrt(np.maximum(mu, 0.0))).T


def _start(inner: np.ndarray, face: np.ndarray, hx: float) -> np.ndarray:
    """Linear start: ``(ε, λ)`` from the interior rows, then the face rows linear in
    ``(a1, a2, γ, η)`` with ``(ε, λ)`` held (``a2 = γ a1`` not imposed)."""
    a = inner[1:, 1:]
    if not (np.all(np.isfinite(a)) and np.linalg.det(a) > 0):
        raise CalibrationError("the interior rows carry no excitation: no field to fit")
    eps, lam = np.linalg.solve(a, inner[1:, 0])
    # c = T u, u = (a1, a2, γ, η, 1)
    t = np.zeros((7, 5))
    t[0, 0] = t[1, 1] = 1.0
    t[2, 2], t[2, 3], t[2, 4] = lam, -1.0, -1.0
    t[3, 4] = eps
    t[4, 3], t[4, 4] = lam, lam
    t[5, 2] = -1.0
    t[6, 2] = eps
    m = t.T @ face @ t
    u = np.linalg.lstsq(m[:4, :4], -m[:4, 4], rcond=None)[0]
    a1, a2, _, eta = u
    a1 = a1 if a1 > 0 else 1.0
    a2 = max(a2, 1e-6 * a1)
    return np.array([eps, a1, a2, lam, max(eta, 1e-3) * hx / 2.0])


def fit_layer(
    steps: Sequence[LayerStep],
    hx: float,
    block_s: float = 1.0,
    theta0: np.ndarray | None = None,
    covariance: bool = True,
) -> LayerFit:
    """Fit ``(ε, a1, a2, λ, h)`` to accumulated :class:`LayerStep` sums.

    Parameters
    ----------
    steps : sequence of LayerStep
        Every block's steps.
    hx : float
        Depth spacing of the grid, mm.
    block_s : float
        Length of the covariance's time blocks, s (batch.py).
    theta0 : ndarray, optional
        Start (default: the linear start of the module docstring).
    covariance : bool
        Compute the block sandwich (off for the online estimate).

    Raises
    ------
    CalibrationError
        No steps, or no excitation of the interior rows.
    """
    if not steps:
        raise CalibrationError("no frames to fit")
    return _fit(
        sum(s.inner - s.inner_noise for s in steps),
        sum(s.face - s.face_noise for s in steps),
        sum(s.noise for s in steps),
        sum(s.rows for s in steps),
        hx,
        theta0,
        steps if covariance else None,
        block_s,
    )


def fit_layer_sums(sums: LayerStep, hx: float, theta0: np.ndarray | None = None) -> np.ndarray:
    """θ̂ = (ε, a1, a2, λ, h) from running sums (a :class:`LayerStep` holding the totals so
    far), without a covariance: the online estimate θ̂(t).

    Raises
    ------
    CalibrationError
        No excitation of the interior rows yet.
    """
    return _fit(
        sums.inner - sums.inner_noise,
        sums.face - sums.face_noise,
        sums.noise,
        sums.rows,
        hx,
        theta0,
        None,
        1.0,
    ).theta


def _fit(
    inner: np.ndarray,
    face: np.ndarray,
    noise: np.ndarray,
    rows: np.ndarray,
    hx: float,
    theta0: np.ndarray | None,
    steps: Sequence[LayerStep] | None,
    block_s: float,
) -> LayerFit:
    """The five-parameter fit on the noise-corrected Gramians, with the block-sandwich
    covariance when the per-step sums ``steps`` are given (:func:`fit_layer`)."""
    face_corr = face.copy()
    face_corr[:2, :2] -= noise
    theta = _start(inner, face_corr, hx) if theta0 is None else np.asarray(theta0, float)
    if not np.all(np.isfinite(theta)):
        raise CalibrationError("no finite start for the fit: the rows carry no excitation")
    theta = _SIGNS * np.maximum(_SIGNS * theta, 1e-12 * max(np.abs(theta).max(), 1e-300))
    theta, weights = _weighted_fit(inner, face_corr, rows, theta, hx)
    rss = np.array(
        [
            _quad(inner, _inner_coefficients(theta)[0]),
            _quad(face_corr, face_coefficients(theta, hx)[0]),
        ]
    )
    c_in, j_in = _inner_coefficients(theta)
    c_face, j_face = face_coefficients(theta, hx)
    info = weights[0] * j_in.T @ inner @ j_in + weights[1] * j_face.T @ face_corr @ j_face
    info = 0.5 * (info + info.T)
    d = np.sqrt(np.maximum(np.diag(info), 1e-300))
    sv = np.sqrt(np.maximum(np.linalg.eigvalsh(info / np.outer(d, d))[::-1], 0.0))
    cov = np.full((_P, _P), np.nan)
    half = np.full(_P, np.nan)
    n_blocks, dof = 0, 0
    step_cov = np.full((_P, _P), np.nan)
    if steps is not None:
        sums, step_meat = _scores(steps, weights, (c_in, j_in), (c_face, j_face), block_s)
        n_blocks = len(sums)
        dof = n_blocks - _P
        inv = np.linalg.pinv(info)
        if len(steps) > _P:
            step_cov = inv @ (step_meat * len(steps) / (len(steps) - _P)) @ inv
        if dof > 0:
            meat = sum(np.outer(v, v) for v in sums.values()) * n_blocks / dof
            cov = inv @ meat @ inv
            half = stats.t.ppf(0.975, dof) * np.sqrt(np.maximum(np.diag(cov), 0.0))
    rms = np.sqrt(np.maximum(rss / np.maximum(rows, 1e-300), 0.0))
    return LayerFit(theta, cov, half, dof, n_blocks, weights, rms, info, sv, step_cov)


def _weighted_fit(
    inner: np.ndarray, face_corr: np.ndarray, rows: np.ndarray, theta: np.ndarray, hx: float
) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Newton from ``theta`` and the group weights, iterated to a fixed point."""
    r_in, r_face = _psd_root(inner), _psd_root(face_corr)
    weights = _weights(inner, face_corr, rows, theta, hx)
    for _ in range(_MAX_WEIGHT_ITERATIONS):
        new = _gauss_newton(r_in, r_face, weights, theta, hx)
        w_new = _weights(inner, face_corr, rows, new, hx)
        done = np.allclose(new, theta, rtol=1e-10, atol=0) and np.allclose(
            w_new, weights, rtol=1e-6
        )
        theta, weights = new, w_new
        if done:
            break
    return theta, weights


def _scores(
    steps: Sequence[LayerStep],
    weights: np.ndarray,
    inner: tuple[np.ndarray, np.ndarray],
    face: tuple[np.ndarray, np.ndarray],
    block_s: float,
) -> tuple[dict[tuple[int, int], np.ndarray], np.ndarray]:
    """The score ``Σ_g w_g J_gᵀ G_g c_g`` summed per time block of each run, and the sum
    of its outer products over single steps (the per-interval covariance's meat).
    ``inner``, ``face``: each group's coefficients ``c`` and their Jacobian ``J``."""
    (c_in, j_in), (c_face, j_face) = inner, face
    sums: dict[tuple[int, int], np.ndarray] = {}
    step_meat = np.zeros((_P, _P))
    for s in steps:
        key = (s.block, int(s.t // block_s))
        gb_face = s.face - s.face_noise
        gb_face[:2, :2] -= s.noise
        score = weights[0] * j_in.T @ ((s.inner - s.inner_noise) @ c_in)
        score = score + weights[1] * j_face.T @ (gb_face @ c_face)
        sums[key] = sums.get(key, 0.0) + score
        step_meat += np.outer(score, score)
    return sums, step_meat


def _gauss_newton(
    r_in: np.ndarray, r_face: np.ndarray, weights: np.ndarray, theta: np.ndarray, hx: float
) -> np.ndarray:
    """Minimise ``Σ_g w_g |R_g c_g(θ)|²`` from ``theta`` (Levenberg–Marquardt).

    In log-parameters: ε, a1, a2, h > 0 and λ < 0 (a standard linear solid), which also
    keeps the fit off ``c = 0``, where the face rows alone vanish.
    """
    sw = np.sqrt(weights)
    x0 = np.log(_SIGNS * theta)

    def params(x: np.ndarray) -> np.ndarray:
        # within six decades of the linear start: beyond it the rows carry no information
        # and the parameters' products would overflow
        return _SIGNS * np.exp(np.clip(x, x0 - _LOG_BOX, x0 + _LOG_BOX))

    def residual(x: np.ndarray) -> np.ndarray:
        th = params(x)
        return np.concatenate(
            [
                sw[0] * (r_in @ _inner_coefficients(th)[0]),
                sw[1] * (r_face @ face_coefficients(th, hx)[0]),
            ]
        )

    def jacobian(x: np.ndarray) -> np.ndarray:
        th = params(x)
        j_in = r_in @ _inner_coefficients(th)[1]
        j_face = r_face @ face_coefficients(th, hx)[1]
        return np.vstack([sw[0] * j_in, sw[1] * j_face]) * th[None, :]

    with np.errstate(over="ignore", invalid="ignore"):
        sol = least_squares(
            residual,
            x0,
            jac=jacobian,
            method="lm",
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
            max_nfev=400,
        )
    if not np.all(np.isfinite(sol.fun)):
        raise CalibrationError("the contact-layer fit diverged: the rows do not determine θ")
    return params(sol.x)


def _weights(
    inner: np.ndarray, face: np.ndarray, rows: np.ndarray, theta: np.ndarray, hx: float
) -> np.ndarray:
    """Group weights ``1/σ̂²_g`` at ``theta`` (normalised): feasible weighted least squares.

    A group that fits to round-off must not silence the other: its mean square is floored
    at a relative level of its rows' own term energies, and the ratio at 1e8.
    """
    c_in, c_face = _inner_coefficients(theta)[0], face_coefficients(theta, hx)[0]
    rss = np.array([_quad(inner, c_in), _quad(face, c_face)])
    energy = np.array([_term_energy(inner, c_in), _term_energy(face, c_face)])
    ms = np.maximum(rss, _RELATIVE_NOISE_FLOOR * energy) / np.maximum(rows, 1e-300)
    ms = np.maximum(np.maximum(ms, 1e-300), _WEIGHT_RATIO_FLOOR * ms.max())
    return (1.0 / ms) / np.sum(1.0 / ms)


def _term_energy(g: np.ndarray, c: np.ndarray) -> float:
    return float(np.sum(c**2 * np.abs(np.diag(g))))


def _quad(g: np.ndarray, c: np.ndarray) -> float:
    return float(max(c @ g @ c, 0.0))
