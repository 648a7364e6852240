"""Identification from the contact face alone: what a real fingertip gives.

A fingertip measures, per taxel and frame, the normal force and the surface
compression — nothing below the face. The regression of the full-field channel needs
``Δφ`` on the face, which needs the layer below it; here the observer's own copy of the
PDE supplies it (model.md §3). The copy is driven by the measured forces and its face is
compared with the measured compressions: *output-error* identification,

    θ̂ = argmin_θ Σ_frames Σ_taxels (d_meas − d̂(θ))² ,

fitted in log-parameters by :func:`scipy.optimize.least_squares`.

The PDE copy (:class:`ModalPlant`)
    The same discrete operator as the plant (catchctl.model.laplacian), diagonalised
    like the plant's separable solver: depth eigenvectors times the lateral sine
    transforms, so every mode is one scalar ODE
    ``c' = κc + (2/hx) g (a1 Q + a2 Q')``, ``κ = ε μ + λ``. With ``z = c − a2 (2/hx) g Q``
    the force rate never appears (``z' = κz + (2/hx) g (a1 + κa2) Q``), and ``z`` is
    integrated exactly for a first-order-hold traction between frames (filters.py's
    weights with pole ``−κ``): no time step, no stiffness problem for the metals.
    Rectangular sections only (the library's samples); a disk raises a clear error.

The traction from the taxel forces
    A taxel force is the integral of the traction over its cell, ``F = W t``;
    the traction on the grid nodes is the smooth least-squares inverse
    ``t = argmin ||W t − F||² + α ||Δ_lat t||²`` (α small, relative), which keeps the
    resultant. What lies below the taxel scale is assumed, not measured: ``calibrate``
    fits with two smoothings α and counts their difference as a systematic error.
    Taxels that are not activated are read as 0 (the sensor's clipped noise floor is not
    a force).

Local identifiability
    The Jacobian ``J`` of the residuals in log-parameters at the optimum gives it: its
    singular values say how well each combination of ``log θ`` is determined, and the
    right singular vectors which combination. Directions whose singular value is below
    ``rank_tol`` of the largest are reported as unidentified — e.g. for a thick sample
    the face sees only ``a1/√ε``, ``a2/√ε`` and ``λ`` in the depth-only limit; the
    lateral shape of the face response is what separates ``ε``.

Covariance: a sandwich over time blocks of the residuals, as for the regression
(batch.py): ``Cov = (JᵀJ)⁻¹ (c Σ_b J_bᵀ r_b r_bᵀ J_b) (JᵀJ)⁻¹``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy import stats
from scipy.optimize import OptimizeResult, least_squares

from catchctl.core.frames import SensorFrame
from catchctl.core.names import PARAM_NAMES
from catchctl.errors import CalibrationError
from catchctl.identification.filters import foh_weights
from catchctl.model.grid import Grid
from catchctl.model.laplacian import depth_operator, face_source_scale, lateral_operator
from catchctl.model.solvers import _dirichlet_eigenvalues, dst_matrix

__all__ = [
    "FaceData",
    "FaceFit",
    "LayerModalPlant",
    "ModalPlant",
    "cell_inverse",
    "compact_traction",
    "denoise_taxel_forces",
    "face_data",
    "fit_face",
    "reconstruct",
    "reconstruction_bias",
    "traction_inverse",
]

PARAMS = PARAM_NAMES
_LOG_BOX = math.log(1e4)
_INVALID_RESIDUAL = 1e3
_SIGNS = np.array([1.0, 1.0, 1.0, -1.0])


class ModalPlant:
    """The viscoelastic PDE on ``grid`` in its eigenmodes, integrated exactly.

    Parameters
    ----------
    grid : Grid
        A rectangle or column grid (the separable case).
    """

    def __init__(self, grid: Grid) -> None:
        if grid.cross_section not in ("rectangle", "column"):
            raise CalibrationError(
                "contact-face identification needs a rectangular sample (its modes are "
                "separable); use the full-field channel for a disk"
            )
        self.grid = grid
        nx = grid.nx
        d = depth_operator(nx, grid.hx).toarray()
        w_sqrt = np.ones(nx)
        w_sqrt[-1] = math.sqrt(0.5)
        d_sym = (w_sqrt[:, None] * d) / w_sqrt[None, :]
        tau, q = np.linalg.eigh(0.5 * (d_sym + d_sym.T))
        v = q / w_sqrt[:, None]
        v_inv = q.T * w_sqrt[None, :]
        if grid.cross_section == "column":
            sy = sz = np.ones((1, 1))
            mu_y = mu_z = np.zeros(1)
        else:
            sy, sz = dst_matrix(grid.ny), dst_matrix(grid.nz)
            mu_y = _dirichlet_eigenvalues(grid.ny, grid.hy)
            mu_z = _dirichlet_eigenvalues(grid.nz, grid.hz)
        self.eigenvalues = tau[:, None, None] + mu_y[None, :, None] + mu_z[None, None, :]
        self._sy, self._sz = sy, sz
        s = face_source_scale(grid)
        # source of a face traction in mode i and the face value of mode i
        self._g = (s * v_inv[:, -1])[:, None, None]
        self._vface = v[-1, :]

    def to_modes(self, traction: np.ndarray) -> np.ndarray:
        """Lateral sine transform of face tractions ``(..., ny, nz)``."""
        return np.matmul(np.matmul(self._sy, traction), self._sz)

    def from_modes(self, modal: np.ndarray) -> np.ndarray:
        """Inverse lateral transform (the transforms are their own inverses)."""
        return np.matmul(np.matmul(self._sy, modal), self._sz)

    def face_response(
        self, theta: np.ndarray, times: np.ndarray, traction_modes: np.ndarray
    ) -> np.ndarray:
        """Face compression in lateral modes at every frame, from rest at ``times[0]``.

        Parameters
        ----------
        theta : array_like
            ``(ε, a1, a2, λ)``.
        times : ndarray, shape (K,)
            Frame times, s.
        traction_modes : ndarray, shape (K, ny, nz)
            :meth:`to_modes` of the face traction at each frame (FOH between frames).

        Returns
        -------
        ndarray, shape (K, ny, nz)
            Lateral modes of the face compression (:meth:`from_modes` gives it on the
            nodes).
        """
        eps, a1, a2, lam = (float(v) for v in theta)
        kappa = eps * self.eigenvalues + lam  # < 0 for a valid θ
        rate = -kappa
        drive = self._g * (a1 - rate * a2)
        jump = (a2 * self._g * self._vface[:, None, None]).sum(axis=0)
        q = np.asarray(traction_modes, dtype=float)
        return _march(
            rate,
            drive,
            q,
            times,
            lambda z, k: np.tensordot(self._vface, z, axes=1) + jump * q[k],
        )


def _march(
    rate: np.ndarray,
    drive: np.ndarray,
    inputs: np.ndarray,
    times: np.ndarray,
    observe: Callable[[np.ndarray, int], np.ndarray],
) -> np.ndarray:
    """March decoupled modes ``z' = −rate·z + drive·u`` exactly over first-order-hold
    inputs ``u`` (``inputs[k]`` broadcasts against the modes), from rest at ``times[0]``;
    ``observe(z, k)`` is the output at frame ``k``."""
    z = np.zeros(np.broadcast_shapes(np.shape(rate), np.shape(drive)))
    out = [observe(z, 0)]
    cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for k, dt in enumerate(np.diff(np.asarray(times, dtype=float))):
        key = round(float(dt) * 1e9)
        coeffs = cache.get(key)
        if coeffs is None:
            decay, w0, w1 = foh_weights(rate, float(dt))
            coeffs = cache[key] = (decay, drive * w0, drive * w1)
        decay, c0, c1 = coeffs
        z = decay * z + c0 * inputs[k] + c1 * inputs[k + 1]
        out.append(observe(z, k + 1))
    return np.array(out)


class LayerModalPlant(ModalPlant):
    """The PDE copy under the contact-layer reading (docs/model.md §1), integrated exactly.

    Per lateral mode the depth modes ``c`` and the layer's traction ``t_L`` form one
    linear system driven by the total face traction ``q`` (FOH between frames):

        c'   = κ ⊙ c + a1 g (q − t_L),                     κ = ε μ + λ
        t_L' = (h/a2) [v_fᵀ((κ − λ) ⊙ c) + s a1 (q − t_L)] − (a1/a2) t_L,

    the bulk's face flux ``(2/hx) a1 t_B`` with ``t_B = q − t_L``, and eq. general1D
    ``t_L + γ ṫ_L = β h (φ_t − λφ)`` with ``φ_t`` at the face substituted (``β = 1/a1``,
    ``γ = a2/a1``, ``s = 2/hx``, ``g`` the face source in the depth modes, ``v_f`` their
    face values). The system is diagonalised per lateral mode and every eigenmode is
    integrated with the FOH weights: no time step. Its parameters are ``(ε, a1, a2, λ,
    h)``; the face has no instantaneous response (the layer's force is a state).
    """

    def face_response(
        self, theta: np.ndarray, times: np.ndarray, traction_modes: np.ndarray
    ) -> np.ndarray:
        """Face compression in lateral modes at every frame, from rest at ``times[0]``.

        Parameters
        ----------
        theta : array_like
            ``(ε, a1, a2, λ, h)``, ``h`` in mm.
        times, traction_modes
            As :meth:`ModalPlant.face_response`.
        """
        eps, a1, a2, lam, h = (float(v) for v in theta)
        if not all(math.isfinite(v) for v in (eps, a1, a2, lam, h)):
            raise CalibrationError("the layered PDE copy needs a finite θ")
        ny, nz = self.eigenvalues.shape[1:]
        nx = self.eigenvalues.shape[0]
        src = face_source_scale(self.grid)
        kappa = (eps * self.eigenvalues + lam).reshape(nx, -1).T  # (modes, nx)
        m = kappa.shape[0]
        g = np.broadcast_to(self._g[:, 0, 0], (m, nx))
        a = np.zeros((m, nx + 1, nx + 1))
        idx = np.arange(nx)
        a[:, idx, idx] = kappa
        a[:, :nx, nx] = -a1 * g
        a[:, nx, :nx] = (h / a2) * self._vface[None, :] * (kappa - lam)
        a[:, nx, nx] = -(h / a2) * src * a1 - a1 / a2
        b = np.zeros((m, nx + 1))
        b[:, :nx] = a1 * g
        b[:, nx] = (h / a2) * src * a1
        lam_a, u = np.linalg.eig(a)
        if np.abs(lam_a.imag).max(initial=0.0) > 1e-9 * np.abs(lam_a).max(initial=1.0):
            raise CalibrationError("the layered PDE copy has oscillating modes: θ is invalid")
        rate = -lam_a.real
        if not np.all(rate > 0):
            raise CalibrationError("the layered PDE copy is unstable for this θ")
        u = u.real
        drive = np.linalg.solve(u, b[:, :, None])[:, :, 0]  # U⁻¹ b
        out_row = np.einsum("i,mij->mj", self._vface, u[:, :nx, :])  # face value per eigenmode
        q = np.asarray(traction_modes, dtype=float).reshape(len(times), m, 1)
        out = _march(rate, drive, q, times, lambda z, k: np.einsum("mj,mj->m", out_row, z))
        return out.reshape(len(times), ny, nz)


def traction_inverse(force_weights: sp.sparray, grid: Grid, alpha: float = 1e-4) -> np.ndarray:
    """The smooth least-squares inverse ``R`` with ``t = R F`` (nodes × taxels).

    Minimises ``||W t − F||² + α' ||Δ_lat t||² + β (Σ t·A − ΣF)²`` with
    ``α' = α tr(WᵀW)/tr(ΔᵀΔ)`` and a heavy ``β``: the smoothest traction that explains
    the taxel forces and keeps the resultant (the taxel cells tile the pad, so force is
    conserved).
    """
    w = sp.csr_array(force_weights).toarray()
    mask = grid.mask.ravel()
    w = w[:, mask]
    n_taxel, n_node = w.shape
    lat = lateral_operator(grid).toarray() if grid.cross_section != "column" else np.eye(1)
    wtw = w.T @ w
    ltl = lat.T @ lat
    a = alpha * np.trace(wtw) / max(np.trace(ltl), 1e-300)
    area = np.full(n_node, grid.cell_area)
    beta = 1e3 * np.trace(wtw) / (n_node * grid.cell_area**2)
    m = wtw + a * ltl + beta * np.outer(area, area) + 1e-12 * np.trace(wtw) * np.eye(n_node)
    rhs = w.T + beta * np.outer(area, np.ones(n_taxel))
    r = np.linalg.solve(m, rhs)
    full = np.zeros((grid.mask.size, n_taxel))
    full[mask] = r
    return full


CONTACT_EXPONENTS = (0.5, 0.75, 1.0)
"""Pressure profiles ``(1 − r²/a²)^m`` of :func:`compact_traction`: Hertz's half-space
(``m = 1/2``), a Winkler layer under a sphere (``m = 1``) and between."""


def compact_traction(
    forces: np.ndarray,
    force_weights: sp.sparray,
    grid: Grid,
    exponents: Sequence[float] = CONTACT_EXPONENTS,
    radii_mm: np.ndarray | None = None,
    centre_yz: tuple[float, float] | None = None,
) -> np.ndarray:
    """Face tractions of a compact contact that explain the taxel forces, frame by frame.

    The smooth inverse (:func:`traction_inverse`) spreads force beyond the contact; under
    the contact-layer reading the face answers the traction locally, so what it puts
    below the taxel scale matters (docs/model.md §8). Here every frame's traction is a
    pressure ``p0 (1 − r²/a²)₊^m`` about the run's force centroid: for each candidate
    ``(a, m)`` the peak ``p0 ≥ 0`` is the least-squares fit of ``W t`` to the forces, and
    the candidate with the smallest misfit is kept. A contact model, not a measurement:
    ``calibrate`` fits with this and with the smooth inverse and counts their
    difference as a systematic error.

    Parameters
    ----------
    forces : ndarray, shape (K, n_taxels)
        Gated taxel forces, N.
    force_weights : sparse matrix, shape (n_taxels, ny·nz)
        ``W`` (mm²).
    grid : Grid
    exponents : sequence of float
        The profiles' exponents ``m``.
    radii_mm : ndarray, optional
        Candidate contact radii (default: every 0.1 of the node spacing up to the face's
        half-diagonal).
    centre_yz : tuple of float, optional
        The contact's centre, mm (default: the centroid of the run's forces spread over
        the nodes by ``Wᵀ``).

    Returns
    -------
    ndarray, shape (K, ny, nz)
        Traction, N/mm².
    """
    w = sp.csr_array(force_weights)
    f = np.asarray(forces, dtype=float)
    weight = np.asarray(w.T @ f.sum(axis=0)).ravel()
    if weight.sum() <= 0:
        return np.zeros((f.shape[0], grid.ny, grid.nz))
    shapes = _contact_shapes(weight, grid, exponents, radii_mm, centre_yz)
    cols = (w @ shapes.T).T  # (candidates, taxels)
    norm = np.einsum("ij,ij->i", cols, cols)
    ok = norm > 0
    shapes, cols, norm = shapes[ok], cols[ok], norm[ok]
    proj = f @ cols.T  # (K, candidates)
    peak = np.maximum(proj, 0.0) / norm[None, :]
    misfit = -(2.0 * peak * proj - peak**2 * norm[None, :])  # ||pC − F||² − ||F||²
    best = np.argmin(misfit, axis=1)
    out = peak[np.arange(f.shape[0]), best][:, None] * shapes[best]
    return out.reshape(f.shape[0], grid.ny, grid.nz)


def _contact_shapes(
    weight: np.ndarray,
    grid: Grid,
    exponents: Sequence[float],
    radii_mm: np.ndarray | None,
    centre_yz: tuple[float, float] | None,
) -> np.ndarray:
    """The candidate profiles ``(1 − r²/a²)₊^m`` on the face nodes, one row each, about
    ``centre_yz`` or the centroid of the nodal ``weight`` (:func:`compact_traction`)."""
    y, z = (c.ravel() for c in grid.face_coordinates())
    if centre_yz is None:
        cy, cz = (weight @ y) / weight.sum(), (weight @ z) / weight.sum()
    else:
        cy, cz = centre_yz
    r2 = (y - cy) ** 2 + (z - cz) ** 2
    if radii_mm is None:
        step = 0.1 * min(grid.hy, grid.hz)
        radii_mm = np.arange(step, math.sqrt(r2.max()) + step, step)
    shapes = np.array(
        [np.clip(1.0 - r2 / a**2, 0.0, None) ** m for m in exponents for a in radii_mm]
    )
    shapes *= grid.mask.ravel()[None, :]
    return shapes


def cell_inverse(force_weights: sp.sparray, grid: Grid) -> np.ndarray:
    """The piecewise-constant inverse: each taxel's force spread evenly over its cell.

    ``t_k = Σ_i (F_i / A_i) W_ik / (h_y h_z)`` — the pressure of cell ``i`` on the part
    of node ``k``'s tributary area inside it. Not used by ``calibrate``: its jumps at
    the cell edges are lateral structure that no contact has, and a fit driven by it is
    far off (docs/calibration.md §5); the traction-model term of the intervals compares
    two smoothings of :func:`traction_inverse` instead.
    """
    w = sp.csr_array(force_weights).toarray()
    area = w.sum(axis=1)
    safe = np.where(area > 0, area, 1.0)
    r = (w / safe[:, None]).T / grid.cell_area
    r[~grid.mask.ravel()] = 0.0
    return r


@dataclass
class FaceData:
    """The contact-face data of one run.

    Attributes
    ----------
    times : ndarray, shape (K,)
    traction_modes : ndarray, shape (K, ny, nz)
        Lateral modes of the traction reconstructed from the taxel forces.
    displacement : ndarray, shape (K, n)
        Measured taxel compressions, mm (the taxels on the sample).
    window_start : int
        First frame whose residual counts (the model still runs from rest).
    """

    times: np.ndarray
    traction_modes: np.ndarray
    displacement: np.ndarray
    window_start: int = 0


def denoise_taxel_forces(forces: np.ndarray, noise_var: float, window: int = 7) -> np.ndarray:
    """Estimate a run's taxel forces from the sensor's noisy readings.

    1. *Signal subspace.* The forces of a run form a ``K × n`` matrix whose signal has
       low rank (a few spatial patterns with their time courses) while white noise
       spreads over all ``n`` dimensions: singular values above the noise edge
       ``σ(√K + √n)`` (Marchenko–Pastur) are kept, the rest dropped.
    2. *Time.* A cubic Savitzky–Golay filter over ``window`` frames removes most of the
       noise left in the kept patterns (no distortion of forces smooth on that scale).

    Why it matters: the face responds *instantly* to the traction through ``a2 f_t``
    (the plant integrates ``φ − a2 f``), so raw force noise enters the predicted
    compressions directly and biases an output-error fit (errors in variables).
    Apply it to gated forces (not activated → 0): the clipped noise floor of an
    unloaded taxel is not a force.
    """
    from scipy.signal import savgol_filter

    x = np.asarray(forces, dtype=float)
    if noise_var <= 0 or min(x.shape) < 2:
        return x.copy()
    u, s, vt = np.linalg.svd(x, full_matrices=False)
    edge = math.sqrt(noise_var) * (math.sqrt(x.shape[0]) + math.sqrt(x.shape[1]))
    r = max(int(np.sum(s > edge)), 1)
    out = (u[:, :r] * s[:r]) @ vt[:r]
    if x.shape[0] > window:
        out = savgol_filter(out, window, 3, axis=0, mode="interp")
    return np.maximum(out, 0.0)


Reconstruction = np.ndarray | Callable[[np.ndarray], np.ndarray]
"""Taxel forces → face traction: a linear inverse (nodes × taxels, e.g.
:func:`traction_inverse`) or a function of the ``(K, n_taxels)`` forces returning
``(K, ny, nz)`` tractions (e.g. :func:`compact_traction` with its weights bound)."""


def reconstruct(inverse: Reconstruction, forces: np.ndarray, grid: Grid) -> np.ndarray:
    """The tractions ``(K, ny, nz)`` that ``inverse`` gives for the forces ``(K, n)``."""
    if callable(inverse):
        return np.asarray(inverse(forces), dtype=float).reshape(len(forces), grid.ny, grid.nz)
    return (forces @ inverse.T).reshape(len(forces), grid.ny, grid.nz)


def face_data(
    frames: Sequence[SensorFrame],
    plant: ModalPlant,
    inverse: Reconstruction,
    taxels: np.ndarray,
    window_start_s: float = 0.0,
    noise_var: float = 0.0,
    gate_n: float | None = None,
) -> FaceData:
    """Turn a run's frames into :class:`FaceData` (taxel forces → traction modes).

    Taxels that are not activated are read as 0 (the clipped noise floor of an
    unloaded taxel is not a force) — or, with ``gate_n``, taxels reading at most
    ``gate_n``; with ``noise_var > 0`` the forces are then denoised
    (:func:`denoise_taxel_forces`).
    """
    if len(frames) < 3:
        raise CalibrationError("a run needs at least 3 frames for the contact-face fit")
    g = plant.grid
    t = np.array([f.t for f in frames])
    forces = np.array([f.taxel_force for f in frames], dtype=float)
    if gate_n is None:
        on = np.array([f.activated for f in frames], dtype=bool)
    else:
        on = forces > gate_n
    forces = denoise_taxel_forces(np.where(on, forces, 0.0), noise_var)
    traction = reconstruct(inverse, forces, g)
    disp = np.array([f.taxel_displacement for f in frames], dtype=float)[:, taxels]
    start = int(np.searchsorted(t - t[0], window_start_s - 1e-9))
    return FaceData(t, plant.to_modes(traction), disp, start)


@dataclass
class FaceFit:
    """Result of the contact-face fit.

    Attributes
    ----------
    theta : ndarray, shape (p,)
        θ̂ (``p = 4``), and the contact layer ``h`` after it with :class:`LayerModalPlant`
        (``p = 5``).
    covariance_log : ndarray, shape (p, p)
        Block-sandwich covariance of ``log |θ̂|``.
    halfwidth : ndarray, shape (p,)
        95 % half-widths in θ (delta method).
    singular_values : ndarray, shape (p,)
        Of the Jacobian in log-parameters (scaled by the residual RMS: information per
        direction).
    directions : ndarray, shape (p, p)
        Right singular vectors (rows), strongest first.
    identified : ndarray of bool, shape (p,)
        Directions above the rank tolerance.
    residual_rms : float
        RMS displacement residual, mm.
    n_blocks, dof : int
        Covariance blocks and the ``t`` quantile's degrees of freedom.
    cost_history : list of float
    nfev : int
    """

    theta: np.ndarray
    covariance_log: np.ndarray
    halfwidth: np.ndarray
    singular_values: np.ndarray
    directions: np.ndarray
    identified: np.ndarray
    residual_rms: float
    n_blocks: int
    dof: int
    nfev: int

    @property
    def condition(self) -> float:
        """Condition number of the Jacobian in log-parameters."""
        s = self.singular_values
        return float(s[0] / s[-1]) if s[-1] > 0 else math.inf

    @property
    def all_identified(self) -> bool:
        """Every direction of log θ is determined."""
        return bool(self.identified.all())

    def unidentified_combinations(self) -> list[str]:
        """The poorly determined combinations, as products of powers of the parameters."""
        out = []
        for v, ok in zip(self.directions, self.identified, strict=True):
            if ok:
                continue
            out.append(_combination(v))
        return out

    def identified_combinations(self) -> list[str]:
        """The determined combinations (for the report when not all are)."""
        return [
            _combination(v) for v, ok in zip(self.directions, self.identified, strict=True) if ok
        ]


def _signs(n: int) -> np.ndarray:
    """Signs of the parameters: θ's four, then the contact layer ``h > 0``."""
    return np.concatenate([_SIGNS, np.ones(n - _SIGNS.size)])


