"""Does a new run of a study agree with the committed reference? (``agreement.csv``)

numba compiles the model for the host CPU, and numpy and OpenBLAS pick SIMD kernels by
CPU, so the same code gives bit-identical designs only on the CPU that made the
reference: elsewhere the last bits of an evaluation differ and an iterative solver can
take another path from the same start (an AMD EPYC ends one paper-ip run after 100
evaluations where the Intel-made store has 224). So:

* on the **same CPU** (every environment stamp of both stores names the same processor,
  numba version and target and numpy SIMD targets, :func:`machines`), every run both stores hold must
  have the same design, success flag and nFval: ``bit-identical``, else ``differs`` with
  the number of runs that do;
* on **another CPU**, each (experiment, configuration) cell is judged by paired
  two-sample tests over the starts both stores hold (the same start on both CPUs, so the
  pair's difference is symmetric about zero when the CPU changes nothing but the path):
  McNemar's exact test on success, and Wilcoxon's signed-rank test on t_f and the gap
  (runs successful on both) and on nFval (all), Holm-adjusted as a family of four at
  :data:`ALPHA`; pairs within rounding of each other (:data:`TIE`) are ties. ``agrees``
  when none rejects, else ``differs`` naming which. At ``n`` pairs the exact signed-rank
  test's smallest p-value is ``2 / 2**n``, so a cell of fewer than 10 pairs can only ever
  agree (``min_detectable`` says so on the row): it is
  evidence of agreement only as strong as its ``n``.

Timings are never compared (they depend on the machine and its load). Reads the two
stores' logged data only.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
from scipy.stats import binomtest, wilcoxon

from idto_study.report.stats.hypotheses import holm
from idto_study.report.stats.intervals import wilson_interval
from idto_study.report.stores.runs import baseline_runs, prepare_runs

__all__ = ["ALPHA", "same_cpu", "agreement",
           "AGREEMENT_COLUMNS"]

ALPHA = 0.01
AGREEMENT_COLUMNS = ("experiment", "configuration", "n", "mode", "verdict", "differences",
                     "success_new_pct", "success_ref_pct", "success_ref_ci_low",
                     "success_ref_ci_high", "t_f_median_new", "t_f_median_ref",
                     "gap_median_new_pct", "gap_median_ref_pct", "success_p_value",
                     "t_f_p_value", "gap_p_value", "nfval_p_value", "min_detectable")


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


#: Pairs closer than this (relative to max(1, |a|, |b|)) are ties: the same design
#: evaluated with other last bits (the largest rounding bound of a stored objective,
#: formulations.conditioning, is 1e-8 relative), not another path. Without it, 60 pairs
#: of paper-de on Exp 1 that differ by 2e-16 in the gap, all one way, "differed".
TIE = 1e-7


def _signed_rank(new: pd.Series, ref: pd.Series) -> float:
    """Wilcoxon's two-sided signed-rank p-value of the pairs' differences, rounding-level
    differences counted as ties (1 when every pair ties: nothing to rank)."""
    a = pd.to_numeric(new, errors="coerce").to_numpy(float)
    b = pd.to_numeric(ref, errors="coerce").to_numpy(float)
    d = a - b
    keep = np.isfinite(d)
    d, a, b = d[keep], a[keep], b[keep]
    d[np.abs(d) <= TIE * np.maximum(1.0, np.maximum(np.abs(a), np.abs(b)))] = 0.0
    if not np.any(d != 0):
        return 1.0
    return float(wilcoxon(d, zero_method="wilcox", alternative="two-sided").pvalue)


def _mcnemar(new: pd.Series, ref: pd.Series) -> float:
    """McNemar's exact p-value: of the pairs that disagree on success, are the two kinds
    of disagreement equally likely?"""
    a, b = new.astype(bool).to_numpy(), ref.astype(bool).to_numpy()
    up, down = int(np.sum(a & ~b)), int(np.sum(~a & b))
    return 1.0 if up + down == 0 else float(binomtest(up, up + down, 0.5).pvalue)


def min_detectable(n: int, family: int = 4, alpha: float = ALPHA) -> str:
    """What a cell of ``n`` pairs can see: the fewest pairs that must all move one way for
    the exact signed-rank test to reject after Holm's correction (``2 / 2**k`` p-value)."""
    k = next((k for k in range(1, 64) if 2.0 / 2**k * family < alpha), 64)
    return (f"{k} of {n} pairs moved one way" if n >= k
            else f"nothing: {n} pairs cannot reject at alpha {alpha:g} (needs {k})")


def _statistical(new: pd.DataFrame, ref: pd.DataFrame) -> dict[str, Any]:
    k_new, k_ref = int(new["success"].sum()), int(ref["success"].sum())
    lo, hi = wilson_interval(k_ref, len(ref))
    both = new["success"].astype(bool).to_numpy() & ref["success"].astype(bool).to_numpy()
    g_new = 100 * _median(new.loc[new["success"], "gap"]) if "gap" in new else math.nan
    g_ref = 100 * _median(ref.loc[ref["success"], "gap"]) if "gap" in ref else math.nan
    p = dict(success=_mcnemar(new["success"], ref["success"]),
             t_f=_signed_rank(new["t_f"][both], ref["t_f"][both]),
             gap=(_signed_rank(new["gap"][both], ref["gap"][both])
                  if "gap" in new and "gap" in ref else 1.0),
             nfval=_signed_rank(new["nfval"], ref["nfval"]))
    adjusted = dict(zip(p, holm(list(p.values()))))
    names = {"success": "success rate", "t_f": "t_f", "gap": "gap", "nfval": "nFval"}
    off = [names[k] for k, v in adjusted.items() if v < ALPHA]
    return dict(verdict="differs" if off else "agrees", differences=", ".join(off),
                success_new_pct=100 * k_new / len(new), success_ref_pct=100 * k_ref / len(ref),
                success_ref_ci_low=100 * lo, success_ref_ci_high=100 * hi,
                t_f_median_new=_median(new.loc[new["success"], "t_f"]),
                t_f_median_ref=_median(ref.loc[ref["success"], "t_f"]),
                gap_median_new_pct=g_new, gap_median_ref_pct=g_ref,
                success_p_value=p["success"], t_f_p_value=p["t_f"], gap_p_value=p["gap"],
                nfval_p_value=p["nfval"], min_detectable=min_detectable(len(new)))


def agreement(new_runs: pd.DataFrame, new_machines: set[str], ref_runs: pd.DataFrame,
              ref_machines: set[str]) -> pd.DataFrame:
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
            row.update(_statistical(a, b))
        rows.append(row)
    return pd.DataFrame(rows, columns=list(AGREEMENT_COLUMNS))
