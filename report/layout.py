"""Text layout of the tables: the long tables (and the ablation and quality-ranking
tables) as :class:`TextTable` blocks of formatted cells, for :mod:`report.writers`.

Two layouts of Tables 2 and 3: :func:`paper_layout`, one compact block "as in the
paper" (metrics as rows, experiments or groups as column groups, cells "ours
(paper)"), and :func:`text_tables`, one detailed block per experiment or group with
the intervals; :func:`report_blocks` gives both, as the report shows them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from report.runs import experiment_label, missing, paper_name
from report.tables import MIN_INTERVAL_RUNS, REFERENCE_GROUP, RUN_RATE_METRICS

__all__ = [
    "LATEX_LABELS",
    "TextTable",
    "format_number",
    "latex_escape",
    "text_tables",
    "paper_layout",
    "report_blocks",
    "group_title",
    "ablation_text_table",
    "ranking_text_table",
    "verdict_text_table",
    "verdict_summary",
    "fingerprint_text_table",
    "fingerprint_beside_paper",
]

#: LaTeX labels of the metrics (math typeset); other labels are escaped text.
LATEX_LABELS: dict[str, str] = {
    "success_rate_pct": r"Success rate [\%]",
    "t_calc_mean_s": r"$t_{\mathrm{calc},\mu}$ [s]",
    "t_calc_cv": r"$t_{\mathrm{calc},\mathrm{CV}}$",
    "nfval_mean": r"$n\mathrm{Fval}_{\mu}$",
    "nfval_cv": r"$n\mathrm{Fval}_{\mathrm{CV}}$",
    "t_f_mean_s": r"$t_{f,\mu}$ [s]",
    "suitability_pct": r"Suitability [\%]",
    "n_trajectories": r"Number of trajectories",
    "t_calc_rel_diff_pct": r"Rel.\ diff.\ of $t_{\mathrm{calc},\mu}$ to Exp 3 Hybrid [\%]",
    "nfval_rel_diff_pct": r"Rel.\ diff.\ of $n\mathrm{Fval}_{\mu}$ to Exp 3 Hybrid [\%]",
    "t_calc_speedup": r"Speed-up, paper / ours ($t_{\mathrm{calc},\mu}$)",
    "nfval_ratio": r"Ratio, paper / ours ($n\mathrm{Fval}_{\mu}$)",
    "gap_median_pct": r"Gap to $F^*$, median [\%]",
    "within_1pct_pct": r"Within 1 \% of $F^*$ [\%]",
}

_NAN = math.nan
_DASH = "–"


def _outer_key(long: pd.DataFrame) -> str:
    return "experiment" if "experiment" in long.columns else "group"


@dataclass
class TextTable:
    """A formatted table: a title, optional column groups and text cells.

    ``groups`` is a list of (label, span) over the columns after the first
    (the row-label column); ``header`` names every column; ``rows`` hold text
    cells; ``latex_rows`` (optional) the same cells with LaTeX-ready first cells.
    """

    title: str
    header: list[str]
    rows: list[list[str]]
    groups: list[tuple[str, int]] = field(default_factory=list)
    caption: str = ""
    latex_first: list[str] = field(default_factory=list)
    #: Column names under the group header (LaTeX/HTML); default: ``header`` with the
    #: configuration prefix removed ("paper-ip 95 % CI" -> "95 % CI").
    short_header: list[str] = field(default_factory=list)

    def sub_header(self) -> list[str]:
        if self.short_header:
            return list(self.short_header)
        return [self.header[0]] + [_strip_group(h) for h in self.header[1:]]


def _strip_group(header: str) -> str:
    """"paper-ip 95 % CI" -> "95 % CI" (the group header names the configuration)."""
    for suffix in (" ours", " 95 % CI", " paper"):
        if header.endswith(suffix):
            return suffix.strip()
    return header


#: Characters :func:`latex_escape` replaces. It lives here, not in :mod:`report.writers`,
#: because the layout already gives each row its LaTeX-ready label (``latex_first``).
_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}", "%": r"\%", "_": r"\_", "&": r"\&", "#": r"\#",
    "$": r"\$", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "μ": r"$\mu$", "–": "--", "−": "$-$", "∞": r"$\infty$",
}


def latex_escape(text: Any) -> str:
    """Escape LaTeX special characters (``% _ & # $ { } ~ ^ \\``) and a few symbols."""
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in str(text))


