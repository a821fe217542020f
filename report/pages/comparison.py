"""One report that sets studies side by side (``idto-study reproduce``: Eq. 2 as printed
and the fuel objective, the paper presets under the fingerprint's reading of fmincon),
with the paper's figures beside them.

It reads the results stores only (as every report does) and links the full reports;
each cell of its tables is a number of one of those stores or of the paper.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import pandas as pd

from idto_study.report.pages.provenance import report_provenance
from idto_study.report.pages.publish import publish
from idto_study.report.pages.study import reference_summary
from idto_study.report.stats.agreement import AGREEMENT_COLUMNS, agreement
from idto_study.report.stats.numbers import as_printed, interval, sig3
from idto_study.report.stats.quality import has_quality, quality_ranking
from idto_study.report.stats.summaries import table2, table2_runs, table3
from idto_study.report.stats.verdicts import COLUMNS, NOTE_SEP, verdict_table
from idto_study.report.stores.paper import PAPER_CITATION
from idto_study.report.stores.read import load_runs, store_machines
from idto_study.report.stores.runs import PAPER_CONFIGURATIONS, experiment_label, experiments_title, missing
from idto_study.report.text.page import Page, Section, sibling_links
from idto_study.report.text.paper_tables import CELLS, HEADERS, cell
from idto_study.report.text.sentences import replanning_claim
from idto_study.report.text.tables import (
    TextTable,
    group_title,
    ranking_text_table,
)
from idto_study.report.text.verdict_text import causes_text_table, verdict_changes, verdict_headline
from idto_study.report.text.writers import write_table

__all__ = ["side_by_side", "verdicts_side_by_side", "build_comparison"]


#: The metrics set side by side, per table.
SIDE_METRICS = {"experiment": ("success_rate_pct", "t_calc_mean_s", "nfval_mean", "t_f_mean_s",
                               "suitability_pct", "within_1pct_pct"),
                "group": ("n_trajectories", "success_rate_pct", "t_calc_mean_s", "nfval_mean",
                          "t_calc_rel_diff_pct", "nfval_rel_diff_pct")}


def side_by_side(longs: dict[str, pd.DataFrame], *, paper: bool = True) -> list[TextTable]:
    """One table per experiment (or Exp 4 group): per paper configuration one row per
    study, then the paper's; metrics as columns (:data:`SIDE_METRICS`), cells "value
    [low, high]" as in each study's own tables."""
    first = next(iter(longs.values()))
    if first.empty:
        return []
    outer = "experiment" if "experiment" in first.columns else "group"
    metrics = SIDE_METRICS[outer]
    header = ["Configuration", "Source"] + [HEADERS[m] for m in metrics]
    blocks = []
    keys = list(dict.fromkeys(k for lg in longs.values() if not lg.empty for k in lg[outer]))
    for o in keys:
        rows = []
        for c in PAPER_CONFIGURATIONS:
            paper_row: dict[str, str] = {}
            for name, lg in longs.items():
                sub = lg[(lg[outer] == o) & (lg["configuration"] == c)] if not lg.empty else lg
                if not len(sub):
                    continue
                sub = sub.set_index("metric")
                rows.append([f"{c} ({PAPER_CONFIGURATIONS[c]})", name] + [
                    cell(sub.loc[m], m) if m in sub.index else "–" for m in metrics])
                for m in metrics:
                    if m in sub.index and not missing(sub.loc[m, "paper"]):
                        paper_row.setdefault(m, as_printed(sub.loc[m, "paper"],
                                                              m == "n_trajectories"))
            if paper and paper_row:
                rows.append([f"{c} ({PAPER_CONFIGURATIONS[c]})", "paper"]
                            + [paper_row.get(m, "–") for m in metrics])
        if rows:
            title = experiment_label(o) if outer == "experiment" else group_title(o)
            blocks.append(TextTable(title=title, header=header, rows=rows,
                                    short_header=list(header), caption=CELLS))
    return blocks


def verdicts_side_by_side(tables: dict[str, pd.DataFrame]) -> TextTable:
    """One row a claim: each study's paper figure (an order claim's rival is the study's
    own closest one), ours [95 % CI] and verdict (with the held-out verdict where it
    differs)."""
    first = next(iter(tables.values()))
    header = ["Claim"]
    for k in tables:
        header += [f"{k}: paper", f"{k}: ours [95 % CI]", f"{k}: verdict"]
    by = {k: t.set_index("claim_id") for k, t in tables.items()}
    rows = []
    for _, r in first.iterrows():
        row = [f"{r['claim']} ({r['claim_id']})"]
        for k in tables:
            if r["claim_id"] not in by[k].index:
                row += ["", "", ""]
                continue
            o = by[k].loc[r["claim_id"]]
            held = str(o.get("verdict_heldout", ""))
            row += [as_printed(o["paper_value"]),
                    f"{sig3(o['our_value'])} {interval(o['our_ci_low'], o['our_ci_high'])}".strip(),
                    str(o["verdict"]) + (f" (held out: {held})" if held and held != o["verdict"]
                                         else "")]
        rows.append(row)
    # a sentence every study's notes share is said once; the others are named by study
    said = {k: list(dict.fromkeys(p.strip() for n in t["note"] if n
                                  for p in n.split(NOTE_SEP)
                                  if p.strip() and not p.strip().startswith("closest rival")))
            for k, t in tables.items()}
    common = set.intersection(*(set(v) for v in said.values())) if said else set()
    parts = [p for p in next(iter(said.values()), []) if p in common]
    parts += [f"{k}: {p}" for k, v in said.items() for p in v if p not in common]
    return TextTable(title="", header=header, rows=rows, short_header=list(header),
                     caption=("Note: " + ". ".join(parts) + ".") if parts else "")


