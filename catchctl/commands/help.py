"""How ``--help`` looks: examples under every command, no type tag on a flag.

Typer's rich help prints a type tag beside every option, ``<bool>`` for a flag that
takes no value at all and ``<list[Path]>`` for a list; :class:`CatchctlCommand` drops
the tag of flags (``--json``, ``--help``) and of variadic arguments. :func:`examples`
turns usage lines into the epilog every command shows.
"""

from __future__ import annotations

from typing import Any

from typer.core import TyperCommand, TyperGroup

__all__ = ["CatchctlCommand", "CatchctlGroup", "command_kwargs", "examples"]


def _untag_flags(params: list[Any]) -> list[Any]:
    for p in params:
        # typer bundles its own click: duck-type the option rather than isinstance
        if getattr(p, "is_flag", False) and getattr(p, "metavar", "") is None:
            p.metavar = ""
        elif getattr(p, "param_type_name", "") == "argument" and p.nargs != 1:
            # "PATHS" says it already; typer would add a Python type, "<list[Path]>"
            p.display_type_rich = lambda ctx: None
    return params


class CatchctlCommand(TyperCommand):
    """A typer command whose flags show no ``<bool>`` tag in ``--help``."""

    def get_params(self, ctx: Any) -> list[Any]:
        return _untag_flags(super().get_params(ctx))


class CatchctlGroup(TyperGroup):
    """A typer group (``catchctl``, ``catchctl devices``) with the same help."""

    def get_params(self, ctx: Any) -> list[Any]:
        return _untag_flags(super().get_params(ctx))


def examples(*lines: str) -> str:
    """The ``Examples`` epilog: one usage line per paragraph, so that none is re-wrapped."""
    body = "\n\n".join(f"  {line}" for line in lines)
    return f"Examples:\n\n{body}"


def command_kwargs(*lines: str) -> dict[str, Any]:
    """Keyword arguments of ``app.command`` for a command with these examples."""
    return {"cls": CatchctlCommand, "epilog": examples(*lines)}
