"""Range checks of the numbers a user gives: one line that states the allowed range.

Typer parses ``--seed -1`` and ``--target-force inf`` without complaint; these checks
turn such values into an :class:`~catchctl.errors.InputError` that names the option,
the allowed range and the value, before anything is started.
"""

from __future__ import annotations

import math

from catchctl.errors import InputError

__all__ = ["SEED_MAX", "check_float", "check_int"]

SEED_MAX = 2**32 - 1
"""Largest seed: what every random generator catchctl seeds accepts alike."""


def _fmt(v: float) -> str:
    return f"{v:g}"


def check_int(name: str, value: int, lo: int, hi: int | None = None) -> int:
    """``value`` if ``lo <= value <= hi`` (``hi`` None: no upper bound), else raise."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if value < lo or (hi is not None and value > hi):
        allowed = f"{lo} to {hi}" if hi is not None else f">= {lo}"
        raise InputError(f"{name} must be an integer {allowed}, got {value}")
    return value


def check_float(
    name: str,
    value: float,
    lo: float,
    hi: float,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
    why: str = "",
) -> float:
    """``value`` if finite and within ``lo..hi`` (ends open or closed), else raise.

    ``why`` explains an upper bound that is not a plain number (e.g. "the maximum force
    of nano-foam").
    """
    left, right = ("(" if lo_open else "["), (")" if hi_open else "]")
    u = f" {unit}" if unit else ""
    allowed = f"a finite number in {left}{_fmt(lo)}, {_fmt(hi)}{right}{u}" + (
        f" ({why})" if why else ""
    )
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be {allowed}, got {value!r}") from None
    bad = not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi)
    if bad:
        raise InputError(f"{name} must be {allowed}, got {value!r}")
    return v
