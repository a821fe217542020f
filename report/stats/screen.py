"""Findings of a one-factor-at-a-time ablation (a study's ``[screen]``), from logged runs only.

Every run of a screen carries its factor, level and context (the crossed values, e.g.
``objective=fuel``); a level's runs are paired with the base runs of the same
experiment, configuration, context and start, so each effect is a paired difference.
Per factor this module makes one table (:func:`effects`: each measure at the level and
at the base, the difference with a 95 % interval, pooled over the experiments), the
interactions with the crossed factor and between factors whose combination was run
(:func:`interactions`), one figure (:func:`report.figures.screen.factor_figure`) and
the sentences of the "Findings" section (:func:`findings`), each generated from a
table cell it names.

Intervals: Wilson for a rate; BCa bootstrap (:func:`report.stats.intervals.bootstrap_mean_ci`)
of the mean paired difference for a difference of rates, and of the mean paired
log-ratio for t_calc (reported as a geometric-mean ratio).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from idto_study.report.stats.intervals import (
    bootstrap_mean_ci,
    two_sample_difference_interval,
    wilson_interval,
)
from idto_study.report.stats.quality import add_targets

__all__ = ["MEASURES", "PAPER_RANGES", "screen_runs", "effects", "interactions", "screen_findings",
           "Finding"]

#: Rate measures: column -> (label, phrase in a sentence).
RATES: dict[str, tuple[str, str]] = {
    "success": ("success", "success"),
    "within": ("within 1 %", "share of runs within 1 % of the reference optimum"),
    "fine": ("feasible on the fine grid", "share of designs feasible on the fine grid"),
}
#: Every measure of an effects table, in column order.
MEASURES = ("success", "within", "fine", "t_calc", "ttt", "gap")
#: The paper's success ranges on Exp 1-3 (Table 2), per configuration, in %.
PAPER_RANGES: dict[str, tuple[float, float]] = {"paper-ip": (57.0, 74.0),
                                                "paper-hybrid": (92.0, 94.0)}
_KEY = ["experiment", "configuration", "context", "start_index"]


def _float(series: pd.Series) -> np.ndarray:
    return pd.to_numeric(series, errors="coerce").to_numpy(float)


def screen_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """The runs of a screen with the measures as columns: ``success``, ``within``
    (NaN without a reference optimum), ``fine`` (NaN if not re-judged), ``t_calc``,
    ``ttt`` (seconds to within 1 %, inf if never), ``gap`` (NaN unless feasible)."""
    if "ablation_factor" not in runs.columns:
        return pd.DataFrame()
    df = runs[runs["ablation_factor"].notna()].copy()
    if df.empty:
        return df
    df["factor"] = df["ablation_factor"].astype(str)
    df["level"] = df["ablation_level"].astype(str)
    ctx = df["ablation_context"] if "ablation_context" in df.columns else pd.Series("", index=df.index)
    df["context"] = ["" if not isinstance(c, str) else c for c in ctx]
    df["success"] = df["success"].astype(bool)
    q = df.get("quality.tau_1e-02", pd.Series(np.nan, index=df.index))
    df["within"] = [np.nan if v is None or (isinstance(v, float) and math.isnan(v)) else float(bool(v))
                    for v in q]
    fine = df.get("fine.success", pd.Series(np.nan, index=df.index))
    df["fine"] = [np.nan if v is None or (isinstance(v, float) and math.isnan(v)) else float(bool(v))
                  for v in fine]
    df = add_targets(df, taus=(1e-2,))
    df["ttt"] = df["ttt_1e-02"].astype(float)
    # A run on another grid was judged on the reference grid at its end: its trace is
    # on its own grid, so its time to target is its t_calc if it met the target, else inf.
    judged = _float(df.get("judged.objective", pd.Series(np.nan, index=df.index)))
    on_other_grid = np.isfinite(judged)
    df.loc[on_other_grid, "ttt"] = np.where(df.loc[on_other_grid, "within"] == 1.0,
                                            df.loc[on_other_grid, "t_calc"], np.inf)
    gap = _float(df.get("gap", pd.Series(np.nan, index=df.index)))
    feasible = df["success"].to_numpy(bool)
    if on_other_grid.any():
        feasible = np.where(on_other_grid, df.get("judged.success", False).fillna(False).astype(bool),
                            feasible)
    df["gap"] = np.where(feasible, gap, np.nan)
    return df


def _pairs(df: pd.DataFrame, factor: str, level: str) -> pd.DataFrame:
    lev = df[(df["factor"] == factor) & (df["level"] == level)]
    base = df[df["factor"] == "base"]
    return lev.merge(base, on=_KEY, suffixes=("", "_base"))


def _rate_cells(p: pd.DataFrame, m: str, seed: int) -> dict[str, float]:
    ok = p[m].notna() & p[f"{m}_base"].notna()
    a, b = p.loc[ok, m].to_numpy(float), p.loc[ok, f"{m}_base"].to_numpy(float)
    out = {f"{m}_n": int(ok.sum())}
    if not ok.any():
        return out | {f"{m}_pct": math.nan, f"{m}_lo": math.nan, f"{m}_hi": math.nan,
                      f"{m}_base_pct": math.nan, f"{m}_diff_pp": math.nan,
                      f"{m}_diff_lo": math.nan, f"{m}_diff_hi": math.nan}
    lo, hi = wilson_interval(int(a.sum()), a.size)
    d = 100.0 * (a - b)
    dlo, dhi = bootstrap_mean_ci(d, seed=seed) if d.size >= 10 else (math.nan, math.nan)
    return out | {f"{m}_pct": 100 * a.mean(), f"{m}_lo": 100 * lo, f"{m}_hi": 100 * hi,
                  f"{m}_base_pct": 100 * b.mean(), f"{m}_diff_pp": d.mean(),
                  f"{m}_diff_lo": dlo, f"{m}_diff_hi": dhi}


def _time_cells(p: pd.DataFrame, seed: int) -> dict[str, float]:
    a, b = p["t_calc"].to_numpy(float), p["t_calc_base"].to_numpy(float)
    ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    lr = np.log(a[ok] / b[ok])
    lo, hi = bootstrap_mean_ci(lr, seed=seed) if lr.size >= 10 else (math.nan, math.nan)
    ttt, ttt_b = p["ttt"].to_numpy(float), p["ttt_base"].to_numpy(float)
    return {"t_calc_median": float(np.median(a[ok])) if ok.any() else math.nan,
            "t_calc_base_median": float(np.median(b[ok])) if ok.any() else math.nan,
            "t_calc_ratio": float(np.exp(lr.mean())) if lr.size else math.nan,
            "t_calc_ratio_lo": math.exp(lo) if math.isfinite(lo) else math.nan,
            "t_calc_ratio_hi": math.exp(hi) if math.isfinite(hi) else math.nan,
            "ttt_median": float(np.median(ttt)) if ttt.size else math.nan,
            "ttt_base_median": float(np.median(ttt_b)) if ttt_b.size else math.nan,
            "ttt_reached": int(np.isfinite(ttt).sum()),
            "ttt_base_reached": int(np.isfinite(ttt_b).sum())}


def effects(df: pd.DataFrame, factor: str, *, seed: int = 0) -> pd.DataFrame:
    """One row per configuration x context x level of ``factor``: every measure at the
    level and at the base, and the paired difference with its interval, pooled over the
    experiments. ``row`` numbers the rows (the findings cite them)."""
    rows = []
    sub = df[df["factor"] == factor]
    for (conf, ctx), g in sub.groupby(["configuration", "context"], sort=True):
        for level in sorted(g["level"].unique(), key=_level_order):
            p = _pairs(df[(df["configuration"] == conf) & (df["context"] == ctx)], factor, level)
            if p.empty:
                continue
            r = {"factor": factor, "configuration": conf, "context": ctx, "level": level,
                 "n_pairs": len(p), "experiments": ",".join(sorted(p["experiment"].unique()))}
            for m in RATES:
                r |= _rate_cells(p, m, seed)
            r |= _time_cells(p, seed)
            gap = p["gap"].to_numpy(float)
            r["gap_median"] = float(np.nanmedian(gap)) if np.isfinite(gap).any() else math.nan
            gb = p["gap_base"].to_numpy(float)
            r["gap_base_median"] = float(np.nanmedian(gb)) if np.isfinite(gb).any() else math.nan
            rows.append(r)
    out = pd.DataFrame(rows)
    if not out.empty:
        out.insert(0, "row", range(1, len(out) + 1))
    return out


def _level_order(level: str) -> tuple[int, float | str]:
    try:
        return (0, float(level))
    except ValueError:
        return (1, level)


def _labels(df: pd.DataFrame) -> dict[tuple[str, str], dict[str, str]]:
    """(factor, level) -> the assignments that level makes relative to the base, read
    from the stored point labels (``key=value|...``)."""
    def parse(label: str) -> dict[str, str]:
        return dict(part.split("=", 1) for part in label.split("|") if "=" in part)
    out: dict[tuple[str, str], dict[str, str]] = {}
    for (conf, ctx, factor, level), g in df.groupby(["configuration", "context", "factor", "level"]):
        base = df[(df["configuration"] == conf) & (df["context"] == ctx) & (df["factor"] == "base")]
        if base.empty:
            continue
        a, b = parse(str(g["ablation"].iloc[0])), parse(str(base["ablation"].iloc[0]))
        out.setdefault((factor, level), {k: v for k, v in a.items() if b.get(k) != v})
    return out


def interactions(df: pd.DataFrame, *, seed: int = 0) -> pd.DataFrame:
    """Interactions, per configuration and rate measure:

    * with the crossed factor: a level's effect in one context minus its effect in the
      first context (``kind = "crossed"``);
    * between factors: a level that makes exactly the assignments of two other levels
      together (a combination run on purpose) gives effect(A+B) - effect(A) - effect(B)
      on the same pairs (``kind = "combination"``).
    """
    rows = []
    for conf in sorted(df["configuration"].unique()):
        dc = df[df["configuration"] == conf]
        contexts = sorted(dc["context"].unique())
        levels = dc[dc["factor"] != "base"][["factor", "level"]].drop_duplicates()
        for f, lev in levels.itertuples(index=False):
            diffs = {}
            for ctx in contexts:
                p = _pairs(dc[dc["context"] == ctx], f, lev)
                diffs[ctx] = p
            if len(contexts) > 1:
                first = contexts[0]
                for ctx in contexts[1:]:
                    for m in RATES:
                        d1, d0 = _paired_diff(diffs[ctx], m), _paired_diff(diffs[first], m)
                        rows.append(_interaction_row(conf, "crossed", f"{f}={lev}",
                                                     f"{ctx} vs {first}", m, d1, d0, seed))
        assigns = _labels(dc)
        singles = {k: v for k, v in assigns.items() if k[0] != "base"}
        for (fa, la), aa in singles.items():
            for (fb, lb), ab in singles.items():
                if (fa, la) >= (fb, lb) or set(aa) & set(ab):
                    continue
                combo = next((k for k, v in singles.items() if v == {**aa, **ab}), None)
                if combo is None:
                    continue
                for ctx in contexts:
                    d = dc[dc["context"] == ctx]
                    pc, pa, pb = _pairs(d, *combo), _pairs(d, fa, la), _pairs(d, fb, lb)
                    keys = set(map(tuple, pc[_KEY].to_numpy())) & set(map(tuple, pa[_KEY].to_numpy())) \
                        & set(map(tuple, pb[_KEY].to_numpy()))
                    for m in RATES:
                        dd = []
                        for p in (pc, pa, pb):
                            p = p[[tuple(k) in keys for k in p[_KEY].to_numpy()]].sort_values(_KEY)
                            dd.append(_paired_diff(p, m))
                        if any(x.size != dd[0].size for x in dd):
                            continue
                        inter = dd[0] - dd[1] - dd[2]
                        lo, hi = bootstrap_mean_ci(inter, seed=seed) if inter.size >= 10 else (math.nan,) * 2
                        rows.append(dict(configuration=conf, kind="combination",
                                         term=f"{fa}={la} x {fb}={lb}", context=ctx, measure=m,
                                         n=int(inter.size), lo=lo, hi=hi,
                                         interaction_pp=float(inter.mean()) if inter.size
                                         else math.nan))
    out = pd.DataFrame(rows)
    if not out.empty:
        out.insert(0, "row", range(1, len(out) + 1))
    return out


def _paired_diff(p: pd.DataFrame, m: str) -> np.ndarray:
    if p.empty:
        return np.array([])
    ok = p[m].notna() & p[f"{m}_base"].notna()
    return 100.0 * (p.loc[ok, m].to_numpy(float) - p.loc[ok, f"{m}_base"].to_numpy(float))


def _interaction_row(conf, kind, term, context, m, d1, d0, seed) -> dict:
    if d1.size < 10 or d0.size < 10:
        lo = hi = math.nan
    else:
        lo, hi = two_sample_difference_interval(d1, d0, seed)
    value = float(d1.mean() - d0.mean()) if d1.size and d0.size else math.nan
    return dict(configuration=conf, kind=kind, term=term, context=context, measure=m,
                n=int(min(d1.size, d0.size)), interaction_pp=value, lo=lo, hi=hi)


# ------------------------------------------------------------------------ sentences
@dataclass(frozen=True)
class Finding:
    """One generated sentence and the table cell that carries it."""

    text: str
    table: str
    row: int


def _excludes(lo: float, hi: float, value: float = 0.0) -> bool:
    return math.isfinite(lo) and math.isfinite(hi) and (lo > value or hi < value)


def _ctx(ctx: str) -> str:
    return f" ({ctx.replace('=', ' ')})" if ctx else ""


def screen_findings(tables: dict[str, pd.DataFrame], inter: pd.DataFrame | None = None,
             paper_ranges: dict[str, tuple[float, float]] | None = None) -> list[Finding]:
    """The "Findings" sentences: each effect whose interval excludes no change, the
    effects that are not detectable, where each configuration's success stands
    against the paper's range, and the interactions whose interval excludes 0."""
    out: list[Finding] = []
    ranges = PAPER_RANGES if paper_ranges is None else paper_ranges
    for factor, t in tables.items():
        name = f"factor `{factor}`"
        quiet: list[tuple[str, int]] = []
        for r in t.itertuples(index=False):
            r = r._asdict()
            said = False
            for m, (_label, phrase) in RATES.items():
                lo, hi = r.get(f"{m}_diff_lo", math.nan), r.get(f"{m}_diff_hi", math.nan)
                if _excludes(lo, hi):
                    out.append(Finding(
                        f"{factor} = {r['level']} changes the {phrase} of {r['configuration']}"
                        f"{_ctx(r['context'])} from {r[f'{m}_base_pct']:.1f} % to "
                        f"{r[f'{m}_pct']:.1f} % ({r[f'{m}_diff_pp']:+.1f} points, 95 % CI "
                        f"{lo:+.1f} to {hi:+.1f}, {r[f'{m}_n']} paired runs on "
                        f"{r['experiments']}).", name, r["row"]))
                    said = True
            lo, hi = r["t_calc_ratio_lo"], r["t_calc_ratio_hi"]
            if _excludes(lo, hi, 1.0):
                out.append(Finding(
                    f"{factor} = {r['level']} takes {r['t_calc_ratio']:.2f} times the base t_calc for "
                    f"{r['configuration']}{_ctx(r['context'])} (geometric mean of paired "
                    f"ratios; 95 % CI {lo:.2f} to {hi:.2f}; medians {r['t_calc_median']:.3g} s "
                    f"against {r['t_calc_base_median']:.3g} s).", name, r["row"]))
                said = True
            if not said:
                quiet.append((f"{r['level']} for {r['configuration']}{_ctx(r['context'])}"
                              f"{_bounds(r)}", r["row"]))
        if quiet:  # one sentence, citing the first of its rows
            out.append(Finding(
                f"No detectable effect (every interval includes no change) of {factor} = "
                + "; ".join(q[0] for q in quiet) + ". Each bracket gives the smallest effect "
                "the runs rule out (the larger end of its 95 % interval); an effect inside "
                "it could not have been seen, and a rate at 0 % or 100 % at the base can "
                "only move one way.", name, quiet[0][1]))
    if ranges:
        out += _range_findings(tables, ranges)
    if inter is not None and not inter.empty:
        for r in inter.itertuples(index=False):
            if _excludes(r.lo, r.hi):
                label = RATES[r.measure][1]
                out.append(Finding(
                    f"Interaction ({r.kind}) {r.term}{'' if r.kind == 'crossed' else _ctx(r.context)}"
                    f"{' ' + r.context if r.kind == 'crossed' else ''} on the {label} of "
                    f"{r.configuration}: {r.interaction_pp:+.1f} points (95 % CI {r.lo:+.1f} to "
                    f"{r.hi:+.1f}, {r.n} runs).", "interactions", r.row))
    return out


