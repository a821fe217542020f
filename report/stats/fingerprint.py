"""How close does each combination of settings come to the paper's fmincon? (``ranking.csv``)

A *combination* is one point of a screen (its ablation label: tolerance reading, step
test, gradients, barrier update, what a budget stop returns, objective). Its distance to
the paper is computed from the paper-ip runs at that point against the paper's IP
figures, one term a figure, each term scale-free so that they can be pooled:

* t_f mean and nFval mean of Exp 1, 2, 3 (Table 2) and the replanning ratios of IP's
  mean nFval and t_calc, Exp 4 over Exp 3 (Table 3 against Table 2; 0.117 and 0.121 in
  the paper): z = ln(ours / paper);
* the success rate of Exp 1, 2, 3: Cohen's h, z = 2 asin(sqrt(ours)) - 2 asin(sqrt(paper))
  (a variance-stabilised difference of proportions; 0.2 is called small, 0.8 large);
* distance = sqrt(mean z^2) over the terms a combination has runs for (``n_terms``): a
  screen of Exp 2-3 has 6 of the 11. The paper prints no objective values, so J is not a
  term. t_f, nFval and success are over the runs the tables use (t_f and nFval over
  successful runs), the ratios over all runs (as the verdicts' replanning claims).

Reads the runs frame only.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from idto_study.report.stores.paper import paper_replanning, paper_table2
from idto_study.report.stores.runs import prepare_runs

__all__ = ["TERMS", "TERM_CLAIMS", "leave_one_term_out", "paper_ip_figures", "fingerprint_ranking",
           ]

CONFIGURATION = "paper-ip"
#: The terms, in order: (name, kind) with kind "log" or "rate".
TERMS: tuple[tuple[str, str], ...] = tuple(
    (f"exp{k}_{m}", kind) for k in (1, 2, 3)
    for m, kind in (("t_f", "log"), ("nfval", "log"), ("success", "rate"))
) + (("replan_nfval_ratio", "log"), ("replan_tcalc_ratio", "log"))

#: The verdict claim (``report/stats/verdicts.py``) each term measures: the claims the paper
#: presets were chosen by, so ``fitted`` (calibration, not evidence).
TERM_CLAIMS: dict[str, str] = {
    **{f"exp{k}_{m}": f"t2_exp{k}_ip_{c}" for k in (1, 2, 3)
       for m, c in (("t_f", "tf"), ("nfval", "nfval"), ("success", "success"))},
    "replan_nfval_ratio": "t3_replan_ip_nfval", "replan_tcalc_ratio": "t3_replan_ip_tcalc"}


def paper_ip_figures() -> dict[str, float]:
    """The paper's IP figure of every term (rates as fractions)."""
    t2 = paper_table2()
    ip = t2[t2["configuration"] == "IP"].set_index("experiment")
    out: dict[str, float] = {}
    for k in (1, 2, 3):
        out[f"exp{k}_t_f"] = float(ip.loc[k, "t_f_mean_s"])
        out[f"exp{k}_nfval"] = float(ip.loc[k, "nfval_mean"])
        out[f"exp{k}_success"] = float(ip.loc[k, "success_rate_pct"]) / 100.0
    change = paper_replanning()  # the verdicts' size-weighted Exp 4 / Exp 3 change, in %
    out["replan_nfval_ratio"] = 1.0 + change[("paper-ip", "nfval")] / 100.0
    out["replan_tcalc_ratio"] = 1.0 + change[("paper-ip", "t_calc")] / 100.0
    return out