def format_number(x: Any, integer: bool = False) -> str:
    """Format a table number: NaN/None -> "–", integers without decimals, otherwise
    1-4 decimals chosen for 4 significant digits (trailing zeros dropped); very small
    magnitudes use scientific notation."""
    if x is None:
        return _DASH
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return _DASH
    if math.isinf(v):
        return "∞" if v > 0 else "−∞"
    if integer or (v.is_integer() and abs(v) < 1e15):
        return f"{v:.0f}"
    a = abs(v)
    if a >= 1000:
        return f"{v:.0f}"
    if a < 1e-4:
        return f"{v:.2e}"
    digits = int(math.floor(math.log10(a))) + 1
    decimals = min(4, max(1, 4 - digits))
    text = f"{v:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _interval(lo: float, hi: float, integer: bool = False) -> str:
    if missing(lo) and missing(hi):
        return _DASH
    return f"[{format_number(lo, integer)}, {format_number(hi, integer)}]"


def text_tables(long: pd.DataFrame, *, outer_labels: dict[str, str] | None = None,
                ratio_rows: bool = True) -> list[TextTable]:
    """Formatted blocks of a long table: one per experiment (Table 2) or group (Table 3).

    Each block has the metrics as rows and, per configuration, the columns "ours",
    "95 % CI" and (for the paper's configurations) "paper"; with ``ratio_rows`` two
    rows give paper / ours for t_calc mu (speed-up) and nFval mu.

    Parameters
    ----------
    long : pandas.DataFrame
        :func:`report.tables.table2` or :func:`report.tables.table3` output.
    outer_labels : dict, optional
        Titles of the blocks by experiment/group key.
    ratio_rows : bool
        Append the two ratio rows.

    Returns
    -------
    list of TextTable
    """
    outer = _outer_key(long)
    blocks: list[TextTable] = []
    if long.empty:
        return blocks
    for o in list(dict.fromkeys(long[outer])):
        sub = long[long[outer] == o]
        configs = list(dict.fromkeys(sub["configuration"]))
        header = ["Metric"]
        groups: list[tuple[str, int]] = []
        has_paper: dict[str, bool] = {}
        for c in configs:
            cs = sub[sub["configuration"] == c]
            has_paper[c] = bool(cs["paper"].notna().any()) or paper_name(c) is not None
            pname = paper_name(c)
            title = f"{c} ({pname})" if pname else c
            span = 3 if has_paper[c] else 2
            groups.append((title, span))
            header += [f"{c} ours", f"{c} 95 % CI"] + ([f"{c} paper"] if has_paper[c] else [])
        metrics = list(dict.fromkeys(sub["metric"]))
        rows, latex_first = [], []
        for m in metrics:
            ms = sub[sub["metric"] == m]
            integer = m == "n_trajectories"
            row = [str(ms["label"].iloc[0])]
            for c in configs:
                r = ms[ms["configuration"] == c]
                if not len(r):
                    row += [_DASH, _DASH] + ([_DASH] if has_paper[c] else [])
                    continue
                r = r.iloc[0]
                n = r["n_runs"] if m in RUN_RATE_METRICS else r["n_success"]
                ci = (_interval(r["lo"], r["hi"], integer) if n >= MIN_INTERVAL_RUNS
                      or missing(r["lo"]) else f"(n = {int(n)})")
                row += [format_number(r["ours"], integer), ci]
                if has_paper[c]:
                    row.append(format_number(r["paper"], integer))
            rows.append(row)
            latex_first.append(LATEX_LABELS.get(m, latex_escape(row[0])))
        if ratio_rows:
            for m, label, key in (("t_calc_mean_s", "Speed-up, paper / ours (t_calc μ)",
                                   "t_calc_speedup"),
                                  ("nfval_mean", "Ratio, paper / ours (nFval μ)",
                                   "nfval_ratio")):
                ms = sub[sub["metric"] == m]
                if not len(ms) or not ms["ratio"].notna().any():
                    continue
                row = [label]
                for c in configs:
                    r = ms[ms["configuration"] == c]
                    val = r["ratio"].iloc[0] if len(r) else _NAN
                    row += [format_number(val), _DASH] + ([_DASH] if has_paper[c] else [])
                rows.append(row)
                latex_first.append(LATEX_LABELS[key])
        title = (outer_labels or {}).get(o, experiment_label(o) if outer == "experiment"
                                         else group_title(o))
        blocks.append(TextTable(title=title, header=header, rows=rows, groups=groups,
                                latex_first=latex_first))
    return blocks


