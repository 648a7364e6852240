"""What ``catchctl materials`` is asked to list: the one place its options are defined.

:class:`MaterialsConfig`'s fields' :func:`~catchctl.core.options.option` metadata builds
the command's typer options. Imports nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from catchctl.core.options import option

__all__ = ["MaterialsConfig"]


@dataclass(frozen=True)
class MaterialsConfig:
    """The library to list: the built-in materials and any extra material files."""

    material_files: tuple[Path, ...] = option(
        (),
        cli="--material-file",
        help="Extra material TOML file(s); their materials join the library.",
        metavar="FILE",
    )
