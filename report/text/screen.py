"""The findings report of a screen: ``findings.md`` with one table and one figure per
factor, the interactions table and the generated "Findings" section (see
:mod:`report.stats.screen`); every table also as CSV."""
from __future__ import annotations

from typing import Any

import pandas as pd

from idto_study.report.stats.numbers import fixed, percent
from idto_study.report.stats.screen import (
    RATES,
)
from idto_study.report.text.tables import TextTable
from idto_study.report.text.writers import md_row

__all__ = ["factor_text_tables", "headline_findings", "screen_table_md", "interactions_md"]


def screen_table_md(t: pd.DataFrame) -> str:
    head = ["row", "configuration", "context", "level", "pairs", "success % (base)",
            "success % [Wilson]", "Δ success pp [95 % CI]", "within 1 % (base)",
            "within 1 %", "Δ within pp [CI]", "fine-grid feasible %", "Δ fine pp [CI]",
            "median gap", "t_calc ratio [CI]", "median t_calc s (base)", "median time to 1 % s (base)"]
    lines = [md_row(head), "|" + "---|" * len(head)]
    for r in t.itertuples(index=False):
        r = r._asdict()
        cells = [str(r["row"]), r["configuration"], r["context"] or "–", r["level"],
                 str(r["n_pairs"]), percent(r["success_base_pct"]),
                 percent(r["success_pct"], r["success_lo"], r["success_hi"]),
                 percent(r["success_diff_pp"], r["success_diff_lo"], r["success_diff_hi"], True),
                 percent(r["within_base_pct"]),
                 percent(r["within_pct"], r["within_lo"], r["within_hi"]),
                 percent(r["within_diff_pp"], r["within_diff_lo"], r["within_diff_hi"], True),
                 percent(r["fine_pct"], r["fine_lo"], r["fine_hi"]),
                 percent(r["fine_diff_pp"], r["fine_diff_lo"], r["fine_diff_hi"], True),
                 fixed(r["gap_median"], ".2e") + f" ({fixed(r['gap_base_median'], '.2e')})",
                 f"{fixed(r['t_calc_ratio'], '.2f')} [{fixed(r['t_calc_ratio_lo'], '.2f')}, "
                 f"{fixed(r['t_calc_ratio_hi'], '.2f')}]",
                 f"{fixed(r['t_calc_median'])} ({fixed(r['t_calc_base_median'])})",
                 f"{fixed(r['ttt_median'])} ({fixed(r['ttt_base_median'])}); reached "
                 f"{r['ttt_reached']} ({r['ttt_base_reached']})"]
        lines.append(md_row(cells))
    return "\n".join(lines) + "\n"


def interactions_md(t: pd.DataFrame) -> str:
    head = ["row", "configuration", "kind", "term", "context", "measure", "runs",
            "interaction pp [95 % CI]"]
    lines = [md_row(head), "|" + "---|" * len(head)]
    for r in t.itertuples(index=False):
        lines.append(md_row([str(r.row), r.configuration, r.kind, r.term, r.context,
                             RATES[r.measure][0], str(r.n),
                             percent(r.interaction_pp, r.lo, r.hi, True)]))
    return "\n".join(lines) + "\n"


def _with_base(v: float, base: float, fmt: str = ".3g") -> str:
    return f"{fixed(v, fmt)} ({fixed(base, fmt)})"


def factor_text_tables(t: pd.DataFrame, factor: str) -> list[TextTable]:
    """A factor's effects table as two page tables of at most eight columns: reliability
    (each rate at the level, the base's in brackets, and the paired difference in points)
    and speed and quality (ratios and medians, the base's in brackets), in the findings'
    own formats, so that every number a finding cites is on the page."""
    def who(r: dict[str, Any]) -> str:
        return r["configuration"] + (f" ({r['context']})" if r["context"] else "")

    recs = [r._asdict() for r in t.itertuples(index=False)]

    def rate(r: dict[str, Any], k: str) -> str:  # "level (base); Δ d [lo, hi]", as cited
        return (f"{percent(r[f'{k}_pct'])} ({percent(r[f'{k}_base_pct'])}); Δ "
                f"{percent(r[f'{k}_diff_pp'], r[f'{k}_diff_lo'], r[f'{k}_diff_hi'], True)}")

    rel = [[str(r["row"]), who(r), str(r["level"]), str(r["n_pairs"]), rate(r, "success"),
            rate(r, "within"), rate(r, "fine")] for r in recs]
    speed = [[str(r["row"]), who(r), str(r["level"]),
              f"{fixed(r['t_calc_ratio'], '.2f')} [{fixed(r['t_calc_ratio_lo'], '.2f')}, "
              f"{fixed(r['t_calc_ratio_hi'], '.2f')}]",
              _with_base(r["t_calc_median"], r["t_calc_base_median"]),
              _with_base(100 * r["gap_median"], 100 * r["gap_base_median"]),
              _with_base(r["ttt_median"], r["ttt_base_median"])] for r in recs]
    h_rel = ["Row", "Configuration", "Level", "Pairs", "Success [%] (base); Δ [points]",
             "Within 1 % [%] (base); Δ [points]", "Fine-grid feasible [%] (base); Δ [points]"]
    h_speed = ["Row", "Configuration", "Level", "t_calc / base t_calc [95 % CI]",
               "Median t_calc [s] (base)", "Median gap [%] (base)", "Median time to 1 % [s] (base)"]
    return [TextTable(f"factor {factor}: reliability", h_rel, rel, short_header=h_rel,
                      caption="Each level against the base point's run of the same start: "
                              "differences level minus base with 95 % intervals (Wilson, "
                              "BCa bootstrap of the paired differences)."),
            TextTable(f"factor {factor}: speed and quality", h_speed, speed,
                      short_header=h_speed,
                      caption="t_calc ratio: geometric mean of the paired ratios with its "
                              "95 % interval; medians at the level, the base's in brackets.")]


def headline_findings(found: list[Any], limit: int = 7) -> list[str]:
    """The findings that open an ablation page: the first of each factor's table, then
    the next ones in order, at most ``limit``; each keeps the table and row it cites."""
    first, rest, seen = [], [], set()
    for f in found:
        (rest if f.table in seen else first).append(f)
        seen.add(f.table)
    return [f"{f.text} [{f.table}, row {f.row}]" for f in (first + rest)[:limit]]