def agreement_with_references(stores: dict[str, Path], runs: dict[str, pd.DataFrame],
                              references: dict[str, Path]) -> pd.DataFrame:
    """:func:`report.stats.agreement.agreement` of each study's store (its ``runs``, already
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


def agreement_lines(a: pd.DataFrame, against: str = "the committed reference") -> list[str]:
    """One line per study: how many of its cells agree with the reference (``against``
    names it), and how."""
    out = []
    for k, g in a.groupby("study", sort=False):
        ok = int(g["verdict"].isin(["bit-identical", "agrees"]).sum())
        how = ("bit for bit (same CPU)" if (g["mode"] == "same CPU").all()
               else "statistically (another CPU: designs are bit-identical only on the CPU "
                    "that made them)")
        bad = ", ".join(f"{r.experiment} {r.configuration} ({r.differences})"
                        for r in g.itertuples() if r.verdict not in ("bit-identical", "agrees"))
        out.append(f"{k}: {ok} of {len(g)} cells agree with {against} {how}"
                   + (f"; differ: {bad}" if bad else "") + ".")
    return out


def build_comparison(stores: dict[str, Path], reports: dict[str, Path], out_dir: Path, *,
                     objectives: dict[str, str] | None = None,
                     references: dict[str, Path] | None = None, n_resamples: int = 2000,
                     seed: int = 0, force: bool = False,
                     heldouts: dict[str, Path] | None = None,
                     reference_heldouts: dict[str, Path] | None = None) -> dict[str, Any]:
    """Write ``report.md``, ``index.html`` and ``verdict.{csv,md,tex}`` setting the studies
    of ``stores`` side by side (labels are the dict keys); ``reports`` are the full
    reports to link; ``objectives`` (label -> the study's objective) adds the Eq. 2 note
    to the verdicts of a study of Eq. 2 as printed; ``references`` (label -> committed
    reference store) adds ``agreement.csv`` and its section (:mod:`report.stats.agreement`), and
    the claims whose verdict differs from the reference's; ``heldouts`` and
    ``reference_heldouts`` (label -> a held-out store) judge each verdict there too.

    Built in a temporary folder that replaces ``out_dir`` whole when complete
    (:func:`report.atomic.building`); the links to ``reports`` are relative to ``out_dir``.
    """
    out_dir = Path(out_dir)
    started = time.perf_counter()
    runs = {k: load_runs(p, None)[0] for k, p in stores.items()}
    held = {k: load_runs(p, None)[0] for k, p in (heldouts or {}).items()}
    agree = agreement_with_references(stores, runs, references or {})
    objectives = objectives or {}
    ref_verdicts = {}
    for k, ref in (references or {}).items():
        if k in stores and Path(ref).resolve() != Path(stores[k]).resolve():
            rh = (reference_heldouts or {}).get(k)
            ref_verdicts[k] = verdict_table(
                load_runs(ref, None)[0], objective=objectives.get(k),
                heldout=load_runs(rh, None)[0] if rh is not None else None,
                n_resamples=n_resamples, seed=seed)
    return publish(out_dir, lambda tmp: _write_comparison(
        runs, reports, tmp, out_dir, objectives=objectives, agree=agree,
        n_resamples=n_resamples, seed=seed, started=started, heldouts=held,
        ref_verdicts=ref_verdicts), keep=list(stores.values()), force=force)


def _write_comparison(runs: dict[str, pd.DataFrame], reports: dict[str, Path], tmp: Path,
                      out_dir: Path, *, objectives: dict[str, str], agree: pd.DataFrame,
                      n_resamples: int, seed: int, started: float,
                      heldouts: dict[str, pd.DataFrame],
                      ref_verdicts: dict[str, pd.DataFrame]) -> dict[str, Any]:
    """The body of :func:`build_comparison`: files written into ``tmp``, links relative to
    ``out_dir`` (where ``tmp`` is moved)."""
    verdicts = {k: verdict_table(r, objective=objectives.get(k), heldout=heldouts.get(k),
                                 n_resamples=n_resamples, seed=seed) for k, r in runs.items()}
    verdicts = {k: v for k, v in verdicts.items() if not v.empty}
    v_block, v_lines = None, []
    if verdicts:
        v_block = verdicts_side_by_side(verdicts)
        v_long = pd.concat([v.assign(study=k) for k, v in verdicts.items()], ignore_index=True)
        write_table(v_long[["study", *COLUMNS]], [v_block], tmp, "verdict",
                    title="Verdicts: what each study reproduced")
        v_lines = [f"{k}: " + " ".join(verdict_headline(v)) for k, v in verdicts.items()]
    c_blocks = []
    for k, v in verdicts.items():
        block = causes_text_table(v)
        if block is not None:
            block.title = f"Causes: {k}"
            c_blocks.append(block)
    vd_lines = [f"{k}: " + line for k, v in verdicts.items() if k in ref_verdicts
                and not ref_verdicts[k].empty for line in verdict_changes(v, ref_verdicts[k])]
    a_block, a_lines = None, []
    if not agree.empty:
        a_block, a_lines = agreement_text_table(agree), agreement_lines(agree)
        write_table(agree, [a_block], tmp, "agreement",
                    title="Agreement with the committed reference")
    t2 = {k: table2(r, n_resamples=n_resamples, seed=seed) for k, r in runs.items()}
    t3 = {k: table3(r, n_resamples=n_resamples, seed=seed) for k, r in runs.items()}
    b2, b3 = side_by_side(t2), side_by_side(t3)
    ranks, ranked = [], {}
    for k, r in runs.items():
        base = table2_runs(r)
        if has_quality(base):
            ranked.update(dict.fromkeys(t2[k]["experiment"]))
            ranks.append(ranking_text_table(quality_ranking(base, n_resamples=n_resamples,
                                                            seed=seed), title=k))
    refs = {k: reference_summary(r) for k, r in runs.items()}
    intro = (f"Tables 2 and 3 of {PAPER_CITATION}, reproduced {len(runs)} times: "
             + ", ".join(f"'{k}' ({len(r)} runs)" for k, r in runs.items())
             + ". Eq. 2 as printed integrates a logarithm that is negative and rewards long "
             "flights; the fuel objective is its units-consistent reading. Both run the "
             "paper's configurations under the reading of fmincon's settings that the "
             "fingerprint chose by evidence (docs/results.md, 'Fingerprint').")
    ref_text = "; ".join(
        f"{k}: " + ", ".join(f"{experiment_label(e)} F* = {f:.7g} "
                             f"(t_f {as_printed(tf)} s)" for e, (f, tf) in sorted(v.items()))
        for k, v in refs.items() if v)
    page = Page("comparison", "IDTO study: the paper reproduced, claim by claim", intro,
                _summary(verdicts, agree))
    page.sections += [
        Section("Verdicts, claim by claim", tables=[v_block] if v_block else [],
                bullets=v_lines),
        Section("Causes", tables=c_blocks),
        Section("Verdicts against the committed reference", bullets=vd_lines),
        Section("Agreement with the committed reference", tables=[a_block] if a_block else [],
                bullets=a_lines, paragraphs=["Rule: docs/results.md, \"Agreement across "
                                             "CPUs\"."] if a_block else []),
        Section("Table 2 side by side", tables=b2),
        Section("Table 3 side by side", tables=b3),
        Section(f"Configurations ranked by time to quality ({experiments_title(ranked)})",
                tables=ranks),
        Section("Reference optima", role="notes",
                paragraphs=[f"Best known, as stored with the runs: {ref_text}."] if ref_text
                else [])]
    # The full reports first: each study's own page, then this page's files.
    page.links = [(k, f"{_rel(p, out_dir)}/index.html") for k, p in reports.items()] \
        + sibling_links(tmp, [p.name for p in tmp.iterdir()])
    page.provenance = report_provenance(
        [e for r in runs.values() for e in r.attrs.get("environments", [])], None, started)
    md, html_page = page.write(tmp)
    return {"markdown": md, "html": html_page,
            "table2": t2, "table3": t3, "verdicts": verdicts, "agreement": agree}


def _summary(verdicts: dict[str, pd.DataFrame], agree: pd.DataFrame) -> list[str]:
    """The verdict of the side-by-side page: each study's counts and its replanning claim
    for IP, and the agreement with the committed reference."""
    out = []
    for k, v in verdicts.items():
        text = verdict_headline(v)[0]
        out.append(f"{k}: {text[:1].lower()}{text[1:]}")
    for k, v in verdicts.items():
        r = v.set_index("claim_id")
        if "t3_replan_ip_nfval" in r.index and r.loc["t3_replan_ip_nfval",
                                                      "verdict"] != "not testable":
            out.append(replanning_claim(f"{k}: replanning, IP's mean nFval",
                                        r.loc["t3_replan_ip_nfval"]))
    if not agree.empty:
        ok = int(agree["verdict"].isin(["bit-identical", "agrees"]).sum())
        out.append(f"Against the committed reference runs, {ok} of {len(agree)} cells agree "
                   "(section \"Agreement with the committed reference\").")
    return out[:7]


def _rel(target: Path, base: Path) -> str:
    return os.path.relpath(Path(target).resolve(), Path(base).resolve())