def paper_layout(long: pd.DataFrame, *, title: str = "") -> TextTable | None:
    """One compact table laid out as in the paper: metrics as rows, experiments (or
    Exp 4 groups) as column groups with one column per configuration; each cell reads
    "ours (paper)" where the paper has a figure, else "ours".

    Returns
    -------
    TextTable or None
        None for an empty ``long``.
    """
    if long.empty:
        return None
    outer = _outer_key(long)
    keys = list(dict.fromkeys(zip(long[outer], long["configuration"])))
    groups: list[tuple[str, int]] = []
    labels = []
    for o, _c in keys:
        label = (experiment_label(o) if outer == "experiment" else
                 ("Exp 3" if o == REFERENCE_GROUP else str(o)))
        labels.append(label)
        if groups and groups[-1][0] == label:
            groups[-1] = (label, groups[-1][1] + 1)
        else:
            groups.append((label, 1))
    header = ["Metric"] + [f"{lab} {paper_name(c) or c}" for lab, (_o, c) in zip(labels, keys)]
    short = ["Metric"] + [paper_name(c) or c for _o, c in keys]
    rows, latex_first = [], []
    for m in list(dict.fromkeys(long["metric"])):
        ms = long[long["metric"] == m]
        integer = m == "n_trajectories"
        row = [str(ms["label"].iloc[0])]
        for o, c in keys:
            r = ms[(ms[outer] == o) & (ms["configuration"] == c)]
            if not len(r):
                row.append(_DASH)
                continue
            ours, paper = r["ours"].iloc[0], r["paper"].iloc[0]
            cell = format_number(ours, integer)
            if not missing(paper):
                cell += f" ({format_number(paper, integer)})"
            row.append(cell)
        rows.append(row)
        latex_first.append(LATEX_LABELS.get(m, latex_escape(row[0])))
    return TextTable(title=title, header=header, rows=rows, groups=groups,
                     caption="Cells: ours (paper).", latex_first=latex_first,
                     short_header=short)


def report_blocks(long: pd.DataFrame) -> list[TextTable]:
    """The text blocks of a table for the report: the compact :func:`paper_layout`
    overview first, then the detailed blocks of :func:`text_tables`."""
    if long.empty:
        return []
    outer = _outer_key(long)
    keys = list(dict.fromkeys(long[outer]))
    overviews = []
    # One overview per experiment (or Exp 4 group): all of them side by side would be
    # 15+ columns wide.
    for o in keys:
        label = (experiment_label(o) if outer == "experiment" else group_title(o))
        t = paper_layout(long[long[outer] == o], title=f"Overview, {label}, laid out as in "
                                                        "the paper")
        if t is not None:
            overviews.append(t)
    return overviews + text_tables(long)


def group_title(group: str) -> str:
    """Title of a Table 3 block: "Exp 4, group Crash", or the Exp 3 reference's."""
    return "Exp 3 Hybrid (reference)" if group == REFERENCE_GROUP else f"Exp 4, group {group}"


def ablation_text_table(ablation: pd.DataFrame) -> TextTable:
    """A formatted block of :func:`report.tables.ablation_table` output."""
    header = ["Experiment", "Configuration", "Ablation", "Runs", "Success [%]",
              "t_calc μ [s]", "t_calc CV", "nFval μ", "nFval CV", "t_f μ [s]",
              "Suitability [%]"]
    rows = []
    for _, r in ablation.iterrows():
        rows.append([experiment_label(r["experiment"]), str(r["configuration"]),
                     str(r["ablation"]), format_number(r["n_runs"], True),
                     format_number(r["success_rate_pct"]), format_number(r["t_calc_mean_s"]),
                     format_number(r["t_calc_cv"]), format_number(r["nfval_mean"]),
                     format_number(r["nfval_cv"]), format_number(r["t_f_mean_s"]),
                     format_number(r["suitability_pct"])])
    return TextTable(title="", header=header, rows=rows)


