"""Physics-guided deformation planning (paper section "Physics-Guided Deformation Planning").

From the identified θ̂ the planner solves the quasi-static PDE with the fingertip template
in contact (``scheme="static"`` of the plant: ``−(εΔ + λ)φ = a1 f`` with unilateral
contact) over a ladder of depths, once, and then answers in microseconds: which depth,
deformation field, contact set and face traction give a resultant force ``F``. The
reference is the field whose quasi-static force equals the target; the outer loop
corrects it.

Under the contact-layer reading the contact is a standard linear solid: a depth reached
quickly first carries the layer's unrelaxed force and then relaxes onto the quasi-static
one. The planner then also tabulates that instantaneous force–depth map, and
:class:`HeldForcePlan` turns a force program into the depth program that holds it (the
contact creeps in, docs/control.md §1, "Planning a held force"). Pure numerics.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from catchctl.errors import InputError
from catchctl.model.grid import Grid
from catchctl.model.material import FREE_FACE_LAG, Theta
from catchctl.model.plant import ViscoelasticPlant
from catchctl.model.templates import Template

__all__ = ["HeldForcePlan", "PlannedReference", "QuasiStaticPlanner", "interp"]


def interp(x: float, xp: list[float], fp: list[float]) -> float:
    """``numpy.interp`` of one number on tables held as lists (~10× faster per call).

    The same arithmetic as numpy's: ``xp`` non-decreasing, ``x`` outside it clamps to
    the end values, on a repeated ``xp`` the last of the repeats is taken, an exact node
    returns its ``fp``, otherwise ``slope·(x − xp[j]) + fp[j]``.

    Parameters
    ----------
    x : float
        Where to interpolate.
    xp, fp : list of float
        The table (``xp`` non-decreasing, at least one entry).

    Returns
    -------
    float
        The interpolated value.
    """
    if x > xp[-1]:
        return fp[-1]
    if x < xp[0]:
        return fp[0]
    j = bisect.bisect_right(xp, x) - 1
    if j >= len(xp) - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


@dataclass(frozen=True)
class PlannedReference:
    """The quasi-static reference for one force.

    Attributes
    ----------
    force_n : float
        The force it was planned for, N.
    depth_mm : float
        Fingertip depth whose static force is ``force_n``, mm.
    field : ndarray, ``grid.shape``
        Reference deformation φ_d, mm.
    face_traction : ndarray, ``(ny, nz)``
        Reference contact traction, N/mm².
    contact : ndarray of bool, ``(ny, nz)``
        Reference contact set.
    compliance_mm_per_n : float
        Local quasi-static compliance dd/dF at this force, mm/N.
    """

    force_n: float
    depth_mm: float
    field: np.ndarray
    face_traction: np.ndarray
    contact: np.ndarray
    compliance_mm_per_n: float

    @property
    def face(self) -> np.ndarray:
        """Reference face deformation φ_d(δ, y, z), mm."""
        return self.field[-1]


class QuasiStaticPlanner:
    """Quasi-static force–deformation map of a material under a fingertip template.

    Parameters
    ----------
    grid : Grid
        The controller's model grid of the sample.
    theta : Theta
        Identified parameters θ̂.
    template : Template
        Fingertip shape.
    max_depth_mm : float
        Deepest depth to tabulate (the material's safe depth).
    levels : int
        Depths in the table (spaced densely near the surface, where contact grows).
    force_cap_n : float, optional
        Stop tabulating past the depth where the force exceeds this (the table then
        spans only the useful range, finely); default: the whole safe depth.
    contact_layer_mm : float or None
        The sample's contact layer (the plant's reading, docs/model.md §1).

    Attributes
    ----------
    depths, forces : ndarray
        The table: depths (mm) and their quasi-static (relaxed) resultant forces (N).
    instant_forces : ndarray or None
        The unrelaxed force at the same depths, N: the layer at its instantaneous
        stiffness ``β h/γ`` beside the elastic bulk (None without a viscous layer).
    """

    def __init__(
        self,
        grid: Grid,
        theta: Theta,
        template: Template,
        max_depth_mm: float,
        levels: int = 48,
        force_cap_n: float | None = None,
        contact_layer_mm: float | None = None,
    ) -> None:
        if not np.isfinite(max_depth_mm) or max_depth_mm <= 0:
            raise InputError(f"planner depth range must be > 0 mm, got {max_depth_mm!r}")
        self.grid, self.theta, self.template = grid, theta, template
        static = ViscoelasticPlant(
            grid, theta, dt=1.0, scheme="static", contact_layer_mm=contact_layer_mm
        )
        span = float(max_depth_mm)
        if force_cap_n is not None:
            # a coarse pass finds the depth where the force passes the cap
            for d in max_depth_mm * (np.arange(1, 17) / 16) ** 1.5:
                static.step_indent(float(d), template)
                if static.resultant_force() > force_cap_n:
                    span = float(d)
                    break
        depths = span * (np.arange(levels + 1) / levels) ** 1.5
        forces, fields, tractions, contacts = [], [], [], []
        for d in depths:
            static.step_indent(float(d), template)
            forces.append(static.resultant_force())
            fields.append(static.phi.copy())
            tractions.append(static.traction.copy())
            contacts.append(static.contact_mask)
        self.depths = depths
        self._depth_list = depths.tolist()
        self.forces = np.maximum.accumulate(np.array(forces))
        self.instant_forces: np.ndarray | None = None
        if contact_layer_mm is not None and theta.gamma > 0:
            # The unrelaxed layer is the static one with k h replaced by β h/γ; the static
            # scheme's layer spring is −β λ h, so a layer h/(−λ γ) thick gives it while the
            # bulk keeps its own λ (docs/model.md §1).
            instant = ViscoelasticPlant(
                grid,
                theta,
                dt=1.0,
                scheme="static",
                contact_layer_mm=contact_layer_mm / (-theta.lam * theta.gamma),
            )
            unrelaxed = []
            for d in depths:
                instant.step_indent(float(d), template)
                unrelaxed.append(instant.resultant_force())
            self.instant_forces = np.maximum.accumulate(np.array(unrelaxed))
        self._fields = np.array(fields)
        self._tractions = np.array(tractions)
        self._contacts = np.array(contacts)
        # the tables as lists and the contact sets as 0/1 rows: a control step then reads
        # scalars only (docs/benchmarks.md, "Speed")
        self._force_list = self.forces.tolist()
        self._contact_rows = self._contacts.reshape(len(depths), -1).astype(float)
        self.contact_sizes: list[int] = self._contacts.reshape(len(depths), -1).sum(1).tolist()

    @property
    def max_force_n(self) -> float:
        """Largest force the table reaches (at the deepest depth), N."""
        return float(self.forces[-1])

    def reachable(self, force_n: float) -> bool:
        """Whether ``force_n`` is reached quasi-statically within the tabulated depth."""
        return force_n <= self.max_force_n

    def depth_for_force(self, force_n: float) -> float:
        """Depth whose quasi-static force is ``force_n`` (linear in the table), mm.

        Beyond the table the deepest depth is returned: the planner never plans past the
        safe depth (:meth:`reachable` tells).
        """
        return interp(max(force_n, 0.0), self._force_list, self._depth_list)

    def bracket(self, depth_mm: float) -> tuple[int, float]:
        """Table interval ``k`` and weight ``w`` of ``depth_mm`` (``(1−w)·[k] + w·[k+1]``)."""
        d = min(max(float(depth_mm), 0.0), self._depth_list[-1])
        k = min(max(bisect.bisect_left(self._depth_list, d) - 1, 0), len(self._depth_list) - 2)
        lo, hi = self._depth_list[k], self._depth_list[k + 1]
        return k, (d - lo) / (hi - lo)

    def contact_at(self, k: int, w: float) -> np.ndarray:
        """Contact set of the nearer table depth, ``(ny, nz)``."""
        return self._contacts[self.contact_index(k, w)]

    @staticmethod
    def contact_index(k: int, w: float) -> int:
        """The table row whose contact set :meth:`contact_at` returns."""
        return k + 1 if w > 0.5 else k

    def contact_sums(self, values: np.ndarray) -> np.ndarray:
        """``Σ`` of a face array ``(ny, nz)`` over each table depth's contact set, ``(levels,)``.

        ``values`` may carry leading axes (``(..., ny, nz)`` gives ``(..., levels)``).
        """
        v = np.asarray(values, dtype=float)
        return v.reshape(*v.shape[:-2], -1) @ self._contact_rows.T

    def project(self, weights: np.ndarray) -> np.ndarray:
        """``Σ_depth weights · φ_k`` for every table field: shape ``(levels, ny, nz)``.

        With the boundary controller's quadrature gains this precomputes ``∫ k φ_d`` for
        every tabulated reference, so a control step needs no field arithmetic.
        """
        return np.einsum("i,kiyz->kyz", weights, self._fields)

    def at_depth(self, depth_mm: float) -> PlannedReference:
        """The static state at ``depth_mm`` (interpolated between table depths)."""
        k, w = self.bracket(depth_mm)
        field = (1 - w) * self._fields[k] + w * self._fields[k + 1]
        traction = (1 - w) * self._tractions[k] + w * self._tractions[k + 1]
        contact = self._contacts[k + 1] if w > 0.5 else self._contacts[k]
        force = (1 - w) * self.forces[k] + w * self.forces[k + 1]
        slope = (self.forces[k + 1] - self.forces[k]) / (self.depths[k + 1] - self.depths[k])
        compliance = 1.0 / slope if slope > 0 else float("inf")
        return PlannedReference(float(force), float(depth_mm), field, traction, contact, compliance)

    def plan(self, force_n: float) -> PlannedReference:
        """The reference whose quasi-static force equals ``force_n``."""
        return self.at_depth(self.depth_for_force(force_n))


class HeldForcePlan:
    """The depth program that holds a force program on a contact-layer sample.

    Per face node the contact is the Zener law of docs/model.md §1, ``t + γ ṫ = (K_B +
    k h) φ + γ (K_B + β h/γ) φ̇``. Summed over a contact whose set changes slowly, the
    resultant obeys ``F + γ Ḟ = F∞(d) + γ d/dt F0(d)`` with the planner's relaxed and
    instantaneous maps ``F∞``, ``F0``. Holding ``F = F_d`` needs ``y = F0(d)`` with

        γ (y − F_d)' = F_d − F∞(F0⁻¹(y)),

    so a step of the target moves ``y`` (the depth) by the unrelaxed step at once, and the
    depth then creeps onto the quasi-static ``F∞⁻¹(F_d)`` with the retardation time
    ``γ F0/F∞``. Each control step integrates this exactly for the local ratio
    ``r = F∞/F0`` (exponential update); the state ``y − F_d`` is continuous through a
    step of the target.

    γ is the resultant's relaxation time: θ̂'s Maxwell lag times the free face's
    :data:`~catchctl.model.material.FREE_FACE_LAG` (the free face around the contact sinks
    in on the layer's time and lengthens the resultant's time by that factor; measured in
    tests/test_plant_viscoelasticity.py).

    Parameters
    ----------
    planner : QuasiStaticPlanner
        A planner with an instantaneous map (``instant_forces`` not None).
    dt : float
        Control step, s.
    """

    def __init__(self, planner: QuasiStaticPlanner, dt: float) -> None:
        if planner.instant_forces is None:
            raise InputError("a held-force plan needs the planner's instantaneous map")
        if not math.isfinite(dt) or dt <= 0:
            raise InputError(f"plan step must be > 0 s, got {dt!r}")
        self.planner = planner
        self.gamma_s = FREE_FACE_LAG * planner.theta.gamma
        self.dt = float(dt)
        instant = planner.instant_forces
        relaxed = planner.forces
        self._instant, self._relaxed = instant.tolist(), relaxed.tolist()
        self._depths = planner.depths.tolist()
        # the ratio where the forces are still tiny: the first loaded table row
        loaded = np.flatnonzero(instant > 0)
        self._r0 = float(relaxed[loaded[0]] / instant[loaded[0]]) if loaded.size else 1.0
        self._lag = 0.0

    def reset(self) -> None:
        """Back to rest (no force, no depth)."""
        self._lag = 0.0

    def depth(self, y: float) -> float:
        """Depth whose instantaneous force is ``y``, mm."""
        assert self.planner.instant_forces is not None
        return interp(max(y, 0.0), self._instant, self._depths)

    def step(self, force_n: float) -> float:
        """The depth for the target ``force_n`` at the next step, mm."""
        f = max(float(force_n), 0.0)
        y = f + self._lag
        relaxed = interp(self.depth(y), self._depths, self._relaxed)
        r = relaxed / y if y > 0 and relaxed > 0 else self._r0
        self._lag += -math.expm1(-r * self.dt / self.gamma_s) * (f - relaxed) / r
        return self.depth(f + self._lag)
