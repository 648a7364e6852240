"""``catchctl batch PROTOCOL.toml``: a whole experiment, calibrate → press → analyze.

Registered in :mod:`catchctl.cli` as ``app.command("batch")(batch_cmd)``. The work is
:func:`catchctl.batch.protocol.load_protocol` (validate; ``--dry-run`` prints the plan)
and :func:`catchctl.batch.runner.run_batch`; this module parses options and prints.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from catchctl.commands.common import user_errors

__all__ = ["EXAMPLES", "batch_cmd"]

EXAMPLES = (
    "catchctl batch protocols/table2.toml --dry-run",
    "catchctl batch protocols/table2.toml",
    "catchctl batch protocols/table2.toml --resume",
)


@user_errors
def batch_cmd(
    protocol: Annotated[
        Path,
        typer.Argument(
            help="Protocol file (TOML), e.g. protocols/table2.toml.",
            show_default=False,
            metavar="PROTOCOL",
        ),
    ],
    dry_run: Annotated[
        bool,
        typer.Option(
            "--dry-run",
            help="Validate and list every run (seed, duration, folder) with a wall-time "
            "estimate measured on this machine; run nothing.",
        ),
    ] = False,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            "-j",
            help="Local worker processes, 1 to 256.",
            show_default="the CPUs",
            metavar="N",
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="Dask scheduler address, e.g. tcp://127.0.0.1:8786 (extra 'dask').",
            metavar="ADDRESS",
        ),
    ] = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Continue a batch: skip complete runs, redo incomplete ones (moved aside first).",
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(help="Output folder.", show_default="the protocol's out", metavar="DIR"),
    ] = None,
) -> None:
    """Run a protocol: calibrations, presses over materials, trials and conditions, analysis.

    Progress goes to stderr; at the end a summary (done, failed, skipped, wall time, where
    the tables and figures are). A failed run is recorded and the batch goes on; the exit
    code is then 1. Ctrl-C stops cleanly (exit 130): continue with --resume.
    """
    from catchctl.batch.protocol import load_protocol
    from catchctl.batch.runner import MAX_JOBS, run_batch
    from catchctl.runtime.checks import check_int

    if jobs is not None:
        check_int("--jobs", jobs, 1, MAX_JOBS)
    plan = load_protocol(protocol, out=out)
    if dry_run:
        _dry_run(plan, jobs)
        return
    result = run_batch(plan, jobs=jobs, scheduler=scheduler, resume=resume, argv=list(sys.argv))
    typer.echo(result.render())
    if result.exit_code:
        raise typer.Exit(result.exit_code)


def _dry_run(plan: Any, jobs: int | None) -> None:
    """``--dry-run``: the plan's listing with wall times measured on the spot."""
    from catchctl.batch.estimate import measure_plan, with_measured_estimates
    from catchctl.batch.runner import default_jobs
    from catchctl.batch.state import check_run

    m = measure_plan(plan, echo=lambda line: typer.echo(line, err=True))
    workers = jobs or default_jobs()
    if m.per_s:
        one = with_measured_estimates(plan, m, 1)
        plan = with_measured_estimates(plan, m, workers)
        basis = (
            f"measured on this machine just now (CPU time of short runs of each kind and "
            f"material, {m.probing_s:.0f} s; other load {m.other_load:.1f} on "
            f"{m.cores} core{'s' if m.cores > 1 else ''})"
        )
        typer.echo(
            plan.listing(
                workers,
                startup_s=m.startup_wall_s(workers),
                basis=basis,
                single_wall_s=one.expected_wall_s(1, m.startup_wall_s(1)),
            )
        )
    else:
        typer.echo(plan.listing(workers))
    complete = sum(check_run(r, plan.run_dir(r)).state == "complete" for r in plan.runs)
    if complete:
        typer.echo(f"{complete} of these runs are complete in {plan.out}: --resume skips them")
