"""How ``--help`` looks: examples under every command, no type tag on a flag.

Typer's rich help prints a type tag beside every option, ``<bool>`` for a flag that
takes no value at all; :class:`CatchctlCommand` drops the tag of flags (``--json``,
``--help``). :func:`examples` turns usage lines into the epilog every command shows.
"""

from __future__ import annotations

from typing import Any

import click
from typer.core import TyperCommand

__all__ = ["CatchctlCommand", "command_kwargs", "examples"]


class CatchctlCommand(TyperCommand):
    """A typer command whose flags show no ``<bool>`` tag in ``--help``."""

    def get_params(self, ctx: click.Context) -> list[click.Parameter]:
        params = super().get_params(ctx)
        for p in params:
            if isinstance(p, click.Option) and p.is_flag and p.metavar is None:
                p.metavar = ""
        return params


def examples(*lines: str) -> str:
    """The ``Examples`` epilog: one usage line per paragraph, so that none is re-wrapped."""
    body = "\n\n".join(f"  {line}" for line in lines)
    return f"Examples:\n\n{body}"


def command_kwargs(*lines: str) -> dict[str, Any]:
    """Keyword arguments of ``app.command`` for a command with these examples."""
    return {"cls": CatchctlCommand, "epilog": examples(*lines)}
