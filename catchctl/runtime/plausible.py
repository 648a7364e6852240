"""Material parameters within what the plant and the controller can compute with.

The material library accepts any finite positive numbers, so ``epsilon = 1e300`` passes
its checks and only fails (or, worse, runs) deep inside the numerics, with a message that
names neither the file nor the key. :func:`check_material` and :func:`check_theta` refuse
such values first. The ranges are wide — several decades beyond every material of the
library (ε from 15 to 2·10⁴ mm²/s, |λ| from 0.5 to 475 1/s) — and are about what the
finite-difference plant can represent, not about physics.
"""

from __future__ import annotations

import math

from catchctl.errors import MaterialError
from catchctl.model.material import Material, Theta

__all__ = ["MECHANICS_RANGES", "THETA_RANGES", "check_material", "check_theta", "material_key"]

THETA_RANGES: dict[str, tuple[float, float, str]] = {
    "epsilon": (1e-6, 1e8, "mm^2/s"),
    "a1": (1e-9, 1e9, "mm^3/(N s)"),
    "a2": (0.0, 1e9, "mm^3/N"),
    "lambda": (-1e6, -1e-9, "1/s"),
}
"""Allowed range of each θ component (both ends included)."""

MECHANICS_RANGES: dict[str, tuple[float, float, str]] = {
    "youngs_modulus_mpa": (1e-6, 1e7, "MPa"),
    "relaxation_time_s": (1e-6, 1e6, "s"),
    "face_stiffness_n_mm3": (1e-9, 1e9, "N/mm^3"),
    "decay_length_mm": (1e-3, 1e4, "mm"),
}
"""Allowed range of the lab measurements θ can be derived from."""


def material_key(material: Material, key: str) -> str:
    """Where a key of ``material`` lives: ``FILE [NAME] key`` (or ``library [NAME] key``)."""
    return f"{material.source} [{material.name}] {key}"


def _outside(value: float, lo: float, hi: float) -> bool:
    return not (math.isfinite(value) and lo <= value <= hi)


def check_theta(theta: Theta, where: str, prefix: str = "theta.") -> None:
    """Raise :class:`MaterialError` if a θ component is outside :data:`THETA_RANGES`.

    ``where`` names the file (and table) in the message; ``prefix`` the key's table.
    """
    for key, value in theta.to_dict().items():
        lo, hi, unit = THETA_RANGES[key]
        if _outside(value, lo, hi):
            raise MaterialError(
                f"{where} {prefix}{key} = {value:g} is outside what the plant can simulate "
                f"(allowed: {lo:g} to {hi:g} {unit})"
            )


def check_material(material: Material) -> None:
    """Raise :class:`MaterialError` if ``material``'s parameters are out of range.

    A material given by its mechanics is checked key by key first, so the message names
    the key the user wrote; then the θ derived from them.
    """
    where = f"{material.source} [{material.name}]"
    mech = material.mechanics
    if mech is not None:
        for key, (lo, hi, unit) in MECHANICS_RANGES.items():
            value = getattr(mech, key, None)
            if value is not None and _outside(float(value), lo, hi):
                raise MaterialError(
                    f"{where} mechanics.{key} = {float(value):g} is outside what the plant "
                    f"can simulate (allowed: {lo:g} to {hi:g} {unit})"
                )
        check_theta(material.theta, where, prefix="theta (from mechanics) ")
    else:
        check_theta(material.theta, where)
