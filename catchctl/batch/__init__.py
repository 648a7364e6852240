"""``catchctl batch``: a whole experiment from one protocol file.

- :mod:`~catchctl.batch.schema` — what a protocol may say: every table and key, with its
  type, default and allowed values, and the checks of values;
- :mod:`~catchctl.batch.protocol` — parse and validate a protocol (TOML, data only) into a
  :class:`~catchctl.batch.plan.Plan`;
- :mod:`~catchctl.batch.plan` — the plan: the list of runs, each with its seed, its
  folder and what it waits for, and the expected wall time; ``--dry-run`` prints it and
  nothing moves;
- :mod:`~catchctl.batch.tasks` — one run of a plan as a pure, picklable function
  (a spec dict in, a result dict out), the same for local processes and Dask;
- :mod:`~catchctl.batch.warm` — the local workers' forkserver, which imports catchctl
  and compiles the plant's kernels once before it forks the workers;
- :mod:`~catchctl.batch.state` — which runs are complete (read from their folders), the
  batch state file, incomplete folders moved aside;
- :mod:`~catchctl.batch.runner` — the scheduler: calibrations first, presses as soon as
  their calibration is there, the analysis last; local processes or a Dask cluster;
  resume, Ctrl-C, progress and the summary.

The protocol format is documented in ``protocols/README.md``.
"""

__all__: list[str] = []
