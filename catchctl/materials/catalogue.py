"""Reading materials: the packaged library and users' own TOML files.

A material file is TOML. Either a library-style file with ``[materials.NAME]`` tables, or
a single material with a top-level ``name``. Each material gives ``theta`` (``epsilon``,
``a1``, ``a2``, ``lambda``) or ``mechanics`` (see :class:`catchctl.model.material.Mechanics`),
plus ``sample`` and ``limits``. Short names and aliases (``foam`` for ``nano-foam``) are
accepted wherever a material is named.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from catchctl.core.names import PARAM_NAMES
from catchctl.errors import MaterialError
from catchctl.model.material import (
    DEFAULT_READING,
    READINGS,
    Limits,
    Material,
    Mechanics,
    Sample,
    Theta,
    default_contact_layer,
    loss_factor_to_relaxation_time,
    theta_from_mechanics,
)

__all__ = ["Catalogue", "load_catalogue", "material_from_mapping", "resolve_material"]

_MATERIAL_KEYS = {
    "description",
    "class",
    "aliases",
    "theta",
    "mechanics",
    "sample",
    "limits",
    "notes",
    "name",
    "contact_layer_mm",
}
_THETA_KEYS = set(PARAM_NAMES)
_MECHANICS_KEYS = {
    "youngs_modulus_mpa",
    "poisson",
    "relaxation_time_s",
    "loss_factor",
    "loss_factor_frequency_hz",
    "relaxed_ratio",
    "face_stiffness_n_mm3",
    "decay_length_mm",
    "reference_contact_radius_mm",
}
_SAMPLE_KEYS = {"cross_section", "width_mm", "height_mm", "diameter_mm", "thickness_mm"}
_LIMIT_KEYS = {"max_force_n", "max_depth_mm", "target_force_n"}
_DEFAULT_RELAXED_RATIO = 0.5


def _normalise(name: str) -> str:
    return name.strip().lower().replace("_", "-").replace(" ", "-")


def _table(where: str, key: str, value: Any, allowed: set[str]) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise MaterialError(f"{where}: '{key}' must be a table")
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise MaterialError(
            f"{where}: unknown key '{key}.{unknown[0]}' (allowed: {', '.join(sorted(allowed))})"
        )
    return dict(value)


def _sample(where: str, raw: Mapping[str, Any]) -> Sample:
    s = _table(where, "sample", raw, _SAMPLE_KEYS)
    section = s.get("cross_section", "rectangle")
    try:
        if section == "disk":
            diameter = s.get("diameter_mm", s.get("width_mm"))
            return Sample("disk", diameter, diameter, s["thickness_mm"])
        return Sample(section, s["width_mm"], s["height_mm"], s["thickness_mm"])
    except KeyError as exc:
        raise MaterialError(f"{where}: sample needs '{exc.args[0]}'") from None


def _mechanics(where: str, raw: Mapping[str, Any], thickness: float) -> Mechanics:
    m = _table(where, "mechanics", raw, _MECHANICS_KEYS)
    tau = m.get("relaxation_time_s")
    if tau is None and "loss_factor" in m:
        tau = loss_factor_to_relaxation_time(
            m["loss_factor"], m.get("loss_factor_frequency_hz", 1.0)
        )
    if tau is None:
        raise MaterialError(f"{where}: mechanics needs relaxation_time_s or loss_factor")
    return Mechanics(
        relaxation_time_s=tau,
        relaxed_ratio=m.get("relaxed_ratio", _DEFAULT_RELAXED_RATIO),
        thickness_mm=thickness,
        youngs_modulus_mpa=m.get("youngs_modulus_mpa"),
        poisson=m.get("poisson"),
        face_stiffness_n_mm3=m.get("face_stiffness_n_mm3"),
        decay_length_mm=m.get("decay_length_mm"),
        reference_contact_radius_mm=m.get("reference_contact_radius_mm"),
    )


def material_from_mapping(
    name: str, raw: Mapping[str, Any], source: str, reading: str = DEFAULT_READING
) -> Material:
    """Build a :class:`Material` from one parsed TOML table; errors name the source and key.

    ``reading`` is how the contact force enters the PDE (docs/model.md §1); the mapping
    from mechanics, and the contact layer, depend on it.
    """
    where = f"{source} [{name}]"
    _check_material_keys(where, raw)
    try:
        sample = _sample(where, raw["sample"])
        limits = _limits(where, raw["limits"])
        theta, layer, mechanics = _theta(where, raw, sample, limits, reading)
    except MaterialError as exc:
        msg = str(exc)
        raise MaterialError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    aliases = raw.get("aliases", [])
    if not isinstance(aliases, list) or not all(isinstance(a, str) for a in aliases):
        raise MaterialError(f"{where}: 'aliases' must be a list of strings")
    try:
        return Material(
            name=name,
            description=str(raw.get("description", name)),
            theta=theta,
            sample=sample,
            limits=limits,
            aliases=tuple(aliases),
            contact_layer_mm=layer,
            mechanics=mechanics,
            notes=str(raw.get("notes", "")),
            source=source,
            extra={"class": raw.get("class", "")},
        )
    except MaterialError as exc:
        raise MaterialError(f"{where}: {exc}") from None


def _check_material_keys(where: str, raw: Mapping[str, Any]) -> None:
    """No key a material table does not know; the tables it must have are there."""
    unknown = sorted(set(raw) - _MATERIAL_KEYS)
    if unknown:
        raise MaterialError(
            f"{where}: unknown key '{unknown[0]}' (allowed: {', '.join(sorted(_MATERIAL_KEYS))})"
        )
    for needed in ("sample", "limits"):
        if needed not in raw:
            raise MaterialError(f"{where}: missing table '{needed}'")


def _limits(where: str, raw: Mapping[str, Any]) -> Limits:
    """The ``limits`` table; the target force defaults to half the maximum force."""
    lim = _table(where, "limits", raw, _LIMIT_KEYS)
    return Limits(
        max_force_n=lim.get("max_force_n", float("nan")),
        max_depth_mm=lim.get("max_depth_mm", float("nan")),
        target_force_n=lim.get("target_force_n", 0.5 * lim.get("max_force_n", float("nan"))),
    )


def _theta(
    where: str, raw: Mapping[str, Any], sample: Sample, limits: Limits, reading: str
) -> tuple[Theta, float | None, Mechanics | None]:
    """θ, the contact layer (mm; None under the traction reading) and the mechanics they
    came from (None when the file gives θ): from exactly one of ``theta`` and
    ``mechanics``."""
    if ("theta" in raw) == ("mechanics" in raw):
        raise MaterialError(f"{where}: give exactly one of 'theta' or 'mechanics'")
    if "theta" in raw:
        t = _table(where, "theta", raw["theta"], _THETA_KEYS)
        missing = sorted(_THETA_KEYS - set(t))
        if missing:
            raise MaterialError(f"{where}: theta needs '{missing[0]}'")
        theta = Theta.from_dict(t)
        layer = None
        if reading == "contact-layer":
            given = raw.get("contact_layer_mm")
            layer = default_contact_layer(theta) if given is None else given
            layer = _finite_key(where, "contact_layer_mm", layer)
        return theta, layer, None
    if "contact_layer_mm" in raw:
        raise MaterialError(f"{where}: 'contact_layer_mm' goes with 'theta'; mechanics derive it")
    mechanics = _mechanics(where, raw["mechanics"], sample.thickness_mm)
    theta, layer = theta_from_mechanics(mechanics, limits.target_force_n, reading)
    return theta, layer, mechanics


def _finite_key(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MaterialError(f"{where}: '{key}' must be a number, got {value!r}")
    return float(value)


def _parse_file(text: str, source: str, reading: str = DEFAULT_READING) -> list[Material]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MaterialError(f"{source}: not valid TOML ({exc})") from None
    if "materials" in data:
        tables = data["materials"]
        if not isinstance(tables, Mapping) or not tables:
            raise MaterialError(f"{source}: [materials] must hold one table per material")
        return [material_from_mapping(n, t, source, reading) for n, t in tables.items()]
    if "name" in data:
        return [material_from_mapping(str(data["name"]), data, source, reading)]
    raise MaterialError(f"{source}: expected [materials.NAME] tables or a top-level 'name'")


@dataclass
class Catalogue:
    """Materials by name, with aliases; later files override the library."""

    materials: dict[str, Material] = field(default_factory=dict)

    def add(self, material: Material) -> None:
        """Add or replace a material."""
        self.materials[_normalise(material.name)] = material

    def names(self) -> list[str]:
        """Canonical names, library order."""
        return [m.name for m in self.materials.values()]

    def get(self, name: str) -> Material:
        """Look up by name, alias or unambiguous prefix; unknown names list the known ones."""
        key = _normalise(name)
        if key in self.materials:
            return self.materials[key]
        for m in self.materials.values():
            if key in {_normalise(a) for a in m.aliases}:
                return m
        prefix = [m for k, m in self.materials.items() if k.startswith(key)]
        if len(prefix) == 1:
            return prefix[0]
        if len(prefix) > 1:
            raise MaterialError(f"ambiguous material {name!r}: {', '.join(m.name for m in prefix)}")
        raise MaterialError(f"unknown material {name!r}; known: {', '.join(self.names())}")


def load_catalogue(
    extra_files: Iterable[str | Path] = (), reading: str = DEFAULT_READING
) -> Catalogue:
    """The packaged library plus ``extra_files`` (user TOML), later ones overriding."""
    if reading not in READINGS:
        raise MaterialError(f"unknown reading {reading!r}: use one of {', '.join(READINGS)}")
    cat = Catalogue()
    text = resources.files("catchctl.materials").joinpath("data/library.toml").read_text("utf-8")
    for m in _parse_file(text, "library.toml", reading):
        cat.add(m)
    for path in extra_files:
        p = Path(path)
        try:
            body = p.read_text("utf-8")
        except OSError as exc:
            raise MaterialError(f"cannot read material file {p}: {exc.strerror}") from None
        for m in _parse_file(body, str(p), reading):
            cat.add(m)
    return cat


def resolve_material(
    name_or_path: str, extra_files: Iterable[str | Path] = (), reading: str = DEFAULT_READING
) -> Material:
    """A material by name/alias, or the single material in a ``.toml`` file's path."""
    if name_or_path.endswith(".toml"):
        path = Path(name_or_path)
        cat = load_catalogue([*extra_files, path], reading)
        try:
            body = path.read_text("utf-8")
        except OSError as exc:
            raise MaterialError(f"cannot read material file {path}: {exc.strerror}") from None
        materials = _parse_file(body, str(path), reading)
        if len(materials) != 1:
            raise MaterialError(
                f"{path} holds {len(materials)} materials; name one with --material"
            )
        return cat.get(materials[0].name)
    return load_catalogue(extra_files, reading).get(name_or_path)
