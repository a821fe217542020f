"""Text layout of the tables: :class:`TextTable` (formatted cells, for
:mod:`report.text.writers`) and the blocks of the ablation, quality-ranking, verdict and
fingerprint tables. Tables 2 and 3 are laid out by :mod:`report.text.paper_tables`.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from idto_study.report.stats.hypotheses import tied_ranks
from idto_study.report.stats.numbers import as_printed, interval, sig3
from idto_study.report.stats.summaries import MIN_INTERVAL_RUNS, REFERENCE_GROUP
from idto_study.report.stores.runs import experiment_label

__all__ = [
    "TextTable",
    "latex_escape",
    "group_title",
    "short_labels",
    "ablation_text_table",
    "ranking_text_table",
    "fingerprint_text_table",
    "leave_one_out_text_table",
    "fingerprint_beside_paper",
]

_DASH = "–"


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


#: Characters :func:`latex_escape` replaces. It lives here, not in :mod:`report.text.writers`,
#: because the layout already gives each row its LaTeX-ready label (``latex_first``).
#: ``< > |`` are no specials, but the default (OT1) text font prints them as "¡ ¿ —".
_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}", "%": r"\%", "_": r"\_", "&": r"\&", "#": r"\#",
    "$": r"\$", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "<": r"\textless{}", ">": r"\textgreater{}", "|": r"\textbar{}",
    "μ": r"$\mu$", "–": "--", "−": "$-$", "∞": r"$\infty$",
}


def latex_escape(text: Any) -> str:
    """Escape LaTeX special characters (``% _ & # $ { } ~ ^ \\``), the characters the
    default text font misprints (``< > |``) and a few symbols."""
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in str(text))


#: The paper's figures and counts, as printed (one definition: :mod:`report.text.sentences`).


def group_title(group: str) -> str:
    """Title of a Table 3 block: "Exp 4, group Crash", or the Exp 3 reference's."""
    return "Exp 3 Hybrid (reference)" if group == REFERENCE_GROUP else f"Exp 4, group {group}"


def short_labels(labels: list[str]) -> dict[str, str]:
    """Ablation labels ("k=v|k=v|...") shortened to the items that differ from the most
    common value of each key across ``labels``; a label of only common values is "base"."""
    parsed = {lab: dict(item.split("=", 1) for item in str(lab).split("|") if "=" in item)
              for lab in labels}
    modal: dict[str, str | None] = {}
    for key in {k for d in parsed.values() for k in d}:
        values = [d.get(key) for d in parsed.values()]  # None: the key left at its default
        modal[key] = max(sorted(set(values), key=str), key=values.count)
    out = {}
    for lab, d in parsed.items():
        diff = [f"{k.removeprefix('settings.')}={d.get(k, 'default')}" for k in sorted(modal)
                if d.get(k) != modal[k]]
        out[lab] = ", ".join(diff) or ("base" if d else str(lab))
    return out


def ablation_text_table(ablation: pd.DataFrame) -> TextTable:
    """A formatted block of :func:`report.stats.summaries.ablation_table` output (the CVs and the
    suitability stay in the CSV), labels shortened by :func:`short_labels`."""
    header = ["Experiment", "Configuration", "Ablation (against the common setting)", "Runs",
              "Success [%]", "t_calc μ [s]", "nFval μ", "t_f μ [s]"]
    short = short_labels([str(v) for v in ablation["ablation"]])
    rows = [[experiment_label(r["experiment"]), str(r["configuration"]),
             short[str(r["ablation"])], as_printed(r["n_runs"], True),
             sig3(r["success_rate_pct"]), sig3(r["t_calc_mean_s"]), sig3(r["nfval_mean"]),
             sig3(r["t_f_mean_s"])] for _, r in ablation.iterrows()]
    return TextTable(title="", header=header, rows=rows, short_header=list(header),
                     caption="One row per experiment, configuration and ablation point; the "
                             "ablation column names only what differs from the setting most "
                             "points share. CVs and suitability: ablation.csv.")


def _rank_cells(ranks: Sequence[int]) -> list[str]:
    """"1", "2=", "2=", "4": a shared rank is marked with "="."""
    counts = {r: list(ranks).count(r) for r in ranks}
    return [f"{r}=" if counts[r] > 1 else str(r) for r in ranks]


def _with_ci(v: Any, lo: Any, hi: Any, n: int) -> str:
    ci = interval(lo, hi) if n >= MIN_INTERVAL_RUNS else ""
    return f"{sig3(v)} {ci}" if ci else sig3(v)


def ranking_text_table(rank: pd.DataFrame, title: str = "") -> TextTable:
    """A formatted block of :func:`report.stats.quality.quality_ranking` output."""
    header = ["Rank", "Configuration", "Runs", "Time to 1 %, median [s]", "Within 1 % [%]",
              "Gap median [%]", "Feasible [%]", "Dense-feasible 1e-3 / 1e-2 [%]",
              "t_calc median [s]"]
    ranks = _rank_cells([int(r) for r in rank["rank"]])
    rows = [[ranks[i], str(r["configuration"]), as_printed(r["n_runs"], True),
             _with_ci(r["ttt_median_s"], r.get("ttt_lo_s"), r.get("ttt_hi_s"), r["n_runs"]),
             _with_ci(r["within_pct"], r["within_lo_pct"], r["within_hi_pct"], r["n_runs"]),
             _with_ci(r["gap_median_pct"], r["gap_lo_pct"], r["gap_hi_pct"], r["n_runs"]),
             sig3(r["feasible_pct"]),
             f"{sig3(r.get('dense_feasible_pct'))} / {sig3(r.get('dense_engineering_pct'))}",
             sig3(r["t_calc_median_s"])]
            for i, (_, r) in enumerate(rank.iterrows())]
    return TextTable(title=title, header=header, rows=rows, short_header=list(header),
                     caption="Ranked by the median time to within 1 % of F* over all runs "
                             "(∞: fewer than half of the runs get there; its interval is the "
                             "order-statistic one): a rank is one more than the number of "
                             "configurations whose interval lies wholly below, so \"=\" marks "
                             "configurations no interval separates. Gap median over the "
                             "feasible runs. Feasible: at the 400 nodes, as the solver was "
                             "judged; dense-feasible: on 2000 points of the path, at 1e-3 "
                             "(strict) and 1e-2 (engineering). Terms: glossary.")


def leave_one_out_text_table(loo: pd.DataFrame) -> TextTable:
    """:func:`report.stats.fingerprint.leave_one_term_out` as a table: one row a held-out term."""
    rows = [[str(r["term"]), str(r["chosen"]), "yes" if r["same_as_full"] else "no",
             sig3(r["distance_others"]), sig3(r["z_held_out"]), sig3(r["z_full_choice"])]
            for _, r in loo.iterrows()]
    header = ["Held-out term", "Chosen on the other terms", "Same as the full choice",
              "Distance (others)", "z held out", "z of the full choice"]
    return TextTable(title="Leave one term out", header=header, rows=rows,
                     short_header=["Term", "Chosen", "Same", "Distance", "z out", "z full"],
                     caption="Each term held out in turn: the combination ranked first on the "
                             "others, and its z on the held-out one (0 is the paper's figure). "
                             "Near 0 where the term was held out means the choice predicts it.")


def fingerprint_text_table(rank: pd.DataFrame, top: int | None = None) -> list[TextTable]:
    """Formatted blocks of :func:`report.stats.fingerprint.fingerprint_ranking` output (the first
    ``top`` rows): the ranking by the settings that vary, then the terms z (at most seven
    columns a table; a term without runs is left out)."""
    rank = rank if top is None else rank.head(top)
    settings = [c for c in ("gradient", "objective", "returned", "settings.mu_strategy",
                            "settings.step_tolerance", "settings.tolerance_scaling")
                if c in rank.columns and rank[c].nunique() > 1]
    fixed = [f"{c.removeprefix('settings.')} = {rank[c].iloc[0]}" for c in
             ("gradient", "objective", "returned", "settings.mu_strategy",
              "settings.step_tolerance", "settings.tolerance_scaling")
             if c in rank.columns and rank[c].nunique() == 1 and len(rank)]
    tied = tied_ranks({str(i): (d, d, d) for i, d in enumerate(rank["distance"])},
                      lower_is_better=True)
    ranks = _rank_cells([tied[str(i)] for i in range(len(rank))])
    header = ["Rank", "Distance", "Terms"] + [c.removeprefix("settings.") for c in settings]
    rows = [[ranks[i], sig3(r["distance"]), as_printed(r["n_terms"], True)]
            + [str(r[c]) for c in settings] for i, (_, r) in enumerate(rank.iterrows())]
    blocks = [TextTable(title="The ranking", header=header, rows=rows, short_header=list(header),
                        caption="Distance to the paper's IP: sqrt(mean z^2) over the terms with "
                                "runs; equal distances share a rank (\"=\"). "
                                + (f"Common to every row: {', '.join(fixed)}. " if fixed else "")
                                + "Terms: glossary, \"distance\".")]
    terms = [c for c in rank.columns if c.startswith("z_") and rank[c].notna().any()]
    for k in range(0, len(terms), 7):
        part = terms[k:k + 7]
        blocks.append(TextTable(
            title=f"Its terms z ({k // 7 + 1})", header=["Rank"] + [t[2:] for t in part],
            rows=[[ranks[i]] + [sig3(r[t]) for t in part]
                  for i, (_, r) in enumerate(rank.iterrows())],
            short_header=["Rank"] + [t[2:] for t in part],
            caption="z = ln(ours / paper) for t_f, nFval and the replanning ratios, Cohen's h "
                    "for the success rates: 0 is the paper's figure."))
    return blocks


def fingerprint_beside_paper(rank: pd.DataFrame, paper: dict[str, float],
                             top: int = 3) -> TextTable:
    """The best ``top`` combinations' figures beside the paper's, one row a term (rates
    in %), so Table 2's and Table 3's IP figures can be read side by side with ours."""
    best = rank.head(top)
    terms = [c[len("ours_"):] for c in rank.columns if c.startswith("ours_")
             and rank.head(top)[c].notna().any()]
    header = ["Figure (IP)", "Paper"] + [f"#{int(r['rank'])}" for _, r in best.iterrows()]
    rows = []
    for t in terms:
        k = 100.0 if t.endswith("success") else 1.0
        rows.append([t, as_printed(k * paper[t])]
                    + [sig3(k * r[f"ours_{t}"]) for _, r in best.iterrows()])
    caption = "; ".join(f"#{int(r['rank'])}: {r['combination']}" for _, r in best.iterrows())
    return TextTable(title="", header=header, rows=rows, short_header=list(header),
                     caption=caption)


def frame_table(df: pd.DataFrame, title: str, caption_text: str) -> TextTable:
    """A page table of ``df`` (its numbers as the table functions rounded them)."""
    cells = [["–" if v is None or (isinstance(v, float) and np.isnan(v)) else str(v)
              for v in row] for row in df.itertuples(index=False)]
    return TextTable(title, list(df.columns), cells, short_header=list(df.columns),
                     caption=caption_text)
