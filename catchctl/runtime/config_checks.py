"""The range checks of a config's options, from the ranges its fields declare.

Each option of a config dataclass (:func:`catchctl.core.options.option`) may give a
range (``lo``, ``hi``, ``lo_open``, ``unit``, ``why``); :func:`check_ranges` checks every
value that is set against it, in field order, with the one-line messages of
:mod:`catchctl.runtime.checks` (the option's name, the allowed range, the value).
"""

from __future__ import annotations

import math
from typing import Any

from catchctl.core.options import options
from catchctl.runtime.checks import check_float, check_int

__all__ = ["check_ranges"]


def check_ranges(cfg: Any) -> None:
    """Check every ranged option of dataclass ``cfg`` that is not None.

    Raises
    ------
    InputError
        One line naming the option, what is allowed and the value.
    """
    for f, opt in options(type(cfg)):
        value = getattr(cfg, f.name)
        if value is None or (opt.lo is None and opt.hi is None):
            continue
        name = opt.flag(f.name) or f.name
        if str(f.type).startswith("int"):
            hi = None if opt.hi is None else int(opt.hi)
            check_int(name, value, -(2**63) if opt.lo is None else int(opt.lo), hi)
        else:
            lo = -math.inf if opt.lo is None else opt.lo
            hi = math.inf if opt.hi is None else opt.hi
            check_float(name, value, lo, hi, lo_open=opt.lo_open, unit=opt.unit, why=opt.why)
