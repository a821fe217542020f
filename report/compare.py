"""One report that sets studies side by side (``idto-study reproduce``: Eq. 2 as printed,
the fuel objective, and the fuel objective under the fingerprint's reading of fmincon),
with the paper's figures beside them.

It reads the results stores only (as every report does) and links the full reports;
each cell of its tables is a number of one of those stores or of the paper.
"""
from __future__ import annotations

import datetime as _dt
import html
import os
from pathlib import Path
from typing import Any

import pandas as pd

from report.agreement import AGREEMENT_COLUMNS, agreement, store_machines
from report.atomic import building, relocate
from report.build import CELLS_NOTE, load_runs, reference_summary
from report.layout import (
    TextTable,
    format_number,
    group_title,
    ranking_text_table,
    verdict_summary,
)
from report.paper import PAPER_CITATION
from report.quality import has_quality, quality_ranking
from report.runs import PAPER_CONFIGURATIONS, baseline_runs, experiment_label
from report.tables import table2, table3
from report.verdicts import COLUMNS, verdict_counts, verdict_table
from report.writers import to_html, to_markdown, write_table

__all__ = ["side_by_side", "verdicts_side_by_side", "build_comparison"]


def side_by_side(longs: dict[str, pd.DataFrame], *, paper: bool = True) -> list[TextTable]:
    """One block per experiment (or Exp 4 group): metrics as rows; per paper
    configuration one column per study and one for the paper."""
    first = next(iter(longs.values()))
    if first.empty:
        return []
    outer = "experiment" if "experiment" in first.columns else "group"
    blocks = []
    keys = list(dict.fromkeys(k for lg in longs.values() if not lg.empty for k in lg[outer]))
    for o in keys:
        configs = [c for c in PAPER_CONFIGURATIONS
                   if any(((lg[outer] == o) & (lg["configuration"] == c)).any()
                          for lg in longs.values() if not lg.empty)]
        if not configs:
            continue
        header, groups = ["Metric"], []
        for c in configs:
            cols = [f"{c} {name}" for name in longs] + ([f"{c} paper"] if paper else [])
            header += cols
            groups.append((f"{c} ({PAPER_CONFIGURATIONS[c]})", len(cols)))
        metrics = list(dict.fromkeys(m for lg in longs.values() if not lg.empty
                                     for m in lg.loc[lg[outer] == o, "metric"]))
        rows = []
        for m in metrics:
            label = None
            row: list[str] = []
            for c in configs:
                pval = None
                for lg in longs.values():
                    r = lg[(lg[outer] == o) & (lg["configuration"] == c) & (lg["metric"] == m)] \
                        if not lg.empty else lg
                    if len(r):
                        label = label or str(r["label"].iloc[0])
                        pval = r["paper"].iloc[0] if pval is None else pval
                    row.append(format_number(r["ours"].iloc[0], m == "n_trajectories")
                               if len(r) else "–")
                if paper:
                    row.append(format_number(pval, m == "n_trajectories"))
            rows.append([label or m] + row)
        title = experiment_label(o) if outer == "experiment" else group_title(o)
        blocks.append(TextTable(title=title, header=header, rows=rows, groups=groups,
                                short_header=["Metric"] + [h.split(" ", 1)[1] for h in header[1:]]))
    return blocks


def verdicts_side_by_side(tables: dict[str, pd.DataFrame]) -> TextTable:
    """One row a claim: the paper's figure, then ours and the verdict of each study."""
    first = next(iter(tables.values()))
    header = ["Claim", "Paper"]
    for k in tables:
        header += [f"{k} ours", f"{k} 95 % CI", f"{k} verdict"]
    rows = []
    for i, r in first.iterrows():
        row = [f"{r['claim']} ({r['claim_id']})", format_number(r["paper_value"])]
        for t in tables.values():
            o = t.iloc[i]
            row += [format_number(o["our_value"]),
                    f"[{format_number(o['our_ci_low'])}, {format_number(o['our_ci_high'])}]",
                    str(o["verdict"])]
        rows.append(row)
    notes = sorted({f"{k}: {n}" for k, t in tables.items() for n in t["note"] if n})
    return TextTable(title="", header=header, rows=rows,
                     caption=("Note: " + " ".join(notes)) if notes else "",
                     groups=[(k, 3) for k in tables], short_header=["Claim", "Paper"]
                     + ["ours", "95 % CI", "verdict"] * len(tables))


