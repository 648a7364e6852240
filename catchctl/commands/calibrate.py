"""``catchctl calibrate``: estimate θ = (ε, a1, a2, λ) with the paper's adaptive observer.

Registered in :mod:`catchctl.cli` as ``app.command("calibrate")(calibrate_cmd)``. The work
is :func:`catchctl.runtime.calibrate.calibrate`; this module only parses options, and
:mod:`~catchctl.commands.calibrate_output` prints. User documentation:
``docs/calibration.md``.
"""

from __future__ import annotations

import sys
from typing import Any

from catchctl.commands.calibrate_output import echo_calibrate, echo_default_material
from catchctl.commands.common import user_errors
from catchctl.commands.options import config_command, config_from_cli, flag
from catchctl.core.defaults import DEFAULT_MATERIAL
from catchctl.errors import CalibrationError
from catchctl.runtime.calibrate_config import CalibrateConfig, check_calibrate_config

__all__ = ["EXAMPLES", "calibrate_cmd"]

EXAMPLES = (
    "catchctl calibrate",
    "catchctl calibrate --material foam --runs 2 --duration 6 --out results/",
)


def _calibrate(values: dict[str, Any], as_json: bool) -> None:
    """Run excitations, replay recorded runs, estimate θ online and by batch least squares.

    Prints θ̂ with 95 % intervals and the persistent-excitation figures, says which
    channel was used and what it identifies, draws OUT/CAL-ID/report.png, logs θ̂(t) to
    OUT/CAL-ID/calibration.mcap and writes the calibration file that press --calibration
    reads. When the data do not determine θ it says which direction is unexcited and
    which excitation would fix it, writes no calibration file (unless --force) and exits
    with code 4. Ctrl-C, SIGTERM and SIGHUP retract and close the log of the run in
    progress and write no calibration file (exit 130, 143, 129).
    """
    if values["material"] is None and not as_json:
        echo_default_material(DEFAULT_MATERIAL)
    cfg = config_from_cli(CalibrateConfig, values, progress=True, command_line=tuple(sys.argv))
    # bad options are answered before the numerics are imported (~1 s); calibrate()
    # repeats the checks (it is also called from Python), which costs microseconds
    check_calibrate_config(cfg)
    from catchctl.runtime.calibrate import calibrate
    from catchctl.runtime.signals import terminate_like_interrupt

    with terminate_like_interrupt():
        result = calibrate(cfg)
    echo_calibrate(result, as_json, forced=cfg.force)
    if not result.trustworthy and not cfg.force:
        raise CalibrationError(result.failure)


_JSON_SUMMARY = flag("as_json", "--json", "Print the summary as JSON.")
calibrate_cmd = user_errors(
    config_command(CalibrateConfig, _calibrate, extra=[(_JSON_SUMMARY, "material_files")])
)
