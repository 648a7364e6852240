"""Material parameters θ = (ε, a1, a2, λ) and their derivation from lab measurements.

The PDE (paper eq. 3dpde) ``φ_t = ε Δφ + a1 f + a2 f_t + λ φ`` has ``a1 = 1/β``,
``a2 = γ/β``, ``λ = −k/β`` (paper eq. general1D). :func:`theta_from_mechanics` maps
Young's modulus, Poisson's ratio, a relaxation time and the sample's thickness to θ; the
mapping and its assumptions are written down in ``docs/model.md``. Units: mm, N, s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from catchctl.core.defaults import DEFAULT_READING as _DEFAULT_READING
from catchctl.core.names import PARAM_NAMES
from catchctl.core.names import READINGS as _READINGS
from catchctl.errors import MaterialError
from catchctl.model.grid import Grid, disk_grid, rectangle_grid

__all__ = [
    "BULK_SPEEDUP",
    "CONTACT_STIFFNESS_FACTOR",
    "DEFAULT_READING",
    "FINGERTIP_RADIUS_MM",
    "FREE_FACE_LAG",
    "LAYER_RELAXED_SHARE",
    "READINGS",
    "REFERENCE_CONTACT_RADIUS_MM",
    "Limits",
    "Material",
    "Mechanics",
    "Sample",
    "Theta",
    "contact_stiffness",
    "default_contact_layer",
    "face_stiffness",
    "hertz_contact_radius",
    "loss_factor_to_relaxation_time",
    "theta_from_mechanics",
]

READINGS = _READINGS
"""How the contact force enters the PDE (docs/model.md §1): the superseded face traction,
or the contact layer."""

DEFAULT_READING = _DEFAULT_READING
"""The reading the library, the simulator and the controller use (docs/model.md §1): the
contact layer, which relaxes and creeps as a standard linear solid. ``reading="traction"``
(``--reading traction``) still selects the superseded face-traction reading."""

REFERENCE_CONTACT_RADIUS_MM = 4.0
"""Contact radius at which a material given by θ alone relaxes to its default ratio, mm;
under the traction reading, the scale of the default decay length."""

FINGERTIP_RADIUS_MM = 13.0
"""Radius of the default fingertip (``sphere:13``), whose contact sets the mapping, mm."""

BULK_SPEEDUP = 32.0
"""κ: the bulk's diffusion time over the reference contact radius is ``γ / κ``.

The bulk is the elastic path of the contact (docs/model.md §1); it must settle well within
the relaxation time for the resultant to relax with ``γ``. κ = 32 keeps the fitted
relaxation time of the library's soft samples within a few per cent of ``γ`` at their
target force (tests/test_plant_viscoelasticity.py); the step stays implicit and stable.
"""

LAYER_RELAXED_SHARE = 0.02
"""The contact layer's own relaxed ratio ``−λγ`` as a share of the material's E∞/E0.

The layer's relaxed stiffness ``k h`` is a local (Winkler) spring beside the bulk's
elastic one; a small share keeps the static force–depth curve that of the bulk.
"""

FREE_FACE_LAG = 1.2
"""Factor by which the free face's sinking-in lengthens the fitted times: ``γ = τ / 1.2``.

