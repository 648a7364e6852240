"""Finite-element reference for a rigid flat punch on the library's soft sample blocks.

Issue 10 asks the plant's static flat-punch force to agree with linear elasticity on the
*same finite block*. This script computes that reference with scikit-fem:

* 3-D small-strain isotropic linear elasticity, E and ν of the material (Table I);
* the block W × H × δ (40 × 40 × 20 mm silicones, 40 × 40 × 30 mm foam), bottom face
  bonded (u = 0);
* top face: a rigid frictionless flat punch of radius R at depth d (u_z = −d on the disc,
  zero tangential traction there), traction-free elsewhere;
* lateral faces: traction-free (the physical case, ``free``) and, for comparison with the
  plant whose lateral faces are φ = 0, fully clamped (``clamped``);
* quarter symmetry (u_x = 0 on x = 0, u_y = 0 on y = 0); quadratic tetrahedra (P2, so
  that ν = 0.47–0.48 does not lock) on a tensor mesh graded towards the punch, then
  bisected repeatedly around the punch's rim, where the traction is singular.

The force is linear in d, so one depth (1 mm) is solved and F/d (N/mm) is stored. Each case
is solved on a sequence of rim refinements until F/d changes by less than ``--tol``
between two; the finest value is the reference and the last change is stored beside it.

Run (a few minutes on a 2-core machine, one process)::

    python bench/fe_flat_punch.py --out tests/data/fe_flat_punch.csv

The output CSV carries the command, the software versions and the convergence study in
``#`` comment lines; ``tests/test_plant_flat_punch_fe.py`` reads it (and never runs
scikit-fem).
"""

from __future__ import annotations

import os

# One thread: the machine is shared (one heavy process at a time).
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

__all__ = ["PunchCase", "graded_axis", "main", "punch_mesh", "solve_punch"]

MATERIALS = ("silicone-40a", "silicone-60a", "nano-foam")
RADII_MM = (4.0, 6.0)
DEPTH_MM = 1.0


@dataclass(frozen=True)
class PunchCase:
    """One block and punch: the geometry and the elastic constants.

    Parameters
    ----------
    width_mm, height_mm, thickness_mm
        The block's lateral sides and its thickness δ, mm.
    youngs_mpa, poisson
        E (MPa) and ν.
    radius_mm
        The punch radius R, mm.
    """

    width_mm: float
    height_mm: float
    thickness_mm: float
    youngs_mpa: float
    poisson: float
    radius_mm: float


def graded_axis(length: float, fine_end: float, h_fine: float, growth: float) -> np.ndarray:
    """Node coordinates on ``[0, length]``: spacing ``h_fine`` up to ``fine_end``, then growing.

    Parameters
    ----------
    length
        The axis length, mm.
    fine_end
        Where the uniform fine spacing stops, mm (clipped to ``length``).
    h_fine
        The fine spacing, mm.
    growth
        Ratio of successive spacings beyond ``fine_end``.

    Returns
    -------
    numpy.ndarray
        Increasing coordinates from 0 to ``length``.
    """
    fine_end = min(fine_end, length)
    n = max(1, round(fine_end / h_fine))
    pts = list(np.linspace(0.0, fine_end, n + 1))
    h = fine_end / n
    while pts[-1] < length - 1e-9:
        h *= growth
        # the last cell absorbs the remainder rather than leaving a sliver
        if pts[-1] + 1.5 * h >= length:
            pts.append(length)
        else:
            pts.append(pts[-1] + h)
    return np.asarray(pts)


