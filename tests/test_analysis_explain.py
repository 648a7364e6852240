"""The paragraph that says why the simulated numbers differ from the paper's."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from catchctl.analysis.explain import noise_budget, why_paragraph
from catchctl.analysis.tables import load_paper_table2


def _metrics(truth: bool) -> pd.DataFrame:
    rows = []
    for trial in range(3):
        for t in (5.0, 9.0):
            meas, true = 8.0 + 0.1 * (trial - 1), 8.0 + 0.01
            rows.append(
                {
                    "material": "nano-foam", "base_material": "nano-foam", "t_s": t,
                    "available": True, "target_force_n": 8.0, "force_n": meas,
                    "fte_N": abs(8.0 - meas), "cde": 1.0, "cde_area_mm2": 1.0,
                    "true_force_n": true if truth else math.nan,
                    "fte_true_N": abs(8.0 - true) if truth else math.nan,
                    "cde_true": 0.1 if truth else math.nan,
                }
            )  # fmt: skip
    return pd.DataFrame(rows)


def test_noise_budget_from_the_parameters():
    tip = {"noise_n": 0.005, "quantum_n": 0.01, "tare_frames": 25, "drift_n_per_sqrt_s": 0.001}
    b = noise_budget(tip, 100, 4.0)
    assert b["white noise"] == pytest.approx(0.05)
    assert b["quantisation"] == pytest.approx(10 * 0.01 / math.sqrt(12))
    assert b["tare residual"] == pytest.approx(10 * math.sqrt(0.005**2 + 0.01**2 / 12) / 5)
    assert b["baseline drift"] == pytest.approx(10 * 0.001 * 2)


def test_paragraph_names_the_dominant_error_and_source():
    tip = {"name": "px6ax-realistic", "noise_n": 0.005, "quantum_n": 0.01, "tare_frames": 30,
           "drift_n_per_sqrt_s": 0.001}  # fmt: skip
    text = why_paragraph(_metrics(True), {"nano-foam": tip}, 127, load_paper_table2())
    # sensor rms: measured − true = −0.11, −0.01, 0.09 → rms 0.0818; control rms 0.01
    assert "rms 0.082 N" in text and "the fingertip dominates" in text
    assert "white noise dominates" in text and "px6ax-realistic" in text


def test_without_truth_the_paragraph_says_measured_only():
    text = why_paragraph(_metrics(False), {"nano-foam": None}, 127, load_paper_table2())
    assert "no ground truth" in text
