"""What every command shares: turning user errors into one line and an exit code."""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from typing import Any, TypeVar

import typer

from catchctl.errors import EXIT_INTERRUPTED, CatchctlError, signal_exit_code

__all__ = ["clean_message", "user_errors"]

F = TypeVar("F", bound=Callable[..., Any])

# equation labels of the paper's LaTeX source ("(paper eq. 3dpdeerror1)") mean nothing to
# a user; the docs give the equations themselves
_LABEL = re.compile(r"\s*\(paper eqs?\.\s[^)]*\)")


def clean_message(message: str) -> str:
    """``message`` without the paper's internal equation labels."""
    return _LABEL.sub("", message)


def _fail(message: str, code: int) -> None:
    typer.echo(f"catchctl: error: {clean_message(message)}", err=True)
    raise typer.Exit(code)


def _notes(exc: BaseException) -> None:
    for note in getattr(exc, "__notes__", ()):
        typer.echo(f"catchctl: {note}", err=True)


def user_errors(fn: F) -> F:
    """Turn :class:`CatchctlError` into one line on stderr and a non-zero exit.

    Ctrl-C exits 130; SIGTERM and SIGHUP (see :mod:`catchctl.runtime.signals`) 128 plus
    the signal number. Notes attached to the exception (what was kept, where) are
    printed first.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except CatchctlError as exc:
            _notes(exc)
            _fail(str(exc), exc.exit_code)
        except KeyboardInterrupt as exc:
            _notes(exc)
            signum = getattr(exc, "signum", None)
            if signum is None:
                _fail("interrupted", EXIT_INTERRUPTED)
            _fail(f"interrupted ({exc.name})", signal_exit_code(signum))  # type: ignore[attr-defined]

    return wrapper  # type: ignore[return-value]
