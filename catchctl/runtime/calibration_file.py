"""The calibration file that ``catchctl calibrate`` writes and ``press --calibration`` reads.

TOML, written atomically (:mod:`catchctl.core.files`): a file is either the previous
calibration or the complete new one. A calibration is never silently overwritten
(:func:`keep_previous`): the file already at the path is kept beside it as
``<stem>.<its UTC modification time>.toml`` (hard-linked, so that the path never lacks a
calibration) and ``calibrate`` says so. Layout (``schema = 1``)::

    kind = "catchctl.calibration"
    schema = 1
    material = "nano-foam"
    trustworthy = true              # false only when written with --force
    channel = "field"               # or "face" (contact face only)
    force_source = "taxels"         # where the force came from
    estimator = "batch least squares (weighted, errors-in-variables corrected)"
    software_version = "0.1.0"
    created_utc = "2026-12-13T20:41:07Z"
    identifiability = "all four parameters identified"
    units = { epsilon = "mm^2/s", ... }

    [theta]                         # what press uses
    epsilon = 15.68
    a1 = 30.1
    a2 = 24.1
    lambda = -0.5

    [theta_online]                  # the adaptive observer's final estimate
    [halfwidth_95]                  # 95 % half-widths of [theta]
    [pe]                            # min_eigenvalue, condition_number, normalisation, ...

    [[runs]]                        # the data it came from
    run_id = "..."
    path = "results/<run-id>/run.mcap"
    program = "multisine"
    replayed = false
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from catchctl.core.files import atomic_write_text
from catchctl.core.names import PARAM_NAMES
from catchctl.errors import InputError, MaterialError
from catchctl.model.material import Theta
from catchctl.runtime.plausible import check_theta
from catchctl.units import UNITS

__all__ = [
    "KIND",
    "SCHEMA",
    "CalibrationRecord",
    "keep_previous",
    "read_calibration",
    "write_calibration",
]

KIND = "catchctl.calibration"
SCHEMA = 1


@dataclass
class CalibrationRecord:
    """Everything a calibration file holds.

    Attributes
    ----------
    material : str
        Canonical material name.
    theta : Theta
        The estimate ``press`` uses.
    halfwidth : dict
        95 % half-widths by parameter name (``lambda`` spelled out).
    theta_online : dict or None
        The adaptive observer's final estimate.
    trustworthy : bool
        False when the data were not persistently exciting and ``--force`` wrote it.
    channel : str
        ``"field"`` or ``"face"``.
    force_source : str
        ``"field"`` or ``"taxels"``.
    estimator : str
        How ``theta`` was computed.
    identifiability : str
        What the data identify (plain text).
    pe : dict
        Persistent-excitation figures.
    runs : list of dict
        ``run_id``, ``path``, ``program``, ``replayed`` of every run used.
    software_version : str
    created_utc : str
    extra : dict
        Anything else (kept verbatim).
    contact_layer_mm : float or None
        See the attribute.
    """

    material: str
    theta: Theta
    halfwidth: dict[str, float]
    trustworthy: bool
    channel: str
    force_source: str
    estimator: str
    identifiability: str
    pe: dict[str, Any]
    runs: list[dict[str, Any]]
    software_version: str
    created_utc: str
    theta_online: dict[str, float] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    contact_layer_mm: float | None = None
    """The identified contact layer ``h`` (contact-layer reading, docs/model.md §1), mm;
    None for a calibration of the face-traction reading."""

    def to_toml(self) -> str:
        """The file's text."""
        doc: dict[str, Any] = {
            "kind": KIND,
            "schema": SCHEMA,
            "material": self.material,
            "trustworthy": bool(self.trustworthy),
            "channel": self.channel,
            "force_source": self.force_source,
            "estimator": self.estimator,
            "identifiability": self.identifiability,
            "software_version": self.software_version,
            "created_utc": self.created_utc,
            "units": {k: UNITS[k] for k in PARAM_NAMES},
            "reading": "traction" if self.contact_layer_mm is None else "contact-layer",
            "theta": self.theta.to_dict(),
            "halfwidth_95": {k: _finite(v) for k, v in self.halfwidth.items()},
            "pe": _clean(self.pe),
            "runs": [_clean(r) for r in self.runs],
        }
        if self.contact_layer_mm is not None:
            doc["contact_layer_mm"] = float(self.contact_layer_mm)
        if self.theta_online is not None:
            doc["theta_online"] = {k: _finite(v) for k, v in self.theta_online.items()}
        if self.extra:
            doc["extra"] = _clean(self.extra)
        return tomli_w.dumps(doc)


