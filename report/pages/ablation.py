"""The ablation page's own parts: ``findings.md`` of a screen (:func:`write_findings`: one
table and one figure per factor, the interactions and the generated findings, every table
also as CSV), its sections on the study page and the sentences that open it
(:func:`ablation_summary`)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from idto_study.report.figures.screen import factor_figure
from idto_study.report.stats.screen import effects, factors_of, interactions, screen_findings, screen_runs
from idto_study.report.text.screen import factor_text_tables, interactions_md, screen_table_md
from idto_study.report.text.writers import md_text

__all__ = ["write_findings"]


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
    found = screen_findings(tables, inter)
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
        md += [f"## factor `{factor}`", "", screen_table_md(t), ""]
        if make_figures:
            paths = factor_figure(t, factor, out)
            files += paths
            if paths:  # [] when the table has no number to draw
                md += [f"![factor {factor}]({paths[0].name})", ""]
    if not inter.empty:
        csv = out / "interactions.csv"
        inter.to_csv(csv, index=False)
        files.append(csv)
        md += ["## interactions", "", interactions_md(inter), ""]
    path = out / "findings.md"
    path.write_text("\n".join(md), encoding="utf-8")
    files.append(path)
    text_tables = [b for factor, t in tables.items() for b in factor_text_tables(t, factor)]
    return {"markdown": path, "files": files, "tables": tables, "interactions": inter,
            "findings": found, "text_tables": text_tables}
