"""Build the study report from a results store: tables, figures, ``index.html``, ``report.md``.

Called by ``idto-study report STUDY`` (which hands over the study's problem file and the
reference optima); the report reads only the store's logged records.
:func:`build_report` never fails because an experiment, a configuration or every
success is missing: tables omit what has no runs, NaN cells read "–", and the
figures say "no data".
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from idto_study.formulations.problem import ProblemFile
from idto_study.formulations.quality import IMPROVEMENT_TOL, ReferenceOptima
from idto_study.report.figures import study as study_figures
from idto_study.report.figures.added import registered_caption
from idto_study.report.figures.captions import CAPTIONS, caption
from idto_study.report.figures.quality import make_quality_figures
from idto_study.report.pages.ablation import write_findings
from idto_study.report.pages.fingerprint import FINGERPRINT_INTRO, write_fingerprint
from idto_study.report.pages.provenance import report_provenance
from idto_study.report.pages.publish import publish
from idto_study.report.stats.numbers import as_printed
from idto_study.report.stats.quality import has_quality, quality_ranking
from idto_study.report.stats.summaries import (
    MIN_INTERVAL_RUNS,
    REFERENCE_GROUP,
    RUN_RATE_METRICS,
    ablation_table,
    table2,
    table2_runs,
    table3,
)
from idto_study.report.stats.verdicts import verdict_table
from idto_study.report.stores.paper import PAPER_CITATION
from idto_study.report.stores.read import load_runs
from idto_study.report.stores.runs import (
    PAPER_CONFIGURATIONS,
    PAPER_EXPERIMENTS,
    PAPER_TABLE2_EXPERIMENTS,
    REPLANNING_EXPERIMENT,
    STUDY_ORDER,
    baseline_runs,
    experiment_label,
    experiment_order,
    experiments_title,
    missing,
)
from idto_study.report.text.fingerprint import fingerprint_findings
from idto_study.report.text.page import Figure, Page, Section, sibling_links
from idto_study.report.text.paper_tables import table_name, themed_tables
from idto_study.report.text.screen import headline_findings
from idto_study.report.text.sentences import beside_paper, order_claim, replanning_claim
from idto_study.report.text.tables import (
    ablation_text_table,
    ranking_text_table,
)
from idto_study.report.text.verdict_text import causes_text_table, verdict_headline, verdict_text_table
from idto_study.report.text.writers import write_table

__all__ = ["build_report", "differences", "paper_summary", "CAUSES_PARAGRAPH"]

#: The fixed explanation of why our figures differ from the paper's.
CAUSES_PARAGRAPH = (
    "Main causes of the differences. (1) Solver: the paper's gradient stage is MATLAB's "
    "fmincon (interior point); ours is Ipopt (through Drake), with fmincon's settings "
    "mapped onto Ipopt's under the reading the fingerprint chose by evidence (forward "
    "differences, each perturbation counted as an evaluation as in the paper; the "
    "first-order optimality tolerance absolute; fmincon's relative step tolerance "
    "emulated in our evaluator; the constraint tolerance absolute, as our judge), so "
    "iterations, stopping points and success rates still differ. (2) Other planners: "
    "the fast, converged and real-time presets use exact analytic gradients, where one "
    "value-and-gradient evaluation counts once, so their nFval are not the paper's "
    "kind. (3) Objective as printed: "
    "Eq. 2's ln integrand rewards long, "
    "low-thrust flights, which pushes the optimisers towards larger t_f (up to its 60 s "
    "bound) and keeps a gradient solver improving until its evaluation budget runs out; "
    "this shifts t_f and, through t_calc < t_f, the suitability, and makes the optimum "
    "depend on how far each solver gets along that direction (the paper-fuel study "
    "repeats everything with the units-consistent fuel objective). (4) Machine and language: "
    "the paper ran MATLAB on an "
    "Intel Core i7-5600U laptop; we run compiled, vectorised model code with Python drivers "
    "on the machine named in the header, so absolute times are not comparable one to one "
    "and the speed-up ratios mix all four effects."
)


# --------------------------------------------------------------------------- differences
def reference_summary(runs: pd.DataFrame) -> dict[str, tuple[float, float]]:
    """(F*, t_f of F*) per experiment, as the runner stored them with each run."""
    out: dict[str, tuple[float, float]] = {}
    if "reference_objective" not in runs.columns:
        return out
    for e, g in runs.groupby("experiment"):
        f = pd.to_numeric(g["reference_objective"], errors="coerce").dropna()
        tf = pd.to_numeric(g.get("reference_t_f", pd.Series(dtype=float)), errors="coerce")
        tf = tf.dropna()
        if len(f):
            out[str(e)] = (float(f.iloc[0]), float(tf.iloc[0]) if len(tf) else math.nan)
    return out


def _quality_text(refs: dict[str, tuple[float, float]]) -> str:
    """The report's sentence on the reference optima it measures gaps against."""
    if not refs:
        return ""
    items = "; ".join(f"{experiment_label(e)}: F* = {f:.7g} at t_f = "
                      f"{as_printed(tf)} s" for e, (f, tf) in sorted(refs.items()))
    return ("Reference optima (best known feasible designs from study/data/optima.json, found by "
            "a documented multistart and certified locally; not proven global), as stored "
            f"with the runs: {items}.")


