"""Claim by claim: did this study reproduce the paper? (``verdict.csv``)

Each claim is one statement of Theron et al. (ICAS 2018), Tables 2 and 3, with the
paper's own figure, ours from the stored runs with a 95 % interval, and a verdict by the
rule of ``docs/results.md#verdicts`` (written once, here, as :func:`verdict`):

* a **value** claim (a success rate, a t_f mean, a suitability) is ``reproduced`` when
  the paper's figure lies in our interval, else ``not reproduced``;
* an **order** claim ("IP is the fastest") is a ratio or a difference that exceeds its
  tie (1 or 0) when the claim holds, taken against the rival closest to breaking it:
  ``reproduced`` when our interval lies wholly past the tie, ``reversed`` when wholly on
  the other side, ``not reproduced`` when it holds the tie (we cannot tell them apart);
* a **direction** claim (a relative change in %) is ``reproduced`` when our interval lies
  wholly on the paper's side of 0 and our value is within a factor 10 of the paper's,
  ``reversed`` when it lies wholly on the other side, else ``not reproduced``;
* ``not testable``: too few runs (fewer than 2 on a side) or no interval.

Reads the runs frame only (as every report does); the paper's figures come from
:mod:`report.paper`, never typed in here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from report.metrics import bootstrap_mean_ci, bootstrap_ratio_ci, rate_difference_ci, wilson_interval
from report.paper import paper_table2, paper_table3
from report.runs import (
    PAPER_CONFIGURATIONS,
    PAPER_EXPERIMENTS,
    PAPER_TABLE2_EXPERIMENTS,
    REPLANNING_EXPERIMENT,
    baseline_runs,
    experiment_number,
    prepare_runs,
)

__all__ = ["COLUMNS", "VERDICTS", "EQ2_NOTE", "NODES_NOTE", "NOTE_SEP", "verdict", "verdict_table",
           "verdict_counts"]

COLUMNS = ("claim_id", "claim", "paper_value", "our_value", "our_ci_low", "our_ci_high",
           "unit", "verdict", "note")
VERDICTS = ("reproduced", "not reproduced", "reversed", "not testable")
#: Said in every row of a study that minimises Eq. 2 as printed.
EQ2_NOTE = ("Eq. 2 as printed: its optimum flies at the 60 s t_f bound (docs/results.md), "
            "a setting the paper's own flights show it did not minimise")
#: Said in every row: the paper's configurations keep the paper's node definition.
NODES_NOTE = ("Judged at the paper's 400 nodes: the paper presets are not padded (our "
              "planners and references hold on 2000 points; docs/results.md, \"Between the "
              "nodes\")")
#: Between the notes of one row (a side-by-side page says a note all studies share once).
NOTE_SEP = " · "
#: Factor within which a direction claim's size must agree (an order of magnitude).
MAGNITUDE = 10.0
_NAMES = {"paper-hybrid": "hybrid", "paper-de": "DE", "paper-ip": "IP"}
_CODES = {"paper-hybrid": "hybrid", "paper-de": "de", "paper-ip": "ip"}


def verdict(kind: str, paper: float, ours: float, lo: float, hi: float,
            tie: float = 0.0) -> str:
    """The verdict of one claim (the rule of the module docstring)."""
    if not all(np.isfinite([ours, lo, hi])):
        return "not testable"
    if kind == "value":
        return "reproduced" if lo <= paper <= hi else "not reproduced"
    if kind == "order":
        return "reproduced" if lo > tie else "reversed" if hi < tie else "not reproduced"
    if kind == "direction":
        side = math.copysign(1.0, paper)
        if (lo > 0 if side < 0 else hi < 0):
            return "reversed"
        wholly = hi < 0 if side < 0 else lo > 0
        sized = ours != 0 and 1.0 / MAGNITUDE <= abs(ours / paper) <= MAGNITUDE
        return "reproduced" if wholly and sized else "not reproduced"
    raise ValueError(f"unknown claim kind {kind!r}: use value, order or direction")


@dataclass(frozen=True)
class _Row:
    claim_id: str
    claim: str
    kind: str
    paper: float
    ours: tuple[float, float, float]  # value, low, high
    unit: str
    tie: float = 0.0

    def as_dict(self, note: str) -> dict:
        v, lo, hi = self.ours
        return dict(claim_id=self.claim_id, claim=self.claim, paper_value=self.paper,
                    our_value=v, our_ci_low=lo, our_ci_high=hi, unit=self.unit,
                    verdict=verdict(self.kind, self.paper, v, lo, hi, self.tie), note=note)


def _ok(g: pd.DataFrame) -> pd.DataFrame:
    return g[g["success"].to_numpy(bool)]


def _rate(g: pd.DataFrame) -> tuple[float, float, float]:
    n, k = len(g), int(g["success"].to_numpy(bool).sum())
    lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
    return (100.0 * k / n if n else math.nan, 100.0 * lo, 100.0 * hi)


def _mean(values: np.ndarray, n_resamples: int, seed: int) -> tuple[float, float, float]:
    v = np.asarray(values, float)
    lo, hi = bootstrap_mean_ci(v, n_resamples=n_resamples, seed=seed)
    return (float(v.mean()) if v.size >= 2 else math.nan, lo, hi)


def _suitability(g: pd.DataFrame) -> tuple[float, float, float]:
    ok = _ok(g)
    k = int((ok["t_calc"].to_numpy(float) < ok["t_f"].to_numpy(float)).sum())
    n = len(ok)
    lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
    return (100.0 * k / n if n >= 2 else math.nan, 100.0 * lo, 100.0 * hi)


def _binding(cands: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    """The comparison closest to breaking an order claim: the lowest lower bound."""
    finite = [c for c in cands if np.isfinite(c[1])]
    return min(finite, key=lambda c: c[1]) if len(finite) == len(cands) and cands else (
        math.nan, math.nan, math.nan)


def _table2_rows(df: pd.DataFrame, n_resamples: int, seed: int) -> list[_Row]:
    paper = paper_table2()
    rows: list[_Row] = []
    for exp in PAPER_TABLE2_EXPERIMENTS:
        k = experiment_number(exp)
        sub = df[df["experiment"] == exp]
        groups = {c: sub[sub["configuration"] == c] for c in PAPER_CONFIGURATIONS}
        pv = {c: paper[(paper["experiment"] == k) & (paper["configuration"] == p)].iloc[0]
              for c, p in PAPER_CONFIGURATIONS.items()}
        rows += _experiment_rows(k, groups, pv, n_resamples, seed)
    return rows


def _experiment_rows(k: int, groups: dict[str, pd.DataFrame], pv: dict[str, pd.Series],
                     n_resamples: int, seed: int) -> list[_Row]:
    """The Table 2 claims of Exp ``k``: ``groups`` our runs, ``pv`` the paper's row, by
    configuration."""
    def ratio(col: str, num: str, den: str) -> tuple[float, float, float]:
        return bootstrap_ratio_ci(_ok(groups[num])[col], _ok(groups[den])[col],
                                  n_resamples=n_resamples, seed=seed)

    def paper_ratio(col: str, num: str, den: str) -> float:
        return float(pv[num][col] / pv[den][col])

    others = {c: [o for o in PAPER_CONFIGURATIONS if o != c] for c in PAPER_CONFIGURATIONS}
    ip, de = "paper-ip", "paper-de"
    rows = [
        _Row(f"t2_exp{k}_ip_fastest", f"Exp {k}: IP has the lowest mean t_calc (ratio of the "
             "closest rival's mean to IP's)", "order",
             min(paper_ratio("t_calc_mean_s", o, ip) for o in others[ip]),
             _binding([ratio("t_calc", o, ip) for o in others[ip]]), "x", 1.0),
        _Row(f"t2_exp{k}_de_slowest", f"Exp {k}: DE has the highest mean t_calc (ratio of "
             "DE's mean to the closest rival's)", "order",
             min(paper_ratio("t_calc_mean_s", de, o) for o in others[de]),
             _binding([ratio("t_calc", de, o) for o in others[de]]), "x", 1.0),
    ]
    diffs = []
    for o in others[de]:
        d, lo, hi = rate_difference_ci(int(groups[de]["success"].sum()), len(groups[de]),
                                       int(groups[o]["success"].sum()), len(groups[o]))
        diffs.append((100 * d, 100 * lo, 100 * hi))
    rows.append(_Row(f"t2_exp{k}_de_most_reliable", f"Exp {k}: DE has the highest success "
                     "rate (difference to the closest rival)", "order",
                     min(float(pv[de]["success_rate_pct"] - pv[o]["success_rate_pct"])
                         for o in others[de]), _binding(diffs), "pp"))
    rows.append(_Row(f"t2_exp{k}_ip_longest_tf", f"Exp {k}: IP's designs fly the longest "
                     "(ratio of IP's mean t_f to the closest rival's)", "order",
                     min(paper_ratio("t_f_mean_s", ip, o) for o in others[ip]),
                     _binding([ratio("t_f", ip, o) for o in others[ip]]), "x", 1.0))
    for c in ("paper-hybrid", "paper-ip"):
        rows.append(_Row(f"t2_exp{k}_{_CODES[c]}_tf", f"Exp {k}: {_NAMES[c]} mean t_f", "value",
                         float(pv[c]["t_f_mean_s"]),
                         _mean(_ok(groups[c])["t_f"], n_resamples, seed), "s"))
    for c in PAPER_CONFIGURATIONS:
        rows.append(_Row(f"t2_exp{k}_{_CODES[c]}_success", f"Exp {k}: {_NAMES[c]} success rate",
                         "value", float(pv[c]["success_rate_pct"]), _rate(groups[c]), "%"))
    for c in PAPER_CONFIGURATIONS:
        rows.append(_Row(f"t2_exp{k}_{_CODES[c]}_suitability", f"Exp {k}: {_NAMES[c]} "
                         "suitability (t_calc < t_f)", "value",
                         float(pv[c]["suitability_pct"]), _suitability(groups[c]), "%"))
    return rows


def paper_replanning() -> dict[tuple[str, str], float]:
    """The paper's replanning changes in % (Exp 4, all groups weighted by size, against
    Exp 3 of the same configuration): ``{(configuration, "nfval" | "t_calc"): %}``."""
    t2, t3 = paper_table2(), paper_table3()
    out = {}
    for c in ("paper-ip", "paper-hybrid"):
        p = PAPER_CONFIGURATIONS[c]
        g = t3[(t3["configuration"] == p) & (t3["group"] != "Exp3")]
        ref = t2[(t2["experiment"] == 3) & (t2["configuration"] == p)].iloc[0]
        w = g["n_trajectories"].to_numpy(float)
        for what, col in (("nfval", "nfval_mean"), ("t_calc", "t_calc_mean_s")):
            mean4 = float((g[col].to_numpy(float) * w).sum() / w.sum())
            out[(c, what)] = 100.0 * (mean4 / float(ref[col]) - 1.0)
    return out


def _replan_rows(df: pd.DataFrame, n_resamples: int, seed: int) -> list[_Row]:
    paper = paper_replanning()
    rows = []
    for c in ("paper-ip", "paper-hybrid"):
        e4 = df[(df["experiment"] == REPLANNING_EXPERIMENT) & (df["configuration"] == c)]
        e3 = df[(df["experiment"] == "exp3") & (df["configuration"] == c)]
        for what, col, code in (("nfval", "nfval", "nfval"), ("t_calc", "t_calc", "tcalc")):
            r, lo, hi = bootstrap_ratio_ci(e4[col], e3[col], n_resamples=n_resamples, seed=seed)
            if not np.isfinite(r) and len(e4) and len(e3) and e3[col].mean() > 0:
                r = float(e4[col].mean() / e3[col].mean())  # the change, without an interval
            rows.append(_Row(f"t3_replan_{_CODES[c]}_{code}",
                             f"Replanning (Exp 4, all trajectories) changes {_NAMES[c]}'s mean "
                             f"{'nFval' if what == 'nfval' else 't_calc'} against Exp 3 (all "
                             "runs)", "direction", paper[(c, what)],
                             (100 * (r - 1), 100 * (lo - 1), 100 * (hi - 1)), "%"))
    return rows


def verdict_table(runs: pd.DataFrame, *, objective: str | None = None, n_resamples: int = 2000,
                  seed: int = 0) -> pd.DataFrame:
    """The claims of Tables 2 and 3 with the paper's figure, ours and a verdict.

    Parameters
    ----------
    runs : pandas.DataFrame
        The study's runs (raw or prepared); its baseline runs of the paper's three
        configurations on the paper's experiments (Exp 1-4) are used.
    objective : str, optional
        The study's objective; ``"paper"`` (Eq. 2 as printed) adds :data:`EQ2_NOTE`.

    Returns
    -------
    pandas.DataFrame
        One row per claim, columns :data:`COLUMNS`; empty when the study has none of the
        paper's configurations on the paper's experiments (a study of other experiments
        tests none of its claims).
    """
    df = baseline_runs(prepare_runs(runs))
    df = df[df["configuration"].isin(list(PAPER_CONFIGURATIONS))
            & df["experiment"].isin(list(PAPER_EXPERIMENTS))]
    if df.empty:
        return pd.DataFrame(columns=list(COLUMNS))
    note = NODES_NOTE + (NOTE_SEP + EQ2_NOTE if objective == "paper" else "")
    rows = _table2_rows(df, n_resamples, seed) + _replan_rows(df, n_resamples, seed)
    return pd.DataFrame([r.as_dict(note) for r in rows], columns=list(COLUMNS))


def verdict_counts(table: pd.DataFrame) -> dict[str, int]:
    """How many claims got each verdict (every verdict named, 0 where none)."""
    counts = table["verdict"].value_counts() if len(table) else pd.Series(dtype=int)
    return {v: int(counts.get(v, 0)) for v in VERDICTS}

