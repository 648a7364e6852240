"""press's typed result: ``to_dict()`` is ``summary.json``, ``to_pandas()`` is the run's
control samples, checked against the MCAP log read back independently."""

from __future__ import annotations

import bisect
import json

import numpy as np
import pandas as pd
import pytest

from catchctl.analysis.logs import read_control_series
from catchctl.analysis.run_series import SERIES_COLUMNS
from catchctl.control.gains import AdmittanceGains
from catchctl.model.material import Theta
from catchctl.recording import schemas
from catchctl.recording.reader import open_run
from catchctl.runtime.press import PressConfig, run_press

DURATION_S = 3.0


@pytest.fixture(scope="module")
def pressed(tmp_path_factory):
    """A short step press of the foam in simulation (seed 2), with a batch's extra key."""
    out = tmp_path_factory.mktemp("result")
    return run_press(
        PressConfig(
            material="nano-foam",
            duration_s=DURATION_S,
            seed=2,
            out=out,
            run_id="r",
            sample_times_s=(1.0, 2.0, 5.0),
            extra_metadata={"trial": 4},
            progress=False,
        )
    )


def test_to_dict_is_the_summary_file_and_the_attributes_are_typed(pressed):
    on_disk = (pressed.run_dir / "summary.json").read_text()
    assert json.dumps(pressed.to_dict(), indent=2, default=float) == on_disk
    d = json.loads(on_disk)
    assert list(d)[-1] == "trial" and d["trial"] == 4  # extra keys last, as batch reads them
    assert isinstance(pressed.theta_used, Theta) and isinstance(pressed.gains, AdmittanceGains)
    assert d["gains"] == [pressed.gains.lambda1, pressed.gains.lambda2]
    assert (pressed.material, pressed.device, pressed.seed) == ("nano-foam", "sim", 2)
    assert pressed.completed and pressed.stop_reason is None
    assert pressed.duration_s == pytest.approx(DURATION_S)
    assert [r["available"] for r in pressed.samples] == [True, True, False]  # 5 s > 3 s


def test_to_pandas_has_one_row_per_logged_control_sample(pressed):
    df = pressed.to_pandas()
    assert list(df.columns) == list(SERIES_COLUMNS)
    log = open_run(pressed.run_dir / "run.mcap")
    # every 10th 1 kHz step is logged: 100 Hz over the run
    assert len(df) == log.message_counts[schemas.TOPIC_CONTROLLER]
    assert len(df) == pytest.approx(100 * DURATION_S, abs=1)
    assert np.allclose(np.diff(df["t_s"]), 0.01, atol=1e-9)
    # a step profile: the target is the nominal target force from the first sample on
    assert np.all(df["target_force_n"] == pressed.target_force_n)
    assert df["true_force_n"].notna().all()  # simulation: the plant's truth exists


def test_to_pandas_equals_the_log_read_back(pressed):
    """The same table from the MCAP log (analysis.logs), to rounding: the log keeps the
    tracking errors, from which the target and the reference depth are rebuilt."""
    mine = pressed.to_pandas()
    logged = read_control_series(pressed.run_dir / "run.mcap")
    pd.testing.assert_frame_equal(mine, logged, rtol=0, atol=1e-12)


def test_frame_columns_are_the_latest_frame_at_or_before_each_sample(pressed):
    """Joined by hand from the ground-truth and frame topics (bisect, not searchsorted)."""
    log = open_run(pressed.run_dir / "run.mcap")
    truth = log.read_topic_arrays(schemas.TOPIC_TRUE_CONTACT, ["t", "resultant_force"])
    frames = log.read_topic_arrays(schemas.TOPIC_FRAME, ["t", "ee_depth"])
    ft = [float(t) for t in frames["t"]]
    assert np.array_equal(truth["t"], frames["t"])
    df = pressed.to_pandas()
    for t, f_true, depth in zip(df["t_s"], df["true_force_n"], df["ee_depth_mm"], strict=True):
        k = bisect.bisect_right(ft, t + 1e-9) - 1
        assert k >= 0
        assert f_true == pytest.approx(truth["resultant_force"][k], abs=1e-12)
        assert depth == pytest.approx(frames["ee_depth"][k], abs=1e-12)