def _combination(v: np.ndarray) -> str:
    names = ("ε", "a1", "a2", "|λ|", "h")[: v.size]
    k = int(np.argmax(np.abs(v)))
    v = v / v[k]
    parts = []
    for name, p in zip(names, v, strict=True):
        if abs(p) < 0.1:
            continue
        parts.append(name if abs(p - 1) < 0.05 else f"{name}^{p:.2g}")
    return "·".join(parts)


def fit_face(
    plant: ModalPlant,
    displacement_weights: np.ndarray,
    runs: Sequence[FaceData],
    start: np.ndarray,
    block_s: float = 1.0,
    rank_tol: float = 1e-3,
    level: float = 0.95,
    max_nfev: int = 200,
) -> FaceFit:
    """Output-error fit of θ to the contact-face data of one or more runs.

    Parameters
    ----------
    plant : ModalPlant
        The PDE copy.
    displacement_weights : ndarray, shape (n, ny·nz)
        Taxel displacement interpolation (rows of the taxels in ``FaceData``).
    runs : sequence of FaceData
        Current and replayed runs (stacked: their residuals are concatenated).
    start : ndarray, shape (p,)
        Starting θ (signs as θ: ε, a1, a2 > 0, λ < 0), with ``h > 0`` after it for a
        :class:`LayerModalPlant`.
    block_s : float
        Covariance time-block length, s.
    rank_tol : float
        Relative singular value below which a direction counts as unidentified.
    """
    if not runs:
        raise CalibrationError("no contact-face data to fit")
    st = np.asarray(start, dtype=float)
    signs = _signs(st.size)
    if np.any(st * signs <= 0):
        raise CalibrationError("the fit needs a start with ε, a1, a2 (, h) > 0 and λ < 0")
    to_taxels = _modes_to_taxels(plant, displacement_weights)
    scale = max(
        float(
            np.sqrt(
                np.mean(
                    np.concatenate([r.displacement[r.window_start :].ravel() for r in runs]) ** 2
                )
            )
        ),
        1e-12,
    )
    residuals = _residuals(plant, to_taxels, runs, signs, scale)
    sol = _least_squares(residuals, np.log(np.abs(st)), max_nfev)
    return _face_fit(sol, signs, scale, runs, block_s, rank_tol, level)