def punch_mesh(case: PunchCase, h_base: float, h_rim: float):
    """Quarter-block tetrahedral mesh graded towards the punch and refined at its rim.

    Coordinates: x, y lateral (0 at the punch axis), z up from the bonded bottom (z = 0) to
    the top face (z = δ).

    Parameters
    ----------
    case
        The block and punch.
    h_base
        Tensor-mesh spacing under the punch (growing by 1.3 away from it), mm.
    h_rim
        Target element size at the rim circle (r = R, z = δ), reached by repeated
        longest-edge bisection of the elements near the rim, mm.

    Returns
    -------
    skfem.MeshTet
        The mesh.
    """
    from skfem import MeshTet

    a, depth = case.radius_mm, case.thickness_mm
    # fine under the punch and a punch radius beyond it, where the surface field varies
    x = graded_axis(case.width_mm / 2, 1.5 * a, h_base, 1.3)
    y = graded_axis(case.height_mm / 2, 1.5 * a, h_base, 1.3)
    zd = graded_axis(depth, 0.75 * a, h_base, 1.3)  # measured down from the top
    z = np.sort(depth - zd)
    mesh = MeshTet.init_tensor(x, y, z)
    # geometric grading towards the rim: refine every element closer to the rim circle than
    # a few of its own sizes, until the ones touching it are h_rim
    for _ in range(60):
        p = mesh.p[:, mesh.t]  # (3, 4, nt)
        centre = p.mean(axis=1)
        size = np.max(
            np.linalg.norm(p[:, [0, 0, 0, 1, 1, 2]] - p[:, [1, 2, 3, 2, 3, 3]], axis=0),
            axis=0,
        )
        dist = np.hypot(np.hypot(centre[0], centre[1]) - a, centre[2] - depth)
        marked = np.nonzero((dist < 1.5 * size) & (size > h_rim))[0]
        if marked.size == 0:
            break
        mesh = mesh.refined(marked)
    return mesh


def _stiffness(sb, youngs: float, poisson: float):
    """Vector P2 elasticity stiffness assembled from the scalar basis ``sb`` (vectorised).

    ``skfem.asm`` of the vector form loops over the 30 × 30 local pairs in Python; this
    builds the same matrix from the nine scalar gradient products
    ``S_ab[i, j] = ∫ ∂_a φ_i ∂_b φ_j`` with one ``einsum``:
    ``K[3i+a, 3j+b] = λ S_ab + μ (δ_ab Σ_c S_cc + S_ba)``. DOF ``3 s + c`` is component
    ``c`` at scalar node ``s``.

    Parameters
    ----------
    sb
        A scalar ``skfem.CellBasis`` (P2 tetrahedra).
    youngs, poisson
        E (MPa) and ν.

    Returns
    -------
    scipy.sparse.csr_matrix
        The stiffness matrix, N/mm.
    """
    from scipy.sparse import coo_matrix

    lam = youngs * poisson / ((1 + poisson) * (1 - 2 * poisson))
    mu = youngs / (2 * (1 + poisson))
    grad = np.stack([phi[0].grad for phi in sb.basis])  # (nloc, 3, ne, nq)
    S = np.einsum("iaeq,jbeq,eq->eijab", grad, grad, sb.dx, optimize=True)
    eye = np.eye(3)
    Ke = (
        lam * S
        + mu * np.einsum("ab,eij->eijab", eye, np.einsum("eijcc->eij", S))
        + mu * np.swapaxes(S, 3, 4)
    )  # (ne, i, j, a, b)
    dofs = sb.element_dofs.T  # (ne, nloc)
    rows = 3 * dofs[:, :, None, None, None] + np.arange(3)[None, None, None, :, None]
    cols = 3 * dofs[:, None, :, None, None] + np.arange(3)[None, None, None, None, :]
    rows, cols = np.broadcast_to(rows, Ke.shape), np.broadcast_to(cols, Ke.shape)
    n = 3 * sb.N
    return coo_matrix((Ke.ravel(), (rows.ravel(), cols.ravel())), shape=(n, n)).tocsr()


