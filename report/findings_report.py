"""The findings report of a screen: ``findings.md`` with one table and one figure per
factor, the interactions table and the generated "Findings" section (see
:mod:`report.findings`); every table also as CSV."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from report.findings import RATES, effects, factors_of, findings, interactions, screen_runs

__all__ = ["write_findings"]

_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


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
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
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
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _interactions_md(t: pd.DataFrame) -> str:
    head = ["row", "configuration", "kind", "term", "context", "measure", "runs",
            "interaction pp [95 % CI]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in t.itertuples(index=False):
        lines.append("| " + " | ".join([str(r.row), r.configuration, r.kind, r.term, r.context,
                                        RATES[r.measure][0], str(r.n),
                                        _pct(r.interaction_pp, r.lo, r.hi, True)]) + " |")
    return "\n".join(lines) + "\n"


def factor_figure(t: pd.DataFrame, factor: str, out_dir: Path) -> list[Path]:
    """Success (Wilson interval) at the base and each level, and the paired t_calc
    ratio, per configuration and context."""
    fig = Figure(figsize=(10, 3.6), layout="constrained")  # no pyplot: no global state
    ax1, ax2 = fig.subplots(1, 2)
    groups = list(t.groupby(["configuration", "context"], sort=True))
    levels = ["base"] + [lv for lv in dict.fromkeys(t["level"])]
    width = 0.8 / max(len(groups), 1)
    for i, ((conf, ctx), g) in enumerate(groups):
        colour = _COLOURS[i % len(_COLOURS)]
        xs, ys, los, his = [], [], [], []
        base = g.iloc[0]
        xs.append(0)
        ys.append(base["success_base_pct"])
        los.append(np.nan)
        his.append(np.nan)
        for r in g.itertuples(index=False):
            xs.append(levels.index(r.level))
            ys.append(r.success_pct)
            los.append(r.success_pct - r.success_lo)
            his.append(r.success_hi - r.success_pct)
        x = np.asarray(xs, float) - 0.4 + width * (i + 0.5)
        label = f"{conf}{' ' + ctx if ctx else ''}"
        ax1.errorbar(x, ys, yerr=[np.nan_to_num(los), np.nan_to_num(his)], fmt="o",
                     color=colour, label=label, capsize=3)
        ratio = g["t_calc_ratio"].to_numpy(float)
        err = [ratio - g["t_calc_ratio_lo"].to_numpy(float), g["t_calc_ratio_hi"].to_numpy(float) - ratio]
        xr = np.array([levels.index(lv) for lv in g["level"]], float) - 0.4 + width * (i + 0.5)
        ax2.errorbar(xr, ratio, yerr=np.nan_to_num(err), fmt="s", color=colour, capsize=3)
    for ax in (ax1, ax2):
        ax.set_xticks(range(len(levels)), levels, rotation=20)
        ax.grid(alpha=0.3)
    ax1.set_ylabel("success % (Wilson 95 % CI)")
    ax1.set_ylim(-3, 103)
    ax1.legend(fontsize=7)
    ax2.axhline(1.0, color="0.5", lw=1)
    ax2.set_yscale("log")
    ax2.set_ylabel("t_calc / base t_calc (paired, 95 % CI)")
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
    md = [f"# Findings: {title}", "",
          f"{len(df)} runs of a one-factor-at-a-time screen ({df['start_index'].nunique()} starts "
          f"on {', '.join(sorted(df['experiment'].unique()))}). Each level is paired with the base "
          "point's run of the same experiment, configuration, context and start; differences are "
          "level minus base, with 95 % intervals (Wilson for a rate; BCa bootstrap of the mean "
          "paired difference; for t_calc the geometric mean of the paired ratios). 'Within 1 %' "
          "is '–' where the problem has no reference optimum. Every sentence below names the "
          "table and row that carry it.", "", "## Findings", ""]
    for f in found:
        md.append(f"- {f.text} [{f.table}, row {f.row}]")
    md += [""]
    for factor, t in tables.items():
        csv = out / f"factor_{''.join(ch if ch.isalnum() else '_' for ch in factor)}.csv"
        t.to_csv(csv, index=False)
        files.append(csv)
        md += [f"## factor `{factor}`", "", _table_md(t), ""]
        if make_figures:
            paths = factor_figure(t, factor, out)
            files += paths
            md += [f"![factor {factor}]({paths[0].name})", ""]
    if not inter.empty:
        csv = out / "interactions.csv"
        inter.to_csv(csv, index=False)
        files.append(csv)
        md += ["## interactions", "", _interactions_md(inter), ""]
    path = out / "findings.md"
    path.write_text("\n".join(md), encoding="utf-8")
    files.append(path)
    return {"markdown": path, "files": files, "tables": tables, "interactions": inter,
            "findings": found}