def _modes_to_taxels(plant: ModalPlant, displacement_weights: np.ndarray) -> np.ndarray:
    """Modal face → taxel displacement in one matrix."""
    dw = np.asarray(displacement_weights, dtype=float)
    ny, nz = plant.grid.ny, plant.grid.nz
    eye = np.eye(ny * nz).reshape(ny * nz, ny, nz)
    return dw @ plant.from_modes(eye).reshape(ny * nz, ny * nz).T


def _residuals(
    plant: ModalPlant,
    to_taxels: np.ndarray,
    runs: Sequence[FaceData],
    signs: np.ndarray,
    scale: float,
) -> Callable[[np.ndarray], np.ndarray]:
    """The fit's residuals in log-parameters: the copy's taxel compressions minus the
    measured ones over every run's window, stacked, in units of the data's RMS."""

    def predict(theta: np.ndarray, run: FaceData) -> np.ndarray:
        modes = plant.face_response(theta, run.times, run.traction_modes)
        return modes.reshape(modes.shape[0], -1) @ to_taxels.T

    n_res = sum(r.displacement[r.window_start :].size for r in runs)

    def residuals(p: np.ndarray) -> np.ndarray:
        theta = signs * np.exp(p)
        try:
            parts = [
                (predict(theta, r) - r.displacement)[r.window_start :].ravel() / scale for r in runs
            ]
        except (CalibrationError, np.linalg.LinAlgError):
            # a θ without a standard linear solid (oscillating or unstable copy): far off
            return np.full(n_res, _INVALID_RESIDUAL)
        return np.concatenate(parts)

    return residuals