def ranking_text_table(rank: pd.DataFrame, title: str = "") -> TextTable:
    """A formatted block of :func:`report.quality.quality_ranking` output."""
    header = ["Rank", "Configuration", "Runs", "Feasible [%]", "Within 1 % [%]", "95 % CI",
              "Gap median [%]", "95 % CI", "t_calc median [s]", "Time to 1 %, median [s]",
              "Time to 1 %, p75 [s]"]
    rows = []
    for _, r in rank.iterrows():
        small = r["n_runs"] < MIN_INTERVAL_RUNS
        rows.append([format_number(r["rank"], True), str(r["configuration"]),
                     format_number(r["n_runs"], True), format_number(r["feasible_pct"]),
                     format_number(r["within_pct"]),
                     f"(n = {int(r['n_runs'])})" if small
                     else _interval(r["within_lo_pct"], r["within_hi_pct"]),
                     format_number(r["gap_median_pct"]),
                     f"(n < {MIN_INTERVAL_RUNS})" if small
                     else _interval(r["gap_lo_pct"], r["gap_hi_pct"]),
                     format_number(r["t_calc_median_s"]), format_number(r["ttt_median_s"]),
                     format_number(r["ttt_p75_s"])])
    return TextTable(title=title, header=header, rows=rows,
                     caption="Ranked by the median time to within 1 % of F* over all runs "
                             "(∞: fewer than half of the runs get there), then by the "
                             "within-1 % rate. Gap median over the feasible runs.")


def verdict_text_table(verdicts: pd.DataFrame, title: str = "") -> TextTable:
    """A formatted block of :func:`report.verdicts.verdict_table` output: one row a claim."""
    header = ["Claim", "Paper", "Ours", "95 % CI", "Unit", "Verdict"]
    rows = [[f"{r['claim']} ({r['claim_id']})", format_number(r["paper_value"]),
             format_number(r["our_value"]), _interval(r["our_ci_low"], r["our_ci_high"]),
             str(r["unit"]), str(r["verdict"])] for _, r in verdicts.iterrows()]
    notes = sorted({str(n) for n in verdicts.get("note", []) if not missing(n)})
    return TextTable(title=title, header=header, rows=rows, short_header=list(header),
                     caption=("Note: " + " ".join(notes)) if notes else "")


def verdict_summary(counts: dict[str, int]) -> str:
    """"6 reproduced, 27 not reproduced, ... of 40 claims" with the rule's home."""
    total = sum(counts.values())
    return (", ".join(f"{n} {v}" for v, n in counts.items()) + f" of {total} claims of the "
            "paper's Tables 2 and 3 (rule: docs/results.md, \"Verdicts\").")


def fingerprint_text_table(rank: pd.DataFrame, top: int | None = None) -> TextTable:
    """A formatted block of :func:`report.fingerprint.fingerprint_ranking` output (the
    first ``top`` rows): the distance and each term z."""
    terms = [c for c in rank.columns if c.startswith("z_")]
    header = ["Rank", "Combination", "Distance", "Terms"] + [t[2:] for t in terms]
    rows = [[format_number(r["rank"], True), str(r["combination"]), format_number(r["distance"]),
             format_number(r["n_terms"], True)] + [format_number(r[t]) for t in terms]
            for _, r in (rank if top is None else rank.head(top)).iterrows()]
    return TextTable(title="", header=header, rows=rows, short_header=list(header),
                     caption="Distance to the paper's IP: sqrt(mean z^2) over the terms with "
                             "runs; z = ln(ours / paper) for t_f, nFval and the replanning "
                             "ratios, Cohen's h for the success rates (docs/results.md, "
                             "\"Fingerprint\").")


def fingerprint_beside_paper(rank: pd.DataFrame, paper: dict[str, float],
                             top: int = 3) -> TextTable:
    """The best ``top`` combinations' figures beside the paper's, one row a term (rates
    in %), so Table 2's and Table 3's IP figures can be read side by side with ours."""
    best = rank.head(top)
    terms = [c[len("ours_"):] for c in rank.columns if c.startswith("ours_")]
    header = ["Figure (IP)", "Paper"] + [f"#{int(r['rank'])}" for _, r in best.iterrows()]
    rows = []
    for t in terms:
        k = 100.0 if t.endswith("success") else 1.0
        rows.append([t, format_number(k * paper[t])]
                    + [format_number(k * r[f"ours_{t}"]) for _, r in best.iterrows()])
    caption = "; ".join(f"#{int(r['rank'])}: {r['combination']}" for _, r in best.iterrows())
    return TextTable(title="", header=header, rows=rows, short_header=list(header),
                     caption=caption)
