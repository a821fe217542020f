"""Does a conclusion generalise? Each claim judged scenario by scenario over the suite.

The rules below were written before the suite was run (docs/results.md, "Beyond the
paper's scenarios"), and every rule is judged the same way on the paper's Exp 1-3 (Exp 4
for a replanning claim) and on each generated scenario:

A run *hits* when it succeeded, its design holds on the dense judge's 2000 points and its
fuel is within 1 % of the scenario's best known (``gap <= 0.01``).

=========================  =================================================================
de_slowest                 paper-de's median nFval is above paper-hybrid's and paper-ip's
de_most_reliable           paper-de's success share is at least paper-hybrid's and paper-ip's
ip_longest                 paper-ip's median t_f (successes) is above paper-hybrid's and DE's
hybrid_cheaper_than_de     paper-hybrid's median nFval is below paper-de's
replanning_cheaper         on the twin, paper-hybrid's median nFval replanning from its designs
                           is below its median nFval planning the scenario from the LHS
realtime_within_1pct       realtime hits on at least 99 % of the starts (20 of 20)
realtime_replan_within_1pct  the same on the replan twin
converged_ip_within_1pct   converged-ip hits on at least 99 % of the starts
realtime_fastest           realtime's median t_calc is below every other configuration's
                           (the runs of one scenario are of one batch, interleaved)
peer_holds                 the B-spline (SNOPT) converges and holds on 2000 points on at least
                           90 % of its starts
curve_costs_under_0.1pct   the scenario's IDTO best known is at most 0.1 % above the best
                           dense-feasible B-spline path
=========================  =================================================================

A claim with no evidence on a scenario (no success to take a median of) is ``n/a`` there
and not counted. Over the generated scenarios a claim **generalises** when the Wilson 95 %
interval of the share of scenarios where it holds has its lower end at or above
:data:`GENERAL` (80 %), **does not generalise** when its upper end is below it, and is
**undecided** otherwise.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from idto_study.report.stats.intervals import wilson_interval

__all__ = ["CLAIMS", "GENERAL", "GENERALITY_COLUMNS", "SuiteData", "generality_table",
           "hits", "scenario_table"]

#: The share of scenarios a general claim holds on (the lower end of its interval).
GENERAL = 0.8
HIT_GAP = 0.01
GENERALITY_COLUMNS = ("claim", "source", "statement", "verdict_exp123", "held_exp123",
                      "scenarios_holding", "scenarios_judged", "share", "ci_low", "ci_high",
                      "verdict")


@dataclass(frozen=True)
class SuiteData:
    """What the claims read: the suite's runs, the peer's solves, and its scenarios."""

    runs: pd.DataFrame  # the suite store's runs (prepared)
    peers: pd.DataFrame  # the peers store's solves (judged_solves)
    paper: tuple[str, ...]  # the paper's scenarios in the suite (exp1..exp3)
    generated: tuple[str, ...]  # the generated scenarios
    twins: dict[str, str]  # base scenario -> its replan experiment
    best: dict[str, float]  # scenario -> best-known fuel


def _dense_ok(df: pd.DataFrame) -> pd.Series:
    if "dense.feasible" in df.columns:
        return df["dense.feasible"].fillna(False).astype(bool)
    if "dense" in df.columns:
        return df["dense"].map(lambda d: bool(isinstance(d, dict) and d.get("feasible")))
    return pd.Series(False, index=df.index)


def hits(runs: pd.DataFrame) -> pd.Series:
    """Whether each run hits (module doc)."""
    gap = pd.to_numeric(runs.get("gap", pd.Series(np.nan, index=runs.index)), errors="coerce")
    return runs["success"].astype(bool) & _dense_ok(runs) & (gap <= HIT_GAP)


def _group(runs: pd.DataFrame, experiment: str, configuration: str) -> pd.DataFrame:
    return runs[(runs["experiment"] == experiment) & (runs["configuration"] == configuration)]


def _median(runs: pd.DataFrame, exp: str, conf: str, col: str, successes: bool = False) -> float:
    g = _group(runs, exp, conf)
    if successes:
        g = g[g["success"].astype(bool)]
    v = pd.to_numeric(g[col], errors="coerce").dropna()
    return float(v.median()) if len(v) else math.nan


def _share(runs: pd.DataFrame, exp: str, conf: str, flag: Callable[[pd.DataFrame], pd.Series]
           ) -> float:
    g = _group(runs, exp, conf)
    return float(flag(g).mean()) if len(g) else math.nan


def _above(a: float, others: Sequence[float]) -> bool | None:
    if not math.isfinite(a) or not all(math.isfinite(o) for o in others):
        return None
    return all(a > o for o in others)


def _success(g: pd.DataFrame) -> pd.Series:
    return g["success"].astype(bool)


H, D, IP = "paper-hybrid", "paper-de", "paper-ip"


def _de_slowest(s: SuiteData, e: str) -> bool | None:
    return _above(_median(s.runs, e, D, "nfval"), [_median(s.runs, e, c, "nfval") for c in (H, IP)])


def _de_most_reliable(s: SuiteData, e: str) -> bool | None:
    de = _share(s.runs, e, D, _success)
    others = [_share(s.runs, e, c, _success) for c in (H, IP)]
    if not math.isfinite(de) or not all(math.isfinite(o) for o in others):
        return None
    return all(de >= o for o in others)


def _ip_longest(s: SuiteData, e: str) -> bool | None:
    return _above(_median(s.runs, e, IP, "t_f", True),
                  [_median(s.runs, e, c, "t_f", True) for c in (H, D)])


def _hybrid_cheaper(s: SuiteData, e: str) -> bool | None:
    return _above(_median(s.runs, e, D, "nfval"), [_median(s.runs, e, H, "nfval")])


def _replanning_cheaper(s: SuiteData, e: str) -> bool | None:
    twin = s.twins.get(e)
    if twin is None:
        return None
    return _above(_median(s.runs, e, H, "nfval"), [_median(s.runs, twin, H, "nfval")])


def _within(conf: str, replan: bool = False) -> Callable[[SuiteData, str], bool | None]:
    def judge(s: SuiteData, e: str) -> bool | None:
        exp = s.twins.get(e) if replan else e
        if exp is None or exp not in s.best:  # no best known: no gap to judge
            return None
        share = _share(s.runs, exp, conf, hits)
        return None if not math.isfinite(share) else share >= 0.99
    return judge


def _realtime_fastest(s: SuiteData, e: str) -> bool | None:
    confs = sorted(set(s.runs.loc[s.runs["experiment"] == e, "configuration"]) - {"realtime"})
    rt = _median(s.runs, e, "realtime", "t_calc")
    others = [_median(s.runs, e, c, "t_calc") for c in confs]
    if not others or not math.isfinite(rt) or not all(math.isfinite(o) for o in others):
        return None
    return all(rt < o for o in others)


def _peer_holds(s: SuiteData, e: str) -> bool | None:
    g = s.peers[s.peers["experiment"] == e] if len(s.peers) else s.peers
    return None if not len(g) else float(g["success"].mean()) >= 0.9


def _curve_cost(s: SuiteData, e: str) -> bool | None:
    g = s.peers[(s.peers["experiment"] == e) & s.peers["success"]] if len(s.peers) else s.peers
    if not len(g) or e not in s.best:
        return None
    return (s.best[e] - float(g["fuel"].min())) / s.best[e] <= 1e-3


@dataclass(frozen=True)
class Claim:
    name: str
    source: str  # "paper" (Theron et al.) or "ours" (this study's headline)
    statement: str
    judge: Callable[[SuiteData, str], bool | None]
    replan: bool = False  # judged on the twin: Exp 4 is the paper's


#: Every claim the suite judges (module doc), in the report's order.
CLAIMS: tuple[Claim, ...] = (
    Claim("de_slowest", "paper", "DE needs the most evaluations", _de_slowest),
    Claim("de_most_reliable", "paper", "DE succeeds at least as often as the others",
          _de_most_reliable),
    Claim("ip_longest", "paper", "IP's designs fly longest", _ip_longest),
    Claim("hybrid_cheaper_than_de", "paper", "the hybrid needs fewer evaluations than DE",
          _hybrid_cheaper),
    Claim("replanning_cheaper", "paper", "replanning from the hybrid's designs is cheaper than "
          "planning", _replanning_cheaper, replan=True),
    Claim("realtime_within_1pct", "ours", "the real-time planner is within 1 % on >= 99 % of "
          "starts", _within("realtime")),
    Claim("realtime_replan_within_1pct", "ours", "the real-time planner replans within 1 % on "
          ">= 99 % of starts", _within("realtime", replan=True), replan=True),
    Claim("converged_ip_within_1pct", "ours", "converged-ip is within 1 % on >= 99 % of starts",
          _within("converged-ip")),
    Claim("realtime_fastest", "ours", "the real-time planner is the fastest configuration",
          _realtime_fastest),
    Claim("peer_holds", "ours", "the B-spline peer holds between its points on >= 90 % of "
          "starts", _peer_holds),
    Claim("curve_costs_under_0.1pct", "ours", "the 7-variable curve costs at most 0.1 % fuel "
          "against the B-spline", _curve_cost),
)


def scenario_table(data: SuiteData) -> pd.DataFrame:
    """One row per base scenario (paper and generated), one column per claim: True,
    False or None (n/a)."""
    rows = []
    for e in (*data.paper, *data.generated):
        rows.append(dict(scenario=e, paper=e in data.paper,
                         **{c.name: c.judge(data, e) for c in CLAIMS}))
    return pd.DataFrame(rows)


def _verdict(lo: float, hi: float) -> str:
    if lo >= GENERAL:
        return "generalises"
    if hi < GENERAL:
        return "does not generalise"
    return "undecided"


def generality_table(table: pd.DataFrame) -> pd.DataFrame:
    """``generality.csv``: per claim, its verdict on Exp 1-3 (how many of them it holds
    on), the generated scenarios where it holds, the share with its Wilson interval, and
    the verdict (module doc)."""
    paper = table[table["paper"]]
    gen = table[~table["paper"]]
    out = []
    for c in CLAIMS:
        p = [v for v in paper[c.name] if v is not None]
        g = [v for v in gen[c.name] if v is not None]
        k, n = int(sum(g)), len(g)
        lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
        held = int(sum(p))
        where = "twins of Exp 1-3; Exp 4 is Exp 2's" if c.replan else "Exp 1-3"
        out.append(dict(
            claim=c.name, source=c.source, statement=c.statement,
            verdict_exp123=("n/a" if not p else "holds" if held == len(p) else
                            "fails" if held == 0 else "mixed"),
            held_exp123=f"{held} of {len(p)} ({where})" if p else "n/a",
            scenarios_holding=k, scenarios_judged=n,
            share=k / n if n else math.nan, ci_low=lo, ci_high=hi,
            verdict=_verdict(lo, hi) if n else "n/a"))
    return pd.DataFrame(out, columns=list(GENERALITY_COLUMNS))