def _estimate(sub: pd.DataFrame, metric: str) -> tuple[tuple[float, float, float], float] | None:
    r = sub[sub["metric"] == metric]
    if not len(r):
        return None
    r = r.iloc[0]
    n = r["n_runs"] if metric in RUN_RATE_METRICS else r["n_success"]
    lo, hi = (r["lo"], r["hi"]) if n >= MIN_INTERVAL_RUNS else (math.nan, math.nan)
    return (float(r["ours"]), float(lo), float(hi)), float(r["paper"])


#: (metric, words, unit) of each figure a "beside the paper" sentence compares.
_BESIDE = (("success_rate_pct", "success", " %"), ("t_calc_mean_s", "t_calc μ", " s"),
           ("nfval_mean", "nFval μ", ""), ("t_f_mean_s", "t_f μ", " s"),
           ("suitability_pct", "suitability", " %"))


def differences(t2: pd.DataFrame, t3: pd.DataFrame) -> list[str]:
    """One sentence per experiment (or Exp 4 group) x paper configuration: each of its
    figures beside the paper's, inside our 95 % interval or above or below it
    (:func:`report.text.sentences.beside_paper`).

    Returns
    -------
    list of str
        Markdown-free sentences (may be empty).
    """
    notes: list[str] = []
    for key, long, title in (("experiment", t2, experiment_label),
                             ("group", t3, lambda g: "Exp 3 Hybrid reference"
                              if g == REFERENCE_GROUP else f"Exp 4 {g}")):
        if long.empty:
            continue
        for (o, c), sub in long.groupby([key, "configuration"], sort=False):
            if not sub["paper"].notna().any():
                continue
            parts = []
            for metric, words, unit in _BESIDE:
                e = _estimate(sub, metric)
                if e is not None and not missing(e[1]) and not missing(e[0][0]):
                    parts.append(beside_paper(words, e[0], e[1], unit).rstrip("."))
            n_runs, n_ok = int(sub["n_runs"].iloc[0]), int(sub["n_success"].iloc[0])
            notes.append(f"{title(o)}, {c} (paper: {PAPER_CONFIGURATIONS.get(c, c)}; "
                         f"{n_ok}/{n_runs} successful): "
                         + ("; ".join(parts) if parts else "no figure of ours to compare")
                         + ".")
    return notes


