"""Statistics that notice degenerate data instead of printing F = 1.000 or W = 0."""

from __future__ import annotations

import numpy as np
import pandas as pd

from catchctl.analysis.rmanova import degenerate_data, mauchly, rm_anova
from catchctl.analysis.tables import table2

TIMES = [5.0, 9.0, 13.0, 17.0]


def _long(y: np.ndarray, dv: str = "cde") -> pd.DataFrame:
    return pd.DataFrame(
        [
            {"trial": i, "t_s": t, dv: y[i, j]}
            for i in range(y.shape[0])
            for j, t in enumerate(TIMES)
        ]
    )


def test_one_toggling_cell_gives_no_f_instead_of_exactly_one():
    """One non-zero cell among zeros: the SS split gives F = 1 for any value of the cell
    (worked by hand: SS_B/(k−1) = SS_BS/((n−1)(k−1)) = c²/(nk)); so no F is reported."""
    y = np.zeros((5, 4))
    y[2, 1] = 13.81
    res = rm_anova(_long(y), "cde")
    eff = res.effects[0]
    assert not np.isfinite(eff.F) and "F is 1 by construction" in eff.note
    assert not np.isfinite(res.sphericity.W) and "singular" in res.sphericity.note
    assert any("zero variance" in m and "13" in m and "9" not in m for m in res.messages)


def test_singular_covariance_is_not_a_mauchly_w_of_zero():
    """Only two subjects vary, on one contrast direction: rank 1 < p = 3."""
    rng = np.random.default_rng(0)
    y = np.ones((6, 4)) + rng.normal(0, 0.1, (6, 1))  # subject offsets only: no time profile
    y[0] += np.array([1.0, -1.0, 0.0, 0.0])
    y[1] += np.array([2.0, -2.0, 0.0, 0.0])
    sph = mauchly([y])
    assert not np.isfinite(sph.W) and "rank 1" in sph.note


def test_healthy_data_have_no_degeneracy_note():
    y = np.random.default_rng(1).normal(1.0, 0.2, (5, 4))
    assert degenerate_data(y, TIMES, "t_s") == []
    res = rm_anova(_long(y), "cde")
    assert np.isfinite(res.effects[0].F) and np.isfinite(res.sphericity.W)


def test_table_says_no_variance_instead_of_plus_minus_zero():
    rows = [
        {"material": "glass-tube", "t_s": t, "fte_N": 0.1 + 0.01 * i, "cde": 0.0}
        for i in range(5)
        for t in TIMES
    ]
    md = table2(pd.DataFrame(rows)).to_markdown()
    assert "0.00 (no variance)" in md and "0.00 ± 0.00" not in md
