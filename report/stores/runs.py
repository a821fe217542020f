"""The runs as the report reads them: cleaning a runs DataFrame and naming its parts.

:func:`prepare_runs` turns the store's frame into one the tables and figures can
rely on (and marks it, so that preparing it again is free); the other functions
select the baseline runs and name and order experiments and configurations.
"""
from __future__ import annotations

import math
import re
from collections.abc import Iterable
from typing import Any

import numpy as np
import pandas as pd

from idto_study.formulations.quality import quality
from idto_study.report.stores.paper import PAPER_CONFIGURATION_NAMES

__all__ = [
    "PAPER_CONFIGURATIONS",
    "PAPER_TABLE2_EXPERIMENTS",
    "REPLANNING_EXPERIMENT",
    "PAPER_EXPERIMENTS",
    "STUDY_ORDER",
    "missing",
    "prepare_runs",
    "refresh_quality",
    "baseline_runs",
    "experiment_number",
    "experiment_label",
    "experiment_sort_key",
    "experiment_order",
    "experiments_title",
    "order_configurations",
    "paper_name",
    "overview",
]

#: Our configuration name -> the paper's column name.
PAPER_CONFIGURATIONS: dict[str, str] = PAPER_CONFIGURATION_NAMES

#: The paper's experiments, by name: Exp 1-3 make its Table 2; Exp 4 replans in Exp 3's
#: scenario and makes its Table 3. Any other experiment is reported under its own name,
#: beside these but without a paper figure.
PAPER_TABLE2_EXPERIMENTS: tuple[str, ...] = ("exp1", "exp2", "exp3")
REPLANNING_EXPERIMENT = "exp4"
PAPER_EXPERIMENTS: tuple[str, ...] = PAPER_TABLE2_EXPERIMENTS + (REPLANNING_EXPERIMENT,)
#: The scenario a replanning run flies when its record names none.
_REPLANNING_SCENARIO = "exp3"

#: Key of ``DataFrame.attrs`` that marks a frame made by :func:`prepare_runs`.
PREPARED = "prepared"
#: Key of ``DataFrame.attrs`` holding the study's experiment names in study order (set by
#: :func:`report.pages.study.load_runs` when the caller knows them; pandas carries it over to
#: selections and copies, as it does :data:`PREPARED`).
STUDY_ORDER = "study_experiments"


def missing(value: Any) -> bool:
    """True for None, NaN and empty/whitespace strings."""
    if value is None:
        return True
    if isinstance(value, str):
        return value.strip() == "" or value.strip().lower() in ("nan", "none")
    try:
        return bool(pd.isna(value))
    except (TypeError, ValueError):
        return False


def _t_f_of(x: Any) -> float:
    try:
        arr = np.asarray(x, dtype=float).ravel()
    except (TypeError, ValueError):
        return math.nan
    return float(arr[6]) if arr.size >= 7 else math.nan


