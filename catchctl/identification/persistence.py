"""Persistent excitation as numbers, and the name of what is not excited.

Paper eq. (PE1): ``∫_t^{t+τ} ψψᵀ dt ≻ 0``. The parameters differ by orders of magnitude
(ε ~ 10²–10⁴ mm²/s, a2 ~ 10⁻⁴–25 mm³/N), so the raw Gramian's eigenvalues mean
nothing; the figures are those of the *normalised* Gramian

    C = D^{−1/2} G D^{−1/2},   D = diag G,

(the columns scaled to unit RMS: a correlation matrix, eigenvalues in [0, 4], trace 4).
``λ_min(C) = 1`` means four orthogonal columns; ``λ_min(C) → 0`` means a combination of
columns carries no information, and its eigenvector says which. ``G`` is the weighted,
noise-corrected Gramian of the estimator (observer.py), so a column that carries only
sensor noise counts as unexcited, not as excitation.

Two verdicts, both reported:

- *persistently exciting*: no column is empty or noise only (``G_jj`` above the
  numerical floor and, when the regressor is noisy, its noise-free part at least
  ``min_snr`` times its noise part), and ``λ_min(C) ≥ threshold``;
- *identified*: the 95 % intervals are narrower than ``rel_tol`` of each value — the
  statistical reading of PE for the amount of data at hand (calibrate's verdict).

When either fails, :func:`diagnose` names the direction — the eigenvector of ``C``'s
smallest eigenvalue, by the parameters that dominate it — and the excitation that would
fill it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "DEFAULT_MIN_SNR",
    "DEFAULT_PE_THRESHOLD",
    "FIXES",
    "LABELS",
    "PEReport",
    "diagnose",
    "pe_report",
]

DEFAULT_PE_THRESHOLD = 1e-10
"""Smallest admissible eigenvalue of the normalised Gramian: numerical rank. Nearly
quasi-static materials (the metals) have ``λ_min`` of 1e-7 and are still identified to
1e-5 from noise-free data, so the statistical verdict (interval widths) carries the rest."""
DEFAULT_MIN_SNR = 100.0
"""Smallest admissible noise-free-to-noise energy of a regressor column. A multisine or
chirp gives ~10⁴ in the force-rate column; a held force (creep test) gives < 10."""

LABELS = ("ε (diffusion)", "a1 (force gain)", "a2 (force-rate gain)", "λ (decay)")
SHORT = ("ε", "a1", "a2", "λ")

FIXES = {
    0: "add slow content with holds (a ramp or a low-band multisine) so that the "
    "deformation spreads in depth and sideways over time",
    1: "add a program that holds several force levels (step or ramp) so that the force "
    "level varies independently of its rate",
    2: "add a program with force changes (chirp or multisine): a held force leaves f_t = 0",
    3: "add longer holds or slower content (step, ramp) so that the creep towards "
    "equilibrium is seen",
}
SCALE_FIX = (
    "add faster content (a chirp to a higher frequency) or sample faster: the response is "
    "nearly quasi-static, so the rate φ_t that fixes the overall scale of θ is small"
)


@dataclass(frozen=True)
class PEReport:
    """The persistence-of-excitation figures of a Gramian.

    Attributes
    ----------
    normalised : ndarray, shape (4, 4)
        ``C`` (rows/columns of unexcited parameters are 0).
    eigenvalues : ndarray, shape (4,)
        Of ``C``, ascending.
    eigenvectors : ndarray, shape (4, 4)
        Columns, matching ``eigenvalues``.
    excited : ndarray of bool, shape (4,)
        Columns with excitation above noise.
    snr : ndarray, shape (4,)
        Noise-free over noise energy per column (inf without a noise model).
    threshold : float
        The admissible ``λ_min``.
    duration_s : float
        Length of the window (longest run), s.
    column_rms : ndarray, shape (4,)
        ``√G_jj``: the scaling of the normalisation.
    alive : ndarray of bool, shape (4,)
        Columns above the numerical floor (before the noise test).
    """

    normalised: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    excited: np.ndarray
    snr: np.ndarray
    threshold: float
    duration_s: float
    column_rms: np.ndarray
    alive: np.ndarray

    @property
    def min_eig(self) -> float:
        """``λ_min(C)`` (0 if a column is unexcited)."""
        return float(self.eigenvalues[0]) if self.excited.all() else 0.0

    @property
    def condition(self) -> float:
        """``λ_max(C)/λ_min(C)`` (inf if singular)."""
        lo = self.min_eig
        return float(self.eigenvalues[-1] / lo) if lo > 0 else float("inf")

    @property
    def persistent(self) -> bool:
        """The data are persistently exciting (module docstring)."""
        return bool(self.excited.all() and self.min_eig >= self.threshold)

    @property
    def weakest(self) -> np.ndarray:
        """Unit vector of the least excited direction (normalised coordinates)."""
        if not self.excited.all():
            v = np.zeros(4)
            v[int(np.argmin(np.where(self.excited, np.inf, self.snr)))] = 1.0
            return v
        v = self.eigenvectors[:, 0]
        return v / v[np.argmax(np.abs(v))]

    def to_dict(self) -> dict[str, object]:
        """Plain data for the log and the calibration file."""
        return {
            "min_eigenvalue": self.min_eig,
            "condition_number": self.condition,
            "eigenvalues": self.eigenvalues.tolist(),
            "persistent": self.persistent,
            "threshold": self.threshold,
            "normalisation": "columns scaled to unit RMS (C = D^-1/2 G D^-1/2)",
            "excited": [bool(e) for e in self.excited],
            "weakest_direction": self.weakest.tolist(),
            "window_s": self.duration_s,
        }


def pe_report(
    gramian: np.ndarray,
    noise_gramian: np.ndarray | None = None,
    threshold: float = DEFAULT_PE_THRESHOLD,
    min_snr: float = DEFAULT_MIN_SNR,
    duration_s: float = float("nan"),
    alive: np.ndarray | None = None,
) -> PEReport:
    """PE figures of the (noise-corrected) Gramian ``gramian`` (model.md §3).

    Parameters
    ----------
    gramian : ndarray, shape (4, 4)
        ``∫ψψᵀ`` of the noise-free regressor (as estimated).
    noise_gramian : ndarray, shape (4, 4), optional
        The noise part removed from it; its diagonal sets each column's SNR.
    threshold : float
        Admissible ``λ_min`` of the normalised Gramian.
    min_snr : float
        Smallest admissible noise-free-to-noise energy of a column.
    duration_s : float
        Window length, for the report.
    alive : ndarray of bool, shape (4,), optional
        Columns that are not identically zero (the estimator's
        :func:`~catchctl.identification.observer.live_columns`, which compares columns
        of the same rows); default: a positive diagonal entry (a relative floor across
        columns would depend on the parameters' units).
    """
    g = 0.5 * (np.asarray(gramian, float) + np.asarray(gramian, float).T)
    d = np.diag(g).copy()
    if alive is None:
        alive = d > 0
    alive = np.asarray(alive, dtype=bool) & (d > 0)
    snr = np.full(4, np.inf)
    if noise_gramian is not None:
        nd = np.diag(np.asarray(noise_gramian, float))
        with np.errstate(divide="ignore", invalid="ignore"):
            snr = np.where(nd > 0, np.maximum(d, 0.0) / nd, np.inf)
    excited = alive & (snr >= min_snr)
    c, ev, vec = _normalised_spectrum(g, d, excited)
    return PEReport(
        c,
        np.maximum(ev, 0.0),
        vec,
        excited,
        snr,
        float(threshold),
        float(duration_s),
        np.sqrt(np.maximum(d, 0.0)),
        alive,
    )


def _normalised_spectrum(
    g: np.ndarray, d: np.ndarray, excited: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``C = D^-1/2 G D^-1/2`` on the excited columns (0 elsewhere) and its eigenvalues
    and eigenvectors, smallest first; an unexcited parameter is an eigen-direction of
    eigenvalue 0."""
    c = np.zeros((4, 4))
    idx = np.flatnonzero(excited)
    if not idx.size:
        return c, np.zeros(4), np.eye(4)
    s = 1.0 / np.sqrt(d[idx])
    c[np.ix_(idx, idx)] = g[np.ix_(idx, idx)] * s[:, None] * s[None, :]
    mu, v = np.linalg.eigh(c[np.ix_(idx, idx)])
    full = np.zeros((4, idx.size))
    full[idx] = v
    dead = np.flatnonzero(~excited)
    ev = np.concatenate([np.zeros(dead.size), mu])
    vec = np.concatenate([np.eye(4)[:, dead], full], axis=1)
    order = np.argsort(ev, kind="stable")
    return c, ev[order], vec[:, order]


def _dominant(v: np.ndarray) -> list[int]:
    """Parameters carrying most of a direction (largest first, ≥ 80 % of its energy)."""
    order = np.argsort(-np.abs(v))
    energy = np.cumsum(v[order] ** 2) / max(float(np.sum(v**2)), 1e-300)
    k = int(np.searchsorted(energy, 0.8) + 1)
    return [int(i) for i in order[:k]]


def diagnose(
    report: PEReport, theta: np.ndarray | None = None, weak: np.ndarray | None = None
) -> list[str]:
    """Lines naming the unexcited (or weakest) direction and the excitation that fixes it.

    Parameters
    ----------
    report : PEReport
    theta : ndarray, shape (4,), optional
        The estimate: a weakest direction along θ itself (in normalised units) is the
        overall scale of θ, fixed only by the rate ``φ_t`` (a nearly quasi-static run).
    weak : ndarray, shape (4,), optional
        A direction (normalised units) to name instead of ``report.weakest``.
    """
    lines = []
    dead = [i for i in range(4) if not report.excited[i]]
    for i in dead:
        snr = report.snr[i]
        why = (
            f"only sensor noise (signal/noise {snr:.2g})"
            if report.alive[i]
            else "no excitation at all (the column is zero up to round-off)"
        )
        lines.append(f"{LABELS[i]} is unexcited: its regressor column carries {why}; {FIXES[i]}")
    if dead and weak is None:
        return lines
    v = report.weakest if weak is None else np.asarray(weak, float)
    v = v / max(float(np.linalg.norm(v)), 1e-300)
    if theta is not None and report.excited.all():
        u = np.asarray(theta, float) * report.column_rms
        u = u / max(float(np.linalg.norm(u)), 1e-300)
        if abs(float(u @ v)) > 0.9:
            lines.append(
                "least excited direction: the overall scale of θ ("
                + " ".join(f"{v[i]:+.2f}·{SHORT[i]}" for i in range(4))
                + f", normalised units); {SCALE_FIX}"
            )
            return lines
    dom = _dominant(v)
    if len(dom) == 1:
        i = dom[0]
        lines.append(f"least excited direction: {LABELS[i]}; {FIXES[i]}")
    else:
        combo = " ".join(f"{v[i]:+.2f}·{SHORT[i]}" for i in dom)
        lines.append(
            f"least excited direction: {combo} (normalised units); "
            f"{FIXES[dom[0]]}; or {FIXES[dom[1]]}"
        )
    return lines
