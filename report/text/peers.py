"""The text of the peers page: its table of rows (:func:`peers_text_table`) and its answers
(:func:`peers_answers`: does the paper's 7-variable curve cost fuel, how much, and which
row gets within a gap fastest)."""
from __future__ import annotations

import math

import pandas as pd

from idto_study.report.stats.numbers import interval, sig3
from idto_study.report.stats.peers import GAP_TARGETS, IDTO_FORMULATIONS, RESOLUTION, lead_ratio
from idto_study.report.text.tables import TextTable
from idto_study.runners.studies.peers import FREE

__all__ = ["peers_text_table", "fastest_row", "peers_answers", "target_verdict", "targets_text_table"]


def peers_text_table(t: pd.DataFrame) -> TextTable:
    header = ["Row", "Success [%] [95 % CI]", "Engineering 1e-2 [%]", "Median gap [%] [95 % CI]",
              "Best gap [%]", "t_f [s]", "t_calc median / p95 [s]", "nFval", "Max dense viol."]
    def ci(v: float, lo: float, hi: float) -> str:
        return "–" if not math.isfinite(v) else (
            f"{sig3(v)} {interval(lo, hi)}" if math.isfinite(lo) else sig3(v))

    rows = [[f"{r['experiment']} {r['row']}",
             ci(r["success_pct"], r["success_lo_pct"], r["success_hi_pct"]),
             sig3(r["engineering_pct"]),
             ci(r["median_gap_pct"], r["gap_lo_pct"], r["gap_hi_pct"]),
             sig3(r["best_gap_pct"]), sig3(r["t_f_median_s"]),
             f"{sig3(r['t_calc_median_s'])} / {sig3(r['t_calc_p95_s'])}",
             sig3(r["nfval_median"]), sig3(r["max_dense_violation"])]
            for _, r in t.iterrows()]
    return TextTable(title="", header=header, rows=rows, short_header=list(header),
                     caption="Success: the solver converged and its path is feasible at 1e-3 "
                             "on 2000 points (the dense judge, the same for every row); "
                             "Engineering: the same at 1e-2. Gap: judged fuel against the best "
                             "any formulation found on the experiment, over the successful "
                             "solves (median with its bootstrap 95 % interval). nFval: model "
                             "evaluations (IDTO, Drake peers) or NLP function evaluations "
                             "(CasADi). Max dense viol.: the largest constraint violation on "
                             "the 2000 points over all solves (units of the constraint: m, N, "
                             "m/s, g). Rows: formulation/variant-size/solver, +pad: constraints "
                             "padded by their sample spacing.")


def fastest_row(t: pd.DataFrame, exp: str, target: float) -> str:
    """The row with the least median t_calc whose median gap is within ``target`` and which
    succeeds on at least half of its starts."""
    g = t[(t["experiment"] == exp) & (t["success_pct"] >= 50)
          & (t["median_gap_pct"] <= 100 * target)]
    if g.empty:
        return f"no row reaches a median gap of {100 * target:g} % with half its starts"
    r = g.sort_values("t_calc_median_s").iloc[0]
    return (f"{r['row']} reaches a median gap of {100 * target:g} % fastest "
            f"({sig3(r['t_calc_median_s'])} s median, {sig3(r['success_pct'])} % success)")


def _reach(r: pd.Series) -> str:
    return (f"median {sig3(r['median_time_s'])} s {interval(r['time_lo_s'], r['time_hi_s'])}, "
            f"{int(r['reached'])}/{int(r['n'])} starts reach it "
            f"{interval(r['reached_lo_pct'], r['reached_hi_pct'])} %")


