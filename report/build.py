"""Build the study report from a results store: tables, figures, ``index.html``, ``report.md``.

Called by ``idto-study report STUDY`` (which hands over the study's problem file and the
reference optima); the report reads only the store's logged records.
:func:`build_report` never fails because an experiment, a configuration or every
success is missing: tables omit what has no runs, NaN cells read "–", and the
figures say "no data".
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from formulations.problem import ProblemFile
from formulations.quality import IMPROVEMENT_TOL, ReferenceOptima
from report import figures as _fig
from report.atomic import building, relocate
from report.findings_report import write_findings
from report.fingerprint import fingerprint_ranking, paper_ip_figures
from report.layout import (
    ablation_text_table,
    fingerprint_beside_paper,
    fingerprint_text_table,
    format_number,
    ranking_text_table,
    report_blocks,
    verdict_summary,
    verdict_text_table,
)
from report.paper import PAPER_CITATION
from report.quality import has_quality, quality_ranking, refresh_quality
from report.quality_figures import make_quality_figures
from report.runs import PAPER_CONFIGURATIONS, baseline_runs, experiment_label, prepare_runs
from report.tables import REFERENCE_GROUP, ablation_table, table2, table3
from report.verdicts import verdict_counts, verdict_table
from report.writers import to_html, to_markdown, write_table
from runners.engine.codec import flatten
from runners.engine.store import ResultStore

__all__ = ["build_report", "load_runs", "differences", "environment_summary",
           "CAUSES_PARAGRAPH", "FIGURE_CAPTIONS"]

#: The fixed explanation of why our figures differ from the paper's.
CAUSES_PARAGRAPH = (
    "Main causes of the differences. (1) Solver: the paper's gradient stage is MATLAB's "
    "fmincon (interior point); ours is Ipopt (through Drake), with fmincon's tolerances "
    "mapped onto Ipopt's as closely as they go (the first-order optimality tolerance "
    "relative to the objective gradient at the start, as fmincon's; the constraint "
    "tolerance absolute, as our judge; fmincon's step tolerance has no Ipopt "
    "equivalent), so iterations, stopping points and success rates differ. (2) Gradients: "
    "the paper let fmincon use forward finite differences, each perturbation counting as "
    "an objective evaluation; we use exact analytic gradients, where one value-and-gradient "
    "evaluation counts once, so an nFval of ours buys about 8 of the paper's (one value "
    "and 7 perturbations) and the search takes different steps. (3) Objective as printed: "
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

#: How to read a table cell.
CELLS_NOTE = ("Cells: ours, its 95 % interval (Wilson for rates, BCa bootstrap for means and "
              "medians; not printed for fewer than 10 runs, where it would only restate the "
              "extremes) and the paper's figure. Statistics other than the rates are over "
              "successful runs; CV uses ddof = 1. Gap = (F - F*) / |F*| against the "
              "reference optimum F*; \"within 1 %\" = feasible and gap <= 1 %, over all "
              "runs. “–”: no data.")

#: Captions of the figures, by file stem.
FIGURE_CAPTIONS: dict[str, str] = {
    "fig1_trajectories": "Fig. 1 analogue: ten randomly chosen (seeded) successful "
                         "trajectories per experiment; spheres drawn to scale, equal axis "
                         "scaling, altitude up; circle = start, square = end.",
    "fig_tcalc_nfval": "Planning time t_calc and model evaluations nFval per configuration "
                       "(log scale; boxes over successful runs, points = all runs, hollow "
                       "grey = failed).",
    "fig_ecdf_tcalc_tf": "Runtime ECDF of t_calc / t_f, COCO-style: every run counts and a "
                         "failed run never arrives, so a curve tops out at the success "
                         "rate; its height at t_calc = t_f (dashed line, or the arrow "
                         "when it lies off the data) is the share of all runs that are "
                         "successful and suitable.",
    "fig_success_rate": "Feasibility success (circles) and within-1 % rate (squares) per "
                        "configuration with 95 % Wilson intervals; black diamonds are the "
                        "paper's success rates (Table 2).",
    "fig_data_profiles": "Data profiles (Moré-Wild): share of all runs whose best feasible "
                         "objective is within tau of F* (dotted 10 %, solid 1 %, dashed "
                         "0.1 %) within a budget of simplex gradients (nFval / 8, top) or "
                         "of seconds (bottom), read from the runs' anytime traces.",
    "fig_performance_profile": "Performance profiles (Dolan-Moré) of time to within 1 % of "
                               "F*: the share of starts a configuration solves within "
                               "alpha times the fastest configuration's time on that "
                               "start.",
    "fig_convergence": "Convergence: median best feasible gap to F* against elapsed time, "
                       "with the interquartile band, from the anytime traces.",
    "fig_time_histories": "Thrust, speed, load factor and pitch term of one successful "
                          "trajectory per experiment (median objective), against their "
                          "limits.",
}


# --------------------------------------------------------------------------- loading
def load_runs(store_path: str | Path, study_name: str | None = None,
              optima: ReferenceOptima | None = None, *,
              skip_damaged: bool = False) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Runs (prepared, see :func:`report.runs.prepare_runs`) and environment of a store.

    Parameters
    ----------
    store_path : str or Path
        The SQLite store written by the batch runner.
    study_name : str, optional
        Keep only the runs of this study (when the store has a ``study`` column).
    optima : ReferenceOptima, optional
        Current reference optima: gaps logged against an older reference are
        re-derived from the logged objectives (see :func:`report.quality.refresh_quality`).
    skip_damaged : bool
        Leave out rows whose JSON cannot be read (their keys in ``runs.attrs["damaged"]``)
        instead of raising :class:`runners.engine.store.DamagedRecord`.

    Returns
    -------
    (pandas.DataFrame, dict)
    """
    path = Path(store_path)
    if not path.exists():
        raise FileNotFoundError(f"results store not found: {path}")
    with ResultStore(path, readonly=True, skip_damaged=skip_damaged) as store:
        runs = store.to_dataframe()
        env = store.environment()
        damaged = list(store.damaged)
    runs = prepare_runs(runs)
    if study_name is not None and runs["study"].notna().any():
        runs = runs[runs["study"] == study_name].reset_index(drop=True)
    runs, n = refresh_quality(runs, optima)
    runs.attrs["quality_refreshed"] = n
    runs.attrs["damaged"] = damaged
    return runs, env