def solve_punch(case: PunchCase, mesh, lateral: str) -> tuple[float, int]:
    """F/d (N/mm) of the whole block (four quarters) and the number of unknowns.

    Parameters
    ----------
    case
        The block and punch.
    mesh
        A quarter-block mesh from :func:`punch_mesh`.
    lateral
        ``"free"`` (traction-free lateral faces) or ``"clamped"`` (u = 0 there).

    Returns
    -------
    tuple of float and int
        F/d for the whole block and the number of degrees of freedom of the quarter.
    """
    import pyamg
    from scipy.sparse.linalg import cg
    from skfem import Basis, ElementTetP2, condense

    a, top = case.radius_mm, case.thickness_mm
    hx, hy = case.width_mm / 2, case.height_mm / 2
    # intorder 2 integrates the products of the P2 gradients (degree 2) exactly
    sb = Basis(mesh, ElementTetP2(), intorder=2)
    K = _stiffness(sb, case.youngs_mpa, case.poisson)
    n_dof = 3 * sb.N
    # vector DOF 3 s + c is component c at scalar P2 node s
    loc = np.repeat(sb.doflocs, 3, axis=1)
    comp = np.tile(np.arange(3), sb.N)

    tol = 1e-8
    on = {
        "bottom": np.abs(loc[2]) < tol,
        "top": np.abs(loc[2] - top) < tol,
        "x0": np.abs(loc[0]) < tol,
        "y0": np.abs(loc[1]) < tol,
        "xw": np.abs(loc[0] - hx) < tol,
        "yw": np.abs(loc[1] - hy) < tol,
    }
    # the punch disc: nodes on the top face within R (the rim refinement makes the
    # staircase of the disc's edge h_rim fine)
    disc = on["top"] & (np.hypot(loc[0], loc[1]) <= a + tol)
    fixed = on["bottom"] | (on["x0"] & (comp == 0)) | (on["y0"] & (comp == 1))
    if lateral == "clamped":
        fixed |= on["xw"] | on["yw"]
    elif lateral != "free":
        raise ValueError(f"lateral must be 'free' or 'clamped', not {lateral!r}")
    punch = disc & (comp == 2) & ~fixed
    u = np.zeros(n_dof)
    u[punch] = -DEPTH_MM  # frictionless: only u_z is prescribed on the disc
    D = np.nonzero(fixed | punch)[0]

    A, b, _, free = condense(K, np.zeros(n_dof), x=u, D=D)
    # smoothed aggregation with the rigid-body modes as the near null space
    xyz = loc[:, free]
    c = comp[free]
    B = np.zeros((free.size, 6))
    for k in range(3):
        B[c == k, k] = 1.0
    # rotations about z, x, y: (−y, x, 0), (0, −z, y), (z, 0, −x)
    B[c == 0, 3], B[c == 1, 3] = -xyz[1, c == 0], xyz[0, c == 1]
    B[c == 1, 4], B[c == 2, 4] = -xyz[2, c == 1], xyz[1, c == 2]
    B[c == 2, 5], B[c == 0, 5] = -xyz[0, c == 2], xyz[2, c == 0]
    ml = pyamg.smoothed_aggregation_solver(A.tocsr(), B=B, max_coarse=2000)
    M = ml.aspreconditioner(cycle="V")
    sol, info = cg(A, b, rtol=1e-7, maxiter=2000, M=M)
    if info != 0:
        raise RuntimeError(f"CG did not converge (info={info})")
    u[free] = sol
    # F d = u^T K u (twice the strain energy); four quarters
    force_per_depth = 4.0 * float(u @ (K @ u)) / DEPTH_MM**2
    return force_per_depth, int(free.size)


