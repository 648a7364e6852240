"""Regression rows of the full-field channel: ``Ψ = [Δφ, f, f_t, φ]`` per row (model.md §3).

The discrete PDE (paper eq. 3dpde) holds node by node, ``φ_t = ε Δφ + a1 f + a2 f_t + λ φ``,
with ``f = 2 t / hx`` on the contact-face layer (the traction ``t`` spread over the face's
half cell) and ``f = 0`` below it. Each node is therefore a regression row; ``a1, a2``
appear only in the face rows, ``ε, λ`` in all of them.

Where the force comes from
    ``"field"``: the field channel's face traction, node by node (the simulator's
    ground truth of the applied traction; a pressure-sensitive film would give it).
    ``"taxels"``: the fingertip's taxel forces, which are what a real rig measures.
    A taxel force is the integral of the traction over the taxel's cell
    (``F_i = Σ_k W_ik t_k``, :meth:`catchctl.sensing.sensor_model.SensorModel.force_weights`),
    so the same linear combination of the face-node equations,
    ``Σ_k W̄_ik (φ_t − εΔφ − λφ)_k = a1 (2/hx) F_i/A_i + a2 (2/hx) Ḟ_i/A_i``
    (``W̄ = W / A``, ``A_i`` the row sums, the taxel's area on the face), is an exact
    regression row that needs only the measured ``F_i``. The face layer then contributes
    one row per taxel; the layers below keep one row per node.

Rows are ordered with the force-carrying rows last, so that the force columns are short
arrays over the last ``n_force_rows`` rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp

from catchctl.core.frames import SensorFrame
from catchctl.core.names import FORCE_SOURCES
from catchctl.errors import CalibrationError
from catchctl.model.grid import Grid
from catchctl.model.laplacian import face_source_scale, laplacian, node_index

__all__ = ["FORCE_SOURCES", "FieldRegressor", "RegressorSample", "estimate_taxel_noise"]

ForceSource = Literal["field", "taxels"]


@dataclass(frozen=True)
class RegressorSample:
    """The raw data of one frame for the regression.

    Attributes
    ----------
    phi : ndarray, shape (n_nodes,)
        ``φ`` on the grid's unknown nodes (packed order), mm.
    force : ndarray, shape (n_force_rows,)
        The PDE's force density ``f`` on the last ``n_force_rows`` rows, N/mm³ (zero on
        the other rows, which are not stored).
    noise_var : ndarray or None
        Variance of the noise in ``force`` per force row (the regressor's noise model),
        (N/mm³)²; None when the force is taken as exact.
    """

    phi: np.ndarray
    force: np.ndarray
    noise_var: np.ndarray | None = None


class FieldRegressor:
    """Turns full-field frames into regression rows on ``grid``.

    The filters act on node fields (``Fⁿ[Δφ] = Δ Fⁿ[φ]``: Δ is time-invariant, so one
    Laplacian per frame, of the filtered field); :meth:`rows` maps a node field to rows.

    Parameters
    ----------
    grid : Grid
        The station's grid (the field channel lives on it).
    force_source : {"field", "taxels"}
        Where ``f`` comes from (module docstring).
    force_weights : sparse matrix, shape (n_taxels, ny·nz), optional
        Taxel force weights (mm²); required for ``"taxels"``. Taxels whose cell does not
        touch the sample are dropped.
    gate_inactive : bool
        ``"taxels"``: take the force of a taxel that is not activated as 0. A taxel
        below its threshold reads its noise floor, which the sensor clips at 0 — a
        positive bias that would otherwise enter every row of the unloaded face.
    force_noise_var : float, optional
        ``"taxels"``: variance of one taxel's force noise, N² (see
        :func:`estimate_taxel_noise`); the samples then carry their rows' noise variance
        for the errors-in-variables correction.
    taxels : array of int, optional
        Use only these taxels, ungated.
    gate_n : float, optional
        Gate at this force (N) instead of the sensor's activation flag (a sensitivity
        check of the gate's truncation of small forces).
    """

    def __init__(
        self,
        grid: Grid,
        force_source: ForceSource = "field",
        force_weights: sp.sparray | sp.spmatrix | None = None,
        gate_inactive: bool = True,
        force_noise_var: float | None = None,
        taxels: np.ndarray | None = None,
        gate_n: float | None = None,
    ) -> None:
        if force_source not in FORCE_SOURCES:
            raise ValueError(f"force source must be one of {FORCE_SOURCES}, got {force_source!r}")
        self.grid = grid
        self.force_source = force_source
        self.gate_inactive = bool(gate_inactive)
        self.gate_n = gate_n
        self._lap = laplacian(grid).tocsr()
        self._nodes = node_index(grid)
        self._n_face = grid.n_face
        self.n_nodes = grid.n_nodes
        self._interior = self.n_nodes - self._n_face
        self._scale = face_source_scale(grid)
        self._taxels: np.ndarray | None = None
        self._noise_row: np.ndarray | None = None
        if force_noise_var is not None and not (
            np.isfinite(force_noise_var) and force_noise_var >= 0
        ):
            raise ValueError(f"force noise variance must be >= 0, got {force_noise_var!r}")
        if force_source == "taxels":
            if force_weights is None:
                raise ValueError("force_source='taxels' needs the taxel force_weights")
            w = sp.csr_array(force_weights)[:, self._nodes]
            area = np.asarray(w.sum(axis=1)).ravel()
            keep = np.flatnonzero(area > 1e-9 * max(area.max(initial=0.0), 1e-300))
            if taxels is not None:
                keep = np.intersect1d(keep, np.asarray(taxels, dtype=int))
                self.gate_inactive = False
            if keep.size == 0:
                raise CalibrationError("no taxel of the fingertip lies on the sample")
            self._taxels = keep
            self._w = sp.csr_array(sp.diags(1.0 / area[keep]) @ w[keep])
            self._force_factor = self._scale / area[keep]
            self.n_rows = self._interior + keep.size
            self.n_force_rows = int(keep.size)
            if force_noise_var:
                self._noise_row = force_noise_var * self._force_factor**2
        else:
            self.n_rows = self.n_nodes
            self.n_force_rows = self._n_face

    @property
    def taxels_used(self) -> np.ndarray | None:
        """Indices of the taxels that give rows (``"taxels"`` source), else None."""
        return self._taxels

    def describe(self) -> dict[str, object]:
        """Plain-data description for logs and the calibration file."""
        return {
            "channel": "field",
            "force_source": self.force_source,
            "gate_inactive": self.gate_inactive,
            "rows": self.n_rows,
            "force_rows": self.n_force_rows,
        }

    def noise_spatial_factors(self) -> np.ndarray:
        """``Σ_rows Σ_j S^a_ij S^b_ij`` for white node noise, per row group, shape (2, 2, 2).

        Group 0: the rows without force, group 1: the force rows (nodes, or taxel
        combinations ``W̄``); ``a, b`` ∈ {0: the node field itself, 1: its Laplacian}.
        The expected Gramian of a field's independent node noise through a row's linear
        map is this factor times the noise's temporal covariance (layer_fit.py).
        """
        lap = self._lap
        n_in = self._interior
        maps_in = (sp.eye(self.n_nodes, format="csr")[:n_in], lap[:n_in])
        face_id = sp.eye(self.n_nodes, format="csr")[n_in:]
        face_lap = lap[n_in:]
        if self.force_source == "taxels":
            maps_face = (sp.csr_array(self._w @ face_id), sp.csr_array(self._w @ face_lap))
        else:
            maps_face = (face_id, face_lap)
        out = np.zeros((2, 2, 2))
        for g, maps in enumerate((maps_in, maps_face)):
            for a in range(2):
                for b in range(2):
                    out[g, a, b] = float(sp.csr_array(maps[a]).multiply(maps[b]).sum())
        return out

    def laplacian(self, nodes: np.ndarray) -> np.ndarray:
        """``Δ`` of a node field (packed)."""
        return self._lap @ nodes

    def rows(self, nodes: np.ndarray) -> np.ndarray:
        """A node field as regression rows (identity for the ``"field"`` source)."""
        if self.force_source == "field":
            return nodes
        return np.concatenate([nodes[: self._interior], self._w @ nodes[self._interior :]])

    def split(self, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A node field as (rows without force — a view, no copy —, force rows)."""
        inner, face = nodes[: self._interior], nodes[self._interior :]
        return inner, (face if self.force_source == "field" else self._w @ face)

    def sample(self, frame: SensorFrame) -> RegressorSample:
        """The data of ``frame``.

        Raises
        ------
        CalibrationError
            The frame has no field channel, or (``"field"`` source) no face traction.
        """
        if frame.field_phi is None:
            raise CalibrationError(
                "the frames carry no full-field channel; use the contact-face channel"
            )
        field = np.asarray(frame.field_phi, dtype=float)
        if field.shape != self.grid.shape:
            raise CalibrationError(
                f"field of shape {field.shape} does not match the grid {self.grid.shape}"
            )
        phi = field.reshape(self.grid.nx, -1)[:, self._nodes].ravel()
        if self.force_source == "field":
            if frame.field_force is None:
                raise CalibrationError("the frames carry no face traction in the field channel")
            q = np.asarray(frame.field_force, dtype=float).reshape(-1)[self._nodes]
            return RegressorSample(phi, self._scale * q)
        force = np.asarray(frame.taxel_force, dtype=float)[self._taxels]
        var = None
        if self.gate_inactive:
            if self.gate_n is None:
                on = np.asarray(frame.activated, dtype=bool)[self._taxels]
            else:
                on = force > self.gate_n
            force = np.where(on, force, 0.0)
            if self._noise_row is not None:
                var = np.where(on, self._noise_row, 0.0)
        elif self._noise_row is not None:
            var = self._noise_row
        return RegressorSample(phi, self._force_factor * force, var)


