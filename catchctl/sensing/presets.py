"""Fingertip presets: every parameter of the tactile fingertip model, with its source.

A preset is a TOML file (shipped ones in ``catchctl/sensing/data/fingertips/``, or the
user's own) with ``name``, ``description`` and one table per parameter holding its
``value`` and its ``source`` (datasheet, paxini-sdk, the paper, or a stated assumption).
:func:`load_fingertip` resolves a name or a path into :class:`FingertipParams`; a missing
key, an unknown key, a negative noise or any other invalid value is one
:class:`~catchctl.errors.InputError` naming the file and the key. Units: mm, N, s.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from catchctl.errors import InputError

__all__ = [
    "DEFAULT_FINGERTIP",
    "PARAMETER_UNITS",
    "FingertipParams",
    "load_fingertip",
    "preset_names",
]

DEFAULT_FINGERTIP = "white-noise"
"""The preset press and simulate use without ``--fingertip``: the former sensor model."""

PARAMETER_UNITS: dict[str, str] = {
    "noise_n": "N",
    "quantum_n": "N",
    "threshold_n": "N",
    "saturation_n": "N",
    "offset_mean_n": "N",
    "offset_sd_n": "N",
    "drift_n_per_sqrt_s": "N/√s",
    "crosstalk": "1",
    "creep_fraction": "1",
    "creep_tau_s": "s",
    "rate_hz": "Hz",
    "latency_s": "s",
    "jitter_s": "s",
    "drop_probability": "1",
    "displacement_noise_mm": "mm",
    "tare_frames": "frames",
}
"""Parameter → unit, in the order of the documented table (docs/sensing.md)."""


@dataclass(frozen=True)
class FingertipParams:
    """The fingertip model's parameters (docs/sensing.md, "The fingertip model").

    Attributes
    ----------
    name : str
        Preset name, recorded in the run log.
    noise_n : float
        Standard deviation of each taxel's white noise per frame, N.
    quantum_n : float
        Resolution of the raw reading, N (0: none).
    threshold_n : float
        Activation threshold of the tared reading, N.
    saturation_n : float
        Full scale of the raw reading per taxel, N (``inf``: none).
    offset_mean_n, offset_sd_n : float
        Mean and taxel-to-taxel spread of the raw baseline of an unloaded taxel, N.
    drift_n_per_sqrt_s : float
        Random-walk drift of each baseline, N/√s (sd after t seconds: ``drift·√t``).
    crosstalk : float
        Fraction of a taxel's force that each of its Delaunay neighbours reads; the
        taxel loses as much, so the sum is conserved.
    creep_fraction, creep_tau_s : float
        The skin's creep: the response is ``(1 − β) F + β · lowpass(F, τ)``.
    rate_hz, latency_s, jitter_s : float
        Frame clock (Hz), delivery delay after the sampling instant (s) and sd of the
        sampling instant about the clock (s).
    drop_probability : float
        Probability that a frame is lost (its ``seq`` is skipped).
    displacement_noise_mm : float
        Standard deviation of the per-taxel displacement noise, mm.
    tare_frames : int
        Frames averaged at no contact by the tare at stage.
    description : str
        One line.
    sources : dict
        Parameter → where its value comes from.
    """

    name: str
    noise_n: float
    quantum_n: float
    threshold_n: float
    saturation_n: float
    offset_mean_n: float
    offset_sd_n: float
    drift_n_per_sqrt_s: float
    crosstalk: float
    creep_fraction: float
    creep_tau_s: float
    rate_hz: float
    latency_s: float
    jitter_s: float
    drop_probability: float
    displacement_noise_mm: float
    tare_frames: int
    description: str = ""
    sources: dict[str, str] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        _validate(self, self.name)

    def with_noise(self, noise_n: float) -> FingertipParams:
        """The same fingertip with another white-noise level (``--noise-n``)."""
        sources = {**self.sources, "noise_n": "command line (--noise-n)"}
        return replace(self, noise_n=float(noise_n), sources=sources)

    def describe(self) -> dict[str, Any]:
        """Plain data for the run log: values, units and sources."""
        d = asdict(self)
        d["saturation_n"] = None if math.isinf(self.saturation_n) else self.saturation_n
        d["units"] = dict(PARAMETER_UNITS)
        return d

    @classmethod
    def legacy(
        cls,
        noise_n: float = 0.0,
        quantum_n: float = 0.01,
        threshold_n: float = 0.02,
        rate_hz: float = 60.0,
        displacement_noise_mm: float = 0.0,
    ) -> FingertipParams:
        """White noise and quantisation only: what ``SimulatorConfig``'s fields describe."""
        return cls(
            name="custom",
            noise_n=noise_n,
            quantum_n=quantum_n,
            threshold_n=threshold_n,
            saturation_n=math.inf,
            offset_mean_n=0.0,
            offset_sd_n=0.0,
            drift_n_per_sqrt_s=0.0,
            crosstalk=0.0,
            creep_fraction=0.0,
            creep_tau_s=1.0,
            rate_hz=rate_hz,
            latency_s=0.0,
            jitter_s=0.0,
            drop_probability=0.0,
            displacement_noise_mm=displacement_noise_mm,
            tare_frames=30,
            description="white noise and quantisation (simulator configuration)",
        )


