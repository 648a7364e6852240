"""catchctl: experiment runner and lab tool for compliant pressing of viscoelastic objects.

Reproduces and extends CATCH-FORM-3D. Units throughout: mm, N, s (see :mod:`catchctl.units`).
"""

from __future__ import annotations

__all__ = ["__version__"]

__version__: str


def __getattr__(name: str) -> str:
    """``__version__``, read from the installed metadata on first use.

    Not at import: :mod:`importlib.metadata` costs ~25 ms, a tenth of ``catchctl --help``
    (issue 14), and only ``--version``, logs and reports need the version.
    """
    if name != "__version__":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("catchctl")
    except PackageNotFoundError:  # running from a source tree that was never installed
        value = "0.0.0+unknown"
    globals()["__version__"] = value
    return value
