"""The fingertip sensor model: the plant's contact face seen through the taxel array.

Pure numerics (model.md §2): no I/O, no clock; randomness only through a passed
``numpy.random.Generator``. Given the contact face's compression ``φ`` (mm) and contact
traction ``t`` (N/mm²) on the grid's face nodes, :meth:`SensorModel.sample` returns the
:class:`~catchctl.core.frames.SensorFrame` the fingertip would report.

Per-taxel force
    The integral of the traction over the taxel's tributary cell (its Voronoi cell on the
    contact plane, clipped to the pad's hull; :func:`catchctl.sensing.layout.voronoi_cells`),
    ``F_i = ∫_{cell_i} I_h t dA``, where ``I_h t`` is the bilinear interpolant of the nodal
    traction. The integral is exact (cells are clipped against the grid's cells and the
    bilinear integrand is integrated with a rule exact for degree 2), so the cells, which
    tile the hull, conserve force: ``Σ_i F_i = Σ_k t_k · h_y h_z`` whenever the traction's
    interpolant vanishes outside the hull, and each ``F_i`` converges at second order in
    the grid spacing to the integral of the continuous traction over the cell.
Per-taxel displacement
    The bilinear interpolant of ``φ`` at the taxel's projected position.
Outside the grid
    The face nodes are interior nodes; the lateral wall, one spacing beyond the outermost
    ones, holds ``φ = 0`` and zero traction, and nothing lies beyond it. The interpolants
    therefore fall linearly to 0 at the wall, and taxels (or parts of cells) beyond the
    sample's lateral extent see force 0 and displacement 0. Nodes outside ``grid.mask``
    count as 0 whatever the arrays hold.
Noise, quantisation, activation
    Gaussian noise (sd ``noise_n``) is added to the force, which is then rounded to the
    nearest multiple of ``quantum_n`` and clipped at 0 (a normal-force sensor reads no
    pull); the displacement gets Gaussian noise (sd ``displacement_noise_mm``). A taxel is
    *activated* when its reported force is strictly above ``threshold_n``. The reported
    resultant is the sum of the reported taxel forces; :func:`resultant_force` gives the
    exact one (the simulator's ground truth).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import sparse

from catchctl.core.frames import SensorFrame
from catchctl.core.layouts import TaxelLayout
from catchctl.core.station import CHANNEL_FIELD, CHANNEL_RESULTANT, CHANNEL_TAXELS
from catchctl.errors import InputError
from catchctl.model.grid import Grid
from catchctl.sensing.layout import clip_polygon, voronoi_cells

__all__ = ["SensorModel", "frame_times", "resultant_force"]

_MAX_CACHED_CENTRES = 8
# Weights by (positions, lattice, mask, centre), shared by every model in the process.
# The matrices are never modified in place, so sharing them is safe.
_MAX_SHARED_WEIGHTS = 16
_SHARED_WEIGHTS: dict[tuple[object, ...], tuple[sparse.csr_array, sparse.csr_array]] = {}
_Y_LO, _Y_HI = np.array([-1.0, 0.0]), np.array([1.0, 0.0])
_Z_LO, _Z_HI = np.array([0.0, -1.0]), np.array([0.0, 1.0])


def resultant_force(face_traction: np.ndarray, grid: Grid) -> float:
    """Exact resultant normal force of a face traction, ``Σ_k t_k · h_y h_z`` (N).

    Parameters
    ----------
    face_traction : ndarray, shape (ny, nz)
        Contact traction on the face nodes, N/mm²; nodes outside ``grid.mask`` ignored.
    grid : Grid
    """
    t = np.asarray(face_traction, dtype=float)
    if t.shape != grid.mask.shape:
        raise InputError(f"face traction must have shape {grid.mask.shape}, got {t.shape}")
    return float(t[grid.mask].sum() * grid.cell_area)


def frame_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """Frame instants ``k / rate`` in ``[0, duration_s]`` (s), without accumulated drift."""
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"frame rate must be a positive number of Hz, got {rate_hz!r}")
    if not (np.isfinite(duration_s) and duration_s >= 0):
        raise InputError(f"duration must be a non-negative number of s, got {duration_s!r}")
    n = math.floor(duration_s * rate_hz + 1e-9)
    return np.arange(n + 1) / rate_hz


def _lattice(grid: Grid) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Face-node lattice padded with the zero-valued wall nodes (y, z, h_y, h_z)."""
    # size/(n+1) is the spacing of both grid builders and also holds for n = 1.
    hy = grid.size_mm[0] / (grid.ny + 1)
    hz = grid.size_mm[1] / (grid.nz + 1)
    yp = np.concatenate([[grid.y[0] - hy], grid.y, [grid.y[-1] + hy]])
    zp = np.concatenate([[grid.z[0] - hz], grid.z, [grid.z[-1] + hz]])
    return yp, zp, hy, hz


