"""Solvers for the implicit step ``(α I − β Δ) φ = r`` of the plant and the observer.

Two exact solvers of the same discrete system:

* :class:`SeparableSolver` for a rectangular Γ: the Laplacian is a Kronecker sum, so it
  is diagonalised by the depth operator's eigenvectors times orthonormal sine transforms
  (DST-I) in y and z. A solve is six small dense matrix products.
* :class:`SparseSolver` for any masked Γ (the disk): a prefactored sparse LU.

Both also give the face block of ``(α I − β Δ)⁻¹`` (the face Green's matrix) that the
unilateral contact solve needs.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from catchctl.model.grid import Grid
from catchctl.model.laplacian import depth_operator, laplacian, pack, unpack

__all__ = [
    "SeparableSolver",
    "SparseSolver",
    "SpectralBasis",
    "dst_matrix",
]


def dst_matrix(n: int) -> np.ndarray:
    """Orthonormal DST-I matrix: symmetric, its own inverse, eigenvectors of the 1-D Laplacian."""
    k = np.arange(1, n + 1)
    return np.sqrt(2.0 / (n + 1)) * np.sin(np.pi * np.outer(k, k) / (n + 1))


def _dirichlet_eigenvalues(n: int, h: float) -> np.ndarray:
    k = np.arange(1, n + 1)
    return -4.0 / h**2 * np.sin(np.pi * k / (2 * (n + 1))) ** 2


class SpectralBasis:
    """Eigenbasis of the discrete Laplacian on a rectangle (or a column).

    ``Δ = (V ⊗ S_y ⊗ S_z) diag(μ) (V⁻¹ ⊗ S_y ⊗ S_z)``: ``V`` diagonalises the depth
    operator (half-cell face), ``S_y, S_z`` are orthonormal DST-I matrices (symmetric and
    their own inverses). Coefficient arrays have the field's shape ``(nx, ny, nz)``.
    """

    def __init__(self, grid: Grid) -> None:
        if grid.cross_section not in ("rectangle", "column"):
            raise ValueError("a spectral basis needs a rectangular cross-section or a column")
        self.grid = grid
        d = depth_operator(grid.nx, grid.hx).toarray()
        w_sqrt = np.ones(grid.nx)
        w_sqrt[-1] = np.sqrt(0.5)
        # W^{1/2} D W^{-1/2} is symmetric: diagonalise it with eigh for real, stable vectors.
        d_sym = (w_sqrt[:, None] * d) / w_sqrt[None, :]
        tau, q = np.linalg.eigh(0.5 * (d_sym + d_sym.T))
        self.v = q / w_sqrt[:, None]
        self.v_inv = q.T * w_sqrt[None, :]
        if grid.cross_section == "column":
            self.s_y = self.s_z = np.ones((1, 1))
            mu_y = mu_z = np.zeros(1)
        else:
            self.s_y, self.s_z = dst_matrix(grid.ny), dst_matrix(grid.nz)
            mu_y = _dirichlet_eigenvalues(grid.ny, grid.hy)
            mu_z = _dirichlet_eigenvalues(grid.nz, grid.hz)
        self.eigenvalues = tau[:, None, None] + mu_y[None, :, None] + mu_z[None, None, :]
        self.face_row = self.v[-1, :].copy()
        self.face_column = self.v_inv[:, -1].copy()
        self._shape = grid.shape

    def lateral(self, a: np.ndarray) -> np.ndarray:
        """Apply ``S_y · S_z`` over the lateral axes (its own inverse)."""
        return np.matmul(np.matmul(self.s_y, a), self.s_z)

    def forward(self, field: np.ndarray) -> np.ndarray:
        """Coefficients of a field."""
        nx = self._shape[0]
        return self.lateral((self.v_inv @ field.reshape(nx, -1)).reshape(self._shape))

    def inverse(self, coeffs: np.ndarray) -> np.ndarray:
        """The field of coefficients."""
        nx = self._shape[0]
        return (self.v @ self.lateral(coeffs).reshape(nx, -1)).reshape(self._shape)

    def face(self, coeffs: np.ndarray) -> np.ndarray:
        """The contact-face layer of the field of ``coeffs``, ``(ny, nz)``: no full inverse."""
        nx, ny, nz = self._shape
        return self.lateral((self.face_row @ coeffs.reshape(nx, -1)).reshape(ny, nz))

    def face_source(self, values: np.ndarray) -> np.ndarray:
        """Coefficients of a field that is ``values`` on the face layer and 0 below."""
        return np.multiply.outer(self.face_column, self.lateral(values))


class SeparableSolver:
    """Exact solver for a rectangular Γ by diagonalising the Kronecker-sum Laplacian.

    Parameters
    ----------
    grid : Grid
        A rectangle (or column) grid.
    alpha, beta : float
        The shift and scale of ``α I − β Δ`` (``α > 0``, ``β >= 0``).
    basis : SpectralBasis, optional
        A basis to share between solvers of the same grid.
    """

    def __init__(
        self, grid: Grid, alpha: float, beta: float, basis: SpectralBasis | None = None
    ) -> None:
        self.grid = grid
        self.basis = basis or SpectralBasis(grid)
        self.inv_diag = 1.0 / (alpha - beta * self.basis.eigenvalues)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Return φ with ``(α I − β Δ) φ = rhs``."""
        return self.basis.inverse(self.basis.forward(rhs) * self.inv_diag)

    def face_green(self) -> np.ndarray:
        """Face block of ``(α I − β Δ)⁻¹``, shape ``(n_face, n_face)``."""
        b = self.basis
        g_modes = np.einsum("i,i,imp->mp", b.face_row, b.face_column, self.inv_diag)
        s2 = np.kron(b.s_y, b.s_z)
        return (s2 * g_modes.ravel()[None, :]) @ s2


class SparseSolver:
    """Prefactored sparse LU of ``α I − β Δ + ρ E`` on any masked grid.

    ``E`` is the diagonal of the contact-face nodes: ``ρ`` carries the contact layer's
    implicit (Robin) term of the plant's face condition (model.md §1; 0 without a layer).
    """

    def __init__(self, grid: Grid, alpha: float, beta: float, face_shift: float = 0.0) -> None:
        self.grid = grid
        lap = laplacian(grid)
        n = lap.shape[0]
        diag = np.full(n, alpha)
        diag[n - grid.n_face :] += face_shift
        m = sp.diags(diag, format="csc") - beta * lap.tocsc()
        self._lu = spla.splu(m.tocsc())

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Return φ with ``(α I − β Δ) φ = rhs``."""
        return unpack(self.grid, self._lu.solve(pack(self.grid, rhs)))

    def face_green(self) -> np.ndarray:
        """Face block of ``(α I − β Δ)⁻¹``, shape ``(n_face, n_face)``."""
        n_face, n = self.grid.n_face, self.grid.n_nodes
        unit = np.zeros((n, n_face))
        unit[n - n_face + np.arange(n_face), np.arange(n_face)] = 1.0
        return self._lu.solve(unit)[n - n_face :, :]
