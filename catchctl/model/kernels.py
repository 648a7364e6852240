"""Compiled kernels of the spectral plant step (numba): paper eq. 3dpde in its eigenbasis.

One call advances :class:`catchctl.model.plant.ViscoelasticPlant` on a rectangle (or a
column) by one step: the face source and the contact layer's history, the free step's
face, the unilateral contact's active-set iteration on the face Green's matrix, and the
new state. The algebra is that of ``plant.py`` (docs/model.md §1–2). What is compiled is
the order of the work (issue 14, docs/benchmarks.md "Speed"):

* the state is touched once per step: the pass that writes the new coefficients also
  sums the *next* step's free face, ``Σ_i v_i inv_i (−c1 a_i^{n+1} − c2 a_i^n)``, which
  depends only on the two states it has in hand (valid while the scheme stays the same;
  the plant recomputes it otherwise);
* the lateral transforms are BLAS products of the rows that matter: the free face only on
  the rows the tip can reach, a contact traction only from its nonzero nodes;
* Python's dozen small numpy calls per step (~1 µs each, most of the old step) are gone.

No ``fastmath``: IEEE semantics, so a kernel differs from a numpy evaluation of the same
formulas only in the order of its sums (round-off).

Layout (``nm = ny·nz``; face arrays flattened C-order):

* ``state`` ``(2, nx, nm)``: the coefficients now (slot ``now``) and one step back; the
  new state is written over the older slot.
* ``inv`` ``(nx, nm)``: the inverse diagonal of ``c0 − dt(εΔ + λ)``; ``dvec`` ``(2, nx)``:
  the face row ``v_i`` and the face column ``f_i`` of the depth eigenvectors, so a unit
  face source's response is ``w = inv·f``.
* ``fops`` ``(2, nm)``: ``g`` (face value of ``w`` per lateral mode) and the layer's
  Sherman–Morrison factor ``1/(1 + ρ g)``.
* ``scal``: ``κ`` (face source per unit traction), ``A_L`` (layer force per unit face
  compression), ``ρ`` (the layer's implicit face term), ``t1, t2`` (the traction
  reading's history weights), ``c1, c2`` (the scheme's).
* ``flags``: ``has_prev`` (``c2 ≠ 0``), ``layer``, ``layer_history`` (the scheme has one).
* ``layer`` ``(2, 2, nm)`` with ``lw`` ``(2, 2, 4)``: the layer's ring of ``(U, t_L)``
  in lateral modes and the weights of its history, by slot (``_LayerHistory``).
* ``work`` ``(9, nm)``: scratch; row 0 carries the free face from step to step.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = [
    "DIVERGED",
    "WORK_ROWS",
    "free_face",
    "lateral",
    "pack_factor",
    "spectral_contact_step",
    "spectral_source_step",
]

DIVERGED = -(1 << 40)
"""Return code of :func:`spectral_contact_step` when the active set did not settle."""

_MAX_ITERATIONS = 100

# cache=True: compiled once per install (the cache sits beside this file, or in numba's
# user cache when the package folder is read-only), not on every process start.
_jit = nb.njit(cache=True, nogil=True)

_FREE, _SOURCE, _HISTORY, _A, _B, _C, _D, _TARGET, _LIMIT = range(9)
WORK_ROWS = 9
"""Rows of the kernels' scratch array."""


@_jit
def lateral(values: np.ndarray, s_y: np.ndarray, s_z: np.ndarray, out: np.ndarray) -> None:
    """``out = S_y · V · S_z`` for a face array ``V`` (flat ``nm``), from its nonzero rows.

    A contact traction is zero off the contact, so both BLAS products take only the
    rows of ``V`` (and columns of ``S_y``) that have a nonzero node.

    Parameters
    ----------
    values : ndarray, shape (nm,)
        ``V`` flattened (C order).
    s_y, s_z : ndarray
        ``S_y`` ``(ny, ny)`` and ``S_z`` ``(nz, nz)``.
    out : ndarray, shape (nm,)
        Result, flattened.
    """
    ny, nz = s_y.shape[0], s_z.shape[0]
    used = np.empty(ny, dtype=np.int64)
    rows = 0
    for k in range(ny):
        for m in range(nz):
            if values[k * nz + m] != 0.0:
                used[rows] = k
                rows += 1
                break
    if rows == 0:
        out[:] = 0.0
        return
    v = values.reshape((ny, nz))
    part = np.empty((rows, nz))
    cols = np.empty((ny, rows))
    for r in range(rows):
        k = used[r]
        part[r] = v[k]
        cols[:, r] = s_y[:, k]
    np.dot(cols, np.dot(part, s_z), out.reshape((ny, nz)))