def _hat_integrals(piece: np.ndarray, y0: float, z0: float, hy: float, hz: float) -> np.ndarray:
    """Integrals over a convex polygon inside one lattice cell of its four bilinear hats.

    Order: corners (0,0), (1,0), (0,1), (1,1) of the cell with lower corner (y0, z0). Fan
    triangles with the edge-midpoint rule, which is exact for the degree-2 integrands.
    """
    v0, va, vb = piece[0], piece[1:-1], piece[2:]
    cross = (va[:, 0] - v0[0]) * (vb[:, 1] - v0[1]) - (va[:, 1] - v0[1]) * (vb[:, 0] - v0[0])
    area = 0.5 * np.abs(cross)
    mids = np.stack([(v0 + va) / 2, (va + vb) / 2, (vb + v0) / 2])  # (3, k, 2)
    u = (mids[..., 0] - y0) / hy
    v = (mids[..., 1] - z0) / hz
    hats = np.stack([(1 - u) * (1 - v), u * (1 - v), (1 - u) * v, u * v])  # (4, 3, k)
    return (hats.sum(axis=1) * area).sum(axis=1) / 3.0


def _edge_halfplanes(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes ``n · x <= c`` whose intersection is the convex polygon."""
    d = np.roll(poly, -1, axis=0) - poly
    normals = np.column_stack([d[:, 1], -d[:, 0]])
    signed = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    if signed < 0:  # clockwise: the normals above point inwards
        normals = -normals
    offsets = np.einsum("ij,ij->i", normals, poly)
    # A tolerance so that lattice corners on an edge count as inside.
    return normals, offsets + 1e-12 * np.linalg.norm(normals, axis=1)


class SensorModel:
    """A fingertip taxel array sampling the plant's contact face (model.md §2).

    Parameters
    ----------
    layout : TaxelLayout
        The array; its cells are rebuilt from ``positions_mm`` (clipped Voronoi).
    grid : Grid
        The plant's grid; the fingertip's contact plane is its face ``x = δ``, with the
        layout's ``(y, z)`` along the grid's ``(y, z)``.
    noise_n : float
        Standard deviation of the Gaussian force noise per taxel, N.
    displacement_noise_mm : float
        Standard deviation of the Gaussian displacement noise per taxel, mm.
    quantum_n : float
        Force resolution, N (0: no quantisation). The paper's array: 0.01 N.
    threshold_n : float
        Activation threshold, N: activated means reported force > threshold.
    rate_hz : float
        Frame rate, Hz. The paper's array: 60 Hz.
    field_channel : bool
        Whether frames carry the full-field "visual" channel.
    """

    def __init__(
        self,
        layout: TaxelLayout,
        grid: Grid,
        *,
        noise_n: float = 0.0,
        displacement_noise_mm: float = 0.0,
        quantum_n: float = 0.01,
        threshold_n: float = 0.02,
        rate_hz: float = 60.0,
        field_channel: bool = False,
    ) -> None:
        for name, value in (
            ("force noise (N)", noise_n),
            ("displacement noise (mm)", displacement_noise_mm),
            ("force quantum (N)", quantum_n),
            ("activation threshold (N)", threshold_n),
        ):
            if not (np.isfinite(value) and value >= 0):
                raise InputError(f"{name} must be a non-negative number, got {value!r}")
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise InputError(f"sensor frame rate must be a positive number of Hz, got {rate_hz!r}")
        self.layout = layout
        self.grid = grid
        self.noise_n = float(noise_n)
        self.displacement_noise_mm = float(displacement_noise_mm)
        self.quantum_n = float(quantum_n)
        self.threshold_n = float(threshold_n)
        self.rate_hz = float(rate_hz)
        self.field_channel = bool(field_channel)
        self._cells = voronoi_cells(layout.positions_mm)
        self._lattice = _lattice(grid)
        self._weights: dict[tuple[float, float], tuple[sparse.csr_array, sparse.csr_array]] = {}
        # A reading equal to the threshold (up to the rounding of q·k) is not above it.
        self._activation_level = self.threshold_n + 1e-9 * max(self.quantum_n, 1e-12)

    # -- timing ----------------------------------------------------------------------

    @property
    def period_s(self) -> float:
        """Time between frames, s."""
        return 1.0 / self.rate_hz

    def frame_time(self, seq: int) -> float:
        """Nominal time of frame ``seq`` (frame 0 at t = 0), s."""
        return seq / self.rate_hz

    def next_frame_time(self, t_prev_frame: float) -> float:
        """When the frame after the one sampled at ``t_prev_frame`` is due, s."""
        return t_prev_frame + self.period_s

    @property
    def channels(self) -> tuple[str, ...]:
        """The channels this model's frames carry (``CHANNEL_*``)."""
        base = (CHANNEL_TAXELS, CHANNEL_RESULTANT)
        return (*base, CHANNEL_FIELD) if self.field_channel else base

    def describe(self) -> dict[str, object]:
        """Plain-data description (for logs and metadata)."""
        return {
            "layout": self.layout.name,
            "taxels": self.layout.count,
            "noise_n": self.noise_n,
            "displacement_noise_mm": self.displacement_noise_mm,
            "quantum_n": self.quantum_n,
            "threshold_n": self.threshold_n,
            "rate_hz": self.rate_hz,
            "channels": list(self.channels),
            "taxel_force": "traction integrated over the taxel's clipped Voronoi cell",
            "taxel_displacement": "bilinear interpolation of the face compression",
        }

    # -- interpolation weights ---------------------------------------------------------

    def force_weights(self, centre_yz: Sequence[float] = (0.0, 0.0)) -> sparse.csr_array:
        """Sparse (n_taxels, ny·nz) map from nodal traction (N/mm²) to taxel force (N).

        Row ``i`` holds the integrals over taxel ``i``'s cell, placed with the fingertip
        centre at ``centre_yz`` on the face, of the nodes' bilinear hat functions (mm²).
        Cached per centre.
        """
        return self._weights_for(centre_yz)[0]

    def displacement_weights(self, centre_yz: Sequence[float] = (0.0, 0.0)) -> sparse.csr_array:
        """Sparse (n_taxels, ny·nz) bilinear interpolation at the taxel positions. Cached."""
        return self._weights_for(centre_yz)[1]

    def _weights_for(self, centre_yz: Sequence[float]) -> tuple[sparse.csr_array, sparse.csr_array]:
        key = (float(centre_yz[0]), float(centre_yz[1]))
        hit = self._weights.get(key)
        if hit is None:
            if not all(np.isfinite(key)):
                raise InputError(f"fingertip centre must be finite, got {centre_yz!r}")
            if len(self._weights) >= _MAX_CACHED_CENTRES:
                self._weights.pop(next(iter(self._weights)))
            hit = self._shared_weights(key)
            self._weights[key] = hit
        return hit

    def _weights_key(self, centre: tuple[float, float]) -> tuple[object, ...]:
        """What the weights depend on: the taxel positions, the face lattice and mask."""
        yp, zp, hy, hz = self._lattice
        pos = np.ascontiguousarray(self.layout.positions_mm, dtype=float)
        mask = np.ascontiguousarray(self.grid.mask)
        return (
            pos.tobytes(),
            yp.tobytes(),
            zp.tobytes(),
            hy,
            hz,
            mask.shape,
            mask.tobytes(),
            centre,
        )

    def _shared_weights(
        self, centre: tuple[float, float]
    ) -> tuple[sparse.csr_array, sparse.csr_array]:
        """The weights from the cache shared by all models (a press builds the
        simulator's and its reference's on the same layout and grid: ~0.1 s each,
        issue 14), built on a miss."""
        key = self._weights_key(centre)
        hit = _SHARED_WEIGHTS.get(key)
        if hit is None:
            if len(_SHARED_WEIGHTS) >= _MAX_SHARED_WEIGHTS:
                _SHARED_WEIGHTS.pop(next(iter(_SHARED_WEIGHTS)))
            c = np.array(centre)
            hit = (self._build_force_weights(c), self._build_displacement_weights(c))
            _SHARED_WEIGHTS[key] = hit
        return hit

    def _to_columns(
        self, rows: np.ndarray, a: np.ndarray, b: np.ndarray, w: np.ndarray
    ) -> sparse.csr_array:
        """Assemble weights on padded-lattice nodes (a, b); wall and masked nodes drop out."""
        ny, nz = self.grid.mask.shape
        i, j = a - 1, b - 1
        real = (i >= 0) & (i < ny) & (j >= 0) & (j < nz)
        real[real] = self.grid.mask[i[real], j[real]]
        shape = (self.layout.count, ny * nz)
        m = sparse.coo_array((w[real], (rows[real], i[real] * nz + j[real])), shape=shape)
        return m.tocsr()  # duplicates are summed

    def _build_force_weights(self, centre: np.ndarray) -> sparse.csr_array:
        yp, zp, hy, hz = self._lattice
        rows, aa, bb, ww = [], [], [], []
        corners = np.array([[0, 0], [1, 0], [0, 1], [1, 1]])
        quarter = np.full(4, hy * hz / 4)  # ∫ of each hat over a whole lattice cell
        for t, cell in enumerate(self._cells):
            poly = cell + centre
            normals, offsets = _edge_halfplanes(poly)
            a_lo = max(int(np.searchsorted(yp, poly[:, 0].min(), "right")) - 1, 0)
            a_hi = min(int(np.searchsorted(yp, poly[:, 0].max(), "left")), yp.size - 1)
            for a in range(a_lo, a_hi):
                strip = clip_polygon(poly, _Y_LO, -yp[a])
                strip = clip_polygon(strip, _Y_HI, yp[a + 1])
                if strip.shape[0] < 3:
                    continue
                b_lo = max(int(np.searchsorted(zp, strip[:, 1].min(), "right")) - 1, 0)
                b_hi = min(int(np.searchsorted(zp, strip[:, 1].max(), "left")), zp.size - 1)
                bs = np.arange(b_lo, b_hi)
                # Lattice cells wholly inside the taxel's cell need no clipping.
                full = np.ones(bs.size, dtype=bool)
                for ya in (yp[a], yp[a + 1]):
                    for zb in (zp[bs], zp[bs + 1]):
                        lhs = normals[:, :1] * ya + normals[:, 1:] * zb
                        full &= np.all(lhs <= offsets[:, None], axis=0)
                for b in bs[full]:
                    ww.append(quarter)
                    aa.append(a + corners[:, 0])
                    bb.append(b + corners[:, 1])
                    rows.append(np.full(4, t))
                for b in bs[~full]:
                    piece = clip_polygon(strip, _Z_LO, -zp[b])
                    piece = clip_polygon(piece, _Z_HI, zp[b + 1])
                    if piece.shape[0] < 3:
                        continue
                    ww.append(_hat_integrals(piece, yp[a], zp[b], hy, hz))
                    aa.append(a + corners[:, 0])
                    bb.append(b + corners[:, 1])
                    rows.append(np.full(4, t))
        if not rows:
            return sparse.csr_array((self.layout.count, self.grid.mask.size))
        return self._to_columns(*map(np.concatenate, (rows, aa, bb, ww)))

    def _build_displacement_weights(self, centre: np.ndarray) -> sparse.csr_array:
        yp, zp, hy, hz = self._lattice
        p = self.layout.positions_mm + centre
        fy, fz = (p[:, 0] - yp[0]) / hy, (p[:, 1] - zp[0]) / hz
        on = (fy >= 0) & (fy <= yp.size - 1) & (fz >= 0) & (fz <= zp.size - 1)
        a = np.clip(np.floor(fy), 0, yp.size - 2).astype(int)
        b = np.clip(np.floor(fz), 0, zp.size - 2).astype(int)
        u, v = fy - a, fz - b
        w = np.stack([(1 - u) * (1 - v), u * (1 - v), (1 - u) * v, u * v], axis=1)
        w[~on] = 0.0
        rows = np.repeat(np.arange(self.layout.count), 4)
        aa = (a[:, None] + np.array([0, 1, 0, 1])).ravel()
        bb = (b[:, None] + np.array([0, 0, 1, 1])).ravel()
        return self._to_columns(rows, aa, bb, w.ravel())

    # -- sampling -------------------------------------------------------------------------

    def _face(self, name: str, arr: np.ndarray) -> np.ndarray:
        a = np.asarray(arr, dtype=float)
        if a.shape != self.grid.mask.shape:
            raise InputError(f"{name} must have shape {self.grid.mask.shape}, got {a.shape}")
        return a

    def taxel_forces(
        self, face_traction: np.ndarray, centre_yz: Sequence[float] = (0.0, 0.0)
    ) -> np.ndarray:
        """Noise-free, unquantised taxel forces, N: the traction integrated over each cell."""
        t = self._face("face traction", face_traction)
        return self.force_weights(centre_yz) @ t.ravel()

    def taxel_displacements(
        self, face_phi: np.ndarray, centre_yz: Sequence[float] = (0.0, 0.0)
    ) -> np.ndarray:
        """Noise-free taxel displacements, mm: ``φ`` interpolated at the taxel positions."""
        phi = self._face("face compression", face_phi)
        return self.displacement_weights(centre_yz) @ phi.ravel()

    def _reported(
        self, force: np.ndarray, disp: np.ndarray, rng: np.random.Generator | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact taxel forces and displacements as the fingertip reports them: noise, then
        the force rounded to the quantum and clipped at 0 (module docstring)."""
        if self.noise_n > 0 or self.displacement_noise_mm > 0:
            if rng is None:
                raise InputError("a noisy sensor model needs a numpy random Generator (rng)")
            if self.noise_n > 0:
                force = force + rng.normal(0.0, self.noise_n, force.shape)
            if self.displacement_noise_mm > 0:
                disp = disp + rng.normal(0.0, self.displacement_noise_mm, disp.shape)
        if self.quantum_n > 0:
            force = np.rint(force / self.quantum_n) * self.quantum_n
        return np.maximum(force, 0.0) + 0.0, disp  # + 0.0 turns -0.0 into 0.0

    def sample(
        self,
        t: float,
        seq: int,
        face_phi: np.ndarray,
        face_traction: np.ndarray,
        ee_depth: float,
        centre_yz: Sequence[float] = (0.0, 0.0),
        field_phi: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> SensorFrame:
        """One sensor frame of the contact face.

        Parameters
        ----------
        t : float
            Station time of the sample, s.
        seq : int
            Frame counter.
        face_phi : ndarray, shape (ny, nz)
            Compression on the face nodes, mm (0 outside ``grid.mask``).
        face_traction : ndarray, shape (ny, nz)
            Contact traction on the face nodes, N/mm² (≥ 0).
        ee_depth : float
            Measured end-effector depth below first contact, mm (passed through).
        centre_yz : pair of float
            Where the fingertip's centre (the layout's origin) sits on the face, mm.
        field_phi : ndarray, optional
            The full compression field (nx, ny, nz) for the field channel; when None the
            channel carries the face compression (what a camera on the surface sees).
        rng : numpy.random.Generator, optional
            Source of the noise; required when any noise level is non-zero.

        Returns
        -------
        SensorFrame
        """
        force, disp = self._reported(
            self.taxel_forces(face_traction, centre_yz),
            self.taxel_displacements(face_phi, centre_yz),
            rng,
        )
        field_force = None
        if self.field_channel:
            field_force = np.array(face_traction, dtype=float)
            field_phi = np.array(face_phi if field_phi is None else field_phi, dtype=float)
        else:
            field_phi = None
        return SensorFrame(
            t=float(t),
            seq=int(seq),
            taxel_force=force,
            taxel_displacement=disp,
            activated=force > self._activation_level,
            resultant_force=float(force.sum()),
            ee_depth=float(ee_depth),
            field_phi=field_phi,
            field_force=field_force,
        )