def paper_summary(verdicts: pd.DataFrame, t2: pd.DataFrame, rank: pd.DataFrame | None
                  ) -> list[str]:
    """The verdict that opens a paper-like page: at most seven sentences, each made by
    :mod:`report.text.sentences` from a table on the page."""
    out = []
    if not verdicts.empty:
        out += verdict_headline(verdicts)[:2]
        v = verdicts.set_index("claim_id")
        for cid, words in (("t3_replan_ip_nfval", "Replanning (Exp 4 against Exp 3), IP's "
                                                  "mean nFval"),
                           ("t3_replan_hybrid_nfval", "Replanning, the hybrid's mean nFval")):
            if cid in v.index and v.loc[cid, "verdict"] != "not testable" and len(out) < 4:
                out.append(replanning_claim(words, v.loc[cid]))
    span = experiments_title(dict.fromkeys(t2["experiment"]))
    if not t2.empty:
        # The paper's headline experiment, where its Table 2 has figures to set beside ours.
        e3 = t2[(t2["experiment"] == "exp3") & (t2["metric"] == "t_calc_mean_s")]
        e3 = e3[e3["n_success"] >= MIN_INTERVAL_RUNS]
        if len(e3) > 1:
            out.append("Exp 3: " + order_claim(
                {r["configuration"]: (r["ours"], r["lo"], r["hi"]) for _, r in e3.iterrows()},
                "mean t_calc", " s", lower_is_better=True, best_word="fastest")[:-1]
                + f" (table \"{table_name(t2, table='2')}: speed\").")
        ip = t2[(t2["experiment"] == "exp3") & (t2["configuration"] == "paper-ip")]
        e = _estimate(ip, "success_rate_pct")
        if e is not None and not missing(e[1]):
            out.append("Exp 3, " + beside_paper("IP's success", e[0], e[1], " %"))
    if rank is not None and len(rank) > 1:
        out.append(f"{span}: " + order_claim(
            {r["configuration"]: (r["within_pct"], r["within_lo_pct"], r["within_hi_pct"])
             for _, r in rank.iterrows()}, "the share of runs within 1 % of F*", " %",
            lower_is_better=False, best_word="most reliable")[:-1]
            + f" (section \"Ranked by time to quality ({span})\").")
    return out[:7]


def _data_notes(runs: pd.DataFrame, t2: pd.DataFrame, t3: pd.DataFrame) -> list[str]:
    notes = []
    present = set(runs["experiment"].dropna())
    # What the store should hold: the study's experiments when the caller named them, else
    # the paper's where it holds some of them (their Table 2 and 3 columns go missing);
    # a study of other experiments expects nothing of the paper's.
    study = runs.attrs.get(STUDY_ORDER)
    expected = list(study) if study is not None else (
        list(PAPER_EXPERIMENTS) if present & set(PAPER_EXPERIMENTS) else [])
    for e in expected:
        if e not in present:
            notes.append(f"{experiment_label(e)} has no runs in the store; its columns are "
                         "omitted.")
    base = baseline_runs(runs)
    for e in PAPER_TABLE2_EXPERIMENTS:  # the experiments the paper gives figures for
        have = set(base.loc[base["experiment"] == e, "configuration"].dropna())
        if have:
            missing = [c for c in PAPER_CONFIGURATIONS if c not in have]
            if missing:
                notes.append(f"{experiment_label(e)}: no runs of {', '.join(missing)}.")
    others = sorted(set(base["configuration"].dropna()) - set(PAPER_CONFIGURATIONS))
    if others:
        notes.append("Configurations without a paper counterpart (paper column omitted): "
                     + ", ".join(others) + ".")
    if "config_hash" in base.columns:
        for (e, c), g in base.groupby(["experiment", "configuration"], sort=False):
            k = g["config_hash"].dropna().nunique()
            if k > 1:
                notes.append(f"{experiment_label(e)}, {c}: runs made with {k} different "
                             "inputs (problem or preset) are pooled.")
    n_abl = int((runs["ablation"] != "").sum())
    if n_abl:
        notes.append(f"{n_abl} ablation run{'' if n_abl == 1 else 's'} excluded from "
                     "Tables 2 and 3 and summarised separately.")
    if runs.attrs.get("quality_refreshed"):
        notes.append(f"{runs.attrs['quality_refreshed']} runs' gaps were re-derived from their "
                     "logged objectives against the current reference optima (the reference "
                     "of their problem changed after they ran).")
    if "gap" in runs.columns:
        gaps = pd.to_numeric(runs["gap"], errors="coerce")
        no_ref = int(gaps.isna().sum())
        if no_ref:
            notes.append(f"{no_ref} run{'' if no_ref == 1 else 's'} without a reference "
                         "optimum for their problem (gap and quality rows are '–' there).")
        beat = runs[runs["success"] & (gaps < -IMPROVEMENT_TOL)]
        if len(beat):
            notes.append(f"{len(beat)} successful run{'' if len(beat) == 1 else 's'} beat "
                         f"the reference optimum by more than {IMPROVEMENT_TOL:g} (relative; "
                         f"best gap {as_printed(100 * gaps[beat.index].min())} %): the "
                         "reference is best known, not global; 'idto-study optima --adopt "
                         "STUDY' polishes, certifies and adopts such designs.")
    else:
        notes.append("The runs record no gap (made before solution quality was measured): "
                     "quality rows and figures are empty.")
    if REPLANNING_EXPERIMENT in present and t3.empty:
        notes.append("Exp 4 runs exist but none could be grouped; Table 3 is empty.")
    if len(runs) and not runs["success"].any():
        notes.append("No run succeeded: every per-success statistic is missing (–).")
    return notes