def _ours(runs: pd.DataFrame) -> dict[str, float]:
    out: dict[str, float] = {}
    for k in (1, 2, 3):
        g = runs[runs["experiment"] == f"exp{k}"]
        if len(g) < 2:
            continue
        ok = g[g["success"].to_numpy(bool)]
        out[f"exp{k}_success"] = float(g["success"].mean())
        if len(ok) >= 2:
            out[f"exp{k}_t_f"] = float(ok["t_f"].mean())
            out[f"exp{k}_nfval"] = float(ok["nfval"].mean())
    e3, e4 = runs[runs["experiment"] == "exp3"], runs[runs["experiment"] == "exp4"]
    if len(e3) >= 2 and len(e4) >= 2:
        out["replan_nfval_ratio"] = float(e4["nfval"].mean() / e3["nfval"].mean())
        out["replan_tcalc_ratio"] = float(e4["t_calc"].mean() / e3["t_calc"].mean())
    return out


def _term(kind: str, ours: float, paper: float) -> float:
    if not (np.isfinite(ours) and np.isfinite(paper)):
        return math.nan
    if kind == "rate":
        return 2 * math.asin(math.sqrt(ours)) - 2 * math.asin(math.sqrt(paper))
    return math.log(ours / paper) if ours > 0 and paper > 0 else math.nan


def _settings(label: str) -> dict[str, str]:
    return dict(part.split("=", 1) for part in label.split("|") if "=" in part)


def fingerprint_ranking(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per combination (the paper-ip runs' ablation label), ranked by distance:
    ``rank, combination, distance, n_terms, n_runs``, the settings (one column each),
    then per term ``z_<term>`` and ``ours_<term>``. Empty without paper-ip runs at
    ablation points."""
    df = prepare_runs(runs)
    df = df[(df["configuration"] == CONFIGURATION) & (df["ablation"] != "")]
    if df.empty:
        return pd.DataFrame()
    paper = paper_ip_figures()
    rows = []
    for label, g in df.groupby("ablation", sort=False):
        ours = _ours(g)
        z = {name: _term(kind, ours.get(name, math.nan), paper[name]) for name, kind in TERMS}
        have = [v for v in z.values() if np.isfinite(v)]
        row = dict(combination=label, n_runs=len(g), n_terms=len(have),
                   distance=math.sqrt(float(np.mean(np.square(have)))) if have else math.nan,
                   **_settings(label))
        row.update({f"z_{k}": v for k, v in z.items()})
        row.update({f"ours_{k}": ours.get(k, math.nan) for k, _ in TERMS})
        rows.append(row)
    out = pd.DataFrame(rows).sort_values(["distance", "combination"], na_position="last")
    out.insert(0, "rank", np.arange(1, len(out) + 1))
    return out.reset_index(drop=True)


def leave_one_term_out(rank: pd.DataFrame) -> pd.DataFrame:
    """An honest restatement of the choice: for each term, the combination the distance
    over the *other* terms ranks first, and its z on the held-out term, beside the z of the
    combination the full distance chose. A choice that holds its held-out terms near 0
    predicts figures it was not fitted to; one that does not was fitted term by term.

    Returns one row per term with runs: ``term, chosen, same_as_full, distance_others,
    z_held_out, z_full_choice`` (empty without a ranking)."""
    ranked = rank.dropna(subset=["distance"]) if len(rank) else rank
    if ranked.empty:
        return pd.DataFrame()
    terms = [t for t, _ in TERMS if f"z_{t}" in ranked and ranked[f"z_{t}"].notna().any()]
    full = ranked.iloc[0]
    rows = []
    for t in terms:
        others = ranked[[f"z_{o}" for o in terms if o != t]].to_numpy(float)
        with np.errstate(all="ignore"):
            d = np.sqrt(np.nanmean(others ** 2, axis=1))
        order = np.lexsort((ranked["combination"].to_numpy(str), np.where(np.isfinite(d), d, np.inf)))
        pick = ranked.iloc[int(order[0])]
        rows.append(dict(term=t, chosen=pick["combination"],
                         same_as_full=pick["combination"] == full["combination"],
                         distance_others=float(d[order[0]]), z_held_out=float(pick[f"z_{t}"]),
                         z_full_choice=float(full[f"z_{t}"])))
    return pd.DataFrame(rows)