_FOURTH_DIFFERENCE = np.array([1.0, -4.0, 6.0, -4.0, 1.0])
_MAD_TO_SD = 1.482602218505602  # 1/Φ⁻¹(3/4): the MAD of a Gaussian is 0.6745 σ


def estimate_taxel_noise(forces: np.ndarray, active: np.ndarray | None = None) -> float:
    """Variance of the taxels' force noise (N²) from the data alone.

    The fourth difference ``d = x₋₂ − 4x₋₁ + 6x₀ − 4x₁ + x₂`` of a taxel's force annihilates
    any cubic, so for a force smooth on the frame scale it is noise only, with variance
    ``70 σ²`` for white noise. ``σ`` is taken from the median absolute ``d`` (robust to
    the few frames where the force is not smooth), pooled over the taxels and over the
    windows in which the taxel is active in all five frames (a taxel at rest reads its
    clipped noise floor, which is not the noise of a loaded taxel).

    Parameters
    ----------
    forces : ndarray, shape (K, n)
        Taxel forces of consecutive frames, N.
    active : ndarray of bool, shape (K, n), optional
        Activation flags (default: all active).

    Returns
    -------
    float
        ``σ̂²``, N² (0 when no five-frame window is active, or the readings are
        constant, e.g. an ideal quantised sensor without noise).
    """
    x = np.asarray(forces, dtype=float)
    if x.ndim != 2 or x.shape[0] < 5:
        return 0.0
    d = sum(c * x[i : x.shape[0] - 4 + i] for i, c in enumerate(_FOURTH_DIFFERENCE))
    if active is not None:
        a = np.asarray(active, dtype=bool)
        ok = np.ones_like(d, dtype=bool)
        for i in range(5):
            ok &= a[i : a.shape[0] - 4 + i]
        d = d[ok]
    else:
        d = d.ravel()
    if d.size == 0:
        return 0.0
    sigma = _MAD_TO_SD * float(np.median(np.abs(d - np.median(d)))) / np.sqrt(70.0)
    return sigma**2
