"""The built-in 3-D viscoelastic plant: implicit time stepping of paper eq. 3dpde.

``φ_t = ε Δφ + a1 f + a2 f_t + λ φ`` on the grid of :mod:`catchctl.model.grid`. How the
contact force enters is the reading of ``docs/model.md`` §1, the *contact layer*: the
force ``t`` on a face node is shared by two paths that see the same face compression,

* the **bulk** below the face takes ``t_B`` as a surface traction (a flux into the PDE,
  ``β ε ∂φ/∂x = t_B``; ``f = 0`` inside the bulk), an elastic path;
* the **contact layer**, a thickness ``h`` under the face that carries its share ``t_L``
  as the PDE's load density ``f = t_L / h`` and is otherwise the paper's lumped model
  (eq. general1D): ``t_L + γ ṫ_L = β h (φ_t − λ φ)``, the viscous path.

``t = t_B + t_L``. Under a held depth the layer relaxes with ``γ`` onto the bulk's elastic
force; under a held force the face creeps. With ``contact_layer_mm=None`` the plant is the
superseded face-traction reading (all of ``t`` enters the face half cell as ``f = 2t/hx``,
with the Maxwell term), kept only for the identification code that still assumes it.

Two ways to drive it:

* :meth:`ViscoelasticPlant.step_traction` — *force in*: a prescribed face traction.
* :meth:`ViscoelasticPlant.step_indent` — *position in*: a rigid template at depth ``d``
  imposes ``φ = d − g`` where it touches; the traction is the multiplier of that
  constraint, unilateral (``t ≥ 0``, no adhesion), found by a primal–dual active-set
  iteration on the face Green's matrix every step.
* :meth:`ViscoelasticPlant.step_fingers` — position in with N rigid fingertips, each at
  its own depth on its own footprint (:mod:`catchctl.model.fingers`); ``step_indent`` is
  its N = 1 case. :meth:`ViscoelasticPlant.step_finger_forces` is force in with one
  unit-resultant traction patch per fingertip.

Time stepping is BDF2 (second order, L-stable) or backward Euler. BDF2 is started — after
a reset, and in position-in again at a corner of the depth program (a ramp that starts or
stops) — by one Richardson-extrapolated backward-Euler step, so the whole curve stays
second order.
Pure numerics: no I/O, no clock; ``t`` counts steps of ``dt``.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from typing import Literal, NamedTuple

import numpy as np
import scipy.linalg as sla

from catchctl.core.defaults import CONTROL_DT_S
from catchctl.errors import InputError
from catchctl.model.fingers import FingerPlacement, Footprints
from catchctl.model.grid import Grid
from catchctl.model.laplacian import face_source_scale
from catchctl.model.material import Theta
from catchctl.model.solvers import SparseSolver, SpectralBasis
from catchctl.model.templates import Template

__all__ = ["SCHEMES", "ContactResult", "ViscoelasticPlant"]

Scheme = Literal["bdf2", "backward-euler", "static"]
Coefficients = tuple[float, float, float]

SCHEMES: dict[str, Coefficients] = {
    # (c0, c1, c2): y_t ≈ (c0 y^{n+1} + c1 y^n + c2 y^{n-1}) / dt
    "backward-euler": (1.0, -1.0, 0.0),
    "bdf2": (1.5, -2.0, 0.5),
    # y_t = 0: every step is the static problem (dt only scales time)
    "static": (0.0, 0.0, 0.0),
}
_BE = SCHEMES["backward-euler"]
_BDF2 = SCHEMES["bdf2"]
_BE_HALF = (2.0, -2.0, 0.0)  # backward Euler over dt/2, written on the step dt

_CACHE_SIZE = 64
_MAX_ACTIVE_SET_ITERATIONS = 100
_CORNER = 0.5  # a change of the input's slope by more than this fraction restarts BDF2


class ContactResult(NamedTuple):
    """Outcome of one position-in step (a named tuple: built every step, it is the
    cheapest record Python has).

    Attributes
    ----------
    active : ndarray of bool, shape (n_face,)
        Face nodes in contact, in mask order (``ViscoelasticPlant.contact_mask`` has
        them on the face's ``(ny, nz)`` layout).
    iterations : int
        Active-set iterations the step took.
    """

    active: np.ndarray
    iterations: int


class _Factorisations:
    """Inverses of face Green's sub-matrices and their columns, one per active set (LRU).

    Contact sets repeat from step to step (a held press keeps one for seconds), so the
    k×k inverse and the ``n_face × k`` column block are kept rather than refactorised.
    """

    def __init__(self, green: np.ndarray) -> None:
        self.green = green
        self._cache: OrderedDict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()

    def blocks(self, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(idx, inverse of G[idx, idx], G[:, idx])`` for the active set."""
        key = np.packbits(active).tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        idx = np.flatnonzero(active)
        # The face block of the step operator's inverse is symmetric positive definite.
        fac = sla.cho_factor(self.green[np.ix_(idx, idx)], check_finite=False)
        inverse = sla.cho_solve(fac, np.eye(idx.size), check_finite=False)
        entry = (idx, inverse, np.ascontiguousarray(self.green[:, idx]))
        self._cache[key] = entry
        if len(self._cache) > _CACHE_SIZE:
            self._cache.popitem(last=False)
        return entry


class _Kernel(NamedTuple):
    """What the compiled step needs of one scheme ``c`` (see :mod:`catchctl.model.kernels`)."""

    inv: np.ndarray
    fops: np.ndarray
    scal: np.ndarray
    flags: np.ndarray
    lw: np.ndarray


class _SpectralState:
    """State as coefficients in the Laplacian's eigenbasis (rectangles and columns).

    The step operator ``c0 − dt(εΔ + λ)`` is diagonal there; the contact layer adds a
    face term ``ρ e_f e_fᵀ`` that is rank one per lateral mode, so it is applied as a
    Sherman–Morrison correction of the face coefficient. Only the face layer is ever
    transformed; the full field is rebuilt only when it is read. Face arrays handed in
    and out are in *face space*, here the lateral modes: the layer's history lives there
    too. A step is one call of a compiled kernel (:mod:`catchctl.model.kernels`), which
    writes the new state over the one two steps back.
    """

    def __init__(
        self,
        grid: Grid,
        theta: Theta,
        dt: float,
        robin: Callable[[float], float],
        layer: bool,
    ):
        self.basis = SpectralBasis(grid)
        self._theta, self._dt, self._robin, self._layer = theta, dt, robin, layer
        self._ops: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]] = {}
        self._steps: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._green: dict[float, _Factorisations] = {}
        # packed factors of contact sets, on the current reach: the kernel is handed the
        # two a step most likely needs (the last step's set, and the one before)
        self._packed: OrderedDict[tuple[float, bytes], np.ndarray] = OrderedDict()
        self._recent: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._field_cache: tuple[int, np.ndarray] | None = None
        self._depth_rows: tuple[bytes, np.ndarray] = (b"", np.zeros(0))
        self._shape = grid.shape
        nm = grid.ny * grid.nz
        self._ring = np.zeros((2, grid.nx, nm))
        self._now = 0
        self.s_y = np.ascontiguousarray(self.basis.s_y)
        # the kernels read S_z's columns as its rows: DST-I is symmetric, exactly as built
        self.s_z = np.ascontiguousarray(self.basis.s_z)
        if not np.array_equal(self.s_z, self.s_z.T):  # pragma: no cover - dst_matrix is
            raise AssertionError("the lateral transform must be symmetric")
        # numba is imported with the first spectral plant, not with this module: a
        # process that never steps one (a refused command, a disk grid) does not pay it
        from catchctl.model import kernels

        self.kernels = kernels
        self.dvec = np.stack([self.basis.face_row, self.basis.face_column])
        self.work = np.zeros((kernels.WORK_ROWS, nm))
        # the scheme whose free face work[0] holds (the last step's kernel left it there)
        self.free_for: Coefficients | None = None
        self._no_factor = np.zeros(1)
        self.version = 0

    @property
    def a(self) -> np.ndarray:
        """The coefficients now, ``grid.shape`` (a view: later steps overwrite it)."""
        return self._ring[self._now].reshape(self._shape)

    def _operator(self, c0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """``(inv, w, g, gain, ρ)`` of the step with coefficient ``c0``.

        ``inv`` is the inverse diagonal of ``c0 − dt(εΔ + λ)``, ``w = inv · e_f`` the
        response to a unit face source, ``g`` its face value per lateral mode,
        ``gain = 1/(1 + ρ g)`` the layer's Sherman–Morrison factor and ``ρ`` the layer's
        implicit face term.
        """
        op = self._ops.get(c0)
        if op is None:
            th, dt, b = self._theta, self._dt, self.basis
            inv = 1.0 / (c0 - dt * th.lam - dt * th.epsilon * b.eigenvalues)
            w = inv * b.face_column[:, None, None]
            g = np.einsum("i,imp->mp", b.face_row, w)
            rho = self._robin(c0)
            gain = 1.0 / (1.0 + rho * g)
            op = self._ops[c0] = (inv, w, g, gain, rho)
        return op

    def stepper(self, c0: float) -> tuple[np.ndarray, np.ndarray, float]:
        """``(inv, fops, ρ)`` of the step with coefficient ``c0`` in the kernels' layout.

        ``inv`` is ``(nx, ny·nz)``; ``fops`` stacks ``g`` and the layer's gain.
        """
        st = self._steps.get(c0)
        if st is None:
            inv, _, g, gain, _ = self._operator(c0)
            fops = np.stack([g, gain]).reshape(2, -1)
            st = self._steps[c0] = (inv.reshape(inv.shape[0], -1), fops)
        return (*st, self._operator(c0)[4])

    def factorisations(self, c0: float) -> _Factorisations:
        fac = self._green.get(c0)
        if fac is None:
            _, _, g, gain, _ = self._operator(c0)
            b = self.basis
            s2 = np.kron(b.s_y, b.s_z)
            fac = self._green[c0] = _Factorisations((s2 * (g * gain).ravel()[None, :]) @ s2)
        return fac

    def factors(self, c0: float) -> tuple[np.ndarray, np.ndarray]:
        """The two packed factors the contact kernel last used for ``c0``."""
        pair = self._recent.get(c0)
        if pair is None:
            pair = self._recent[c0] = (self._no_factor, self._no_factor)
        return pair

    def fetch_factor(self, c0: float, active: np.ndarray, reach: np.ndarray) -> None:
        """Put the factor of ``active`` first among :meth:`factors` (from the LRU caches)."""
        key = (c0, np.packbits(active).tobytes())
        packed = self._packed.get(key)
        if packed is None:
            idx, inverse, columns = self.factorisations(c0).blocks(active)
            rows = columns.T[:, reach]
            packed = self.kernels.pack_factor(np.searchsorted(reach, idx), inverse, rows)
            self._packed[key] = packed
            if len(self._packed) > _CACHE_SIZE:
                self._packed.popitem(last=False)
        else:
            self._packed.move_to_end(key)
        first, _ = self.factors(c0)
        if packed is not first:
            self._recent[c0] = (packed, first)

    def new_reach(self) -> None:
        """The tip's reach changed: the packed factors (on the old reach) are void."""
        self._packed.clear()
        self._recent.clear()

    def face_in(self, values: np.ndarray) -> np.ndarray:
        """A face array ``(ny, nz)`` in face space (its lateral modes)."""
        return self.basis.lateral(values)

    def face_out(self, modes: np.ndarray) -> np.ndarray:
        """The face array of face-space ``modes`` (the transform is its own inverse)."""
        return self.basis.lateral(modes)

    def load(self, phi: np.ndarray, phi_prev: np.ndarray) -> None:
        self.restore((self.basis.forward(phi), self.basis.forward(phi_prev)))

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        # copies: the ring's slots are overwritten by later steps
        return self._ring[self._now].copy(), self._ring[1 - self._now].copy()

    def restore(self, saved: tuple[np.ndarray, np.ndarray]) -> None:
        a, a_prev = saved
        self._now = 0
        self._ring[0] = a.reshape(self._ring.shape[1:])
        self._ring[1] = a_prev.reshape(self._ring.shape[1:])
        self.free_for = None
        self.version += 1

    def commit(self, c: Coefficients) -> None:
        """The kernel of scheme ``c`` wrote the new state over the older slot (and the next
        free face of ``c`` into ``work[0]``): make it the current one."""
        self._now = 1 - self._now
        self.free_for = c
        self.version += 1

    def field(self) -> np.ndarray:
        if self._field_cache is None or self._field_cache[0] != self.version:
            self._field_cache = (self.version, self.basis.inverse(self.a))
        return self._field_cache[1]

    def face(self) -> np.ndarray:
        return self.basis.face(self.a)

    def depth_sum(self, weights: np.ndarray) -> np.ndarray:
        """``Σ_i weights_i φ(x_i, ·)`` on the face, ``(ny, nz)``, without rebuilding φ."""
        key = weights.tobytes()
        if self._depth_rows[0] != key:  # the observer asks with the same gains every frame
            self._depth_rows = (key, np.asarray(weights, dtype=float) @ self.basis.v)
        row = self._depth_rows[1]
        out = np.empty(self._shape[1:])
        self.kernels.lateral(row @ self._ring[self._now], self.s_y, self.s_z, out.reshape(-1))
        return out


class _FieldState:
    """State as the field itself, stepped with a prefactored sparse LU (any masked grid).

    Face space is the face itself.
    """

    def __init__(
        self,
        grid: Grid,
        theta: Theta,
        dt: float,
        robin: Callable[[float], float],
        layer: bool,
    ):
        self._grid, self._theta, self._dt, self._robin = grid, theta, dt, robin
        self._layer = layer
        self._solvers: dict[float, SparseSolver] = {}
        self._green: dict[float, _Factorisations] = {}
        self.version = 0

    def _solver(self, c0: float) -> SparseSolver:
        sol = self._solvers.get(c0)
        if sol is None:
            th, dt = self._theta, self._dt
            sol = self._solvers[c0] = SparseSolver(
                self._grid, c0 - dt * th.lam, dt * th.epsilon, face_shift=self._robin(c0)
            )
        return sol

    def factorisations(self, c0: float) -> _Factorisations:
        fac = self._green.get(c0)
        if fac is None:
            fac = self._green[c0] = _Factorisations(self._solver(c0).face_green())
        return fac

    def face_in(self, values: np.ndarray) -> np.ndarray:
        return values

    def face_out(self, values: np.ndarray) -> np.ndarray:
        return values.copy()

    def load(self, phi: np.ndarray, phi_prev: np.ndarray) -> None:
        self.phi, self.phi_prev = phi.copy(), phi_prev.copy()
        self.version += 1

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        return self.phi, self.phi_prev

    def restore(self, saved: tuple[np.ndarray, np.ndarray]) -> None:
        self.phi, self.phi_prev = saved
        self.version += 1

    def prepare(
        self, c: Coefficients, src: np.ndarray, need_face: bool = True
    ) -> tuple[tuple[float, np.ndarray], np.ndarray]:
        _, c1, c2 = c
        rhs = -c1 * self.phi - c2 * self.phi_prev
        rhs[-1] += src
        free = self._solver(c[0]).solve(rhs)
        return (c[0], free), free[-1]

    def finish(
        self, token: tuple[float, np.ndarray], extra: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        c0, state = token
        if extra is not None:
            rhs = np.zeros(self._grid.shape)
            rhs[-1] = extra
            state = state + self._solver(c0).solve(rhs)
        return state, state[-1] if self._layer else None

    def commit(self, state: np.ndarray) -> None:
        self.phi_prev, self.phi = self.phi, state
        self.version += 1

    def field(self) -> np.ndarray:
        return self.phi

    def face(self) -> np.ndarray:
        return self.phi[-1]


class _LayerHistory:
    """The contact layer's face compression and force, now and one step back (face space).

    Both steps sit in one ``(2 steps, 2 kinds, ny, nz)`` buffer used as a ring, so the
    layer's history (a fixed combination of the four arrays) is one small matrix product
    and a step writes its new pair over the oldest instead of copying the others along.
    """

    def __init__(self, face_shape: tuple[int, int]) -> None:
        self._buf = np.zeros((2, 2, *face_shape))
        self._rows = self._buf.reshape(4, -1)
        self.flat = self._buf.reshape(2, 2, -1)  # the compiled step's view
        self._now = 0

    def reset(self, face_now: np.ndarray, face_prev: np.ndarray) -> None:
        """Start from rest of the layer with the given face compressions."""
        self._buf[...] = 0.0
        self._now = 0
        self._buf[0, 0] = face_now
        self._buf[1, 0] = face_prev

    def history(self, weights: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """``weights[now] @ [U, t_L of the two steps]``, shape ``(k, ny, nz)``.

        ``weights`` holds the same ``k × 4`` matrix for either step in the buffer's first
        slot, its columns ordered ``U_now, t_L now, U_before, t_L before`` by slot.
        """
        out = weights[self._now] @ self._rows
        return out.reshape(out.shape[0], *self._buf.shape[2:])

    def push(self, face: np.ndarray, gain: float, history: np.ndarray | None) -> None:
        """The new step: face compression ``face``, layer force ``gain·face + history``."""
        new = 1 - self._now
        slot = self._buf[new]
        slot[0] = face
        np.multiply(face, gain, out=slot[1])
        if history is not None:
            slot[1] += history
        self._now = new

    @property
    def slot(self) -> int:
        """The buffer's slot of the last step."""
        return self._now

    def flip(self) -> None:
        """The compiled step wrote the new pair into the other slot: make it the last."""
        self._now = 1 - self._now

    def now(self) -> np.ndarray:
        """``(U, t_L)`` of the last step, a copy ``(2, ny, nz)``."""
        return self._buf[self._now].copy()

    def layer(self) -> np.ndarray:
        """``t_L`` of the last step (a view into the buffer: copy it to keep it)."""
        return self._buf[self._now, 1]

    def load(self, now: np.ndarray, before: np.ndarray | None = None) -> None:
        """Overwrite the last step's pair (and, if given, the one before)."""
        self._buf[self._now] = now
        if before is not None:
            self._buf[1 - self._now] = before


class ViscoelasticPlant:
    """Implicit integrator of the viscoelastic PDE on a grid (paper eq. 3dpde).

    Parameters
    ----------
    grid : Grid
        The sample's grid.
    theta : Theta
        The material's true parameters.
    dt : float
        Step, s (the control step, 1 ms by default).
    scheme : {"bdf2", "backward-euler", "static"}
        Time discretisation; ``static`` solves the quasi-static problem at every step.
    contact_layer_mm : float or None
        Thickness ``h`` of the contact layer (``docs/model.md`` §1), mm; None selects the
        superseded face-traction reading.

    Attributes
    ----------
    phi : ndarray, shape ``grid.shape``
        Compression field, mm.
    traction : ndarray, shape ``(ny, nz)``
        Contact traction on the face (bulk and layer together), N/mm².
    layer_traction : ndarray, shape ``(ny, nz)``
        The contact layer's share ``t_L`` of it, N/mm² (zero without a layer).
    t : float
        Simulated time, s.
    """

    def __init__(
        self,
        grid: Grid,
        theta: Theta,
        dt: float = CONTROL_DT_S,
        scheme: Scheme = "bdf2",
        contact_layer_mm: float | None = None,
    ) -> None:
        if not np.isfinite(dt) or dt <= 0:
            raise InputError(f"time step must be > 0 s, got {dt!r}")
        if scheme not in SCHEMES:
            raise InputError(f"unknown scheme {scheme!r}: use one of {', '.join(SCHEMES)}")
        if contact_layer_mm is not None and not (
            np.isfinite(contact_layer_mm) and contact_layer_mm > 0
        ):
            raise InputError(f"contact layer must be > 0 mm, got {contact_layer_mm!r}")
        self.grid = grid
        self.theta = theta
        self.dt = float(dt)
        self.scheme = scheme
        self.contact_layer_mm = None if contact_layer_mm is None else float(contact_layer_mm)
        self._source = face_source_scale(grid)
        self._mask3 = np.broadcast_to(grid.mask, grid.shape)
        self._state: _SpectralState | _FieldState
        layer = self.contact_layer_mm is not None
        if grid.cross_section in ("rectangle", "column"):
            self._state = _SpectralState(grid, theta, self.dt, self._robin, layer)
        else:
            self._state = _FieldState(grid, theta, self.dt, self._robin, layer)
        self._layer = _LayerHistory(grid.mask.shape) if layer else None
        self._constants: dict[Coefficients, tuple] = {}
        self._zero_src = self._state.face_in(np.zeros(grid.mask.shape))
        self._zero_src.flags.writeable = False
        self._face_y, self._face_z = grid.face_coordinates()
        self._gap_cache: tuple[Template, tuple[float, float], np.ndarray] | None = None
        self._fingers_cache: tuple[tuple[FingerPlacement, ...], Footprints] | None = None
        self._one_owner = np.zeros(grid.n_face, dtype=np.int64)
        self._one_depth = np.zeros(1)
        self._face_shape = grid.mask.shape
        self._owner = self._one_owner
        self._n_fingers = 1
        self._known_fingers: dict[tuple[FingerPlacement, ...], Footprints] = {}
        self._reach_cache = np.zeros(grid.n_face, dtype=bool)
        self._full_mask = bool(grid.mask.all())
        self._zero_face = np.zeros(grid.mask.shape)
        self._zero_face.flags.writeable = False
        self._spectral = isinstance(self._state, _SpectralState)
        self._kernels: dict[Coefficients, _Kernel] = {}
        nm = grid.mask.size
        # the compiled step's stand-ins for what a reading does not have
        self._no_layer = np.zeros((2, 2, nm))
        self._zero_flat = np.zeros(nm)
        self._reach = np.zeros(0, dtype=np.int64)
        self._reach_rows = np.zeros(0, dtype=np.int64)
        self._s_yr = np.zeros((0, grid.ny))
        self.reset()

    # -- state -----------------------------------------------------------------------
    def reset(self, phi0: np.ndarray | None = None, phi_prev: np.ndarray | None = None) -> None:
        """Start at rest, or from ``phi0`` (with ``phi_prev`` one step earlier, if known).

        Without ``phi_prev`` the first step is a self-starting (extrapolated) one.
        """
        shape = self.grid.shape
        start = np.zeros(shape) if phi0 is None else np.array(phi0, dtype=float)
        before = start if phi_prev is None else np.array(phi_prev, dtype=float)
        if start.shape != shape or before.shape != shape:
            raise InputError(f"initial field must have shape {shape}")
        self._state.load(start * self._mask3, before * self._mask3)
        zeros = np.zeros(shape[1:])
        self.traction = zeros
        self._traction_prev = zeros
        if self._layer is not None:
            self._layer.reset(
                self._state.face_in(start[-1] * self.grid.mask),
                self._state.face_in(before[-1] * self.grid.mask),
            )
        self._active = np.zeros(self.grid.n_face, dtype=bool)
        self._steps = 0
        self._history = phi_prev is not None
        self._inputs: list = []  # the last inputs: floats, or one array per fingertip

    @property
    def phi(self) -> np.ndarray:
        """Compression field, ``grid.shape``, mm (rebuilt on demand; do not modify)."""
        return self._state.field()

    def depth_sum(self, weights: np.ndarray) -> np.ndarray:
        """``Σ_i weights_i φ(x_i, y, z)`` over the depth nodes, ``(ny, nz)``, mm.

        ``weights @ phi`` along the depth axis; on a rectangle it is taken from the
        spectral state without rebuilding the field.
        """
        w = np.asarray(weights, dtype=float)
        if w.shape != (self.grid.nx,):
            raise InputError(f"depth weights must have shape ({self.grid.nx},), got {w.shape}")
        if isinstance(self._state, _SpectralState):
            return self._state.depth_sum(w)
        return np.tensordot(w, self.phi, axes=1)

    @property
    def layer_traction(self) -> np.ndarray:
        """The contact layer's share ``t_L`` of the traction, ``(ny, nz)``, N/mm².

        Zero without a layer; rebuilt on demand from the layer's history.
        """
        if self._layer is None:
            return np.zeros(self.grid.mask.shape)
        return self._state.face_out(self._layer.layer())

    @property
    def face_phi(self) -> np.ndarray:
        """Compression of the contact face, ``(ny, nz)``, mm."""
        return self._state.face()

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self._steps * self.dt

    @property
    def steps(self) -> int:
        """Steps taken since the last reset."""
        return self._steps

    @property
    def contact_mask(self) -> np.ndarray:
        """Face nodes in contact after the last step, ``(ny, nz)``."""
        out = np.zeros(self.grid.mask.shape, dtype=bool)
        out[self.grid.mask] = self._active
        return out

    def resultant_force(self) -> float:
        """Resultant contact force ``Σ t · cell_area``, N."""
        return float(self.traction[self.grid.mask].sum() * self.grid.cell_area)

    def contact_area(self) -> float:
        """Area of the face nodes in contact, mm²."""
        return float(self._active.sum() * self.grid.cell_area)

    # -- the face law ------------------------------------------------------------------
    def _layer_gain(self, c: Coefficients) -> float:
        """``A_L``: the layer force per unit new face compression, N/mm³ (eq. general1D)."""
        h = self.contact_layer_mm
        if h is None:
            return 0.0
        th, dt = self.theta, self.dt
        c0 = c[0]
        return th.beta * h * (c0 / dt - th.lam) / (1.0 + c0 * th.gamma / dt)

    def _step_constants(self, c: Coefficients) -> tuple:
        """``(κ, A_L, layer weights or None, w1, w2)`` of the step ``c``.

        Computed once per scheme (the plant's parameters are fixed), since a step would
        otherwise spend more on these scalars than on some of its array passes.

        The layer's history ``B_L``, the part of the new layer force set by the previous
        steps (N/mm², eq. general1D discretised like ``φ_t``), is
        ``(β h (c1 U + c2 U⁻) − γ (c1 t_L + c2 t_L⁻)) / (dt + c0 γ)``; its weights come as
        the two ``2 × 4`` matrices :meth:`_LayerHistory.history` takes, the first row
        giving the step's face source ``−κ B_L``, the second ``B_L``. None for a history-
        free scheme (static) or without a layer. The traction reading's history source
        is ``w1 t + w2 t⁻``, i.e. ``a2 (c1 t + c2 t⁻)`` scaled to the face.
        """
        hit = self._constants.get(c)
        if hit is not None:
            return hit
        th, dt, h = self.theta, self.dt, self.contact_layer_mm
        c0, c1, c2 = c
        kappa = self._kappa(c0)
        weights = None
        if h is not None and (c1 != 0 or c2 != 0):
            k = np.array([th.beta * h * c1, th.beta * h * c2, -th.gamma * c1, -th.gamma * c2])
            k /= dt * (1.0 + c0 * th.gamma / dt)
            by_slot = k[[0, 2, 1, 3]], k[[1, 3, 0, 2]]  # (U, t_L) now in slot 0, or in slot 1
            weights = tuple(np.stack([-kappa * row, row]) for row in by_slot)
        a2 = self._source * th.a2
        hit = (kappa, self._layer_gain(c), weights, a2 * c1, a2 * c2)
        self._constants[c] = hit
        return hit

    def _kappa(self, c0: float) -> float:
        """Face source per unit contact traction at the new time (the rhs of a step)."""
        th = self.theta
        if self.contact_layer_mm is None:
            return self._source * (self.dt * th.a1 + c0 * th.a2)
        return self._source * self.dt * th.a1

    def _robin(self, c0: float) -> float:
        """Implicit face term of the layer: the bulk's traction is ``t − A_L φ − B_L``."""
        return self._kappa(c0) * self._layer_gain((c0, 0.0, 0.0)) if self.contact_layer_mm else 0.0

    def _source_and_history(
        self, k: tuple, traction: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The step's face source in face space (history, and ``κ·traction`` if given)
        and the layer's history ``B_L`` (None if it has none).

        The layer's history stays in face space, so it costs one small product and no
        transform; only the traction reading's history and a prescribed traction are
        transformed (once, together).
        """
        kappa, _, weights, t1, t2 = k
        if self._layer is None:
            src = t1 * self.traction + t2 * self._traction_prev
            if traction is not None:
                src += kappa * traction
            return self._state.face_in(src), None
        if weights is None:
            if traction is None:
                return self._zero_src, None
            return self._state.face_in(kappa * traction), None
        hist = self._layer.history(weights)
        if traction is None:
            return hist[0], hist[1]
        src = self._state.face_in(kappa * traction)
        src += hist[0]
        return src, hist[1]

    # -- stepping --------------------------------------------------------------------
    def _plan(self, level: float, corners: bool = True) -> Coefficients | None:
        """The coefficients of this step, or None for a self-starting (extrapolated) step.

        A corner is where the input's slope jumps: its second difference is more than
        half the slope and more than four times the previous second difference (a smooth
        program's curvature changes slowly, a ramp's end does not).
        """
        if self.scheme != "bdf2":
            return SCHEMES[self.scheme]
        if not self._history:
            return None
        x = self._inputs
        if corners and len(x) >= 2:
            slope_now, slope_before = level - x[-1], x[-1] - x[-2]
            bend = slope_now - slope_before
            bend_before = slope_before - (x[-2] - x[-3]) if len(x) >= 3 else 0.0
            if abs(bend) > _CORNER * max(abs(slope_now), abs(slope_before)) and abs(
                bend
            ) > 4.0 * abs(bend_before):
                return None
        return _BDF2

    def _plan_many(self, levels: np.ndarray) -> Coefficients | None:
        """:meth:`_plan` of several fingertips' depths: a corner of any one restarts."""
        if self.scheme != "bdf2" or not self._history:
            return self._plan(0.0, corners=False)
        if any(np.shape(v) not in ((), levels.shape) for v in self._inputs):
            return None  # another set of fingertips: its depths are no history for these
        x = [np.broadcast_to(np.asarray(v, dtype=float), levels.shape) for v in self._inputs]
        if len(x) >= 2:
            slope_now, slope_before = levels - x[-1], x[-1] - x[-2]
            bend = np.abs(slope_now - slope_before)
            bend_before = np.abs(slope_before - (x[-2] - x[-3])) if len(x) >= 3 else 0.0
            size = np.maximum(np.abs(slope_now), np.abs(slope_before))
            if np.any((bend > _CORNER * size) & (bend > 4.0 * bend_before)):
                return None
        return _BDF2

    def _remember(self, level: float | np.ndarray) -> None:
        self._inputs = [*self._inputs[-2:], level]

    def _advance(
        self,
        state: np.ndarray,
        traction_next: np.ndarray,
        k: tuple,
        face_next: np.ndarray | None,
        layer_history: np.ndarray | None,
    ) -> None:
        self._state.commit(state)
        if self._layer is not None:
            # t_L = A_L U + B_L; U and B_L are zero off Γ, so t_L is too
            self._layer.push(face_next, k[1], layer_history)  # type: ignore[arg-type]
        self._traction_prev, self.traction = self.traction, traction_next
        self._steps += 1

    def _extrapolated(
        self, one_step: Callable[[Coefficients, float], None], midpoint: bool, unilateral: bool
    ) -> None:
        """Richardson-extrapolated backward Euler, ``2·BE(dt/2)∘BE(dt/2) − BE(dt)``.

        Second order and L-stable, so BDF2 starts (after a reset, or again at a corner of
        the input) without the first-order error a plain backward-Euler start leaves.
        ``one_step(c, w)`` steps with the input a fraction ``w`` of the way from the last
        one to the new one: at a corner the half step takes the midpoint (the input is
        piecewise linear between samples); after a reset the new value (a step input).
        ``unilateral``: the blend of two contact steps is clipped to ``t ≥ 0``.
        """
        saved = self._save()
        one_step(_BE, 1.0)
        full = self._save()
        self._load(saved)
        one_step(_BE_HALF, 0.5 if midpoint else 1.0)
        one_step(_BE_HALF, 1.0)
        half = self._save()
        a, traction, layer = (2 * h - f for h, f in zip(half[:3], full[:3], strict=True))
        a_then, traction_then, layer_then, steps = saved
        self._state.restore((a, a_then))
        self.traction, self._traction_prev = traction, traction_then
        if unilateral:
            self.traction = np.maximum(traction, 0.0)
        if self._layer is not None:
            self._layer.load(layer, layer_then)
        self._steps = steps + 1
        self._history = True

    def _save(self) -> tuple:
        a = self._state.snapshot()[0]
        # the layer's arrays live in a ring buffer that later steps overwrite: copy them
        layer = np.zeros(0) if self._layer is None else self._layer.now()
        return (a, self.traction, layer, self._steps)

    def _load(self, saved: tuple) -> None:
        a, self.traction, layer, self._steps = saved
        if self._layer is not None:
            # the half steps are backward Euler: they read only the last step's pair
            self._layer.load(layer)
        self._state.restore((a, self._state.snapshot()[1]))

    def _kernel(self, c: Coefficients) -> _Kernel:
        """The compiled step's constants of the scheme ``c`` (once per scheme)."""
        kn = self._kernels.get(c)
        if kn is None:
            assert isinstance(self._state, _SpectralState)
            kappa, a_l, weights, t1, t2 = self._step_constants(c)
            inv, fops, rho = self._state.stepper(c[0])
            layer = self._layer is not None
            lw = np.zeros((2, 2, 4)) if weights is None else np.stack(weights)
            flags = np.array([c[2] != 0, layer, weights is not None], dtype=np.int64)
            scal = np.array([kappa, a_l, rho, t1, t2, c[1], c[2]])
            kn = self._kernels[c] = _Kernel(inv, fops, scal, flags, lw)
        return kn

    def _kernel_inputs(self) -> tuple[np.ndarray, int, np.ndarray, np.ndarray]:
        """The layer's ring and slot, and the last two tractions (flat) for the traction
        reading's history; each reading gets stand-ins for what it does not have (one
        call: this runs every step)."""
        if self._layer is None:
            return self._no_layer, 0, self.traction.reshape(-1), self._traction_prev.reshape(-1)
        return self._layer.flat, self._layer.slot, self._zero_flat, self._zero_flat

    def _spectral_done(self, c: Coefficients, q: np.ndarray, active: np.ndarray) -> None:
        """Book a step the compiled kernel took: its traction ``q`` (flat) and contact."""
        self._state.commit(c)  # type: ignore[arg-type]
        if self._layer is not None:
            self._layer.flip()
        self._traction_prev, self.traction = self.traction, q.reshape(self._face_shape)
        self._active = active
        self._steps += 1

    def step_traction(self, traction: np.ndarray | float) -> None:
        """Advance one step with the face traction ``traction`` at the new time (force in).

        Parameters
        ----------
        traction : ndarray of shape (ny, nz), or float
            Traction at ``t + dt``, N/mm² (positive presses into the sample).
        """
        # a fresh array (the caller's may change); assignment broadcasts and converts
        q = np.empty(self.grid.mask.shape)
        q[...] = traction
        if not self._full_mask:
            q = np.where(self.grid.mask, q, 0.0)
        q_last = self.traction
        one_step = self._source_step if self._spectral else self._source_step_field

        def step(c: Coefficients, w: float) -> None:
            one_step(c, q if w == 1.0 else q_last + w * (q - q_last))

        # a force program restarts only after a reset: the identification's excitation
        # programs are smooth, and a restart on every bend of a fast multisine would
        # trade BDF2's error for the extrapolated step's on most steps (so the plan does
        # not look at the level)
        plan = self._plan(0.0, corners=False)
        if plan is None:
            self._extrapolated(step, midpoint=self._history, unilateral=False)
            level = float(q.sum())
        else:
            level = one_step(plan, q)
            self._history = True
        self._remember(level)

    def _source_step(self, c: Coefficients, q: np.ndarray) -> float:
        """One force-in step of the spectral state (one kernel call); returns ``Σ q``."""
        st = self._state
        assert isinstance(st, _SpectralState)
        kn = self._kernel(c)
        layer, slot, trac, trac_prev = self._kernel_inputs()
        flat = q.reshape(-1)
        active = np.empty(flat.size, dtype=bool)
        level = st.kernels.spectral_source_step(
            st._ring, st._now, kn.inv, st.dvec, kn.fops, st.s_y, st.s_z, kn.scal, kn.flags,
            layer, slot, kn.lw, trac, trac_prev, flat, active, st.work, st.free_for == c,
        )  # fmt: skip
        self._spectral_done(c, flat, active)
        return level

    def _source_step_field(self, c: Coefficients, q: np.ndarray) -> float:
        """One force-in step of the sparse field state; returns ``Σ q``."""
        k = self._step_constants(c)
        src, layer_history = self._source_and_history(k, q)
        token, _ = self._state.prepare(c, src, need_face=False)  # type: ignore[union-attr]
        self._active = q[self.grid.mask] > 0
        state, face = self._state.finish(token, None)  # type: ignore[union-attr]
        self._advance(state, q, k, face, layer_history)
        return float(q.sum())

    def step_indent(
        self, depth_mm: float, template: Template, centre_yz: tuple[float, float] = (0.0, 0.0)
    ) -> ContactResult:
        """Advance one step with the rigid ``template`` at ``depth_mm`` (position in).

        Parameters
        ----------
        depth_mm : float
            Depth of the template's lowest point below the undeformed surface, mm.
        template : Template
            The fingertip's shape.
        centre_yz : tuple of float
            Lateral position of the template's lowest point, mm.
        """
        depth_mm = float(depth_mm)
        gap = self._gap(template, centre_yz)
        # the one tip's depth in a kept array: a new one every step costs more than a
        # tenth of a microsecond the step does not otherwise spend
        depths = self._one_depth
        depths[0] = depth_mm
        return self._indent(gap, depth_mm, depths, self._plan(depth_mm))

    def step_fingers(
        self, depths_mm: Sequence[float] | np.ndarray, placements: Sequence[FingerPlacement]
    ) -> ContactResult:
        """Advance one step with N rigid fingertips, each at its own depth (position in).

        Fingertip ``j`` imposes ``φ = d_j − g_j`` on the nodes of its footprint it touches;
        the contact is unilateral per node and the fingertips interact through the
        sample (docs/control.md, "Several fingertips: superposition"). With one
        fingertip this is :meth:`step_indent`, to the last bit.

        Parameters
        ----------
        depths_mm : sequence of float, length N
            Depth of each fingertip's lowest point below the undeformed surface, mm.
        placements : sequence of FingerPlacement, length N
            The fingertips (checked once per set: on the face, footprints apart).

        Raises
        ------
        InputError
            No fingertip, one off the face or covering no grid node, two that overlap,
            or a number of depths that differs from the number of fingertips.
        """
        fp = self._place(placements)
        depths = np.array(depths_mm, dtype=float).reshape(-1)
        if depths.size != len(fp):
            raise InputError(f"{depths.size} fingertip depths given for {len(fp)} fingertips")
        if not np.all(np.isfinite(depths)):
            raise InputError(f"fingertip depths must be finite, got {depths.tolist()}")
        if len(fp) == 1:
            level = float(depths[0])
            return self._indent(fp.gap, level, depths, self._plan(level))
        return self._indent(fp.gap, depths, depths, self._plan_many(depths))

    def _indent(
        self,
        gap: np.ndarray,
        level: float | np.ndarray,
        depths: np.ndarray,
        plan: Coefficients | None,
    ) -> ContactResult:
        """One position-in step on the current footprints with the coefficients ``plan``
        (None: self-starting); ``level`` is remembered for the next corner check."""
        one_step = self._contact_step if self._spectral else self._contact_step_field
        if plan is not None:
            iterations = one_step(plan, gap, depths)
            self._history = True
        else:
            last = np.asarray(self._inputs[-1] if self._inputs else depths, dtype=float)
            # a float is the last step's one depth (or a traction's level, as before); an
            # array of another length came from another set of fingertips
            if last.ndim == 0:
                depths_last = np.full(depths.shape, float(last))
            else:
                depths_last = last if last.shape == depths.shape else depths
            count = [0]

            def step(c: Coefficients, w: float) -> None:
                d = depths if w == 1.0 else depths_last + w * (depths - depths_last)
                count[0] += one_step(c, gap, d)

            self._extrapolated(step, midpoint=self._history, unilateral=True)
            self._active = self.traction[self.grid.mask] > 0
            iterations = count[0]
        self._remember(level)
        return ContactResult(self._active, iterations)

    def _contact_step(self, c: Coefficients, gap: np.ndarray, depths: np.ndarray) -> int:
        """One step of the unilateral contact problem on the spectral state (compiled).

        Returns the active-set iterations. The kernel asks for the factor of a contact
        set it has not got; the factors stay in :class:`_Factorisations`' cache.
        """
        st = self._state
        assert isinstance(st, _SpectralState)
        kn = self._kernel(c)
        layer, slot, trac, trac_prev = self._kernel_inputs()
        active = np.empty(self._active.size, dtype=bool)
        q = np.empty(active.size)
        have_free = st.free_for == c
        resume = 0
        while True:
            fac_a, fac_b = st.factors(c[0])
            r = st.kernels.spectral_contact_step(
                st._ring, st._now, kn.inv, st.dvec, kn.fops, st.s_y, st.s_z, kn.scal,
                kn.flags, layer, slot, kn.lw, trac, trac_prev, gap, depths, self._owner,
                self._reach, self._reach_rows, self._s_yr, self._active, active, fac_a, fac_b, q,
                st.work, have_free, resume,
            )  # fmt: skip
            if r >= 0:
                break
            if r == st.kernels.DIVERGED:  # pragma: no cover - PDAS converges
                raise RuntimeError("contact active set did not converge")
            st.fetch_factor(c[0], active, self._reach)
            resume = -r
        self._spectral_done(c, q, active)
        return r

    def _contact_step_field(self, c: Coefficients, gap: np.ndarray, depths: np.ndarray) -> int:
        """One step of the unilateral contact problem on the field state.

        Returns the active-set iterations.
        """
        grid = self.grid
        depth_at = depths[self._owner]  # each node's fingertip's depth
        target = depth_at - gap
        k = self._step_constants(c)
        kappa = k[0]
        src, layer_history = self._source_and_history(k, None)
        token, free_face_2d = self._state.prepare(c, src)  # type: ignore[union-attr]
        free_face = free_face_2d.ravel() if self._full_mask else free_face_2d[grid.mask]
        # target is −inf where the tip cannot reach, so "face < limit" is False there
        limit = target - 1e-12 * np.maximum(1.0, np.abs(depth_at))
        active = (free_face < limit) | (self._active & self._reach_cache)
        iterations = 0
        q_field = None
        if active.any():
            fac = self._state.factorisations(c[0])
            gap_free = target - free_face
            while True:
                iterations += 1
                if iterations > _MAX_ACTIVE_SET_ITERATIONS:  # pragma: no cover - PDAS converges
                    raise RuntimeError("contact active set did not converge")
                q = np.zeros(grid.n_face)
                face = free_face
                if active.any():
                    idx, inverse, columns = fac.blocks(active)
                    q_active = (inverse @ gap_free[idx]) / kappa
                    q[idx] = q_active
                    face = free_face + kappa * (columns @ q_active)
                # on active nodes face = target > limit: keep those pushing, add penetrated
                new_active = (q > 0) | (face < limit)
                if (new_active == active).all():
                    break
                active = new_active
            if active.any():
                np.maximum(q, 0.0, out=q)
                if self._full_mask:
                    q_field = q.reshape(grid.mask.shape)
                else:
                    q_field = np.zeros(grid.mask.shape)
                    q_field[grid.mask] = q
        state, face = self._state.finish(  # type: ignore[union-attr]
            token, None if q_field is None else kappa * q_field
        )
        self._active = active
        traction = self._zero_face if q_field is None else q_field
        self._advance(state, traction, k, face, layer_history)
        return iterations

    def _gap(self, template: Template, centre_yz: tuple[float, float]) -> np.ndarray:
        """The template's gap on the face nodes (flat, mask order), cached per placement."""
        cache = self._gap_cache
        if cache is not None and (cache[0] is template or cache[0] == template):
            if cache[1] == centre_yz:
                return cache[2]
        g = template.gap(self._face_y - centre_yz[0], self._face_z - centre_yz[1])
        gap = np.ascontiguousarray(g[self.grid.mask], dtype=float)
        self._gap_cache = (template, centre_yz, gap)
        self._fingers_cache = None
        self._owner = self._one_owner
        self._one_tip_from_now()
        self._use_reach(gap)
        return gap

    def _place(self, placements: Sequence[FingerPlacement]) -> Footprints:
        """The footprints of ``placements`` (checked once per set), made the current ones."""
        key = tuple(placements)
        cache = self._fingers_cache
        if cache is not None and cache[0] == key:
            return cache[1]
        fp = self._known_fingers.get(key)
        if fp is None:
            fp = Footprints(self.grid, key)
            if len(self._known_fingers) >= 8:
                self._known_fingers.pop(next(iter(self._known_fingers)))
            self._known_fingers[key] = fp
        self._fingers_cache = (key, fp)
        self._gap_cache = None
        self._owner = fp.owner
        if len(fp) == 1:
            self._one_tip_from_now()
        self._n_fingers = len(fp)
        self._use_reach(fp.gap)
        return fp

    def _one_tip_from_now(self) -> None:
        """One fingertip from this step on: several fingertips' depths are no history for
        its corner check (:meth:`_plan` reads floats only)."""
        if self._n_fingers > 1:
            self._inputs = [v for v in self._inputs if np.ndim(v) == 0]
        self._n_fingers = 1

    def _use_reach(self, gap: np.ndarray) -> None:
        """The reach of a new gap: the nodes a tip can touch, their rows, the void factors."""
        self._reach_cache = np.isfinite(gap)
        self._reach = np.flatnonzero(self._reach_cache).astype(np.int64)
        self._reach_rows = np.unique(self._reach // self.grid.nz).astype(np.int64)
        if isinstance(self._state, _SpectralState):
            self._s_yr = np.ascontiguousarray(self._state.basis.s_y[self._reach_rows])
            self._state.new_reach()

    # -- several fingertips ------------------------------------------------------------
    def _per_finger(self, values: np.ndarray) -> np.ndarray:
        """``Σ`` of a per-node array (mask order) over each current fingertip's nodes."""
        out = np.zeros(self._n_fingers)
        for j in range(self._n_fingers):
            out[j] = values[self._reach_cache & (self._owner == j)].sum()
        return out

    def finger_forces(self) -> np.ndarray:
        """Each fingertip's resultant contact force after the last step, ``(N,)``, N.

        The fingertips are those of the last :meth:`step_fingers` (one after
        :meth:`step_indent`).
        """
        return self._per_finger(self.traction[self.grid.mask]) * self.grid.cell_area

    def finger_contact_areas(self) -> np.ndarray:
        """Each fingertip's contact area after the last step, ``(N,)``, mm²."""
        return self._per_finger(self._active.astype(float)) * self.grid.cell_area

    def finger_contact_masks(self) -> np.ndarray:
        """Each fingertip's contact nodes after the last step, ``(N, ny, nz)``."""
        out = np.zeros((self._n_fingers, *self.grid.mask.shape), dtype=bool)
        for j in range(self._n_fingers):
            out[j][self.grid.mask] = self._active & self._reach_cache & (self._owner == j)
        return out

    def step_finger_forces(
        self, forces_n: Sequence[float] | np.ndarray, patches: np.ndarray
    ) -> None:
        """Force in with N fingertips: fingertip ``j`` presses ``forces_n[j] · patches[j]``.

        The force-in path (:meth:`step_traction`) with one prescribed pressure patch per
        fingertip; the face traction is their sum, so the response is exactly the sum
        of the fingertips' own (the plant is linear under a prescribed traction).

        Parameters
        ----------
        forces_n : sequence of float, length N
            Each fingertip's resultant, N (negative values press nothing: clipped at 0).
        patches : ndarray, shape (N, ny, nz)
            Each fingertip's traction per newton, 1/mm² (``Σ patch · cell_area = 1``).
        """
        f = np.asarray(forces_n, dtype=float).reshape(-1)
        p = np.asarray(patches, dtype=float)
        if p.ndim != 3 or p.shape[0] != f.size or p.shape[1:] != self.grid.mask.shape:
            raise InputError(
                f"{f.size} fingertip forces need patches of shape "
                f"({f.size}, {self.grid.ny}, {self.grid.nz}), got {p.shape}"
            )
        if not np.all(np.isfinite(f)):
            raise InputError(f"fingertip forces must be finite, got {f.tolist()}")
        traction = max(f[0], 0.0) * p[0]
        for j in range(1, f.size):
            traction = traction + max(f[j], 0.0) * p[j]
        self.step_traction(traction)