def _least_squares(
    residuals: Callable[[np.ndarray], np.ndarray], p0: np.ndarray, max_nfev: int
) -> OptimizeResult:
    """Levenberg–Marquardt from ``p0`` (θ's four), or trust-region in a box (with h)."""
    if p0.size == 4:
        return least_squares(
            residuals, p0, method="lm", x_scale=1.0, max_nfev=max_nfev, xtol=1e-12, ftol=1e-12
        )
    # the layered copy has directions the face barely sees (docs/model.md §8); within
    # a box of four decades about the start the fit cannot run off to 0 or ∞ there
    return least_squares(
        residuals,
        p0,
        method="trf",
        bounds=(p0 - _LOG_BOX, p0 + _LOG_BOX),
        x_scale=1.0,
        max_nfev=max_nfev,
        xtol=1e-12,
        ftol=1e-12,
    )


def _block_scores(
    jac: np.ndarray, r: np.ndarray, runs: Sequence[FaceData], block_s: float
) -> np.ndarray:
    """``Jᵀr`` per time block of each run: the block sandwich's meat, one row a block."""
    blocks = []
    offset = 0
    for run in runs:
        t = run.times[run.window_start :]
        n_taxel = run.displacement.shape[1]
        key = ((t - t[0]) // block_s).astype(int)
        for b in np.unique(key):
            rows = np.flatnonzero(key == b)
            idx = (offset + rows[:, None] * n_taxel + np.arange(n_taxel)[None, :]).ravel()
            blocks.append(jac[idx].T @ r[idx])
        offset += t.size * n_taxel
    return np.array(blocks)


def _face_fit(
    sol: OptimizeResult,
    signs: np.ndarray,
    scale: float,
    runs: Sequence[FaceData],
    block_s: float,
    rank_tol: float,
    level: float,
) -> FaceFit:
    """θ̂, its block-sandwich covariance and what the Jacobian's SVD says is identified."""
    theta = signs * np.exp(sol.x)
    jac = sol.jac
    r = sol.fun
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    identified = s > rank_tol * s[0]
    sb = _block_scores(jac, r, runs, block_s)
    n_blocks = sb.shape[0]
    dof = max(n_blocks - theta.size, 1)
    info = jac.T @ jac
    inv = np.linalg.pinv(info)
    cov = inv @ (sb.T @ sb * (n_blocks / dof)) @ inv
    q = float(stats.t.ppf(0.5 + level / 2, dof))
    half_log = q * np.sqrt(np.maximum(np.diag(cov), 0.0))
    rms = float(np.sqrt(np.mean(r**2))) * scale
    return FaceFit(
        theta=theta,
        covariance_log=cov,
        halfwidth=np.abs(theta) * half_log,
        singular_values=s / max(float(np.sqrt(np.mean(r**2))), 1e-300),
        directions=vt,
        identified=identified,
        residual_rms=rms,
        n_blocks=n_blocks,
        dof=dof,
        nfev=int(sol.nfev),
    )


def reconstruction_bias(
    plant: ModalPlant,
    displacement_weights: np.ndarray,
    runs: Sequence[FaceData],
    theta: np.ndarray,
    force_weights: sp.sparray,
    inverse: Reconstruction,
    gate_n: float,
    block_s: float = 1.0,
) -> np.ndarray:
    """Parametric-bootstrap estimate of the bias that the traction reconstruction causes.

    The taxels see the traction only through their cells (``F = W t``) and read small
    forces as 0; the reconstruction ``R F`` therefore differs from the true traction
    below the taxel scale, and θ̂ inherits that. Taking θ̂ and the reconstructed traction
    as the truth, the same round trip is simulated — compressions from the PDE copy,
    taxel forces ``W t`` gated at ``gate_n``, reconstruction, fit — and the fitted θ
    minus θ̂ estimates the bias (returned; ``θ̂ − bias`` is the corrected estimate).
    """
    w = sp.csr_array(force_weights)
    dw = np.asarray(displacement_weights, dtype=float)
    to_taxels = _modes_to_taxels(plant, dw)
    synthetic = []
    for run in runs:
        modes = plant.face_response(theta, run.times, run.traction_modes)
        disp = modes.reshape(modes.shape[0], -1) @ to_taxels.T
        nodal = plant.from_modes(run.traction_modes).reshape(run.times.size, -1)
        forces = (w @ nodal.T).T
        forces = np.where(forces > gate_n, forces, 0.0)
        traction = reconstruct(inverse, forces, plant.grid)
        synthetic.append(FaceData(run.times, plant.to_modes(traction), disp, run.window_start))
    refit = fit_face(plant, dw, synthetic, theta, block_s=block_s)
    return refit.theta - np.asarray(theta, float)