def target_verdict(tt: pd.DataFrame, d: pd.DataFrame, exp: str, target: float,
                   planner: str = "idto-7/realtime") -> str:
    """Which row reaches ``target`` first on ``exp`` (least median time to it over all its
    starts, a miss never reaching it), the best-tuned peer (the fastest row of another
    formulation than the 7-variable design's) and the planner's lead over that peer as a
    ratio of median times with its interval."""
    g = tt[(tt["experiment"] == exp) & (tt["target_pct"] == 100 * target)]
    g = g[g["median_time_s"] < math.inf].sort_values("median_time_s")
    head = f"{exp}, within {100 * target:g} % of the best fuel"
    if g.empty:
        return f"{head}: no row reaches it on half its starts."
    first = g.iloc[0]
    line = f"{head}: {first['row']} first ({_reach(first)})"
    peers = g[~g["formulation"].isin(IDTO_FORMULATIONS)]
    if peers.empty:
        return line + "; no peer formulation reaches it on half its starts."
    peer = peers.iloc[0]
    line += ("; the first is the best-tuned peer" if peer["row"] == first["row"]
             else f"; the best-tuned peer {peer['row']} ({_reach(peer)})")
    mine = g[g["row"] == planner]
    if mine.empty:
        return line + f"; {planner} does not reach it on half its starts."
    ratio, lo, hi = lead_ratio(d, exp, peer["row"], planner, target)
    return line + (f"; {planner}'s lead over it: {sig3(ratio)}x {interval(lo, hi)} "
                   "(the peer's median time over the planner's)")


def targets_text_table(tt: pd.DataFrame) -> TextTable:
    rows = [[f"{r['experiment']} {r['row']}", f"{r['target_pct']:g}",
             f"{int(r['reached'])}/{int(r['n'])} {interval(r['reached_lo_pct'], r['reached_hi_pct'])}",
             f"{sig3(r['median_time_s'])} {interval(r['time_lo_s'], r['time_hi_s'])}"]
            for _, r in tt.iterrows()]
    header = ["Row", "Target gap [%]", "Starts reaching it [95 % CI, %]",
              "Median time to it [s] [95 % CI]"]
    return TextTable(title="", header=header, rows=rows, short_header=list(header),
                     caption="A start reaches the target when its solve succeeds (converged, "
                             "feasible at 1e-3 on 2000 points) with judged fuel within the "
                             "target of the best any formulation found on the experiment; its "
                             "time is the row's t_calc (a warm start's includes the real-time "
                             "plan and its conversion). The median is over all starts, a miss "
                             "counting as never (∞ when fewer than half reach it); intervals: "
                             "Wilson for the count, percentile bootstrap for the median.")


def peers_answers(t: pd.DataFrame, d: pd.DataFrame, tt: pd.DataFrame | None = None) -> list[str]:
    """The answers: does the 7-variable curve cost fuel, how much, who gets there fastest."""
    lines = []
    for exp in [e for e in t["experiment"].unique() if not str(e).endswith(FREE)]:
        dd = d[(d["experiment"] == exp) & d["success"]]
        if dd.empty:
            lines.append(f"{exp}: no solve succeeded under the dense judge.")
            continue
        best = dd.loc[dd["fuel"].idxmin()]
        idto = dd[dd["formulation"].isin(["idto", "casadi-idto"])]
        if idto.empty:
            lines.append(f"{exp}: no 7-variable solve succeeded; the best is {best['row']}.")
            continue
        ib = float(idto["fuel"].min())
        cost = (ib - float(best["fuel"])) / float(best["fuel"])
        word = ("costs no fuel the judge can resolve" if cost <= RESOLUTION else
                f"costs {100 * cost:.3g} % fuel ({1e6 * (ib - best['fuel']):.3g} mg)")
        lines.append(
            f"{exp}: the best 7-variable design ({sig3(1e3 * ib)} g, judged on 2000 points) "
            f"against the best of any formulation ({best['row']}, start {int(best['start_index'])}: "
            f"{sig3(1e3 * float(best['fuel']))} g): the paper's curve {word} "
            f"(resolution {100 * RESOLUTION:g} %).")
        free = d[(d["experiment"] == f"{exp}{FREE}") & d["success"]]
        if len(free):
            lb = float(free["fuel"].min())
            lines.append(f"{exp}: without its spheres the least fuel found is {sig3(1e3 * lb)} g "
                         f"(the no-sphere relaxation, {len(free)} solves): the spheres cost "
                         f"{100 * (float(best['fuel']) - lb) / lb:.3g} % of fuel, against which "
                         f"the 7-variable curve's cost is {100 * cost:.3g} %.")
        if tt is None:
            lines += [f"{exp}: " + fastest_row(t, exp, tau) + "." for tau in GAP_TARGETS]
        else:
            lines += [target_verdict(tt, d, exp, tau).rstrip(".") + "." for tau in GAP_TARGETS]
    return lines