# --------------------------------------------------------------------------- build
def build_report(store_path: str | Path, out_dir: str | Path, *, study_name: str | None = None,
                 problem_file: ProblemFile | None = None,
                 optima: ReferenceOptima | None = None, seed: int = 0, n_resamples: int = 2000,
                 make_figures: bool = True, skip_damaged: bool = False,
                 force: bool = False,
                 experiments: Sequence[str] | None = None,
                 heldout_store: str | Path | None = None) -> dict[str, Any]:
    """Write the whole report of a results store into ``out_dir`` (``force``: replace a
    folder that is not a report this tool built, :func:`report.atomic.building`).

    Files: ``table2.{csv,md,tex}``, ``table3.{csv,md,tex}``, ``ablation.{csv,md,tex}``
    (only with ablation runs), the figures of :func:`report.figures.study.make_figures`
    (PNG and PDF), ``report.md`` and a self-contained ``index.html``.

    Parameters
    ----------
    store_path : str or Path
        SQLite results store (:class:`runners.engine.store.ResultStore`).
    out_dir : str or Path
        Output directory (created).
    study_name : str, optional
        Keep only this study's runs; also the report's title.
    problem_file : ProblemFile, optional
        The study's problem, to draw paths and spheres from the stored designs (without
        it the path figures say so).
    optima : ReferenceOptima, optional
        Current reference optima (see :func:`load_runs`).
    seed : int
        Seed of the bootstrap and of the trajectory sample.
    n_resamples : int
        Bootstrap resamples.
    make_figures : bool
        Skip the figures when False.
    experiments : sequence of str, optional
        The study's experiment names in study order: tables and figures follow it, and
        an experiment of it without runs is named in "About the data" (see
        :func:`load_runs`). Default: the experiments the store holds, ordered by name.
    heldout_store : str or Path, optional
        The store of the same configurations on held-out starts: each verdict is judged
        there too (``verdict_heldout``, ``stable``).

    Returns
    -------
    dict
        ``out_dir``, ``tables`` (name -> [csv, md, tex]), ``figures`` (paths),
        ``markdown``, ``html``, ``files`` (every path written), ``n_runs``,
        ``differences`` and ``data_notes`` (lists of str), ``table2``/``table3``
        (the long DataFrames) and ``verdicts`` (:func:`report.stats.verdicts.verdict_table`;
        written as ``verdict.{csv,md,tex}`` when the study has the paper's configurations).

    The report is built in a temporary folder next to ``out_dir`` and replaces it whole
    when complete (:func:`report.atomic.building`): a failing build leaves no
    half-written folder and a previous report as it was.
    """
    out = Path(out_dir)
    started = time.perf_counter()
    runs, env = load_runs(store_path, study_name, optima, skip_damaged=skip_damaged,
                          experiments=experiments)
    damaged = runs.attrs["damaged"]
    heldout = load_runs(heldout_store, None, optima)[0] if heldout_store is not None else None
    info = publish(out, lambda tmp: _write_report(
        runs, env, store_path, tmp, study_name=study_name, problem_file=problem_file,
        seed=seed, n_resamples=n_resamples, make_figures=make_figures, started=started,
        heldout=heldout), keep=[store_path], force=force)
    return dict(info, damaged=damaged)


