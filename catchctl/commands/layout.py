"""``catchctl layout --out FILE``: write the Foxglove layout shipped with catchctl.

Registered in :mod:`catchctl.cli` as ``app.command("layout")(layout_cmd)``. The layout
is package data (``catchctl/recording/layouts/catchctl.json``, built by
:mod:`catchctl.recording.layout_build`); it opens a recorded run and a live one alike
(``docs/logs.md``, "Live"). Written atomically: FILE is its old self or the whole layout.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer

from catchctl.commands.common import user_errors
from catchctl.commands.options import config_command, config_from_cli
from catchctl.core.options import option
from catchctl.errors import OutputError

__all__ = ["EXAMPLES", "LayoutConfig", "layout_cmd"]

EXAMPLES = (
    "catchctl layout --out catchctl-layout.json",
    "catchctl press --material foam --live",
)


@dataclass(frozen=True)
class LayoutConfig:
    """What ``catchctl layout`` is asked to do."""

    out: Path = option(
        Path("catchctl-layout.json"), help="The layout file to write.", metavar="FILE"
    )


def write_layout(out: Path) -> Path:
    """Write the packaged layout to ``out`` (atomically); the path written.

    Raises
    ------
    OutputError
        ``out`` is a folder or cannot be written.
    """
    from catchctl.core.files import atomic_write_bytes
    from catchctl.recording.layout_build import layout_path

    if out.is_dir():
        raise OutputError(f"--out {out}: is a folder, not a file")
    data = layout_path().read_bytes()
    try:
        return atomic_write_bytes(out, data)
    except OSError as err:
        raise OutputError(f"--out {out}: cannot write ({err.strerror or err})") from None


def _layout(values: dict[str, Any]) -> None:
    """Write the Foxglove layout for catchctl's runs (force, depth, contact, taxels, θ̂).

    In Foxglove: Layouts → Import from file. Then open a run.mcap, or connect to a run
    started with --live (Open connection → ws://127.0.0.1:8765).
    """
    cfg = config_from_cli(LayoutConfig, values)
    path = write_layout(cfg.out)
    typer.echo(f"layout: {path} (Foxglove: Layouts → Import from file)")


layout_cmd = user_errors(config_command(LayoutConfig, _layout))