@_jit
def _free_on_rows(
    modes: np.ndarray, s_yr: np.ndarray, rows: np.ndarray, s_z: np.ndarray, out: np.ndarray
) -> None:
    """``S_y · X · S_z`` of the face modes ``X`` on the face rows ``rows`` (``s_yr``: their S_y)."""
    ny, nz = modes.size // s_z.shape[0], s_z.shape[0]
    if rows.size == 0:
        return
    part = np.dot(np.dot(s_yr, modes.reshape((ny, nz))), s_z)
    for r in range(rows.size):
        base = rows[r] * nz
        for col in range(nz):
            out[base + col] = part[r, col]


@_jit
def free_face(
    state: np.ndarray,
    now: int,
    inv: np.ndarray,
    dvec: np.ndarray,
    c1: float,
    c2: float,
    has_prev: bool,
    out: np.ndarray,
) -> None:
    """Face modes of the free step ``inv·(−c1 a − c2 a⁻)``: ``Σ_i v_i ·`` (``out``, nm)."""
    nx, nm = state.shape[1], state.shape[2]
    a, a_prev = state[now], state[1 - now]
    out[:] = 0.0
    for i in range(nx):
        f = dvec[0, i]
        if has_prev:
            for n in range(nm):
                out[n] += f * (inv[i, n] * (-c1 * a[i, n] - c2 * a_prev[i, n]))
        else:
            for n in range(nm):
                out[n] += f * (inv[i, n] * (-c1 * a[i, n]))


@_jit
def _advance(
    state: np.ndarray, now: int, inv: np.ndarray, dvec: np.ndarray, scal: np.ndarray,
    has_prev: bool, s: np.ndarray, next_free: np.ndarray,
) -> None:  # fmt: skip
    """The new state ``inv·(−c1 a − c2 a⁻ + f s)`` over ``a⁻``, and the next free face.

    ``s`` is the step's whole face source (modes). ``next_free`` gets the face modes of
    the next step's free state under the same scheme.
    """
    nx, nm = state.shape[1], state.shape[2]
    c1, c2 = scal[5], scal[6]
    a, new = state[now], state[1 - now]
    next_free[:] = 0.0
    for i in range(nx):
        v, f = dvec[0, i], dvec[1, i]
        if has_prev:
            for n in range(nm):
                x = inv[i, n] * (-c1 * a[i, n] - c2 * new[i, n] + f * s[n])
                new[i, n] = x
                next_free[n] += v * (inv[i, n] * (-c1 * x - c2 * a[i, n]))
        else:
            for n in range(nm):
                x = inv[i, n] * (-c1 * a[i, n] + f * s[n])
                new[i, n] = x
                next_free[n] += v * (inv[i, n] * (-c1 * x))


@_jit
def _history_and_source(
    flags: np.ndarray, scal: np.ndarray, layer: np.ndarray, lnow: int, lw: np.ndarray,
    trac: np.ndarray, trac_prev: np.ndarray, q: np.ndarray, s_y: np.ndarray,
    s_z: np.ndarray, work: np.ndarray,
) -> None:  # fmt: skip
    """The step's face source (modes, ``work[1]``) and the layer's history (``work[2]``).

    ``q`` is the prescribed traction (force in) or zeros (position in, before the solve).
    Layer: source ``κ q − κ B_L`` with ``B_L`` the fixed combination ``lw[lnow]`` of the
    ring's four arrays. Traction reading: ``κ q + t1 t + t2 t⁻`` (its Maxwell history).
    """
    nm = work.shape[1]
    kappa, t1, t2 = scal[0], scal[3], scal[4]
    src, hist, phys = work[_SOURCE], work[_HISTORY], work[_A]
    if flags[1]:
        for n in range(nm):
            phys[n] = kappa * q[n]
    else:
        for n in range(nm):
            phys[n] = kappa * q[n] + t1 * trac[n] + t2 * trac_prev[n]
    lateral(phys, s_y, s_z, src)
    if flags[1] and flags[2]:
        w = lw[lnow]
        u0, l0, u1, l1 = layer[0, 0], layer[0, 1], layer[1, 0], layer[1, 1]
        for n in range(nm):
            src[n] += w[0, 0] * u0[n] + w[0, 1] * l0[n] + w[0, 2] * u1[n] + w[0, 3] * l1[n]
            hist[n] = w[1, 0] * u0[n] + w[1, 1] * l0[n] + w[1, 2] * u1[n] + w[1, 3] * l1[n]
    else:
        hist[:] = 0.0