#: What a page of each kind is about (its intro's first words).
PAPER_INTRO = f"Tables 2 and 3 of {PAPER_CITATION}"
_INTROS = {"ablation": "a screen of the paper's configurations, one factor at a time from a "
                       "base point",
           "fingerprint": FINGERPRINT_INTRO}


def _kind(runs: pd.DataFrame, fp: pd.DataFrame, found: dict[str, Any] | None) -> str:
    """The page template a store's runs call for (:data:`report.text.page.KINDS`)."""
    # A screen of paper-ip alone measures how close its settings come to the paper's IP.
    if not fp.empty and (runs["configuration"] == "paper-ip").all() \
            and (runs["ablation"] != "").all():
        return "fingerprint"
    if found is not None and baseline_runs(runs).empty:
        return "ablation"
    return "paper"


def _figures(paths: list[Path]) -> list[Figure]:
    # a built-in's or a factor's caption, else an added figure's own
    return [Figure(p, caption(p.stem) or registered_caption(p.stem, CAPTIONS))
            for p in paths if p.suffix == ".png"]


def _write_report(runs: pd.DataFrame, env: dict[str, Any], store_path: str | Path, out: Path, *,
                  study_name: str | None, problem_file: ProblemFile | None, seed: int,
                  n_resamples: int, make_figures: bool, started: float,
                  heldout: pd.DataFrame | None = None) -> dict[str, Any]:
    """The body of :func:`build_report`: every file written into ``out``."""
    objective = problem_file.model.objective if problem_file is not None else None
    t2 = table2(runs, n_resamples=n_resamples, seed=seed)
    t3 = table3(runs, n_resamples=n_resamples, seed=seed)
    blocks2, blocks3 = themed_tables(t2, table="2"), themed_tables(t3, table="3")
    tables = {}
    if blocks2:
        span2 = experiments_title(dict.fromkeys(t2["experiment"]))
        tables["table2"] = write_table(t2, blocks2, out, "table2", title=f"Table 2 — {span2}")
    if blocks3:
        tables["table3"] = write_table(t3, blocks3, out, "table3",
                                       title="Table 3 — Exp 4 (replanning)")
    abl = ablation_table(runs, n_resamples=n_resamples, seed=seed)
    abl_block = None
    if not abl.empty:
        abl_block = ablation_text_table(abl)
        tables["ablation"] = write_table(abl, [abl_block], out, "ablation",
                                         title="Ablation runs")
    verdicts = verdict_table(runs, objective=objective, heldout=heldout, n_resamples=n_resamples,
                             seed=seed)
    verdict_block = cause_block = None
    if not verdicts.empty:
        verdict_block = verdict_text_table(verdicts)
        cause_block = causes_text_table(verdicts)
        tables["verdict"] = write_table(verdicts, [verdict_block], out, "verdict",
                                        title="Verdicts: what this study reproduced")
    fp, fp_blocks, fp_files = write_fingerprint(runs, out)
    if fp_files:
        tables["ranking"] = fp_files
    q_runs = table2_runs(runs)
    span = experiments_title(experiment_order(q_runs))
    quality_block, rank = None, None
    if has_quality(q_runs):
        rank = quality_ranking(q_runs, n_resamples=n_resamples, seed=seed)
        quality_block = ranking_text_table(rank)
        tables["quality_ranking"] = write_table(
            rank, [quality_block], out, "quality_ranking",
            title=f"Configurations ranked by time to quality ({span})")
    found = write_findings(runs, out, title=study_name or Path(store_path).stem, seed=seed,
                           make_figures=make_figures)
    refs = reference_summary(runs)
    fig_paths: list[Path] = []
    if make_figures:
        fig_paths = study_figures.make_figures(runs, out, seed=seed, problem_file=problem_file)
        fig_paths += make_quality_figures(runs, out)
    notes = differences(t2, t3)
    data_notes = _data_notes(runs, t2, t3)
    kind = _kind(runs, fp, found)
    name = study_name or Path(store_path).stem
    page = Page(kind=kind, title=f"IDTO study report: {name}",
                intro=(f"{len(runs)} runs of {name}: {_INTROS.get(kind, PAPER_INTRO)}. "
                       f"{_quality_text(refs)}").strip(),
                summary=_summary(kind, verdicts, t2, rank, fp, found))
    page.sections += [
        Section("Verdicts, claim by claim", tables=[b for b in (verdict_block, cause_block) if b],
                paragraphs=verdict_headline(verdicts)),
        Section("The fingerprint", tables=fp_blocks),
        Section(f"Ranked by time to quality ({span})",
                tables=[quality_block] if quality_block else []),
        Section(table_name(t2, table="2"), tables=blocks2),
        Section("Table 3 (Exp 4, replanning)", tables=blocks3),
        Section("Ablation screen", tables=(found or {}).get("text_tables", [])
                + ([abl_block] if abl_block else []),
                paragraphs=[f"Every finding with its table and row: findings.md "
                            f"({len(found['findings'])} findings)."] if found else []),
        Section("Figures", role="figure", figures=_figures(fig_paths + (
            [p for p in found["files"] if p.suffix == ".png"] if found else []))),
        Section("Beside the paper, figure by figure", role="notes", bullets=notes),
        Section("Why our figures differ from the paper's", role="notes",
                paragraphs=[CAUSES_PARAGRAPH] if notes else []),
        Section("About the data", role="notes", bullets=data_notes)]
    if kind == "ablation":  # the screen's own tables before the fingerprint's
        page.sections.insert(1, page.sections.pop(5))
    written = sorted(p.name for p in out.iterdir())
    page.links = sibling_links(out, written)
    page.provenance = report_provenance(runs.attrs.get("environments") or [env], runs, started)
    md_path, html_path = page.write(out)
    files = [p for paths in tables.values() for p in paths] + fig_paths + [md_path, html_path]
    files += found["files"] if found is not None else []
    return {"out_dir": out, "tables": tables, "figures": fig_paths, "markdown": md_path,
            "html": html_path, "files": files, "n_runs": int(len(runs)),
            "differences": notes, "data_notes": data_notes, "table2": t2, "table3": t3,
            "verdicts": verdicts, "kind": kind, "summary": page.summary}


def _summary(kind: str, verdicts: pd.DataFrame, t2: pd.DataFrame, rank: pd.DataFrame | None,
             fp: pd.DataFrame, found: dict[str, Any] | None) -> list[str]:
    """The sentences that open the page: the verdict or the findings."""
    if kind == "fingerprint":
        return fingerprint_findings(fp)
    if kind == "ablation" and found is not None:
        return headline_findings(found["findings"])
    return paper_summary(verdicts, t2, rank)