def _finite(v: Any) -> Any:
    """TOML has inf/nan, but some readers do not: store non-finite numbers as strings."""
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj if v is not None]
    if isinstance(obj, float):
        return _finite(obj)
    if hasattr(obj, "item"):  # numpy scalar
        return _clean(obj.item())
    return obj


def write_calibration(path: str | Path, record: CalibrationRecord) -> Path:
    """Write ``record`` to ``path`` atomically (an existing file is replaced only whole)."""
    text = record.to_toml()
    read_text(text, str(path))  # never write what cannot be read back
    return atomic_write_text(path, text)


def keep_previous(path: str | Path) -> Path | None:
    """Keep the file at ``path`` (if any) as ``<stem>.<UTC mtime>[-n]<suffix>`` beside it.

    The copy is a hard link where the file system allows (a plain copy otherwise), so
    ``path`` itself stays in place until the new calibration replaces it atomically.

    Returns
    -------
    Path or None
        The kept copy, or None when there was nothing at ``path``.
    """
    p = Path(path)
    try:
        mtime = p.stat().st_mtime
    except FileNotFoundError:
        return None
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(mtime))
    for n in range(1000):
        kept = p.with_name(f"{p.stem}.{stamp}{'' if n == 0 else f'-{n}'}{p.suffix}")
        try:
            os.link(p, kept)
            return kept
        except FileExistsError:
            continue
        except OSError:
            # no hard links here: copy (exclusive create, so nothing is overwritten)
            with contextlib.suppress(FileExistsError):
                with open(p, "rb") as src, open(kept, "xb") as dst:
                    shutil.copyfileobj(src, dst)
                shutil.copystat(p, kept)
                return kept
    raise InputError(f"{p}: too many kept calibrations beside it; tidy the folder")


def read_calibration(path: str | Path) -> CalibrationRecord:
    """Read a calibration file.

    Raises
    ------
    InputError
        Missing or unreadable file, not TOML, not a catchctl calibration, another schema
        version, a missing or invalid θ.
    """
    p = Path(path)
    try:
        text = p.read_text("utf-8")
    except OSError as exc:
        raise InputError(f"cannot read calibration file {p}: {exc.strerror}") from None
    return read_text(text, str(p))


def read_text(text: str, source: str) -> CalibrationRecord:
    """Parse the text of a calibration file (``source`` names it in errors)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML ({exc})") from None
    if doc.get("kind") != KIND:
        raise InputError(f"{source}: not a catchctl calibration file (kind = {KIND!r} missing)")
    if doc.get("schema") != SCHEMA:
        raise InputError(
            f"{source}: calibration schema {doc.get('schema')!r}; this catchctl reads {SCHEMA}"
        )
    raw = doc.get("theta")
    if not isinstance(raw, dict) or any(k not in raw for k in Theta.NAMES):
        raise InputError(f"{source}: [theta] needs epsilon, a1, a2 and lambda")
    try:
        theta = Theta.from_array([float(raw[k]) for k in Theta.NAMES])
    except (TypeError, ValueError, MaterialError) as exc:
        raise InputError(f"{source}: invalid [theta]: {exc}") from None
    check_theta(theta, source, prefix="[theta] ")
    material = doc.get("material")
    if not isinstance(material, str) or not material:
        raise InputError(f"{source}: no material")
    layer = doc.get("contact_layer_mm")
    if layer is not None:
        if isinstance(layer, bool) or not isinstance(layer, int | float):
            raise InputError(f"{source}: contact_layer_mm must be a number (mm), got {layer!r}")
        if not (math.isfinite(float(layer)) and float(layer) > 0):
            raise InputError(f"{source}: contact_layer_mm must be > 0 mm, got {layer!r}")

    def num(d: Any) -> dict[str, float]:
        return {str(k): float(v) for k, v in (d or {}).items()}

    return CalibrationRecord(
        material=material,
        theta=theta,
        halfwidth=num(doc.get("halfwidth_95")),
        trustworthy=bool(doc.get("trustworthy", False)),
        channel=str(doc.get("channel", "")),
        force_source=str(doc.get("force_source", "")),
        estimator=str(doc.get("estimator", "")),
        identifiability=str(doc.get("identifiability", "")),
        pe=dict(doc.get("pe", {})),
        runs=list(doc.get("runs", [])),
        software_version=str(doc.get("software_version", "")),
        created_utc=str(doc.get("created_utc", "")),
        theta_online=num(doc["theta_online"]) if "theta_online" in doc else None,
        extra=dict(doc.get("extra", {})),
        contact_layer_mm=None if layer is None else float(layer),
    )