def agreement_with_references(stores: dict[str, Path], runs: dict[str, pd.DataFrame],
                              references: dict[str, Path]) -> pd.DataFrame:
    """:func:`report.agreement.agreement` of each study's store (its ``runs``, already
    loaded) with its reference store (the labels both dicts have), one frame with a
    leading ``study`` column."""
    frames = []
    for k, ref in references.items():
        if k not in stores or Path(ref).resolve() == Path(stores[k]).resolve():
            continue
        a = agreement(runs[k], store_machines(stores[k]), load_runs(ref, None)[0],
                      store_machines(ref))
        frames.append(a.assign(study=k))
    if not frames:
        return pd.DataFrame(columns=["study", *AGREEMENT_COLUMNS])
    return pd.concat(frames, ignore_index=True)[["study", *AGREEMENT_COLUMNS]]


def agreement_text_table(a: pd.DataFrame) -> TextTable:
    header = ["Study", "Experiment", "Configuration", "Runs", "Mode", "Verdict", "What differs"]
    rows = [[str(r["study"]), str(r["experiment"]), str(r["configuration"]), str(r["n"]),
             str(r["mode"]), str(r["verdict"]), str(r["differences"] or "–")]
            for _, r in a.iterrows()]
    return TextTable(title="", header=header, rows=rows, short_header=list(header))


def agreement_lines(a: pd.DataFrame) -> list[str]:
    """One line per study: how many of its cells agree with the reference, and how."""
    out = []
    for k, g in a.groupby("study", sort=False):
        ok = int(g["verdict"].isin(["bit-identical", "agrees"]).sum())
        how = ("bit for bit (same CPU)" if (g["mode"] == "same CPU").all()
               else "statistically (another CPU: designs are bit-identical only on the CPU "
                    "that made them)")
        bad = ", ".join(f"{r.experiment} {r.configuration} ({r.differences})"
                        for r in g.itertuples() if r.verdict not in ("bit-identical", "agrees"))
        out.append(f"{k}: {ok} of {len(g)} cells agree with the committed reference {how}"
                   + (f"; differ: {bad}" if bad else "") + ".")
    return out


def build_comparison(stores: dict[str, Path], reports: dict[str, Path], out_dir: Path, *,
                     objectives: dict[str, str] | None = None,
                     references: dict[str, Path] | None = None, n_resamples: int = 2000,
                     seed: int = 0) -> dict[str, Any]:
    """Write ``report.md``, ``index.html`` and ``verdict.{csv,md,tex}`` setting the studies
    of ``stores`` side by side (labels are the dict keys); ``reports`` are the full
    reports to link; ``objectives`` (label -> the study's objective) adds the Eq. 2 note
    to the verdicts of a study of Eq. 2 as printed; ``references`` (label -> committed
    reference store) adds ``agreement.csv`` and its section (:mod:`report.agreement`).

    Built in a temporary folder that replaces ``out_dir`` whole when complete
    (:func:`report.atomic.building`); the links to ``reports`` are relative to ``out_dir``.
    """
    out_dir = Path(out_dir)
    runs = {k: load_runs(p, None)[0] for k, p in stores.items()}
    agree = agreement_with_references(stores, runs, references or {})
    with building(out_dir, keep=list(stores.values())) as tmp:
        info = _write_comparison(runs, reports, tmp, out_dir, objectives=objectives or {},
                                 agree=agree, n_resamples=n_resamples, seed=seed)
    return relocate(info, tmp, out_dir)