The free face around the contact carries the layer too, so it sinks in on the layer's
time scale and drags the contact's force with it; measured on the library's soft samples
(default grid, 13 mm sphere at the target force), relaxation and retardation times came
out 11–18 % longer than γ and γ/(E∞/E0) without this factor.
"""

_DEFAULT_RATIO_FOR_THETA = 0.5
_MAX_RATIO = 0.999


def _finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MaterialError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise MaterialError(f"{name} must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class Theta:
    """The PDE's parameters θ = (ε, a1, a2, λ).

    Attributes
    ----------
    epsilon : float
        Diffusion (stress redistribution), mm²/s, > 0.
    a1 : float
        Compliance to force, mm³/(N·s), > 0 (``1/β``).
    a2 : float
        Compliance to force rate, mm³/N, >= 0 (``γ/β``).
    lam : float
        Reaction, 1/s, < 0 (``−k/β``).
    """

    epsilon: float
    a1: float
    a2: float
    lam: float

    NAMES = PARAM_NAMES

    def __post_init__(self) -> None:
        eps = _finite("epsilon", self.epsilon)
        a1 = _finite("a1", self.a1)
        a2 = _finite("a2", self.a2)
        lam = _finite("lambda", self.lam)
        if eps <= 0:
            raise MaterialError(f"epsilon must be > 0 (diffusion), got {eps:g}")
        if a1 <= 0:
            raise MaterialError(f"a1 must be > 0 (a1 = 1/beta), got {a1:g}")
        if a2 < 0:
            raise MaterialError(f"a2 must be >= 0 (a2 = gamma/beta), got {a2:g}")
        if lam >= 0:
            raise MaterialError(f"lambda must be < 0 (lambda = -k/beta, k > 0), got {lam:g}")

    def to_array(self) -> np.ndarray:
        """θ as ``[ε, a1, a2, λ]`` (the order of :attr:`NAMES`)."""
        return np.array([self.epsilon, self.a1, self.a2, self.lam])

    @classmethod
    def from_array(cls, values: np.ndarray | Sequence[float]) -> Theta:
        """Build from ``[ε, a1, a2, λ]``; the inverse of :meth:`to_array`.

        Raises
        ------
        MaterialError
            Not four values, or values θ cannot take (see the attributes).
        """
        v = [float(x) for x in np.ravel(np.asarray(values, dtype=float))]
        if len(v) != len(cls.NAMES):
            raise MaterialError(f"theta needs {len(cls.NAMES)} values (ε, a1, a2, λ), got {len(v)}")
        return cls(v[0], v[1], v[2], v[3])

    def to_dict(self) -> dict[str, float]:
        """θ keyed by name (``lambda`` spelled out); the inverse of :meth:`from_dict`."""
        return self.named(self.to_array())

    @classmethod
    def from_dict(cls, values: Mapping[str, float]) -> Theta:
        """Build from a mapping keyed by :attr:`NAMES` (extra keys are ignored).

        Raises
        ------
        MaterialError
            A name is missing, or a value is not one θ can take.
        """
        missing = [k for k in cls.NAMES if k not in values]
        if missing:
            raise MaterialError(f"theta lacks {', '.join(missing)}")
        return cls(*(values[k] for k in cls.NAMES))

    @classmethod
    def named(cls, values: np.ndarray | Sequence[float]) -> dict[str, float]:
        """Any four numbers in θ's order keyed by θ's names, unchecked.

        For what is shaped like θ without being a valid θ: an online estimate on its
        way, half-widths of an interval, relative errors.
        """
        v = np.ravel(np.asarray(values, dtype=float))
        if v.size != len(cls.NAMES):
            raise ValueError(f"θ has {len(cls.NAMES)} entries, got {v.size}")
        return dict(zip(cls.NAMES, v.tolist(), strict=True))

    @property
    def beta(self) -> float:
        """β = 1/a1, N·s/mm³."""
        return 1.0 / self.a1

    @property
    def gamma(self) -> float:
        """γ = a2/a1: the Maxwell lag of the force behind the strain, s."""
        return self.a2 / self.a1

    @property
    def decay_rate(self) -> float:
        """α = √(−λ/ε): inverse decay length of the deformation, 1/mm."""
        return math.sqrt(-self.lam / self.epsilon)


def face_stiffness(theta: Theta, thickness_mm: float, contact_layer_mm: float = 0.0) -> float:
    """Static face stiffness per unit area under a uniform load, N/mm³ (docs/model.md §1).

    The bulk's ``β ε α coth(α δ)`` beside the contact layer's relaxed ``k h``.
    """
    alpha = theta.decay_rate
    bulk = theta.beta * theta.epsilon * alpha / math.tanh(alpha * thickness_mm)
    return bulk - theta.beta * theta.lam * contact_layer_mm


def hertz_contact_radius(force_n: float, indentation_modulus: float, radius_mm: float) -> float:
    """Hertz contact radius ``a = (3 F R / 4 E*)^(1/3)`` of a sphere on a half-space, mm."""
    return (3.0 * force_n * radius_mm / (4.0 * indentation_modulus)) ** (1.0 / 3.0)


CONTACT_STIFFNESS_FACTOR = 0.54
"""``c`` in the contact's force per displaced volume ``K = c E*/a`` (N/mm³).

