"""The paper's Table II from per-run metrics: mean ± sd and n per material and time.

Input is a long DataFrame with one row per run and sample time and the columns
``run_id, material, trial, t_s, fte_N, cde, cde_dist_mm, cde_area_mm2``. The table has
the paper's layout (rows materials; columns FTE at each time, then CDE at each time) and
carries, for the materials that the paper also reports, the paper's values beside the
measured ones (from the shipped copy ``data/table2_paper.csv``). Material names match
after normalisation (case, spaces, punctuation): "Silicone (40A)" is "silicone-40a".

Writers are atomic (:mod:`catchctl.core.files`: a temporary file in the target folder,
then ``os.replace``).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from catchctl.core.files import atomic_write_text
from catchctl.errors import InputError

__all__ = [
    "QUANTITIES",
    "TABLE2_QUANTITIES",
    "TRUTH_QUANTITIES",
    "Table2",
    "load_paper_table2",
    "material_key",
    "table2",
]

QUANTITIES: dict[str, tuple[str, str]] = {
    "fte_N": ("FTE", "N"),
    "cde": ("CDE", ""),
    "cde_dist_mm": ("ε_dist", "mm"),
    "cde_area_mm2": ("ε_area", "mm²"),
    "fte_true_N": ("FTE vs truth", "N"),
    "cde_subtaxel": ("CDE sub-taxel area", ""),
    "cde_true": ("CDE vs truth", ""),
}
"""Column → (label, unit) of every quantity a table may summarise. ``fte_N`` and ``cde``
are as measured by the fingertip (``cde`` with the paper's hull area), ``cde_subtaxel``
with the sub-taxel area; ``fte_true_N`` and ``cde_true`` are against the plant's truth
(simulation only; NaN for a rig's logs)."""

TRUTH_QUANTITIES: tuple[str, ...] = ("fte_true_N", "cde_true")
"""The quantities that only a simulation with ground truth has."""

TABLE2_QUANTITIES: tuple[str, str] = ("fte_N", "cde")
"""The two blocks of the paper's Table II, in its order."""

_TIME_ATOL = 1e-6


def material_key(name: object) -> str:
    """Normalised material name: lower case, runs of other characters become "-"."""
    return re.sub(r"[^0-9a-z]+", "-", str(name).strip().lower()).strip("-")


def load_paper_table2() -> pd.DataFrame:
    """The paper's Table II as shipped: columns ``material, quantity, t_s, mean, sd``."""
    ref = resources.files("catchctl.analysis").joinpath("data", "table2_paper.csv")
    with ref.open("r", encoding="utf-8") as fh:
        paper = pd.read_csv(fh)
    paper["material"] = paper["material"].map(material_key)
    return paper


# --------------------------------------------------------------------------- the table


def _fmt_time(t: float) -> str:
    return f"{t:g} s"


def _fmt_cell(mean: float, sd: float, decimals: int) -> str:
    if not np.isfinite(mean):
        return "–"
    if not np.isfinite(sd):
        return f"{mean:.{decimals}f}"
    if sd <= 1e-9 * max(abs(mean), 1.0):
        # every trial gave the same value: say so rather than print a plain ± 0.00
        return f"{mean:.{decimals}f} (no variance)"
    return f"{mean:.{decimals}f} ± {sd:.{decimals}f}"


@dataclass(frozen=True)
class Table2:
    """Per material and sample time: mean, sd (ddof = 1) and n of each quantity.

    Attributes
    ----------
    stats : DataFrame
        Long form: ``material, quantity, t_s, mean, sd, n, paper_mean, paper_sd``
        (paper columns NaN where the paper has no value for that material).
    materials : tuple of str
        Row order (order of first appearance in the input).
    times : tuple of float
        Sample times, s, ascending.
    quantities : tuple of str
        Summarised columns, in table order.
    """

    stats: pd.DataFrame
    materials: tuple[str, ...]
    times: tuple[float, ...]
    quantities: tuple[str, ...]

    # ---- numbers
    def to_pandas(self) -> pd.DataFrame:
        """The long statistics table (a copy)."""
        return self.stats.copy()

    def value(self, material: str, quantity: str, t_s: float, column: str = "mean") -> float:
        """One number of the table, e.g. ``value("nano-foam", "fte_N", 5.0, "sd")``."""
        s = self.stats
        hit = s[
            (s["material"] == material)
            & (s["quantity"] == quantity)
            & np.isclose(s["t_s"], t_s, atol=_TIME_ATOL)
        ]
        if hit.empty:
            raise KeyError((material, quantity, t_s))
        return float(hit[column].iloc[0])

    def to_wide(self, quantities: Sequence[str] | None = None) -> pd.DataFrame:
        """Paper layout: one row per material, columns ``{q}@{t}s_{mean|sd|n}`` for each
        quantity and time (in that order), then the paper's ``paper_{q}@{t}s_{mean|sd}``."""
        qs = tuple(quantities or self.quantities)
        index = pd.Index(self.materials, name="material")
        cols: dict[str, pd.Series] = {}
        paper_cols: dict[str, pd.Series] = {}
        for q in qs:
            for t in self.times:
                part = self._cell(q, t)
                stem = f"{q}@{t:g}s"
                cols[f"{stem}_mean"] = part["mean"]
                cols[f"{stem}_sd"] = part["sd"]
                cols[f"{stem}_n"] = part["n"].astype("Int64")
                paper_cols[f"paper_{stem}_mean"] = part["paper_mean"]
                paper_cols[f"paper_{stem}_sd"] = part["paper_sd"]
        # one concat: column by column insertion fragments the frame (pandas warns)
        out = pd.concat({**cols, **paper_cols}, axis=1)
        out.index = index
        return out

    def _cell(self, q: str, t: float) -> pd.DataFrame:
        s = self.stats
        part = s[(s["quantity"] == q) & np.isclose(s["t_s"], t, atol=_TIME_ATOL)]
        return part.set_index("material").reindex(list(self.materials))

    def to_dict(self) -> dict[str, object]:
        """JSON-ready dict: ``{"times": …, "materials": {m: {q: [{t_s, mean, sd, n,
        paper_mean, paper_sd}, …]}}}``; NaN becomes None."""

        def num(x: object) -> float | None:
            return None if x is None or pd.isna(x) else float(x)  # type: ignore[arg-type]

        mats: dict[str, dict[str, list[dict[str, object]]]] = {}
        for m in self.materials:
            mats[m] = {}
            for q in self.quantities:
                cells = []
                for t in self.times:
                    row = self._cell(q, t).loc[m]
                    cells.append(
                        {
                            "t_s": float(t),
                            "mean": num(row["mean"]),
                            "sd": num(row["sd"]),
                            "n": int(row["n"]) if pd.notna(row["n"]) else 0,
                            "paper_mean": num(row["paper_mean"]),
                            "paper_sd": num(row["paper_sd"]),
                        }
                    )
                mats[m][q] = cells
        return {
            "times_s": [float(t) for t in self.times],
            "quantities": {
                q: {"label": QUANTITIES[q][0], "unit": QUANTITIES[q][1]} for q in self.quantities
            },
            "sd": "sample standard deviation (ddof = 1) over trials",
            "paper": "CATCH-FORM-3D Table II, for materials it reports",
            "materials": mats,
        }

    # ---- text
    def to_markdown(self, decimals: int = 2) -> str:
        """Markdown: the measured Table II, the paper's values for the matching materials,
        and (when present) the two CDE parts in their own units."""
        main = [q for q in TABLE2_QUANTITIES if q in self.quantities]
        parts = [q for q in ("cde_dist_mm", "cde_area_mm2") if q in self.quantities]
        out = ["**Table II (measured): mean ± sd over trials**", ""]
        out += self._md_block(main, decimals, paper=False)
        matched = [m for m in self.materials if self._has_paper(m)]
        out += ["", "**Table II (paper), for the materials measured here**", ""]
        if matched:
            out += self._md_block(main, decimals, paper=True, materials=matched)
        else:
            out.append("No measured material appears in the paper's Table II.")
        if parts:
            out += ["", "**CDE parts (measured): mean ± sd**", ""]
            out += self._md_block(parts, decimals, paper=False)
        side = [q for q in ("fte_N", "fte_true_N", "cde", "cde_subtaxel", "cde_true")
                if q in self.quantities]  # fmt: skip
        if self.has_truth():
            out += [
                "",
                "**Measured by the fingertip beside against the plant's truth: mean ± sd**",
                "",
                "FTE and CDE as the fingertip measures them (CDE with the paper's hull area, "
                "and with the sub-taxel area), FTE vs truth = |target − plant's resultant|, "
                "CDE vs truth = the reference against the plant's face and contact area.",
                "",
            ]
            out += self._md_block(side, decimals, paper=False)
        else:
            out += [
                "",
                "No ground truth in these logs (a rig, or a replay): FTE and CDE above are "
                "as measured by the fingertip only.",
            ]
        out.append("")
        return "\n".join(out)

    def has_truth(self) -> bool:
        """Whether any cell holds a value against the plant's truth (simulation)."""
        s = self.stats
        return bool(s.loc[s["quantity"].isin(TRUTH_QUANTITIES), "n"].sum() > 0)

    def _has_paper(self, material: str) -> bool:
        s = self.stats
        return bool(s.loc[s["material"] == material, "paper_mean"].notna().any())

    def _md_block(
        self,
        qs: Sequence[str],
        decimals: int,
        paper: bool,
        materials: Sequence[str] | None = None,
    ) -> list[str]:
        mats = list(materials or self.materials)
        header = ["Material"]
        for q in qs:
            label, unit = QUANTITIES[q]
            header += [f"{label} {_fmt_time(t)}" + (f" ({unit})" if unit else "")
                       for t in self.times]  # fmt: skip
        if not paper:
            header.append("n")
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for m in mats:
            cells = [m]
            ns: list[int] = []
            for q in qs:
                for t in self.times:
                    row = self._cell(q, t).loc[m]
                    if paper:
                        cells.append(_fmt_cell(row["paper_mean"], row["paper_sd"], decimals))
                    else:
                        cells.append(_fmt_cell(row["mean"], row["sd"], decimals))
                        ns.append(int(row["n"]) if pd.notna(row["n"]) else 0)
            if not paper:
                if len(set(ns)) == 1:
                    cells.append(str(ns[0]))
                else:  # differing n: say so in every cell
                    k = 1
                    for n in ns:
                        cells[k] += f" (n={n})"
                        k += 1
                    cells.append(f"{min(ns)}–{max(ns)}")
            lines.append("| " + " | ".join(cells) + " |")
        return lines

    # ---- files
    def to_csv(self, path: str | os.PathLike[str] | None = None) -> str:
        """The wide (paper-layout) table as CSV; written atomically when ``path`` is given."""
        text = self.to_wide().to_csv(float_format="%.6g")
        if path is not None:
            atomic_write_text(path, text)
        return text

    def to_json(self, path: str | os.PathLike[str] | None = None) -> str:
        """:meth:`to_dict` as JSON; written atomically when ``path`` is given."""
        text = json.dumps(self.to_dict(), indent=2, ensure_ascii=False, allow_nan=False)
        if path is not None:
            atomic_write_text(path, text + "\n")
        return text

    def write_markdown(self, path: str | os.PathLike[str], decimals: int = 2) -> Path:
        """Write :meth:`to_markdown` atomically; returns the path."""
        return atomic_write_text(path, self.to_markdown(decimals))


def table2(
    df: pd.DataFrame,
    times: Sequence[float] | None = None,
    quantities: Sequence[str] | None = None,
    paper: pd.DataFrame | None = None,
) -> Table2:
    """Summarise per-run metrics into Table II.

    Parameters
    ----------
    df : DataFrame
        Long form, one row per run and sample time, with ``material``, ``t_s`` and the
        quantity columns.
    times : sequence of float, optional
        Sample times to tabulate (default: every ``t_s`` in the data, ascending).
    quantities : sequence of str, optional
        Columns to summarise (default: those of :data:`QUANTITIES` present; ``fte_N``
        and ``cde`` are required).
    paper : DataFrame, optional
        The paper's values (default :func:`load_paper_table2`).

    Notes
    -----
    ``mean`` and ``sd`` (ddof = 1) are over the non-missing values of a cell; ``n`` counts
    them (a run whose CDE is NaN, e.g. with no activated taxel, lowers ``n``). ``sd`` of a
    single value is NaN. Materials are normalised with :func:`material_key`.
    """
    qs = _quantities(df, quantities)
    data = df.copy()
    data["material"] = data["material"].map(material_key)
    data["t_s"] = pd.to_numeric(data["t_s"], errors="coerce")
    if data["t_s"].isna().any():
        raise InputError("metrics table has rows without a numeric t_s")
    materials = tuple(dict.fromkeys(data["material"].tolist()))
    all_times = np.unique(data["t_s"].to_numpy(dtype=float))
    ts = tuple(float(t) for t in (all_times if times is None else np.sort(np.asarray(times))))
    paper_df = (
        load_paper_table2()
        if paper is None
        else paper.assign(material=paper["material"].map(material_key))
    )
    rows = [
        row
        for m in materials
        for q in qs
        for row in _cells(data[data["material"] == m], m, q, ts, paper_df)
    ]
    stats = pd.DataFrame(
        rows, columns=["material", "quantity", "t_s", "mean", "sd", "n", "paper_mean", "paper_sd"]
    )
    return Table2(stats, materials, ts, qs)


def _quantities(df: pd.DataFrame, quantities: Sequence[str] | None) -> tuple[str, ...]:
    """The quantities to tabulate; a table without them (or without ``material`` and
    ``t_s``) is refused, and so is an unknown quantity."""
    missing = [c for c in ("material", "t_s") if c not in df.columns]
    if quantities is None:
        missing += [q for q in TABLE2_QUANTITIES if q not in df.columns]
        qs = tuple(q for q in QUANTITIES if q in df.columns)
    else:
        qs = tuple(quantities)
        missing += [q for q in qs if q not in df.columns]
        unknown = [q for q in qs if q not in QUANTITIES]
        if unknown:
            raise InputError(f"unknown quantity {unknown}; known: {list(QUANTITIES)}")
    if missing:
        raise InputError(f"metrics table lacks column(s) {missing}")
    return qs


def _cells(
    dm: pd.DataFrame, material: str, q: str, ts: Sequence[float], paper_df: pd.DataFrame
) -> list[dict[str, Any]]:
    """Mean, sd (ddof = 1) and n of quantity ``q`` of one material at each time, with the
    paper's values where it has them."""
    vals_all = pd.to_numeric(dm[q], errors="coerce")
    pq = paper_df[(paper_df["material"] == material) & (paper_df["quantity"] == q)]
    rows = []
    for t in ts:
        v = vals_all[np.isclose(dm["t_s"], t, atol=_TIME_ATOL)].dropna()
        n = int(v.size)
        hit = pq[np.isclose(pq["t_s"].astype(float), t, atol=_TIME_ATOL)]
        rows.append(
            {
                "material": material,
                "quantity": q,
                "t_s": t,
                "mean": float(v.mean()) if n else np.nan,
                "sd": float(v.std(ddof=1)) if n > 1 else np.nan,
                "n": n,
                "paper_mean": float(hit["mean"].iloc[0]) if len(hit) else np.nan,
                "paper_sd": float(hit["sd"].iloc[0]) if len(hit) else np.nan,
            }
        )
    return rows