@_jit
def _finish(
    state: np.ndarray, now: int, inv: np.ndarray, dvec: np.ndarray, fops: np.ndarray,
    flags: np.ndarray, scal: np.ndarray, layer: np.ndarray, lnow: int, total: np.ndarray,
    work: np.ndarray,
) -> None:  # fmt: skip
    """The new state and layer pair from the step's whole face source ``total`` (modes).

    With the layer its face term acts on the new face value, ``U = (free + g·total)/(1 +
    ρ g)``; the state takes the source ``total − ρ U`` and the layer's force is
    ``A_L U + B_L``.
    """
    nm = work.shape[1]
    free, hist, s = work[_FREE], work[_HISTORY], work[_D]
    if flags[1]:
        g, gain = fops[0], fops[1]
        rho, a_l = scal[2], scal[1]
        slot = layer[1 - lnow]
        for n in range(nm):
            u = (free[n] + g[n] * total[n]) * gain[n]
            s[n] = total[n] - rho * u
            slot[0, n] = u
            slot[1, n] = a_l * u + hist[n]
    else:
        for n in range(nm):
            s[n] = total[n]
    _advance(state, now, inv, dvec, scal, flags[0] != 0, s, free)


@_jit
def spectral_source_step(
    state: np.ndarray, now: int, inv: np.ndarray, dvec: np.ndarray, fops: np.ndarray,
    s_y: np.ndarray, s_z: np.ndarray, scal: np.ndarray, flags: np.ndarray,
    layer: np.ndarray, lnow: int, lw: np.ndarray, trac: np.ndarray, trac_prev: np.ndarray,
    q: np.ndarray, active: np.ndarray, work: np.ndarray, have_free: bool,
) -> float:  # fmt: skip
    """One force-in step: the prescribed face traction ``q`` (flat ``nm``) at the new time.

    Writes the new state and layer pair (see the module's layout), ``active = q > 0``,
    and the next step's free face into ``work[0]``; ``have_free`` says whether
    ``work[0]`` already holds this step's. Returns ``Σ q``.
    """
    if not have_free:
        free_face(state, now, inv, dvec, scal[5], scal[6], flags[0] != 0, work[_FREE])
    _history_and_source(flags, scal, layer, lnow, lw, trac, trac_prev, q, s_y, s_z, work)
    _finish(state, now, inv, dvec, fops, flags, scal, layer, lnow, work[_SOURCE], work)
    level = 0.0
    for n in range(q.size):
        active[n] = q[n] > 0.0
        level += q[n]
    return level


@_jit
def _factor_matches(fac: np.ndarray, on: np.ndarray, k: int) -> bool:
    """Whether the packed factor ``fac`` is that of the reach positions ``on[:k]``."""
    if int(fac[0]) != k:
        return False
    for a in range(k):
        if int(fac[1 + a]) != on[a]:
            return False
    return True


