"""The findings report of a screen: ``findings.md`` with one table and one figure per
factor, the interactions table and the generated "Findings" section (see
:mod:`report.stats.screen`); every table also as CSV."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from idto_study.report.figures import palette
from idto_study.report.stats.screen import RATES, effects, factors_of, findings, interactions, screen_runs
from idto_study.report.text.tables import TextTable
from idto_study.report.text.writers import md_row, md_text

__all__ = ["write_findings", "factor_text_tables", "headline_findings"]


def _pct(v: float, lo: float | None = None, hi: float | None = None, signed: bool = False) -> str:
    if not math.isfinite(v):
        return "–"
    s = f"{v:+.1f}" if signed else f"{v:.1f}"
    if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi):
        s += f" [{lo:+.1f}, {hi:+.1f}]" if signed else f" [{lo:.1f}, {hi:.1f}]"
    return s


def _num(v: float, fmt: str = ".3g") -> str:
    if v is None or not math.isfinite(v):
        return "–" if v is None or math.isnan(v) else ("inf" if v > 0 else "-inf")
    return format(v, fmt)


def _table_md(t: pd.DataFrame) -> str:
    head = ["row", "configuration", "context", "level", "pairs", "success % (base)",
            "success % [Wilson]", "Δ success pp [95 % CI]", "within 1 % (base)",
            "within 1 %", "Δ within pp [CI]", "fine-grid feasible %", "Δ fine pp [CI]",
            "median gap", "t_calc ratio [CI]", "median t_calc s (base)", "median time to 1 % s (base)"]
    lines = [md_row(head), "|" + "---|" * len(head)]
    for r in t.itertuples(index=False):
        r = r._asdict()
        cells = [str(r["row"]), r["configuration"], r["context"] or "–", r["level"],
                 str(r["n_pairs"]), _pct(r["success_base_pct"]),
                 _pct(r["success_pct"], r["success_lo"], r["success_hi"]),
                 _pct(r["success_diff_pp"], r["success_diff_lo"], r["success_diff_hi"], True),
                 _pct(r["within_base_pct"]),
                 _pct(r["within_pct"], r["within_lo"], r["within_hi"]),
                 _pct(r["within_diff_pp"], r["within_diff_lo"], r["within_diff_hi"], True),
                 _pct(r["fine_pct"], r["fine_lo"], r["fine_hi"]),
                 _pct(r["fine_diff_pp"], r["fine_diff_lo"], r["fine_diff_hi"], True),
                 _num(r["gap_median"], ".2e") + f" ({_num(r['gap_base_median'], '.2e')})",
                 f"{_num(r['t_calc_ratio'], '.2f')} [{_num(r['t_calc_ratio_lo'], '.2f')}, "
                 f"{_num(r['t_calc_ratio_hi'], '.2f')}]",
                 f"{_num(r['t_calc_median'])} ({_num(r['t_calc_base_median'])})",
                 f"{_num(r['ttt_median'])} ({_num(r['ttt_base_median'])}); reached "
                 f"{r['ttt_reached']} ({r['ttt_base_reached']})"]
        lines.append(md_row(cells))
    return "\n".join(lines) + "\n"


def _interactions_md(t: pd.DataFrame) -> str:
    head = ["row", "configuration", "kind", "term", "context", "measure", "runs",
            "interaction pp [95 % CI]"]
    lines = [md_row(head), "|" + "---|" * len(head)]
    for r in t.itertuples(index=False):
        lines.append(md_row([str(r.row), r.configuration, r.kind, r.term, r.context,
                             RATES[r.measure][0], str(r.n),
                             _pct(r.interaction_pp, r.lo, r.hi, True)]))
    return "\n".join(lines) + "\n"


def _with_base(v: float, base: float, fmt: str = ".3g") -> str:
    return f"{_num(v, fmt)} ({_num(base, fmt)})"


def factor_text_tables(t: pd.DataFrame, factor: str) -> list[TextTable]:
    """A factor's effects table as two page tables of at most eight columns: reliability
    (each rate at the level, the base's in brackets, and the paired difference in points)
    and speed and quality (ratios and medians, the base's in brackets), in the findings'
    own formats, so that every number a finding cites is on the page."""
    def who(r: dict[str, Any]) -> str:
        return r["configuration"] + (f" ({r['context']})" if r["context"] else "")

    recs = [r._asdict() for r in t.itertuples(index=False)]

    def rate(r: dict[str, Any], k: str) -> str:  # "level (base); Δ d [lo, hi]", as cited
        return (f"{_pct(r[f'{k}_pct'])} ({_pct(r[f'{k}_base_pct'])}); Δ "
                f"{_pct(r[f'{k}_diff_pp'], r[f'{k}_diff_lo'], r[f'{k}_diff_hi'], True)}")

    rel = [[str(r["row"]), who(r), str(r["level"]), str(r["n_pairs"]), rate(r, "success"),
            rate(r, "within"), rate(r, "fine")] for r in recs]
    speed = [[str(r["row"]), who(r), str(r["level"]),
              f"{_num(r['t_calc_ratio'], '.2f')} [{_num(r['t_calc_ratio_lo'], '.2f')}, "
              f"{_num(r['t_calc_ratio_hi'], '.2f')}]",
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


def factor_figure(t: pd.DataFrame, factor: str, out_dir: Path) -> list[Path]:
    """Success (Wilson interval) at the base and each level, and the paired t_calc
    ratio, per configuration and context (on the x axis). Colour and marker mark the
    level (:func:`report.figures.palette.level_colour`), not the configuration; [] when no cell
    has a number."""
    groups = list(t.groupby(["configuration", "context"], sort=True))
    levels = ["base"] + list(dict.fromkeys(t["level"]))
    cells = np.r_[t["success_base_pct"].to_numpy(float), t["success_pct"].to_numpy(float),
                  t["t_calc_ratio"].to_numpy(float)]
    if not groups or not np.isfinite(cells).any():
        return []  # no picture of empty panels
    fig = Figure(figsize=(max(10.0, 1.1 * len(groups) + 6.0), 4.0),
                 layout="constrained")  # no pyplot: no global state
    ax1, ax2 = fig.subplots(1, 2)
    width = 0.8 / len(levels)
    for li, lv in enumerate(levels):
        c, m = palette.level_colour(li), palette.level_marker(li)
        dx = -0.4 + width * (li + 0.5)
        xs, ys, los, his, xr, ratio, rlo, rhi = [], [], [], [], [], [], [], []
        for gi, (_, g) in enumerate(groups):
            if li == 0:  # the base point: its rate, once per group
                xs.append(gi + dx)
                ys.append(g.iloc[0]["success_base_pct"])
                los.append(np.nan)
                his.append(np.nan)
                continue
            for r in g[g["level"] == lv].itertuples(index=False):
                xs.append(gi + dx)
                ys.append(r.success_pct)
                los.append(r.success_pct - r.success_lo)
                his.append(r.success_hi - r.success_pct)
                xr.append(gi + dx)
                ratio.append(r.t_calc_ratio)
                rlo.append(r.t_calc_ratio - r.t_calc_ratio_lo)
                rhi.append(r.t_calc_ratio_hi - r.t_calc_ratio)
        label = "base point" if li == 0 else f"{factor} = {lv}"
        ax1.errorbar(xs, ys, yerr=[np.nan_to_num(los), np.nan_to_num(his)], fmt=m,
                     color=c, label=label, capsize=3, linestyle="none")
        if xr:
            ax2.errorbar(xr, ratio, yerr=[np.nan_to_num(rlo), np.nan_to_num(rhi)], fmt=m,
                         color=c, capsize=3, linestyle="none")
    names = [f"{conf}{' ' + ctx if ctx else ''}" for (conf, ctx), _ in groups]
    for ax in (ax1, ax2):
        ax.set_xticks(range(len(groups)), names, rotation=20, ha="right", fontsize=8)
        ax.grid(alpha=0.3)
    ax1.set_ylabel("success [%] (Wilson 95 % CI)")
    ax1.set_ylim(-3, 103)
    ax2.axhline(1.0, color="0.5", lw=1)
    ax2.set_yscale("log")
    ax2.set_ylabel("t_calc / base t_calc [-] (paired, 95 % CI)")
    fig.legend(loc="outside right upper", fontsize=8, frameon=False, title="level")
    fig.suptitle(f"factor {factor}")
    stem = "factor_" + "".join(ch if ch.isalnum() else "_" for ch in factor)
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=110)
    return paths


def write_findings(runs: pd.DataFrame, out_dir: str | Path, *, title: str, seed: int = 0,
                   make_figures: bool = True) -> dict[str, Any] | None:
    """Write ``findings.md`` (and its CSV tables and figures) for the screen runs of
    ``runs``; None when there are none."""
    df = screen_runs(runs)
    if df.empty:
        return None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tables = {f: effects(df, f, seed=seed) for f in factors_of(df)}
    tables = {f: t for f, t in tables.items() if not t.empty}
    inter = interactions(df, seed=seed)
    found = findings(tables, inter)
    files: list[Path] = []
    md = [f"# Findings: {md_text(title)}", "",
          f"{len(df)} runs of a one-factor-at-a-time screen ({df['start_index'].nunique()} starts "
          f"on {md_text(', '.join(sorted(df['experiment'].unique())))}). Each level is paired with the base "
          "point's run of the same experiment, configuration, context and start; differences are "
          "level minus base, with 95 % intervals (Wilson for a rate; BCa bootstrap of the mean "
          "paired difference; for t_calc the geometric mean of the paired ratios). 'Within 1 %' "
          "is '–' where the problem has no reference optimum. Every sentence below names the "
          "table and row that carry it.", "", "## Findings", ""]
    for f in found:
        md.append(f"- {md_text(f.text)} [{md_text(f.table)}, row {f.row}]")
    md += [""]
    for factor, t in tables.items():
        csv = out / f"factor_{''.join(ch if ch.isalnum() else '_' for ch in factor)}.csv"
        t.to_csv(csv, index=False)
        files.append(csv)
        md += [f"## factor `{factor}`", "", _table_md(t), ""]
        if make_figures:
            paths = factor_figure(t, factor, out)
            files += paths
            if paths:  # [] when the table has no number to draw
                md += [f"![factor {factor}]({paths[0].name})", ""]
    if not inter.empty:
        csv = out / "interactions.csv"
        inter.to_csv(csv, index=False)
        files.append(csv)
        md += ["## interactions", "", _interactions_md(inter), ""]
    path = out / "findings.md"
    path.write_text("\n".join(md), encoding="utf-8")
    files.append(path)
    text_tables = [b for factor, t in tables.items() for b in factor_text_tables(t, factor)]
    return {"markdown": path, "files": files, "tables": tables, "interactions": inter,
            "findings": found, "text_tables": text_tables}