def _validate(p: FingertipParams, where: str) -> None:
    def bad(key: str, what: str) -> InputError:
        return InputError(
            f"fingertip preset {where}: {key} must be {what}, got {getattr(p, key)!r}"
        )

    for key in PARAMETER_UNITS:
        value = getattr(p, key)
        if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
            raise bad(key, "a number")
    for key in (
        "noise_n", "quantum_n", "threshold_n", "offset_sd_n", "drift_n_per_sqrt_s",
        "latency_s", "jitter_s", "displacement_noise_mm", "crosstalk", "creep_fraction",
    ):  # fmt: skip
        if not (math.isfinite(getattr(p, key)) and getattr(p, key) >= 0):
            raise bad(key, "a finite number >= 0")
    if not math.isfinite(p.offset_mean_n):
        raise bad("offset_mean_n", "finite")
    if not p.saturation_n > 0:
        raise bad("saturation_n", "> 0 (inf: no saturation)")
    for key in ("creep_tau_s", "rate_hz"):
        if not (math.isfinite(getattr(p, key)) and getattr(p, key) > 0):
            raise bad(key, "a finite number > 0")
    if p.creep_fraction > 1:
        raise bad("creep_fraction", "<= 1")
    if not 0 <= p.drop_probability < 1:
        raise bad("drop_probability", "in [0, 1)")
    if p.crosstalk > 0.1:
        # with up to ~8 neighbours a taxel would keep less than 20 % of its own force
        raise bad("crosstalk", "<= 0.1 (a fraction per neighbour)")
    if p.latency_s + 4 * p.jitter_s >= 1.0 / p.rate_hz * 10:
        raise bad("latency_s", "well below ten frame periods")
    if not (isinstance(p.tare_frames, int) and p.tare_frames >= 1):
        raise bad("tare_frames", "an integer >= 1")


def _data_dir() -> Any:
    return resources.files("catchctl.sensing").joinpath("data", "fingertips")


def preset_names() -> tuple[str, ...]:
    """Names of the shipped presets."""
    return tuple(
        sorted(
            p.name.removesuffix(".toml") for p in _data_dir().iterdir() if p.name.endswith(".toml")
        )
    )


def _parse(text: str, where: str) -> FingertipParams:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"fingertip preset {where}: not valid TOML ({err})") from None
    known = set(PARAMETER_UNITS) | {"name", "description"}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise InputError(f"fingertip preset {where}: unknown key {unknown[0]!r}")
    if not isinstance(doc.get("name"), str) or not doc["name"]:
        raise InputError(f"fingertip preset {where}: missing key 'name'")
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for key in PARAMETER_UNITS:
        if key not in doc:
            raise InputError(f"fingertip preset {where}: missing key {key!r}")
        entry = doc[key]
        if not isinstance(entry, dict) or "value" not in entry:
            raise InputError(f"fingertip preset {where}: {key} needs a 'value' (and a 'source')")
        if not isinstance(entry.get("source"), str) or not entry["source"].strip():
            raise InputError(f"fingertip preset {where}: {key} needs a 'source' string")
        values[key] = entry["value"]
        sources[key] = entry["source"]
    names = {f.name for f in fields(FingertipParams)}
    assert set(values) <= names
    try:
        return FingertipParams(
            name=doc["name"], description=str(doc.get("description", "")), sources=sources, **values
        )
    except InputError as err:  # name the file, not the preset's own name
        prefix = f"fingertip preset {doc['name']}:"
        raise InputError(str(err).replace(prefix, f"fingertip preset {where}:", 1)) from None


def load_fingertip(name_or_path: str | Path) -> FingertipParams:
    """A shipped preset by name, or a preset file.

    Raises
    ------
    InputError
        Unknown name, unreadable file, or an invalid preset (one line naming the key).
    """
    text = str(name_or_path)
    if text in preset_names():
        res = _data_dir().joinpath(f"{text}.toml")
        return _parse(res.read_text(encoding="utf-8"), text)
    path = Path(text)
    if path.suffix == ".toml" and path.is_file():
        try:
            body = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise InputError(f"fingertip preset {path}: cannot read it ({err})") from None
        return _parse(body, str(path))
    raise InputError(
        f"unknown fingertip preset {text!r}: use one of {', '.join(preset_names())} "
        "or a preset .toml file"
    )