# --------------------------------------------------------------------------- environment
_ENV_FIELDS: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...] = (
    # label, key substrings to look for (first match wins), substrings to avoid
    ("Python", ("python_version", "python"), ("executable", "path", "implementation")),
    ("Drake", ("drake_version", "drake"), ("path",)),
    ("NumPy", ("numpy_version", "numpy"), ("path", "config")),
    ("CPU", ("cpu_model", "cpu_name", "processor", "cpu", "machine"),
     ("count", "cores", "freq", "n_cpu", "ncpu", "threads", "affinity")),
    ("Cores", ("cpu_count", "n_cores", "cores", "ncpu", "n_cpu", "logical"), ()),
    ("Git commit", ("git_commit", "commit", "git", "revision"), ("dirty", "branch", "date")),
)


def environment_summary(env: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The header items (Python, Drake, NumPy, CPU, cores, git commit) of an environment
    dict whatever its key names ("unknown" where absent)."""
    flat = {str(k).lower(): v for k, v in flatten(dict(env or {})).items()}
    out = []
    for label, wanted, avoid in _ENV_FIELDS:
        value = None
        for w in wanted:
            for k, v in flat.items():
                leaf = k.rsplit(".", 1)[-1]
                if w in leaf and not any(a in leaf for a in avoid) and v not in (None, ""):
                    value = v
                    break
            if value is not None:
                break
        out.append((label, "unknown" if value is None else str(value)))
    return out


# --------------------------------------------------------------------------- differences
def _fmt_pct(x: float) -> str:
    return f"{format_number(x)} %"


def _times(ratio: float, more: str, less: str) -> str:
    if not np.isfinite(ratio) or ratio <= 0:
        return ""
    if ratio >= 1.0:
        return f"{format_number(ratio)}× {more}"
    return f"{format_number(1.0 / ratio)}× {less}"


def _row(sub: pd.DataFrame, metric: str) -> pd.Series | None:
    r = sub[sub["metric"] == metric]
    return r.iloc[0] if len(r) else None


def _success_note(r: pd.Series | None) -> str | None:
    if r is None or not np.isfinite(r["paper"]) or not np.isfinite(r["ours"]):
        return None
    ours, paper, lo, hi = r["ours"], r["paper"], r["lo"], r["hi"]
    ci = f"[{format_number(lo)}, {format_number(hi)}] %"
    diff = ours - paper
    if np.isfinite(lo) and np.isfinite(hi) and lo <= paper <= hi:
        return (f"success rate {_fmt_pct(ours)} vs the paper's {_fmt_pct(paper)}: the paper's "
                f"value lies inside our 95 % Wilson interval {ci}, so the difference is not "
                f"significant")
    side = "higher" if diff > 0 else "lower"
    return (f"success rate {_fmt_pct(ours)} vs the paper's {_fmt_pct(paper)}: "
            f"{format_number(abs(diff))} points {side}, and our 95 % Wilson interval {ci} "
            f"excludes the paper's value")


def _ratio_note(r: pd.Series | None, what: str, unit: str, more: str, less: str) -> str | None:
    if r is None or not np.isfinite(r["paper"]):
        return None
    if not np.isfinite(r["ours"]):
        return f"{what}: no successful run of ours (paper {format_number(r['paper'])}{unit})"
    text = _times(r["ratio"], more, less)
    return (f"{what} {format_number(r['ours'])}{unit} vs {format_number(r['paper'])}{unit}"
            + (f" ({text})" if text else ""))


def _diff_note(r: pd.Series | None, what: str, unit: str, points: bool) -> str | None:
    if r is None or not np.isfinite(r["paper"]) or not np.isfinite(r["ours"]):
        return None
    d = r["ours"] - r["paper"]
    if d == 0:
        change = "equal"
    elif points:
        change = f"{'+' if d >= 0 else '−'}{format_number(abs(d))} points"
    elif r["paper"] != 0:
        rel = 100.0 * d / r["paper"]
        change = f"{'+' if rel >= 0 else '−'}{format_number(abs(rel))} %"
    else:
        change = ""
    return (f"{what} {format_number(r['ours'])}{unit} vs {format_number(r['paper'])}{unit}"
            + (f" ({change})" if change else ""))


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
                      f"{format_number(tf)} s" for e, (f, tf) in sorted(refs.items()))
    return ("Reference optima (best known feasible designs from study/optima.json, found by "
            "a documented multistart and certified locally; not proven global), as stored "
            f"with the runs: {items}.")


def _quality_note(sub: pd.DataFrame, ref: tuple[float, float] | None) -> str | None:
    """Gap and within-1 % of one cell, and whether its t_f is nearer F*'s than the paper's."""
    g, w, tf = _row(sub, "gap_median_pct"), _row(sub, "within_1pct_pct"), _row(sub, "t_f_mean_s")
    if g is None or w is None or not np.isfinite(w["ours"]):
        return None
    text = (f"quality: gap median {format_number(g['ours'])} %, within 1 % of F* on "
            f"{format_number(w['ours'])} % of runs")
    if ref is not None and tf is not None and np.isfinite(ref[1]) and np.isfinite(tf["ours"]) \
            and np.isfinite(tf["paper"]):
        ours_d, paper_d = abs(tf["ours"] - ref[1]), abs(tf["paper"] - ref[1])
        verdict = ("by t_f our designs are nearer the optimum than the paper's, so our "
                   "planning time is not bought with worse designs than the paper's"
                   if ours_d <= paper_d else
                   "by t_f the paper's designs are nearer the optimum than ours, so part of "
                   "our speed may be bought with worse designs")
        text += (f"; t_f μ {format_number(tf['ours'])} s (paper {format_number(tf['paper'])} s) "
                 f"against {format_number(ref[1])} s at F*: {verdict}")
    return text


def differences(t2: pd.DataFrame, t3: pd.DataFrame,
                refs: dict[str, tuple[float, float]] | None = None) -> list[str]:
    """Plain-word notes comparing our tables with the paper's, one per column of the paper.

    For every experiment (or Exp 4 group) x configuration with a paper value: whether our
    success rate's Wilson interval excludes the paper's, the speed-up of t_calc mu and the
    ratio of nFval mu, the change of t_f mu and of the suitability.

    Returns
    -------
    list of str
        Markdown-free sentences (may be empty).
    """
    notes: list[str] = []
    refs = refs or {}
    for key, long, title in (("experiment", t2, experiment_label),
                             ("group", t3, lambda g: "Exp 3 Hybrid reference"
                              if g == REFERENCE_GROUP else f"Exp 4 {g}")):
        if long.empty:
            continue
        for (o, c), sub in long.groupby([key, "configuration"], sort=False):
            if not sub["paper"].notna().any():
                continue
            n_runs, n_ok = int(sub["n_runs"].iloc[0]), int(sub["n_success"].iloc[0])
            parts = []
            if key == "group":
                nt = _row(sub, "n_trajectories")
                if nt is not None and np.isfinite(nt["paper"]):
                    k = int(nt["ours"]) if np.isfinite(nt["ours"]) else 0
                    parts.append(f"{k} trajector{'y' if k == 1 else 'ies'} vs the "
                                 f"paper's {format_number(nt['paper'], True)}")
            for p in (_success_note(_row(sub, "success_rate_pct")),
                      _ratio_note(_row(sub, "t_calc_mean_s"), "t_calc μ", " s",
                                  "faster than the paper", "slower than the paper"),
                      _ratio_note(_row(sub, "nfval_mean"), "nFval μ", "",
                                  "fewer evaluations", "more evaluations"),
                      _diff_note(_row(sub, "t_f_mean_s"), "t_f μ", " s", False),
                      _diff_note(_row(sub, "suitability_pct"), "suitability", " %", True)):
                if p:
                    parts.append(p)
            if key == "group" and o != REFERENCE_GROUP:
                rd = _row(sub, "t_calc_rel_diff_pct")
                if rd is not None and np.isfinite(rd["ours"]) and np.isfinite(rd["paper"]):
                    parts.append(f"t_calc μ relative to Exp 3 Hybrid {format_number(rd['ours'])} "
                                 f"% vs the paper's {format_number(rd['paper'])} %")
            q = _quality_note(sub, refs.get("exp3" if key == "group" else o))
            if q:
                parts.append(q)
            if n_ok == 0:
                parts.append("no successful run, so every per-success figure is missing")
            pname = PAPER_CONFIGURATIONS.get(c, c)
            notes.append(f"{title(o)}, {c} (paper: {pname}; {n_ok}/{n_runs} successful): "
                         + "; ".join(parts) + ".")
    return notes


def _data_notes(runs: pd.DataFrame, t2: pd.DataFrame, t3: pd.DataFrame) -> list[str]:
    notes = []
    present = set(runs["experiment"].dropna())
    for e in ("exp1", "exp2", "exp3", "exp4"):
        if e not in present:
            notes.append(f"{experiment_label(e)} has no runs in the store; its columns are "
                         "omitted.")
    base = baseline_runs(runs)
    for e in ("exp1", "exp2", "exp3"):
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
                         f"best gap {format_number(100 * gaps[beat.index].min())} %): the "
                         "reference is best known, not global; 'idto-study optima --adopt "
                         "STUDY' polishes, certifies and adopts such designs.")
    else:
        notes.append("The runs record no gap (made before solution quality was measured): "
                     "quality rows and figures are empty.")
    if "exp4" in present and t3.empty:
        notes.append("Exp 4 runs exist but none could be grouped; Table 3 is empty.")
    if len(runs) and not runs["success"].any():
        notes.append("No run succeeded: every per-success statistic is missing (–).")
    return notes


# --------------------------------------------------------------------------- HTML
_CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:24px auto;
max-width:1600px;padding:0 20px;color:#222;line-height:1.4}
h1{font-size:1.6em;margin-bottom:.2em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:1.6em} h3{margin-bottom:.3em}
table.results,table.env{border-collapse:collapse;margin:.4em 0 1.2em 0;font-size:13px}
table.results th,table.results td,table.env td,table.env th{border:1px solid #d0d0d0;
padding:3px 7px} table.results th{background:#f0f3f7} table.results th.group{background:#dfe7f1}
table.results td{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
table.results td.metric{text-align:left;font-weight:600;white-space:nowrap}
table.results td.paper{color:#555;background:#fafafa} table.results td.ci{color:#666;
font-size:12px} table.results tbody tr:nth-child(even) td{background-color:#f9fbfd}
.env{font-size:13px} .meta{color:#555;font-size:13px} figure{margin:1em 0 2em 0}
figure img{max-width:100%;border:1px solid #e3e3e3} figcaption{font-size:13px;color:#444}
ul.notes li{margin-bottom:.35em} .scroll{overflow-x:auto}
"""


def _html_page(title: str, env_items: list[tuple[str, str]], env: Mapping[str, Any],
               blocks2: list, blocks3: list, abl_block: Any, figure_pngs: list[Path],
               notes: list[str], data_notes: list[str], n_runs: int, generated: str,
               quality_text: str = "", quality_block: Any = None, verdict_block: Any = None,
               verdict_line: str = "", fingerprint_block: Any = None,
               fingerprint_beside: Any = None) -> str:
    esc = html.escape
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>{esc(title)}</title><style>{_CSS}</style></head><body>"]
    parts.append(f"<h1>{esc(title)}</h1>")
    parts.append(f"<p class='meta'>Reproduction of Tables 2 and 3 of {esc(PAPER_CITATION)}<br>"
                 f"{n_runs} runs; generated {esc(generated)}.</p>")
    parts.append("<table class='env'><tr>" + "".join(f"<th>{esc(k)}</th>" for k, _ in env_items)
                 + "</tr><tr>" + "".join(f"<td>{esc(v)}</td>" for _, v in env_items)
                 + "</tr></table>")
    parts.append(f"<p class='meta'>{esc(CELLS_NOTE)}</p>")
    if quality_text:
        parts.append(f"<p class='meta'>{esc(quality_text)}</p>")
    if verdict_block is not None:
        parts.append("<h2>Verdicts: what this study reproduced</h2>"
                     f"<p>{esc(verdict_line)}</p><div class='scroll'>" + to_html(verdict_block)
                     + "</div>" + (f"<p class='meta'>{esc(verdict_block.caption)}</p>"
                                   if verdict_block.caption else ""))
    if fingerprint_block is not None:
        parts.append("<h2>Combinations ranked by distance to the paper's IP</h2>"
                     f"<p class='meta'>{esc(fingerprint_block.caption)}</p>"
                     "<div class='scroll'>" + to_html(fingerprint_block) + "</div>")
        if fingerprint_beside is not None:
            parts.append("<h3>The best three beside the paper (Tables 2 and 3, IP)</h3>"
                         f"<p class='meta'>{esc(fingerprint_beside.caption)}</p>"
                         "<div class='scroll'>" + to_html(fingerprint_beside) + "</div>")
    if quality_block is not None:
        parts.append("<h2>Configurations ranked by time to quality (Exp 1–3)</h2>"
                     f"<p class='meta'>{esc(quality_block.caption)}</p>"
                     "<div class='scroll'>" + to_html(quality_block) + "</div>")
    parts.append("<h2>Table 2 — Exp 1–3</h2>")
    parts.append("<div class='scroll'>" + (to_html(blocks2) if blocks2 else "<p>No runs.</p>")
                 + "</div>")
    parts.append("<h2>Table 3 — Exp 4 (replanning)</h2>")
    parts.append("<div class='scroll'>" + (to_html(blocks3) if blocks3 else "<p>No runs.</p>")
                 + "</div>")
    if abl_block is not None:
        parts.append("<h2>Ablation runs</h2><div class='scroll'>" + to_html(abl_block)
                     + "</div>")
    parts.append("<h2>Figures</h2>")
    for png in figure_pngs:
        data = base64.b64encode(png.read_bytes()).decode("ascii")
        cap = _fig.caption(png.stem, FIGURE_CAPTIONS)
        parts.append(f"<figure><img alt='{esc(png.stem)}' src='data:image/png;base64,{data}'>"
                     f"<figcaption>{esc(cap)} ({esc(png.name)}, "
                     f"{esc(png.with_suffix('.pdf').name)})</figcaption></figure>")
    parts.append("<h2>Differences from the paper</h2>")
    if notes:
        parts.append("<ul class='notes'>" + "".join(f"<li>{esc(n)}</li>" for n in notes)
                     + "</ul>")
    else:
        parts.append("<p>No configuration with a paper counterpart has runs.</p>")
    if data_notes:
        parts.append("<h3>About the data</h3><ul class='notes'>"
                     + "".join(f"<li>{esc(n)}</li>" for n in data_notes) + "</ul>")
    parts.append(f"<p>{esc(CAUSES_PARAGRAPH)}</p>")
    if env:
        parts.append("<h2>Environment</h2><table class='env'>"
                     + "".join(f"<tr><th>{esc(str(k))}</th><td>{esc(str(v))}</td></tr>"
                               for k, v in flatten(dict(env)).items()) + "</table>")
    parts.append("</body></html>")
    return "\n".join(parts)


# --------------------------------------------------------------------------- build
def build_report(store_path: str | Path, out_dir: str | Path, *, study_name: str | None = None,
                 problem_file: ProblemFile | None = None,
                 optima: ReferenceOptima | None = None, seed: int = 0, n_resamples: int = 2000,
                 make_figures: bool = True, skip_damaged: bool = False) -> dict[str, Any]:
    """Write the whole report of a results store into ``out_dir``.

    Files: ``table2.{csv,md,tex}``, ``table3.{csv,md,tex}``, ``ablation.{csv,md,tex}``
    (only with ablation runs), the figures of :func:`report.figures.make_figures`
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

    Returns
    -------
    dict
        ``out_dir``, ``tables`` (name -> [csv, md, tex]), ``figures`` (paths),
        ``markdown``, ``html``, ``files`` (every path written), ``n_runs``,
        ``differences`` and ``data_notes`` (lists of str), ``table2``/``table3``
        (the long DataFrames) and ``verdicts`` (:func:`report.verdicts.verdict_table`;
        written as ``verdict.{csv,md,tex}`` when the study has the paper's configurations).

    The report is built in a temporary folder next to ``out_dir`` and replaces it whole
    when complete (:func:`report.atomic.building`): a failing build leaves no
    half-written folder and a previous report as it was.
    """
    out = Path(out_dir)
    runs, env = load_runs(store_path, study_name, optima, skip_damaged=skip_damaged)
    damaged = runs.attrs["damaged"]
    with building(out, keep=[store_path]) as tmp:
        info = _write_report(runs, env, store_path, tmp, study_name=study_name,
                             problem_file=problem_file, seed=seed, n_resamples=n_resamples,
                             make_figures=make_figures)
    return dict(relocate(info, tmp, out), damaged=damaged)


def _write_report(runs: pd.DataFrame, env: dict[str, Any], store_path: str | Path, out: Path, *,
                  study_name: str | None, problem_file: ProblemFile | None, seed: int,
                  n_resamples: int, make_figures: bool) -> dict[str, Any]:
    """The body of :func:`build_report`: every file written into ``out``."""
    objective = problem_file.model.objective if problem_file is not None else None
    t2 = table2(runs, n_resamples=n_resamples, seed=seed)
    t3 = table3(runs, n_resamples=n_resamples, seed=seed)
    blocks2, blocks3 = report_blocks(t2), report_blocks(t3)
    tables = {
        "table2": write_table(t2, blocks2, out, "table2", title="Table 2 — Exp 1–3"),
        "table3": write_table(t3, blocks3, out, "table3",
                              title="Table 3 — Exp 4 (replanning)"),
    }
    abl = ablation_table(runs, n_resamples=n_resamples, seed=seed)
    abl_block = None
    if not abl.empty:
        abl_block = ablation_text_table(abl)
        tables["ablation"] = write_table(abl, [abl_block], out, "ablation",
                                         title="Ablation runs")
    verdicts = verdict_table(runs, objective=objective, n_resamples=n_resamples, seed=seed)
    verdict_block = None
    if not verdicts.empty:
        verdict_block = verdict_text_table(verdicts)
        tables["verdict"] = write_table(verdicts, [verdict_block], out, "verdict",
                                        title="Verdicts: what this study reproduced")
    fp = fingerprint_ranking(runs)
    fp_block = fp_beside = None
    if not fp.empty:
        fp_block = fingerprint_text_table(fp)
        fp_beside = fingerprint_beside_paper(fp, paper_ip_figures())
        tables["ranking"] = write_table(fp, [fp_block], out, "ranking",
                                        title="Combinations ranked by distance to the paper's IP")
    q_runs = baseline_runs(runs)
    q_runs = q_runs[q_runs["experiment"].isin(["exp1", "exp2", "exp3"])]
    quality_block = None
    if has_quality(q_runs):
        rank = quality_ranking(q_runs, n_resamples=n_resamples, seed=seed)
        quality_block = ranking_text_table(rank)
        tables["quality_ranking"] = write_table(
            rank, [quality_block], out, "quality_ranking",
            title="Configurations ranked by time to quality (Exp 1–3)")
    found = write_findings(runs, out, title=study_name or Path(store_path).stem, seed=seed,
                           make_figures=make_figures)
    refs = reference_summary(runs)
    quality_text = _quality_text(refs)
    fig_paths: list[Path] = []
    if make_figures:
        fig_paths = _fig.make_figures(runs, out, seed=seed, problem_file=problem_file)
        fig_paths += make_quality_figures(runs, out)
    pngs = [p for p in fig_paths if p.suffix == ".png"]

    notes = differences(t2, t3, refs)
    data_notes = _data_notes(runs, t2, t3)
    env_items = environment_summary(env)
    title = f"IDTO study report{f': {study_name}' if study_name else ''}"
    generated = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")

    md = [f"# {title}", "",
          f"Reproduction of Tables 2 and 3 of {PAPER_CITATION}", "",
          f"{len(runs)} runs from `{Path(store_path).name}`; generated {generated}.", "",
          "| " + " | ".join(k for k, _ in env_items) + " |",
          "|" + "---|" * len(env_items),
          "| " + " | ".join(v.replace("|", "\\|") for _, v in env_items) + " |", "",
          CELLS_NOTE, "", quality_text, ""]
    if verdict_block is not None:
        md += ["## Verdicts: what this study reproduced", "",
               verdict_summary(verdict_counts(verdicts)), "", to_markdown(verdict_block)]
    if fp_block is not None:
        md += ["## Combinations ranked by distance to the paper's IP", "",
               "### The best three beside the paper (Tables 2 and 3, IP)", "",
               to_markdown(fp_beside), "### The ranking", "", to_markdown(fp_block)]
    if quality_block is not None:
        md += ["## Configurations ranked by time to quality (Exp 1–3)", "",
               to_markdown(quality_block)]
    md += ["## Table 2 — Exp 1–3", "",
          to_markdown(blocks2) if blocks2 else "_No runs._\n",
          "## Table 3 — Exp 4 (replanning)", "",
          to_markdown(blocks3) if blocks3 else "_No runs._\n"]
    if abl_block is not None:
        md += ["## Ablation runs", "", to_markdown(abl_block, heading_level=3)]
    if found is not None:
        md += ["## Findings of the ablation screen", "",
               f"One table and one figure per factor, with {len(found['findings'])} generated "
               "findings: [findings.md](findings.md).", ""]
    if pngs:
        md += ["## Figures", ""]
        for p in pngs:
            md += [f"![{p.stem}]({p.name})", "",
                   f"*{_fig.caption(p.stem, FIGURE_CAPTIONS)}* "
                   f"([PDF]({p.with_suffix('.pdf').name}))", ""]
    md += ["## Differences from the paper", ""]
    md += [f"- {n}" for n in notes] or ["No configuration with a paper counterpart has runs."]
    md.append("")
    if data_notes:
        md += ["### About the data", ""] + [f"- {n}" for n in data_notes] + [""]
    md += [CAUSES_PARAGRAPH, ""]
    md_path = out / "report.md"
    md_path.write_text("\n".join(md), encoding="utf-8")

    html_path = out / "index.html"
    html_path.write_text(_html_page(title, env_items, env, blocks2, blocks3, abl_block, pngs,
                                    notes, data_notes, len(runs), generated, quality_text,
                                    quality_block, verdict_block,
                                    verdict_summary(verdict_counts(verdicts)), fp_block,
                                    fp_beside),
                         encoding="utf-8")
    files = [p for paths in tables.values() for p in paths] + fig_paths + [md_path, html_path]
    files += found["files"] if found is not None else []
    return {"out_dir": out, "tables": tables, "figures": fig_paths, "markdown": md_path,
            "html": html_path, "files": files, "n_runs": int(len(runs)),
            "differences": notes, "data_notes": data_notes, "table2": t2, "table3": t3,
            "verdicts": verdicts}
