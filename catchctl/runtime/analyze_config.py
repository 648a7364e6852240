"""What ``catchctl analyze`` is asked to do: the one place its options are defined.

:class:`AnalyzeConfig`'s fields' :func:`~catchctl.core.options.option` metadata builds
the command's typer parameters (``catchctl analyze --help``), its range checks
(:func:`check_analyze_config`) and a batch protocol's ``[analyze]`` keys. Imports
nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from catchctl.core.defaults import SAMPLE_TIMES_S
from catchctl.core.options import Key, option
from catchctl.runtime.config_checks import check_ranges

__all__ = ["MAX_WORKERS", "AnalyzeConfig", "check_analyze_config"]

MAX_WORKERS = 64
"""Most processes reading logs."""


@dataclass(frozen=True)
class AnalyzeConfig:
    """The logs to analyze and how; the CLI builds one from its arguments and options."""

    paths: tuple[Path, ...] = option(
        argument=True,
        help="Results folders (searched recursively for *.mcap) or run logs.",
        show_default=False,
    )
    at: str = option(
        ",".join(f"{t:g}" for t in SAMPLE_TIMES_S),
        help="Sample times, s, comma-separated.",
        metavar="T1,T2,...",
    )
    out: Path | None = option(
        None, help="Output folder.", show_default="PATH/analysis/", metavar="DIR"
    )
    as_json: bool = option(
        False, cli="--json", help="Also write table2.json and analysis.json; print the JSON."
    )
    figures: bool = option(
        True,
        cli="--no-figures",
        help="Do not draw the PNG figures.",
        negate=True,
        protocol=Key("bool", doc="Write the PNG figures."),
    )
    workers: int | None = option(
        None,
        help="Processes reading logs, 1 to 64 (1: no extra process).",
        show_default="min(4, CPUs)",
        metavar="N",
        lo=1,
        hi=MAX_WORKERS,
    )


def check_analyze_config(cfg: AnalyzeConfig) -> None:
    """The range checks of an analysis (``--workers``), before the numerics are imported.

    Raises
    ------
    InputError
        One line naming the option, what is allowed and the value.
    """
    check_ranges(cfg)
