"""Tables 2 and 3 as themed tables that read at a glance: configurations as rows, metrics as
columns, at most eight columns each, cells "value [low, high]" with 3 significant
figures, units in the header, the paper's figure (as printed) in its own column.

Themes: speed, reliability and quality (every configuration), and beside the paper (the
paper's three, with its figures). The long tables (:mod:`report.stats.summaries`, written as CSV at
full precision) are the data; these are their views.
"""
from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from idto_study.report.stats.numbers import as_printed, interval, sig3
from idto_study.report.stats.summaries import MIN_INTERVAL_RUNS, REFERENCE_GROUP, RUN_RATE_METRICS
from idto_study.report.stores.runs import (
    PAPER_TABLE2_EXPERIMENTS,
    experiment_label,
    experiments_title,
    missing,
    paper_name,
)
from idto_study.report.text.tables import TextTable

__all__ = ["HEADERS", "THEMES_2", "THEMES_3", "themed_tables", "table_name", "cell",
           "CELLS"]

#: Column header (with unit) of each metric.
HEADERS: dict[str, str] = {
    "success_rate_pct": "Success [%]", "t_calc_mean_s": "t_calc μ [s]",
    "t_calc_cv": "t_calc CV", "nfval_mean": "nFval μ", "nfval_cv": "nFval CV",
    "t_f_mean_s": "t_f μ [s]", "suitability_pct": "Suitability [%]",
    "gap_median_pct": "Gap median [%]", "within_1pct_pct": "Within 1 % [%]",
    "n_trajectories": "Trajectories", "t_calc_rel_diff_pct": "Δ t_calc μ vs Exp 3 Hybrid [%]",
    "nfval_rel_diff_pct": "Δ nFval μ vs Exp 3 Hybrid [%]",
}
#: (title, metrics, beside the paper) of Table 2's themes.
THEMES_2: tuple[tuple[str, tuple[str, ...], bool], ...] = (
    ("speed", ("t_calc_mean_s", "t_calc_cv", "nfval_mean", "nfval_cv"), False),
    ("reliability and quality", ("success_rate_pct", "suitability_pct", "t_f_mean_s",
                                 "gap_median_pct", "within_1pct_pct"), False),
    ("beside the paper: reliability", ("success_rate_pct", "suitability_pct", "t_f_mean_s"),
     True),
    ("beside the paper: speed", ("t_calc_mean_s", "nfval_mean", "nfval_cv"), True),
)
#: The same for Table 3 (Exp 4 groups and the Exp 3 Hybrid reference).
THEMES_3: tuple[tuple[str, tuple[str, ...], bool], ...] = (
    ("speed", ("n_trajectories", "t_calc_mean_s", "t_calc_cv", "nfval_mean", "nfval_cv"),
     False),
    ("reliability and quality", ("success_rate_pct", "suitability_pct", "t_f_mean_s",
                                 "gap_median_pct", "within_1pct_pct"), False),
    ("beside the paper: trajectories and speed", ("n_trajectories", "t_calc_mean_s",
                                                  "nfval_mean"), True),
    ("beside the paper: change against Exp 3 Hybrid", ("t_calc_rel_diff_pct",
                                                       "nfval_rel_diff_pct"), True),
)
#: How to read a cell (the caption of every themed table).
CELLS = (f"Cells: ours with its 95 % interval [low, high] (not printed for fewer than "
         f"{MIN_INTERVAL_RUNS} runs); success and within 1 % over all runs, the rest "
         "(suitability too) over successful runs; "
         "the paper's figure as printed. Terms: glossary.")


def cell(r: pd.Series, metric: str) -> str:
    """One long-table row as "value [low, high]" (the interval only from 10 runs on)."""
    integer = metric == "n_trajectories"
    text = sig3(r["ours"], integer)
    n = r["n_runs"] if metric in RUN_RATE_METRICS else r["n_success"]
    ci = interval(r["lo"], r["hi"]) if n >= MIN_INTERVAL_RUNS else ""
    return f"{text} {ci}" if ci else text


def _theme(long: pd.DataFrame, outer: str, title: str, metrics: Sequence[str],
           paper: bool) -> TextTable | None:
    """One themed table over every (experiment or group, configuration) of ``long``."""
    sub = long[long["metric"].isin(metrics)]
    if paper:  # the paper's configurations on its experiments: where it has figures
        sub = sub[sub["configuration"].map(paper_name).notna()]
        if outer == "experiment":
            sub = sub[sub["experiment"].isin(PAPER_TABLE2_EXPERIMENTS)]
    keys = list(dict.fromkeys(zip(sub[outer], sub["configuration"])))
    if not keys:
        return None
    first = "Experiment" if outer == "experiment" else "Group"
    header = [first, "Configuration"]
    for m in metrics:
        header += [HEADERS[m]] + ([f"{HEADERS[m]} paper"] if paper else [])
    if not paper:
        header.insert(2, "Runs")
    rows = []
    for o, c in keys:
        cells = sub[(sub[outer] == o) & (sub["configuration"] == c)].set_index("metric")
        label = experiment_label(o) if outer == "experiment" else (
            "Exp 3 (reference)" if o == REFERENCE_GROUP else str(o))
        name = f"{c} ({paper_name(c)})" if paper else c
        row = [label, name]
        if not paper:
            row.append(as_printed(cells["n_runs"].iloc[0], True))
        for m in metrics:
            r = cells.loc[m] if m in cells.index else None
            row.append("–" if r is None else cell(r, m))
            if paper:
                row.append("–" if r is None or missing(r["paper"])
                           else as_printed(r["paper"], m == "n_trajectories"))
        rows.append(row)
    return TextTable(title=title, header=header, rows=rows, short_header=list(header),
                     caption=CELLS)


def table_name(long: pd.DataFrame, *, table: str) -> str:
    """"Table 2 (Exp 1–3)" (or the experiments it holds, by their names: "Table 2
    (hidden-sphere)") or "Table 3 (Exp 4, replanning)": the title of its section and
    the first words of its themes' titles."""
    if table != "2":
        return "Table 3 (Exp 4, replanning)"
    exps = dict.fromkeys(long["experiment"]) if "experiment" in long.columns else {}
    return f"Table 2 ({experiments_title(exps)})"


def themed_tables(long: pd.DataFrame, *, table: str) -> list[TextTable]:
    """The themed tables of Table 2 (``table="2"``) or Table 3 (``"3"``); none for an
    empty table, and a theme with no row (no paper configuration on one of the paper's
    experiments) is left out."""
    if long.empty:
        return []
    outer = "experiment" if "experiment" in long.columns else "group"
    themes = THEMES_2 if table == "2" else THEMES_3
    name = table_name(long, table=table)
    out = []
    for title, metrics, paper in themes:
        t = _theme(long, outer, f"{name}: {title}", metrics, paper)
        if t is not None:
            out.append(t)
    return out

