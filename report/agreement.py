"""Does a new run of a study agree with the committed reference? (``agreement.csv``)

numba compiles the model for the host CPU, so the same code gives bit-identical designs
only on the CPU that made the reference: elsewhere the last bits of an evaluation differ
and an iterative solver can take another path from the same start (an AMD EPYC ends one
paper-ip run after 100 evaluations where the Intel-made store has 224). So:

* on the **same CPU** (every environment stamp of both stores names the same processor
  and numba version), every
  run both stores hold must have the same design, success flag and nFval:
  ``bit-identical``, else ``differs`` with the number of runs that do;
* on **another CPU**, each (experiment, configuration) cell is judged statistically over
  the starts both stores hold: the new success rate inside the reference's 95 % Wilson
  interval, the median t_f and the median gap within :data:`BOUNDS`, and a two-sided
  Mann-Whitney U test on nFval at :data:`ALPHA` (its power is low for a few starts, which
  the row's ``n`` says): ``agrees`` when all four hold, else ``differs`` naming which.

Timings are never compared (they depend on the machine and its load). Reads the two
stores' logged data only.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.stats import mannwhitneyu

from report.metrics import wilson_interval
from report.runs import baseline_runs, prepare_runs
from runners.engine.store import ResultStore

__all__ = ["BOUNDS", "ALPHA", "Bounds", "machines", "store_machines", "same_cpu", "agreement",
           "AGREEMENT_COLUMNS"]

ALPHA = 0.01
AGREEMENT_COLUMNS = ("experiment", "configuration", "n", "mode", "verdict", "differences",
                     "success_new_pct", "success_ref_pct", "success_ref_ci_low",
                     "success_ref_ci_high", "t_f_median_new", "t_f_median_ref",
                     "gap_median_new_pct", "gap_median_ref_pct", "nfval_p_value")


@dataclass(frozen=True)
class Bounds:
    """How far the medians of two CPUs' runs may be apart and still agree."""

    #: Median t_f: this many seconds, or this fraction of the reference's, the larger.
    t_f_s: float = 0.5
    t_f_rel: float = 0.02
    #: Median gap to F*: this many percentage points, or this fraction of the reference's.
    gap_pp: float = 0.1
    gap_rel: float = 0.25


BOUNDS = Bounds()


def machines(history: list[Mapping[str, Any]]) -> set[str]:
    """The (CPU, numba) pairs a store's environment history names: what compiled its runs."""
    return {f"{e.get('cpu') or '?'} (numba {e.get('numba') or '?'})" for e in history}


def store_machines(path: str | Path) -> set[str]:
    """:func:`machines` of the store at ``path``."""
    with ResultStore(path, readonly=True) as store:
        return machines([e["info"] for e in store.environment_history()])


def same_cpu(new: set[str], ref: set[str]) -> bool:
    """Whether both stores were made on one and the same machine kind (a store made on
    several is compared statistically)."""
    return len(new) == 1 and new == ref and "?" not in next(iter(new))


def _median(values: pd.Series) -> float:
    v = pd.to_numeric(values, errors="coerce").to_numpy(float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else math.nan


def _identical(a: pd.Series, b: pd.Series) -> bool:
    xa, xb = np.asarray(a["x"], float), np.asarray(b["x"], float)
    return (xa.shape == xb.shape and bool(np.array_equal(xa, xb, equal_nan=True))
            and bool(a["success"]) == bool(b["success"]) and a["nfval"] == b["nfval"])


def _statistical(new: pd.DataFrame, ref: pd.DataFrame, bounds: Bounds) -> dict[str, Any]:
    k_new, k_ref = int(new["success"].sum()), int(ref["success"].sum())
    lo, hi = wilson_interval(k_ref, len(ref))
    s_new = k_new / len(new)
    tf_new, tf_ref = _median(new.loc[new["success"], "t_f"]), _median(ref.loc[ref["success"], "t_f"])
    g_new = 100 * _median(new.loc[new["success"], "gap"]) if "gap" in new else math.nan
    g_ref = 100 * _median(ref.loc[ref["success"], "gap"]) if "gap" in ref else math.nan
    nf_new, nf_ref = new["nfval"].to_numpy(float), ref["nfval"].to_numpy(float)
    p = (1.0 if np.array_equal(np.sort(nf_new), np.sort(nf_ref))
         else float(mannwhitneyu(nf_new, nf_ref, alternative="two-sided").pvalue))
    off = []
    if not lo - 1e-12 <= s_new <= hi + 1e-12:
        off.append("success rate")
    if not (math.isnan(tf_new) and math.isnan(tf_ref)) and not abs(tf_new - tf_ref) <= max(
            bounds.t_f_s, bounds.t_f_rel * abs(tf_ref)):
        off.append("median t_f")
    if not (math.isnan(g_new) and math.isnan(g_ref)) and not abs(g_new - g_ref) <= max(
            bounds.gap_pp, bounds.gap_rel * abs(g_ref)):
        off.append("median gap")
    if p < ALPHA:
        off.append("nFval distribution")
    return dict(verdict="differs" if off else "agrees", differences=", ".join(off),
                success_new_pct=100 * s_new, success_ref_pct=100 * k_ref / len(ref),
                success_ref_ci_low=100 * lo, success_ref_ci_high=100 * hi,
                t_f_median_new=tf_new, t_f_median_ref=tf_ref, gap_median_new_pct=g_new,
                gap_median_ref_pct=g_ref, nfval_p_value=p)


def agreement(new_runs: pd.DataFrame, new_machines: set[str], ref_runs: pd.DataFrame,
              ref_machines: set[str], *, bounds: Bounds = BOUNDS) -> pd.DataFrame:
    """One row per (experiment, configuration) both stores hold, over their common runs
    (the same keys: the same start, seed and study point), columns
    :data:`AGREEMENT_COLUMNS`. ``mode`` is ``same CPU`` or ``another CPU`` (see
    :func:`machines` and :func:`same_cpu`)."""
    new = baseline_runs(prepare_runs(new_runs)).set_index("key")
    ref = baseline_runs(prepare_runs(ref_runs)).set_index("key")
    common = new.index.intersection(ref.index)
    same = same_cpu(new_machines, ref_machines)
    rows = []
    for (exp, cfg), keys in new.loc[common].groupby(["experiment", "configuration"]).groups.items():
        a, b = new.loc[keys], ref.loc[keys]
        row: dict[str, Any] = dict(experiment=exp, configuration=cfg, n=len(keys),
                                   mode="same CPU" if same else "another CPU")
        if same:
            n_diff = sum(not _identical(a.loc[k], b.loc[k]) for k in keys)
            row.update(verdict="differs" if n_diff else "bit-identical",
                       differences=f"{n_diff} of {len(keys)} runs" if n_diff else "")
        else:
            row.update(_statistical(a, b, bounds))
        rows.append(row)
    return pd.DataFrame(rows, columns=list(AGREEMENT_COLUMNS))