def _library_cases() -> dict[str, dict[str, float]]:
    """E, ν and the block of each soft material, from catchctl's library."""
    from catchctl.materials import load_catalogue

    cat = load_catalogue(reading="contact-layer")
    out = {}
    for name in MATERIALS:
        m = cat.get(name)
        out[name] = {
            "E": m.mechanics.youngs_modulus_mpa,
            "nu": m.mechanics.poisson,
            "W": m.sample.width_mm,
            "H": m.sample.height_mm,
            "T": m.sample.thickness_mm,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the refinement study for every case and write the CSV table.

    Parameters
    ----------
    argv
        Command-line arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code.
    """
    try:
        import pyamg  # noqa: F401
        import scipy
        import skfem
    except ImportError as exc:
        print(
            f'fe_flat_punch: needs the bench extra ({exc.name} missing): pip install -e ".[bench]"',
            file=sys.stderr,
        )
        return 2

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="tests/data/fe_flat_punch.csv")
    ap.add_argument("--tol", type=float, default=0.02, help="relative change to stop at")
    ap.add_argument("--h-base", type=float, default=1.0, help="tensor spacing under the punch")
    ap.add_argument(
        "--h-rim",
        type=float,
        nargs="+",
        default=[0.5, 0.25, 0.125],
        help="rim element sizes of the refinement sequence, coarse to fine",
    )
    ap.add_argument("--materials", nargs="+", default=list(MATERIALS))
    ap.add_argument("--lateral", nargs="+", default=["free", "clamped"])
    args = ap.parse_args(argv)

    lib = _library_cases()
    rows: list[str] = []
    study: list[str] = []
    t_start = time.perf_counter()
    for name in args.materials:
        p = lib[name]
        for radius in RADII_MM:
            case = PunchCase(p["W"], p["H"], p["T"], p["E"], p["nu"], radius)
            meshes = []
            for h_rim in args.h_rim:
                # the base spacing follows the rim's so that the whole mesh refines
                meshes.append((h_rim, punch_mesh(case, min(args.h_base, 4 * h_rim), h_rim)))
            for lateral in args.lateral:
                prev = None
                history = []
                for h_rim, mesh in meshes:
                    t0 = time.perf_counter()
                    fd, ndof = solve_punch(case, mesh, lateral)
                    dt = time.perf_counter() - t0
                    change = float("nan") if prev is None else abs(fd - prev) / fd
                    history.append(f"{h_rim:g}:{fd:.4f}")
                    line = (
                        f"{name} R={radius:g} {lateral}: h_rim={h_rim:g} mm, "
                        f"{mesh.t.shape[1]} tets, {ndof} dofs, F/d={fd:.4f} N/mm, "
                        f"change={change:.4f}, {dt:.1f} s"
                    )
                    print(line, flush=True)
                    if prev is not None and change < args.tol:
                        break
                    prev = fd
                study.append(f"# {name} R={radius:g} {lateral}: " + " ".join(history))
                rows.append(
                    f"{name},{radius:g},{lateral},{p['E']:g},{p['nu']:g},{p['T']:g},"
                    f"{fd:.5g},{h_rim:g},{mesh.t.shape[1]},{ndof},{change:.4f}"
                )
    elapsed = time.perf_counter() - t_start
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    header = [
        "# Rigid frictionless flat punch on catchctl's soft sample blocks: 3-D linear",
        "# elasticity (scikit-fem, P2 tetrahedra, quarter symmetry, bonded bottom).",
        f"# made by: python bench/fe_flat_punch.py {' '.join(argv or sys.argv[1:])}".rstrip(),
        f"# on {stamp}, {platform.machine()} {platform.python_implementation()} "
        f"{platform.python_version()}, scikit-fem {skfem.__version__}, numpy {np.__version__},"
        f" scipy {scipy.__version__}; {elapsed:.0f} s in all",
        f"# depth solved: {DEPTH_MM:g} mm (F is linear in d); lateral = free (traction-free"
        " sides) or clamped (u = 0 on the sides)",
        "# f_per_d_n_mm: F/d of the whole block; h_rim_mm: element size at the punch rim of",
        "# the finest mesh; dofs: unknowns of the quarter; rel_change: |F/d change| to the",
        "# previous refinement (h_rim twice as large). Refinement study (h_rim:F/d):",
        *study,
        "material,radius_mm,lateral,youngs_mpa,poisson,thickness_mm,f_per_d_n_mm,"
        "h_rim_mm,tets,dofs,rel_change",
    ]
    text = "\n".join([*header, *rows]) + "\n"
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