Hertz gives ``16/(9π) ≈ 0.57`` over the relaxed contact's volume ``(3/4) π R d²`` and
``4/(3π) ≈ 0.42`` over the sphere's geometric overlap ``π R d²``, where the layer starts
(the free face has not sunk in yet). The layer's instantaneous share is set against a
volume between the two; 0.54 is the value that puts the fitted E∞/E0 of the library's
soft samples within 9 % of their stated ones (tests/test_plant_viscoelasticity.py).
"""


def contact_stiffness(indentation_modulus: float, contact_radius_mm: float) -> float:
    """The contact's force per displaced volume, ``c E*/a`` (:data:`CONTACT_STIFFNESS_FACTOR`).

    A local layer of stiffness ``K`` (a structure) gives ``K`` instead.
    """
    return CONTACT_STIFFNESS_FACTOR * indentation_modulus / contact_radius_mm


def _layer_thickness(
    theta: Theta, ratio: float, contact_stiffness_n_mm3: float, what: str
) -> float:
    """Contact layer ``h`` that makes the relaxed/instantaneous ratio ``ratio`` (§1).

    At a contact whose bulk stiffness per displaced volume is ``K``, the layer adds
    ``β h / γ`` instantly and ``k h`` once relaxed: ``(k h + K)/(β h/γ + K) = ratio``.
    """
    layer_ratio = -theta.lam * theta.gamma
    if not layer_ratio < ratio:
        raise MaterialError(
            f"{what}: relaxation needs beta/k > gamma (-lambda*a2/a1 = {layer_ratio:.3g} "
            f"must be < {ratio:.3g})"
        )
    ratio = min(ratio, _MAX_RATIO)
    instant = contact_stiffness_n_mm3 * (1.0 - ratio) / (ratio - layer_ratio)
    return instant * theta.gamma / theta.beta


def default_contact_layer(theta: Theta) -> float:
    """Contact layer of a material given by θ alone, mm.

    Chosen so that a Hertz-like contact of :data:`REFERENCE_CONTACT_RADIUS_MM` relaxes to
    half its instantaneous force (the bulk's modulus is ``E* = 2 β ε``).
    """
    k_ref = contact_stiffness(2.0 * theta.beta * theta.epsilon, REFERENCE_CONTACT_RADIUS_MM)
    return _layer_thickness(theta, _DEFAULT_RATIO_FOR_THETA, k_ref, "theta")


def loss_factor_to_relaxation_time(loss_factor: float, frequency_hz: float) -> float:
    """γ from a loss factor ``tan δ`` measured at ``frequency_hz``: ``γ = tan δ / ω``.

    The face law ``t + γ t_t = K φ`` lags the force by ``arctan(ω γ)``.
    """
    lf = _finite("loss factor", loss_factor)
    f = _finite("loss-factor frequency (Hz)", frequency_hz)
    if lf <= 0 or f <= 0:
        raise MaterialError("loss factor and its frequency must both be > 0")
    return lf / (2 * math.pi * f)


@dataclass(frozen=True)
class Mechanics:
    """Lab measurements of a sample, the inputs of :func:`theta_from_mechanics`.

    Give either Young's modulus and Poisson's ratio (a continuum sample), or an
    effective face stiffness with a decay length (a structure, e.g. a thin plate or a
    tube, whose give is its bending and the fingertip's skin, not a modulus).

    Attributes
    ----------
    relaxation_time_s : float
        Stress-relaxation time, s (the Maxwell lag γ).
    relaxed_ratio : float
        Relaxed over instantaneous modulus E∞/E0 in (0, 1]; sets the creep time
        ``γ / ratio``.
    thickness_mm : float
        Sample thickness δ, mm.
    youngs_modulus_mpa : float or None
        Young's modulus E (quasi-static compression), MPa = N/mm².
    poisson : float or None
        Poisson's ratio ν, in (-1, 0.5).
    face_stiffness_n_mm3 : float or None
        Effective static face stiffness per unit area, N/mm³ (instead of E and ν).
    decay_length_mm : float or None
        Lateral length over which a structure's give spreads; required with a face
        stiffness (it sets the structure's equivalent thickness, ``ℓ tanh(δ/ℓ)``).
    reference_contact_radius_mm : float or None
        Contact radius at which the mapping puts E∞/E0 exactly; default: the contact of
        the 13 mm fingertip at the material's target force.
    """

    relaxation_time_s: float
    relaxed_ratio: float
    thickness_mm: float
    youngs_modulus_mpa: float | None = None
    poisson: float | None = None
    face_stiffness_n_mm3: float | None = None
    decay_length_mm: float | None = None
    reference_contact_radius_mm: float | None = None

    def __post_init__(self) -> None:
        tau = _finite("relaxation time (s)", self.relaxation_time_s)
        ratio = _finite("relaxed ratio", self.relaxed_ratio)
        thick = _finite("thickness (mm)", self.thickness_mm)
        if tau <= 0:
            raise MaterialError(f"relaxation time must be > 0 s, got {tau:g}")
        if not 0 < ratio <= 1:
            raise MaterialError(f"relaxed ratio E_inf/E_0 must lie in (0, 1], got {ratio:g}")
        if thick <= 0:
            raise MaterialError(f"sample thickness must be > 0 mm, got {thick:g}")
        if self.decay_length_mm is not None:
            ell = _finite("decay length (mm)", self.decay_length_mm)
            if ell <= 0:
                raise MaterialError(f"decay length must be > 0 mm, got {ell:g}")
        if self.reference_contact_radius_mm is not None:
            a_ref = _finite("reference contact radius (mm)", self.reference_contact_radius_mm)
            if a_ref <= 0:
                raise MaterialError(f"reference contact radius must be > 0 mm, got {a_ref:g}")
        continuum = self.youngs_modulus_mpa is not None or self.poisson is not None
        structural = self.face_stiffness_n_mm3 is not None
        if continuum == structural:
            raise MaterialError(
                "give either youngs_modulus_mpa and poisson, or face_stiffness_n_mm3 "
                "with decay_length_mm"
            )
        if structural:
            k = _finite("face stiffness (N/mm^3)", self.face_stiffness_n_mm3)
            if k <= 0:
                raise MaterialError(f"face stiffness must be > 0 N/mm^3, got {k:g}")
            if self.decay_length_mm is None:
                raise MaterialError("a face stiffness needs decay_length_mm too")
            return
        if self.youngs_modulus_mpa is None or self.poisson is None:
            raise MaterialError("give both youngs_modulus_mpa and poisson")
        e = _finite("Young's modulus (MPa)", self.youngs_modulus_mpa)
        nu = _finite("Poisson's ratio", self.poisson)
        if e <= 0:
            raise MaterialError(f"Young's modulus must be > 0 MPa, got {e:g}")
        if not -1.0 < nu < 0.5:
            raise MaterialError(
                f"Poisson's ratio must lie in (-1, 0.5), got {nu:g} "
                "(0.5 is incompressible: the scalar model cannot represent it)"
            )

    @property
    def decay_length(self) -> float:
        """Decay length ℓ of the traction reading, mm (default ``4 mm · (1 + 2ν)``)."""
        if self.decay_length_mm is not None:
            return float(self.decay_length_mm)
        return REFERENCE_CONTACT_RADIUS_MM * (1 + 2 * float(self.poisson))

    @property
    def indentation_modulus(self) -> float:
        """E* = E/(1 − ν²), MPa; for a structure, ``2 K ℓ tanh(δ/ℓ)`` (its bulk's E*)."""
        if self.face_stiffness_n_mm3 is not None:
            ell = float(self.decay_length_mm)  # type: ignore[arg-type]
            return 2.0 * self.face_stiffness_n_mm3 * ell * math.tanh(self.thickness_mm / ell)
        return float(self.youngs_modulus_mpa) / (1 - float(self.poisson) ** 2)

    def reference_contact(self, force_n: float) -> tuple[float, float]:
        """Reference contact radius (mm) and its stiffness per displaced volume (N/mm³).

        A continuum sample: the Hertz contact of the 13 mm fingertip at ``force_n``.
        A structure responds locally: the layer of stiffness K under the sphere,
        ``F = K π R d²``, contact radius ``√(2 R d)``.
        """
        r_tip = FINGERTIP_RADIUS_MM
        if self.face_stiffness_n_mm3 is not None:
            k = float(self.face_stiffness_n_mm3)
            depth = math.sqrt(force_n / (k * math.pi * r_tip))
            a = self.reference_contact_radius_mm or math.sqrt(2 * r_tip * depth)
            return a, k
        estar = self.indentation_modulus
        a = self.reference_contact_radius_mm or hertz_contact_radius(force_n, estar, r_tip)
        return a, contact_stiffness(estar, a)


def _traction_theta(m: Mechanics) -> Theta:
    """The superseded traction reading's mapping (docs/model.md §8): ``γ = τ``,
    ``λ = −(E∞/E0)/τ``, ``ε = −λ ℓ²``, ``a1 = ε / E*`` with the face stiffness
    ``β ε α coth(αδ) = E* α coth(αδ)``."""
    lam = -m.relaxed_ratio / m.relaxation_time_s
    ell = m.decay_length
    epsilon = -lam * ell**2
    if m.face_stiffness_n_mm3 is not None:
        estar = m.face_stiffness_n_mm3 * ell * math.tanh(m.thickness_mm / ell)
    else:
        estar = m.indentation_modulus
    a1 = epsilon / estar
    return Theta(epsilon=epsilon, a1=a1, a2=m.relaxation_time_s * a1, lam=lam)


def theta_from_mechanics(
    m: Mechanics, reference_force_n: float, reading: str = DEFAULT_READING
) -> tuple[Theta, float | None]:
    """Map lab measurements to θ and the contact layer ``h`` (``docs/model.md`` §5).

    * the bulk is the static, elastic path: the scalar half-space with ``β ε = E*/2``
      has the surface compliance ``1/(π E* r)`` of linear elasticity (Boussinesq), so
      Hertz and the flat punch follow; a structure's bulk has the ``E*`` that gives its
      face stiffness;
    * ``γ = τ / FREE_FACE_LAG``: the layer relaxes with the material's relaxation time,
      less the lag its free face adds (:data:`FREE_FACE_LAG`, measured);
    * ``ε = κ a²/γ`` (:data:`BULK_SPEEDUP`): the bulk settles within ``γ/κ`` over the
      reference contact radius ``a``, so it does not add a relaxation of its own;
    * ``λ = −LAYER_RELAXED_SHARE · (E∞/E0) / γ``: the layer's own relaxed stiffness
      ``k h`` stays a small local part of the static stiffness;
    * ``h`` from ``(k h + K)/(β h/γ + K) = E∞/E0`` at the reference contact, where ``K``
      is the bulk's force per displaced volume there.

    Parameters
    ----------
    m : Mechanics
        The sample's measurements.
    reference_force_n : float
        Force whose contact sets the reference radius (the material's target force).

    reading : {"traction", "contact-layer"}
        The reading to map for (:data:`READINGS`).

    Returns
    -------
    (Theta, float or None)
        θ and the contact layer thickness ``h``, mm (None under the traction reading).
    """
    if reading not in READINGS:
        raise MaterialError(f"unknown reading {reading!r}: use one of {', '.join(READINGS)}")
    if reading == "traction":
        return _traction_theta(m), None
    gamma = m.relaxation_time_s / FREE_FACE_LAG
    a_ref, k_ref = m.reference_contact(reference_force_n)
    shear = 0.5 * m.indentation_modulus
    epsilon = BULK_SPEEDUP * a_ref**2 / gamma
    a1 = epsilon / shear
    ratio = min(m.relaxed_ratio, _MAX_RATIO)
    lam = -LAYER_RELAXED_SHARE * ratio / gamma
    try:
        theta = Theta(epsilon=epsilon, a1=a1, a2=gamma * a1, lam=lam)
    except MaterialError as exc:
        # e.g. E = 1e300 MPa: a1 = ε/(E*/2) underflows to 0; name what the user wrote
        key = "face_stiffness_n_mm3" if m.face_stiffness_n_mm3 is not None else "youngs_modulus_mpa"
        value = (
            m.face_stiffness_n_mm3 if m.face_stiffness_n_mm3 is not None else m.youngs_modulus_mpa
        )
        raise MaterialError(
            f"mechanics {key} = {value:g} with relaxation_time_s = {m.relaxation_time_s:g} "
            f"map to a theta the plant cannot simulate ({exc})"
        ) from None
    return theta, _layer_thickness(theta, ratio, k_ref, "mechanics")


@dataclass(frozen=True)
class Sample:
    """Geometry of the simulated sample: Ω = [0, δ] × Γ.

    Attributes
    ----------
    cross_section : {"rectangle", "disk"}
    width_mm, height_mm : float
        Sides of the rectangle, or the disk's diameter (twice).
    thickness_mm : float
        δ.
    """

    cross_section: str
    width_mm: float
    height_mm: float
    thickness_mm: float

    def __post_init__(self) -> None:
        if self.cross_section not in ("rectangle", "disk"):
            raise MaterialError(
                f"cross_section must be 'rectangle' or 'disk', got {self.cross_section!r}"
            )
        for name in ("width_mm", "height_mm", "thickness_mm"):
            v = _finite(name, getattr(self, name))
            if v <= 0:
                raise MaterialError(f"sample {name} must be > 0, got {v:g}")

    def grid(self, lateral_spacing_mm: float = 2.0, depth_cells: int = 12) -> Grid:
        """The sample's grid at about ``lateral_spacing_mm`` sideways, ``depth_cells`` deep."""
        if not np.isfinite(lateral_spacing_mm) or lateral_spacing_mm <= 0:
            raise MaterialError(f"lateral spacing must be > 0 mm, got {lateral_spacing_mm!r}")

        def nodes(side: float) -> int:
            return max(3, round(side / lateral_spacing_mm) - 1)

        if self.cross_section == "disk":
            return disk_grid(self.thickness_mm, self.width_mm, depth_cells, nodes(self.width_mm))
        return rectangle_grid(
            self.thickness_mm,
            self.width_mm,
            self.height_mm,
            depth_cells,
            nodes(self.width_mm),
            nodes(self.height_mm),
        )


@dataclass(frozen=True)
class Limits:
    """Safe operating range of a material.

    Attributes
    ----------
    max_force_n : float
        Largest resultant force that may be applied, N.
    max_depth_mm : float
        Largest indentation depth, mm.
    target_force_n : float
        Default press target, N.
    """

    max_force_n: float
    max_depth_mm: float
    target_force_n: float

    def __post_init__(self) -> None:
        for name in ("max_force_n", "max_depth_mm", "target_force_n"):
            v = _finite(name, getattr(self, name))
            if v <= 0:
                raise MaterialError(f"{name} must be > 0, got {v:g}")
        if self.target_force_n > self.max_force_n:
            raise MaterialError(
                f"target force {self.target_force_n:g} N exceeds max force {self.max_force_n:g} N"
            )


@dataclass(frozen=True)
class Material:
    """A material of the library: its θ, sample geometry, limits and provenance."""

    name: str
    description: str
    theta: Theta
    sample: Sample
    limits: Limits
    aliases: tuple[str, ...] = ()
    contact_layer_mm: float | None = None
    mechanics: Mechanics | None = None
    notes: str = ""
    source: str = "library"
    extra: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        layer = self.contact_layer_mm
        if layer is not None and not (math.isfinite(layer) and layer > 0):
            raise MaterialError(f"contact_layer_mm must be > 0 mm, got {layer!r}")

    @property
    def reading(self) -> str:
        """The reading the material's θ is for (:data:`READINGS`)."""
        return "traction" if self.contact_layer_mm is None else "contact-layer"

    @property
    def face_stiffness(self) -> float:
        """Static face stiffness per unit area under a uniform load, N/mm³."""
        return face_stiffness(self.theta, self.sample.thickness_mm, self.contact_layer_mm or 0.0)
