"""Why the simulated Table II differs from the paper's: one paragraph, computed from the runs.

Pure: from the metrics table (one row per run and sample time) and the fingertip preset
each run recorded. It splits the measured FTE into the fingertip's own error (measured
− true resultant at the sample frames) and the controller's true tracking error (target
− true resultant), budgets the fingertip's resultant noise from the preset's parameters
(white noise, quantisation, the tare's residual, the baseline drift) and names the
largest, and says how much of the CDE is its area term. Units: N, mm, mm².
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["noise_budget", "why_paragraph"]


def noise_budget(tip: Mapping[str, Any], n_taxels: int, t_s: float) -> dict[str, float]:
    """Predicted sd of the measured resultant by source, N (static load, skin settled).

    ``white noise √n σ``, ``quantisation √n q/√12``, ``tare residual √n σ_taxel/√N_tare``
    (``σ_taxel² = σ² + q²/12``) and ``drift √n δ √t`` at time ``t_s`` after the tare.
    """
    n = max(int(n_taxels), 0)
    sigma = float(tip.get("noise_n") or 0.0)
    q = float(tip.get("quantum_n") or 0.0)
    frames = max(int(tip.get("tare_frames") or 1), 1)
    drift = float(tip.get("drift_n_per_sqrt_s") or 0.0)
    s_taxel = math.sqrt(sigma**2 + q**2 / 12)
    return {
        "white noise": math.sqrt(n) * sigma,
        "quantisation": math.sqrt(n) * q / math.sqrt(12),
        "tare residual": math.sqrt(n) * s_taxel / math.sqrt(frames),
        "baseline drift": math.sqrt(n) * drift * math.sqrt(max(t_s, 0.0)),
    }


def _rms(x: pd.Series) -> float:
    v = pd.to_numeric(x, errors="coerce").dropna().to_numpy(dtype=float)
    return float(np.sqrt(np.mean(v**2))) if v.size else math.nan


def why_paragraph(
    metrics: pd.DataFrame,
    fingertips: Mapping[str, Mapping[str, Any] | None],
    n_taxels: int,
    paper: pd.DataFrame,
) -> str:
    """The paragraph (markdown, one block).

    Parameters
    ----------
    metrics : DataFrame
        The study's metrics (``material`` = group label, ``base_material``,
        ``fte_N``, ``fte_true_N``, ``force_n``, ``true_force_n``, ``target_force_n``,
        ``cde``, ``cde_area_mm2``, ``cde_true``, ``t_s``).
    fingertips : mapping
        Group label → the fingertip preset its runs recorded (None: a rig or old log).
    n_taxels : int
        Taxels of the fingertip.
    paper : DataFrame
        The paper's Table II (``material, quantity, t_s, mean, sd``; normalised names).
    """
    df = metrics[metrics["available"].astype(bool)] if "available" in metrics else metrics
    if df.empty:
        return ""
    parts = ["**Why these numbers differ from the paper's** (computed from these runs):"]
    parts += _against_paper(df, paper)
    truth = df["fte_true_N"].notna() if "fte_true_N" in df else pd.Series(False, index=df.index)
    if not truth.any():
        parts.append(
            "These logs carry no ground truth (a rig or a replay), so the FTE cannot be "
            "split into the fingertip's error and the controller's here."
        )
        return " ".join(parts)
    dt = df[truth]
    parts += _fte_split(dt)
    parts += _noise_budget_sentences(fingertips, n_taxels, float(dt["t_s"].mean()))
    parts += _cde_area_share(df, dt)
    return " ".join(parts)


def _against_paper(df: pd.DataFrame, paper: pd.DataFrame) -> list[str]:
    """Mean FTE and CDE beside the paper's, over the materials the paper reports."""
    with_paper = df[df["base_material"].isin(set(paper["material"]))]
    if not len(with_paper):
        return []
    mine = paper["material"].isin(with_paper["base_material"])
    pf = paper[(paper["quantity"] == "fte_N") & mine]
    pc = paper[(paper["quantity"] == "cde") & mine]
    return [
        f"on the materials the paper reports, FTE measured by the fingertip averages "
        f"{with_paper['fte_N'].mean():.3f} N against the paper's {pf['mean'].mean():.3f} N, "
        f"CDE {with_paper['cde'].mean():.2f} against {pc['mean'].mean():.2f}."
    ]


def _fte_split(dt: pd.DataFrame) -> list[str]:
    """The measured FTE split into the fingertip's error and the controller's."""
    sensor = _rms(dt["force_n"] - dt["true_force_n"])
    control = _rms(dt["target_force_n"] - dt["true_force_n"])
    return [
        f"Against the plant's truth FTE averages {dt['fte_true_N'].mean():.3f} N: at the "
        f"sample frames the fingertip's own error (measured − true resultant) has rms "
        f"{sensor:.3f} N and the controller's true tracking error rms {control:.3f} N, so "
        f"{'the fingertip' if sensor > control else 'the controller'} dominates the measured FTE."
    ]


def _noise_budget_sentences(
    fingertips: Mapping[str, Mapping[str, Any] | None], n_taxels: int, t_s: float
) -> list[str]:
    """The first preset's predicted resultant sd at ``t_s`` and its dominant source."""
    tips = {label: tip for label, tip in fingertips.items() if tip}
    if not tips:
        return []
    tip = next(iter(tips.values()))
    budget = noise_budget(tip, n_taxels, t_s)
    total = math.sqrt(sum(v**2 for v in budget.values()))
    if total > 0:
        top = max(budget, key=lambda k: budget[k])
        listing = ", ".join(f"{k} {v:.3f}" for k, v in budget.items() if v > 0)
        out = [
            f"The fingertip preset `{tip.get('name', '?')}` predicts a resultant sd of "
            f"{total:.3f} N at t = {t_s:g} s ({listing} N); {top} dominates "
            f"({100 * budget[top] ** 2 / total**2:.0f} % of the variance); skin creep, "
            "crosstalk, latency and drops act only while the force changes."
        ]
    else:
        out = [f"The fingertip preset `{tip.get('name', '?')}` adds no noise."]
    if len({t.get("name") for t in tips.values()}) > 1:
        out.append("(The groups used different presets; the budget is the first's.)")
    return out


def _cde_area_share(df: pd.DataFrame, dt: pd.DataFrame) -> list[str]:
    """The share of the measured CDE that is its area term, and the CDE against the truth."""
    area = 0.6 * pd.to_numeric(df["cde_area_mm2"], errors="coerce")
    cde = pd.to_numeric(df["cde"], errors="coerce")
    if not cde.sum() > 0:
        return []
    return [
        f"Of the measured CDE, the area term 0.6·ε_area (hull of activated taxels) is "
        f"{100 * area.sum() / cde.sum():.0f} %; against the truth CDE averages "
        f"{pd.to_numeric(dt['cde_true'], errors='coerce').mean():.3f}."
    ]