def _bounds(r: dict) -> str:
    """The equivalence bounds of a quiet effect: "(success within +-3.7 points, ...)"."""
    parts = []
    for m, (label, _phrase) in RATES.items():
        lo, hi = r.get(f"{m}_diff_lo", math.nan), r.get(f"{m}_diff_hi", math.nan)
        if math.isfinite(lo) and math.isfinite(hi):
            base = r.get(f"{m}_base_pct", math.nan)
            edge = " at a base of 0 %" if base == 0 else " at a base of 100 %" if base == 100 else ""
            bound = max(abs(lo), abs(hi))
            n = int(r.get(f"{m}_n", 0) or 0)
            if lo == hi and n:  # every pair agreed: a bootstrap interval has no width, but
                # the discordant share is only known to be below its Wilson bound
                bound, edge = 100 * wilson_interval(0, n)[1], edge + f", no pair of {n} differs"
            parts.append(f"{label} within ±{bound:.1f} points{edge}")
    lo, hi = r.get("t_calc_ratio_lo", math.nan), r.get("t_calc_ratio_hi", math.nan)
    if math.isfinite(lo) and math.isfinite(hi) and lo > 0:
        parts.append(f"t_calc within ×{max(hi, 1 / lo):.2f}")
    return f" ({', '.join(parts)})" if parts else ""