def prepare_runs(runs: pd.DataFrame | None) -> pd.DataFrame:
    """A cleaned copy of a runs DataFrame that the tables and figures can rely on.

    Adds missing columns (``experiment``, ``configuration``, ``scenario``,
    ``group``, ``ablation``, ``study``, ``success``, ``t_calc``, ``nfval``,
    ``t_f``, ``x``, ``x0``, ``objective``); success flags become bool (missing ->
    False); ``t_calc``/``nfval``/``t_f`` become float (``t_f`` from ``x[6]``
    where missing); ``scenario`` defaults to the experiment (``exp3`` for
    the replanning ``exp4``); ``ablation`` is "" for baseline runs.

    The result is marked (``attrs["prepared"]``, which pandas carries over to
    selections and copies of it); a marked frame is returned as it is, so the
    tables and figures can call this on what they are given at no cost.

    Parameters
    ----------
    runs : pandas.DataFrame or None
        As returned by :meth:`runners.engine.store.ResultStore.to_dataframe`, or a frame
        already prepared.

    Returns
    -------
    pandas.DataFrame
        A new frame with a fresh RangeIndex, or ``runs`` itself when it is marked.
    """
    if runs is not None and runs.attrs.get(PREPARED) is True:
        return runs
    df = pd.DataFrame() if runs is None else runs.copy()
    df = df.reset_index(drop=True)
    n = len(df)
    if "ablation" not in df.columns and "ablation_label" in df.columns:
        # The runner stores the ablation point as ``ablation_label`` ("key=value|...").
        df["ablation"] = df["ablation_label"]
    for name in ("experiment", "configuration", "scenario", "group", "ablation", "study",
                 "x", "x0"):
        if name not in df.columns:
            df[name] = pd.Series([None] * n, dtype=object)
    for name in ("t_calc", "nfval", "t_f", "objective"):
        if name not in df.columns:
            df[name] = np.nan
        df[name] = pd.to_numeric(df[name], errors="coerce").astype(float)
    if "success" not in df.columns:
        df["success"] = False
    df["success"] = [False if missing(v) else bool(v) for v in df["success"]]
    df["success"] = df["success"].astype(bool)
    df["experiment"] = [None if missing(v) else str(v) for v in df["experiment"]]
    df["configuration"] = [None if missing(v) else str(v) for v in df["configuration"]]
    tf_missing = df["t_f"].isna()
    if tf_missing.any():
        df.loc[tf_missing, "t_f"] = [_t_f_of(x) for x in df.loc[tf_missing, "x"]]
    scen = []
    for s, e in zip(df["scenario"], df["experiment"]):
        if not missing(s):
            scen.append(str(s))
        elif e == REPLANNING_EXPERIMENT:
            scen.append(_REPLANNING_SCENARIO)
        else:
            scen.append(e)
    df["scenario"] = pd.Series(scen, dtype=object)
    df["group"] = pd.Series([None if missing(g) else str(g) for g in df["group"]], dtype=object)
    df["ablation"] = pd.Series(["" if missing(a) else str(a) for a in df["ablation"]],
                               dtype=object)
    df = canonical_order(df)
    df.attrs[PREPARED] = True
    return df


#: The order every table and interval reads runs in. A store keeps insertion order, which
#: differs between one worker and several; a bootstrap with a fixed seed over the same
#: runs in another order gives another interval, so a borderline verdict could flip.
ORDER = ("study", "experiment", "configuration", "ablation", "start_index", "key")