def _write_comparison(runs: dict[str, pd.DataFrame], reports: dict[str, Path], tmp: Path,
                      out_dir: Path, *, objectives: dict[str, str], agree: pd.DataFrame,
                      n_resamples: int, seed: int) -> dict[str, Any]:
    """The body of :func:`build_comparison`: files written into ``tmp``, links relative to
    ``out_dir`` (where ``tmp`` is moved)."""
    verdicts = {k: verdict_table(r, objective=objectives.get(k), n_resamples=n_resamples,
                                 seed=seed) for k, r in runs.items()}
    verdicts = {k: v for k, v in verdicts.items() if not v.empty}
    v_block, v_lines = None, []
    if verdicts:
        v_block = verdicts_side_by_side(verdicts)
        v_long = pd.concat([v.assign(study=k) for k, v in verdicts.items()], ignore_index=True)
        write_table(v_long[["study", *COLUMNS]], [v_block], tmp, "verdict",
                    title="Verdicts: what each study reproduced")
        v_lines = [f"{k}: {verdict_summary(verdict_counts(v))}" for k, v in verdicts.items()]
    a_block, a_lines = None, []
    if not agree.empty:
        a_block, a_lines = agreement_text_table(agree), agreement_lines(agree)
        write_table(agree, [a_block], tmp, "agreement",
                    title="Agreement with the committed reference")
    t2 = {k: table2(r, n_resamples=n_resamples, seed=seed) for k, r in runs.items()}
    t3 = {k: table3(r, n_resamples=n_resamples, seed=seed) for k, r in runs.items()}
    b2, b3 = side_by_side(t2), side_by_side(t3)
    ranks = {}
    for k, r in runs.items():
        base = baseline_runs(r)
        base = base[base["experiment"].isin(["exp1", "exp2", "exp3"])]
        if has_quality(base):
            ranks[k] = ranking_text_table(quality_ranking(base, n_resamples=n_resamples,
                                                          seed=seed), title=k)
    refs = {k: reference_summary(r) for k, r in runs.items()}
    generated = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    title = "IDTO study: the paper reproduced, claim by claim"
    intro = (f"Tables 2 and 3 of {PAPER_CITATION}, reproduced {len(runs)} times: "
             + ", ".join(f"'{k}' ({len(r)} runs)" for k, r in runs.items())
             + ". Each cell is ours for one study, then the paper's figure. Eq. 2 as "
             "printed integrates a logarithm that is negative and rewards long flights; "
             "the fuel objective is its units-consistent reading; 'fmincon' runs the "
             "paper's configurations under the reading of fmincon's settings that the "
             "fingerprint chose by evidence (docs/results.md).")
    ref_text = "; ".join(
        f"{k}: " + ", ".join(f"{experiment_label(e)} F* = {f:.7g} "
                             f"(t_f {format_number(tf)} s)" for e, (f, tf) in sorted(v.items()))
        for k, v in refs.items() if v)
    links = [(k, Path(p)) for k, p in reports.items()]
    md = [f"# {title}", "", intro, "", CELLS_NOTE, ""]
    if ref_text:
        md += [f"Reference optima (best known): {ref_text}.", ""]
    md += ["Full reports: " + ", ".join(f"[{k}]({_rel(p, out_dir)}/report.md)"
                                        for k, p in links), ""]
    if v_block is not None:
        md += ["## Verdicts: what each study reproduced", ""] + [f"- {t}" for t in v_lines]
        md += ["", to_markdown(v_block)]  # with its caption, the Eq. 2 note
    if a_block is not None:
        md += ["## Agreement with the committed reference", ""] + [f"- {t}" for t in a_lines]
        md += ["", "Rule: docs/results.md, \"Agreement across CPUs\".", "",
               to_markdown(a_block)]
    md += ["## Table 2 side by side", "", to_markdown(b2) if b2 else "_No runs._\n",
           "## Table 3 side by side", "", to_markdown(b3) if b3 else "_No runs._\n"]
    if ranks:
        md += ["## Configurations ranked by time to quality (Exp 1–3)", ""]
        md += [to_markdown(list(ranks.values()))]
    (tmp / "report.md").write_text("\n".join(md), encoding="utf-8")
    esc = html.escape
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{esc(title)}"
             "</title><style>body{font-family:sans-serif;max-width:1500px;margin:24px auto;"
             "padding:0 20px}table.results{border-collapse:collapse;font-size:13px}"
             "table.results td,table.results th{border:1px solid #ccc;padding:3px 7px}"
             "table.results td{text-align:right}</style></head><body>",
             f"<h1>{esc(title)}</h1><p>{esc(intro)}</p><p>{esc(CELLS_NOTE)}</p>"]
    if ref_text:
        parts.append(f"<p>Reference optima (best known): {esc(ref_text)}.</p>")
    parts.append("<p>Full reports: " + ", ".join(
        f"<a href='{esc(_rel(p, out_dir))}/index.html'>{esc(k)}</a>" for k, p in links) + "</p>")
    if v_block is not None:
        parts += ["<h2>Verdicts: what each study reproduced</h2><ul>"
                  + "".join(f"<li>{esc(t)}</li>" for t in v_lines) + "</ul>",
                  to_html(v_block)]
        parts += [f"<p>{esc(v_block.caption)}</p>"] if v_block.caption else []
    if a_block is not None:
        parts += ["<h2>Agreement with the committed reference</h2><ul>"
                  + "".join(f"<li>{esc(t)}</li>" for t in a_lines) + "</ul>", to_html(a_block)]
    parts += ["<h2>Table 2 side by side</h2>", to_html(b2) if b2 else "<p>No runs.</p>",
              "<h2>Table 3 side by side</h2>", to_html(b3) if b3 else "<p>No runs.</p>"]
    if ranks:
        parts += ["<h2>Configurations ranked by time to quality (Exp 1–3)</h2>",
                  to_html(list(ranks.values()))]
    parts.append(f"<p>Generated {esc(generated)}.</p></body></html>")
    (tmp / "index.html").write_text("\n".join(parts), encoding="utf-8")
    return {"markdown": tmp / "report.md", "html": tmp / "index.html",
            "table2": t2, "table3": t3, "verdicts": verdicts, "agreement": agree}


def _rel(target: Path, base: Path) -> str:
    return os.path.relpath(Path(target).resolve(), Path(base).resolve())