def _range_findings(tables: dict[str, pd.DataFrame],
                    ranges: dict[str, tuple[float, float]]) -> list[Finding]:
    """For each configuration with a paper range: the base's success and the levels whose
    Wilson interval meets the range (or the closest level if none does)."""
    out = []
    allrows = [(f, r._asdict()) for f, t in tables.items() for r in t.itertuples(index=False)]
    for conf, (plo, phi) in ranges.items():
        rows = [(f, r) for f, r in allrows if r["configuration"] == conf
                and r["context"] in ("", "objective=paper") and math.isfinite(r["success_pct"])]
        if not rows:
            continue
        f0, r0 = rows[0]
        n0 = int(r0["n_pairs"])
        blo, bhi = wilson_interval(round(r0["success_base_pct"] * n0 / 100), n0)
        base_meets = 100 * blo <= phi and 100 * bhi >= plo
        out.append(Finding(
            f"The base point gives {conf} a success of {r0['success_base_pct']:.1f} % (Wilson "
            f"95 % CI {100 * blo:.1f} to {100 * bhi:.1f}) on {r0['experiments']}; the paper "
            f"reports {plo:g}-{phi:g} %"
            + (", so the base is already consistent with it." if base_meets else "."),
            f"factor `{f0}`", r0["row"]))
        if base_meets:
            continue
        meets = [(f, r) for f, r in rows if r["success_lo"] <= phi and r["success_hi"] >= plo]
        if meets:
            for f, r in meets:
                out.append(Finding(
                    f"{f} = {r['level']} gives {conf} a success consistent with the paper's "
                    f"{plo:g}-{phi:g} % (its Wilson interval meets that range): "
                    f"{r['success_pct']:.1f} % (95 % CI {r['success_lo']:.1f} to "
                    f"{r['success_hi']:.1f}).", f"factor `{f}`", r["row"]))
        else:
            f, r = min(rows, key=lambda fr: min(abs(fr[1]["success_pct"] - plo),
                                                abs(fr[1]["success_pct"] - phi)))
            out.append(Finding(
                f"No single switch brings {conf} into the paper's {plo:g}-{phi:g} %; the "
                f"closest is {f} = {r['level']} with {r['success_pct']:.1f} % (Wilson 95 % CI "
                f"{r['success_lo']:.1f} to {r['success_hi']:.1f}).", f"factor `{f}`", r["row"]))
    return out


def factors_of(df: pd.DataFrame) -> Sequence[str]:
    """The screen's factors in the order they first appear (base excluded)."""
    seen = []
    for f in df["factor"]:
        if f != "base" and f not in seen:
            seen.append(f)
    return seen