# One function (77 lines): most is the docstring of its 28 arguments; the body (25) is split below.
@_jit
def spectral_contact_step(
    state: np.ndarray, now: int, inv: np.ndarray, dvec: np.ndarray, fops: np.ndarray,
    s_y: np.ndarray, s_z: np.ndarray, scal: np.ndarray, flags: np.ndarray,
    layer: np.ndarray, lnow: int, lw: np.ndarray, trac: np.ndarray, trac_prev: np.ndarray,
    gap: np.ndarray, depths: np.ndarray, owner: np.ndarray, reach: np.ndarray,
    reach_rows: np.ndarray,
    s_yr: np.ndarray, last: np.ndarray, active: np.ndarray, fac_a: np.ndarray,
    fac_b: np.ndarray, q: np.ndarray, work: np.ndarray, have_free: bool, resume: int,
) -> int:  # fmt: skip
    """One position-in step: the rigid tips impose ``φ = depth − gap`` where they touch.

    The traction is the constraint's multiplier, ``t ≥ 0``, found by the primal–dual
    active-set iteration on the face Green's matrix ``G`` (``κ G`` maps a face traction
    to its face compression): on the active set ``κ G_AA q_A = target − free face``, and
    a node is active next if it pushes (``q > 0``) or is penetrated (face below
    ``target − 10⁻¹² max(1, |depth|)``). The iteration works on the nodes the tips can
    reach only; nothing else can touch. Several fingertips are one tip with a piecewise
    target: a node's depth is its owner's (:class:`catchctl.model.fingers.Footprints`).

    Parameters
    ----------
    gap : ndarray, shape (nm,)
        The owning template's height above its lowest point (``inf`` where none reaches).
    depths : ndarray, shape (n_tips,)
        The tips' depths, mm.
    owner : ndarray of int64, shape (nm,)
        The tip each node belongs to (any where ``gap`` is ``inf``).
    reach, reach_rows, s_yr : ndarray
        Flat indices of the nodes the tip can reach (increasing), the face rows they lie
        in and ``S_y`` on those rows.
    last : ndarray of bool, shape (nm,)
        The last step's contact (read when ``resume == 0``).
    active : ndarray of bool, shape (nm,)
        Out: this step's contact, or the set the iteration needs a factor for (which it
        reads back when ``resume > 0``).
    fac_a, fac_b : ndarray
        Two packed factors at hand (:func:`pack_factor`).
    q : ndarray, shape (nm,)
        Out: the contact traction (zero off the contact), N/mm².
    have_free : bool
        ``work[0]`` holds this step's free face (the last step left it there).
    resume : int
        0 for a new step; ``k > 0`` to redo iteration ``k`` with a factor of
        ``active`` among the two (the free step is kept in ``work``).

    Returns
    -------
    int
        The iterations taken (the step is done); ``−k`` if iteration ``k`` needs the
        factor of the set now in ``active`` (call again with ``resume = k``); or
        :data:`DIVERGED`.
    """
    nm = work.shape[1]
    kappa = scal[0]
    if resume == 0:
        if not have_free:
            free_face(state, now, inv, dvec, scal[5], scal[6], flags[0] != 0, work[_FREE])
        _contact_start(
            fops, s_y, s_z, scal, flags, layer, lnow, lw, trac, trac_prev, gap, depths,
            owner, reach, reach_rows, s_yr, last, active, q, work,
        )  # fmt: skip
        iterations = 0
    else:
        iterations = resume - 1
    iterations = _active_set(reach, active, fac_a, fac_b, kappa, q, work, iterations)
    if iterations < 0:
        return iterations
    # the whole face source: the free step's and the contact traction's
    free, total = work[_A], work[_C]
    for n in range(nm):
        free[n] = kappa * q[n]
    lateral(free, s_y, s_z, total)
    for n in range(nm):
        total[n] += work[_SOURCE][n]
    _finish(state, now, inv, dvec, fops, flags, scal, layer, lnow, total, work)
    return iterations


@_jit
def _contact_start(
    fops: np.ndarray, s_y: np.ndarray, s_z: np.ndarray, scal: np.ndarray,
    flags: np.ndarray, layer: np.ndarray, lnow: int, lw: np.ndarray, trac: np.ndarray,
    trac_prev: np.ndarray, gap: np.ndarray, depths: np.ndarray, owner: np.ndarray,
    reach: np.ndarray, reach_rows: np.ndarray, s_yr: np.ndarray, last: np.ndarray,
    active: np.ndarray, q: np.ndarray, work: np.ndarray,
) -> None:  # fmt: skip
    """A new contact step's targets, limits, free face on the reach and first active set.

    Reach-space rows of ``work`` (first ``nr`` entries): ``_TARGET``, ``_LIMIT``, and the
    free face in ``_A``; ``q`` is zeroed and the step's source is in ``work[_SOURCE]``.
    """
    nm, nr = work.shape[1], reach.size
    free_m, src = work[_FREE], work[_SOURCE]
    free, face, total = work[_A], work[_B], work[_C]
    target, limit = work[_TARGET], work[_LIMIT]
    for r in range(nr):
        n = reach[r]
        depth = depths[owner[n]]
        target[r] = depth - gap[n]
        limit[r] = target[r] - 1e-12 * max(1.0, abs(depth))
    q[:] = 0.0
    _history_and_source(flags, scal, layer, lnow, lw, trac, trac_prev, q, s_y, s_z, work)
    g, gain = fops[0], fops[1]
    for n in range(nm):
        total[n] = free_m[n] + g[n] * src[n]
        if flags[1]:
            total[n] *= gain[n]
    _free_on_rows(total, s_yr, reach_rows, s_z, face)
    active[:] = False
    for r in range(nr):
        n = reach[r]
        free[r] = face[n]
        active[n] = (free[r] < limit[r]) or last[n]