def canonical_order(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` sorted by :data:`ORDER` (the columns it has; missing values last), with a
    fresh RangeIndex: the same runs give the same frame however they were stored."""
    cols = [c for c in ORDER if c in df.columns]
    if not cols or len(df) < 2:
        return df
    keys = pd.DataFrame({c: df[c].map(lambda v: (1, "") if missing(v) else (0, v))
                         for c in cols})
    order = sorted(range(len(df)), key=lambda i: tuple(keys.iat[i, k] for k in range(len(cols))))
    return df.iloc[order].reset_index(drop=True)


def baseline_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """The runs without an ablation point (``ablation`` empty or missing)."""
    if "ablation" not in runs.columns:
        return runs
    mask = [missing(a) for a in runs["ablation"]]
    return runs.loc[mask]


def experiment_number(experiment: Any) -> int | None:
    """``"exp3"`` -> 3; None for a name not of the form ``exp<N>`` (``"hidden-sphere"``,
    ``"exp3-hidden"``: a digit inside another name does not make it the paper's Exp 3)."""
    m = re.fullmatch(r"exp(\d+)", str(experiment))
    return int(m.group(1)) if m else None


def experiment_label(experiment: Any) -> str:
    """``"exp3"`` -> ``"Exp 3"``; any other name as it is."""
    k = experiment_number(experiment)
    return f"Exp {k}" if k is not None else str(experiment)


def experiment_sort_key(e: Any) -> tuple:
    """Sort key of experiments: numbered ones by number, then the others by name."""
    k = experiment_number(e)
    return (0, k, str(e)) if k is not None else (1, 0, str(e))


def experiment_order(runs: pd.DataFrame, include: Iterable[str] | None = None) -> list[str]:
    """The distinct experiments of ``runs`` (those in ``include`` only, when given): in
    study order where ``runs.attrs`` has it (:data:`STUDY_ORDER`), the others after them
    sorted by :func:`experiment_sort_key`."""
    keep = None if include is None else {str(e) for e in include}
    names = [str(e) for e in dict.fromkeys(runs["experiment"].dropna())
             if keep is None or str(e) in keep] if "experiment" in runs.columns else []
    study = [str(e) for e in runs.attrs.get(STUDY_ORDER) or ()]
    first = [e for e in study if e in names]
    return first + sorted((e for e in names if e not in first), key=experiment_sort_key)


def experiments_title(experiments: Iterable[str]) -> str:
    """What a table over ``experiments`` names in its title: "Exp 1–3" (the paper's
    Table 2) when they are all of the paper's Exp 1-3 (some of them, too), else their
    labels: "Exp 1, hidden-sphere"."""
    exps = list(experiments)
    if all(e in PAPER_TABLE2_EXPERIMENTS for e in exps):
        return "Exp 1–3"
    return ", ".join(experiment_label(e) for e in exps)


def order_configurations(configurations: Iterable[Any]) -> list[str]:
    """Distinct configurations: the paper's (Hybrid, DE, IP) first, then the others in
    order of first appearance."""
    seen: list[str] = []
    for c in configurations:
        if c is not None and not missing(c) and str(c) not in seen:
            seen.append(str(c))
    paper = [c for c in PAPER_CONFIGURATIONS if c in seen]
    return paper + [c for c in seen if c not in PAPER_CONFIGURATIONS]


def paper_name(configuration: str) -> str | None:
    """The paper's name of one of our configurations (None if the paper has none)."""
    return PAPER_CONFIGURATIONS.get(configuration)


def overview(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (experiment, configuration, ablation point): runs, success, median
    t_calc and nFval of the successes, and quality where every run records it (the table
    ``run`` prints after a study)."""
    if df.empty:
        return pd.DataFrame()
    df = df.assign(ablation_label=df.get("ablation_label", pd.Series("", index=df.index)).fillna(""))
    rows = []
    for (e, c, a), d in df.groupby(["experiment", "configuration", "ablation_label"], sort=False):
        ok = d[d.success.astype(bool)]
        row = dict(experiment=e, configuration=c, ablation=a or "-", runs=len(d),
                   success_pct=round(100 * len(ok) / len(d), 1),
                   t_calc_median_ms=round(1e3 * ok.t_calc.median(), 1) if len(ok) else None,
                   nfval_median=ok.nfval.median() if len(ok) else None)
        if "quality.tau_1e-02" in d.columns and d["quality.tau_1e-02"].notna().all():
            row["within_1pct"] = round(100 * d["quality.tau_1e-02"].astype(bool).mean(), 1)
            row["gap_median_pct"] = round(100 * ok.gap.median(), 3) if len(ok) else None
        rows.append(row)
    return pd.DataFrame(rows)


def refresh_quality(runs: pd.DataFrame, optima: Any) -> tuple[pd.DataFrame, int]:
    """Re-derive gap and quality flags from each run's *logged* objective and success
    where the reference optimum of its problem (by the stored ``reference_key``) has
    changed since the run, e.g. after ``idto-study optima --adopt``.

    Returns
    -------
    (pandas.DataFrame, int)
        The runs (a copy when anything changed) and how many were refreshed.
    """
    if "reference_key" not in runs.columns or optima is None:
        return runs, 0
    out, n = runs, 0
    for i, r in runs.iterrows():
        key = r.get("reference_key")
        ref = optima.entries.get(key) if isinstance(key, str) else None
        stored = float(pd.to_numeric(r.get("reference_objective"), errors="coerce"))
        if ref is None or stored == ref.objective:
            continue
        if out is runs:
            out = runs.copy()
        # A run on another grid was judged for quality on the reference grid (``judged``).
        judged = isinstance(r.get("judged.objective"), (int, float)) and not pd.isna(
            r.get("judged.objective"))
        objective = r.get("judged.objective") if judged else r.get("objective", math.nan)
        success = r.get("judged.success") if judged else r.get("success")
        q = quality(float(objective), bool(success), ref, key)
        for k, v in q.items():
            if k == "quality":
                for t, flag in v.items():
                    out.loc[i, f"quality.{t}"] = flag
            else:
                out.loc[i, k] = v
        n += 1
    return out, n
