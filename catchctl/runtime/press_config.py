"""What ``catchctl press`` is asked to do, and the checks that need no numerics.

This module imports nothing heavy (no numpy, scipy, mcap, matplotlib): the CLI builds a
:class:`PressConfig` and runs :func:`check_press_config` *before* it imports
:mod:`catchctl.runtime.press`, so a bad ``--seed``, ``--duration``, ``--run-id``, ``--out``
or fingertip preset is refused in the time the interpreter takes to start (issue 14).
:func:`catchctl.runtime.press.run_press` runs the same checks first, so a press started
from Python (batch, tests) is refused with the same message in the same order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from catchctl.runtime.checks import SEED_MAX, check_float, check_int
from catchctl.runtime.outputs import check_output_dir, check_run_id
from catchctl.sensing.presets import DEFAULT_FINGERTIP, load_fingertip

if TYPE_CHECKING:
    from catchctl.model.material import Theta
    from catchctl.sensing.presets import FingertipParams

__all__ = [
    "DEFAULT_GAINS",
    "DEFAULT_MATERIAL",
    "MAX_DURATION_S",
    "MAX_NOISE_N",
    "SAMPLE_TIMES_S",
    "PressConfig",
    "check_press_config",
]

DEFAULT_GAINS = "0.2,0.5"
DEFAULT_MATERIAL = "nano-foam"
MAX_DURATION_S = 3600.0
"""Longest press, s: an hour of station time (the paper's press is 17 s)."""
MAX_NOISE_N = 10.0
"""Largest simulated taxel noise sd, N (the fingertip's is 0.005 N)."""
SAMPLE_TIMES_S = (5.0, 9.0, 13.0, 17.0)


@dataclass(frozen=True)
class PressConfig:
    """Everything a press needs; the CLI builds one from its options."""

    material: str | None = None
    target_force_n: float | None = None
    profile: str = "step"
    duration_s: float = 17.0
    template: str = "sphere:13"
    gains: str = DEFAULT_GAINS
    calibration: Path | None = None
    seed: int = 0
    device: str = "sim"
    out: Path = Path("results")
    run_id: str | None = None
    noise_n: float | None = None
    """Taxel white-noise sd, N; None: the fingertip preset's."""
    fingertip: str = DEFAULT_FINGERTIP
    """Fingertip preset name or preset file (simulation)."""
    sample_times_s: tuple[float, ...] = SAMPLE_TIMES_S
    material_files: tuple[Path, ...] = ()
    station_file: Path | None = None
    replay: Path | None = None
    theta_override: Theta | None = None
    progress: bool = False
    command_line: tuple[str, ...] = ()
    extra_metadata: dict[str, Any] = field(default_factory=dict)
    """Further run metadata (e.g. a batch's ``trial`` and ``condition``), in the log and
    in ``summary.json``; keys press sets itself are refused."""


def check_press_config(cfg: PressConfig) -> FingertipParams:
    """The checks of a press that need no material and no numerics, in press's order.

    The number options' ranges, the run id, the output folder (probed, nothing left
    behind), then the fingertip preset (with ``--noise-n`` applied).

    Parameters
    ----------
    cfg : PressConfig
        The press to check.

    Returns
    -------
    FingertipParams
        The simulated fingertip the press will use.

    Raises
    ------
    InputError, OutputError
        One line naming the option or file and what is allowed.
    """
    check_float("--duration", cfg.duration_s, 0.0, MAX_DURATION_S, lo_open=True, unit="s")
    if cfg.noise_n is not None:
        check_float("--noise-n", cfg.noise_n, 0.0, MAX_NOISE_N, unit="N")
    check_int("--seed", cfg.seed, 0, SEED_MAX)
    if cfg.run_id is not None:
        check_run_id(cfg.run_id)
    check_output_dir(cfg.out)
    tip = load_fingertip(cfg.fingertip)
    return tip if cfg.noise_n is None else tip.with_noise(cfg.noise_n)