@_jit
def _active_set(
    reach: np.ndarray, active: np.ndarray, fac_a: np.ndarray, fac_b: np.ndarray,
    kappa: float, q: np.ndarray, work: np.ndarray, iterations: int,
) -> int:  # fmt: skip
    """The primal–dual active-set iteration from ``active``; writes ``q`` when it settles.

    Returns the iterations taken, ``−k`` if iteration ``k`` needs a factor of ``active``
    that is neither of the two at hand, or :data:`DIVERGED`.
    """
    nr = reach.size
    free, face = work[_A], work[_B]
    target, limit, q_r = work[_TARGET], work[_LIMIT], work[_D]
    on = np.empty(nr, dtype=np.int64)
    q_a = np.empty(nr)
    k = 0
    for r in range(nr):
        if active[reach[r]]:
            k += 1
    if k == 0:
        return iterations
    while True:
        iterations += 1
        if iterations > _MAX_ITERATIONS:
            return DIVERGED
        k = 0
        for r in range(nr):
            q_r[r] = 0.0
            face[r] = free[r]
            if active[reach[r]]:
                on[k] = r
                k += 1
        if k > 0:
            if _factor_matches(fac_a, on, k):
                _solve_on(fac_a, on, k, nr, kappa, target, free, q_a, q_r, face)
            elif _factor_matches(fac_b, on, k):
                _solve_on(fac_b, on, k, nr, kappa, target, free, q_a, q_r, face)
            else:
                return -iterations
        changed = False
        for r in range(nr):
            n = reach[r]
            new = (q_r[r] > 0.0) or (face[r] < limit[r])
            if new != active[n]:
                changed = True
                active[n] = new
        if not changed:
            break
    for r in range(nr):
        q[reach[r]] = max(q_r[r], 0.0)
    return iterations


@_jit
def _solve_on(
    fac: np.ndarray, on: np.ndarray, k: int, nr: int, kappa: float, target: np.ndarray,
    free: np.ndarray, q_a: np.ndarray, q_r: np.ndarray, face: np.ndarray,
) -> None:  # fmt: skip
    """``q_A = G_AA⁻¹ (target − free)_A / κ`` on the set ``on[:k]``, and the face it makes.

    A sum of the inverse's columns (stored as rows): vector work, the same sums in the
    same order as the dot products.
    """
    base = 1 + k
    for a in range(k):
        q_a[a] = 0.0
    for b in range(k):
        gb = target[on[b]] - free[on[b]]
        row = base + b * k
        for a in range(k):
            q_a[a] += fac[row + a] * gb
    for a in range(k):
        q_r[on[a]] = q_a[a] / kappa
    base += k * k
    for a in range(k):
        c = kappa * q_r[on[a]]
        row = base + a * nr
        for r in range(nr):
            face[r] += c * fac[row + r]


def pack_factor(positions: np.ndarray, inverse: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """One active set's factor as :func:`spectral_contact_step` takes it (one array).

    Parameters
    ----------
    positions : ndarray of int, shape (k,)
        The set's nodes as positions in the reach list, increasing.
    inverse : ndarray, shape (k, k)
        ``G_AA⁻¹`` (stored transposed: the kernel sums its columns).
    rows : ndarray, shape (k, n_reach)
        ``G[A, reach]``.

    Returns
    -------
    ndarray
        ``[k, positions…, inverseᵀ (row-major)…, rows (row-major)…]``.
    """
    k = positions.size
    parts = [[float(k)], positions.astype(float), inverse.T.ravel(), rows.ravel()]
    return np.concatenate(parts)
