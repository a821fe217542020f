"""Claim by claim: did this study reproduce the paper? (``verdict.csv``)

Each claim is one statement of Theron et al. (ICAS 2018), Tables 2 and 3, with the
paper's own figure, ours from the stored runs with a 95 % interval, the interval of the
difference on the claim's scale and a verdict by the rule of ``docs/results.md#verdicts``
(:func:`report.stats.equivalence.judge_claim`, its margins in ``report/data/margins.toml``).

A claim is built by a *spec* (a function of :class:`Evidence`), so that a cause's test
(:mod:`report.stats.causes`) can judge the same claim again on corrected evidence. Every t_calc
claim has machine-independent twins (``_nfval``, ``_papercost``); claims the paper
presets were chosen by are ``fitted`` (:data:`report.stats.fingerprint.TERM_CLAIMS`); time
claims need runs of one batch; a held-out study's verdicts make ``stable``.

Reads the runs frame only (as every report does); the paper's figures come from
:mod:`report.stores.paper`, never typed in here.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np
import pandas as pd

from idto_study.report.stats.equivalence import (
    VERDICTS,
    gap_difference,
    judge_claim,
    log_term,
    margin,
    paper_log_term,
    rate_vs_paper,
    rule,
)
from idto_study.report.stats.fingerprint import TERM_CLAIMS
from idto_study.report.stats.intervals import (
    LogTerm,
    bootstrap_mean_ci,
    bootstrap_ratio_ci,
    log_difference,
    rate_difference_ci,
    wilson_interval,
)
from idto_study.report.stores.paper import paper_table2, paper_table3
from idto_study.report.stores.runs import (
    PAPER_CONFIGURATIONS,
    PAPER_EXPERIMENTS,
    PAPER_TABLE2_EXPERIMENTS,
    REPLANNING_EXPERIMENT,
    baseline_runs,
    experiment_number,
    missing,
    prepare_runs,
)

__all__ = ["COLUMNS", "VERDICTS", "EQ2_NOTE", "NODES_NOTE", "NOTE_SEP", "Evidence", "Judged",
           "FITTED", "GROUPS", "claim_specs", "verdict_table", "paper_evidence", "rejudge"]

COLUMNS = ("claim_id", "claim", "paper_value", "our_value", "our_ci_low", "our_ci_high",
           "unit", "verdict", "note", "quantity", "margin", "margin_scale", "diff", "diff_low",
           "diff_high", "n_min", "sample", "fitted", "preliminary", "time_claim",
           "verdict_heldout", "stable", "cause", "cause_test", "cause_result")
#: Said in every row of a study that minimises Eq. 2 as printed.
EQ2_NOTE = ("Eq. 2 as printed: its optimum flies at the 60 s t_f bound (docs/results.md), "
            "a setting the paper's own flights show it did not minimise")
#: Said in every row: the paper's configurations keep the paper's node definition.
NODES_NOTE = ("Judged at the paper's 400 nodes: the paper presets are not padded (our "
              "planners and references hold on 2000 points; docs/results.md, \"Between the "
              "nodes\")")
#: Between the notes of one row (a side-by-side page says a note all studies share once).
NOTE_SEP = " · "
ONE_SAMPLE = "one-sample: the paper prints no spread of t_f"
_NAMES = {"paper-hybrid": "hybrid", "paper-de": "DE", "paper-ip": "IP"}
_CODES = {"paper-hybrid": "hybrid", "paper-de": "de", "paper-ip": "ip"}
#: Our column of each measured quantity -> the paper's mean and CV columns (paper-cost
#: time is our nFval at the paper's cost per evaluation: judged against its t_calc).
_PAPER_COLUMNS = {"t_calc": ("t_calc_mean_s", "t_calc_cv"), "nfval": ("nfval_mean", "nfval_cv"),
                  "t_f": ("t_f_mean_s", None), "papercost": ("t_calc_mean_s", "t_calc_cv")}
_WORDS = {"t_calc": "t_calc", "nfval": "nFval", "papercost": "paper-cost time", "t_f": "t_f"}
GROUPS = ("Crash", "Improved", "Same")


class Evidence:
    """What claims read: our runs of the paper's configurations and the paper's figures.

    A cause's test corrects it by overriding :meth:`values` (our side) or
    :meth:`paper_mean` (the paper's side) and judging the claim again.
    """

    def __init__(self, runs: pd.DataFrame, n_resamples: int = 2000, seed: int = 0) -> None:
        self.runs, self.n_resamples, self.seed = runs, n_resamples, seed
        self.t2, self.t3 = paper_table2(), paper_table3()

    @classmethod
    def like(cls, base: Evidence) -> Evidence:
        """The same runs and paper figures as ``base``, read through ``cls`` (a correction)."""
        out = cls.__new__(cls)
        out.__dict__.update(base.__dict__)
        return out

    def group(self, exp: str, conf: str, ok: bool = False) -> pd.DataFrame:
        r = self.runs
        g = r[(r["experiment"] == exp) & (r["configuration"] == conf)]
        return g[g["success"].to_numpy(bool)] if ok else g

    def cost(self, exp: str, conf: str) -> float:
        """The paper's seconds per evaluation of a configuration on an experiment."""
        row = self.paper_row(exp, conf)
        return float(row["t_calc_mean_s"] / row["nfval_mean"])

    def values(self, exp: str, conf: str, col: str, ok: bool = True) -> np.ndarray:
        g = self.group(exp, conf, ok)
        if col == "papercost":
            return self.nfval(g, exp, conf) * self.cost(exp, conf)
        return self.nfval(g, exp, conf) if col == "nfval" else g[col].to_numpy(float)

    def nfval(self, g: pd.DataFrame, exp: str, conf: str) -> np.ndarray:
        """The evaluations of runs ``g`` (a cause's test may count them otherwise)."""
        return g["nfval"].to_numpy(float)

    def paper_row(self, exp: str, conf: str) -> pd.Series:
        t2 = self.t2
        hit = t2[(t2["experiment"] == experiment_number(exp))
                 & (t2["configuration"] == PAPER_CONFIGURATIONS[conf])]
        return hit.iloc[0]

    def paper_count(self, exp: str, conf: str) -> int:
        """The paper's successful runs of 100 (the count its means are over)."""
        return int(round(float(self.paper_row(exp, conf)["success_rate_pct"])))

    def paper_mean(self, exp: str, conf: str, col: str) -> LogTerm:
        mean_col, cv_col = _PAPER_COLUMNS[col]
        row = self.paper_row(exp, conf)
        return paper_log_term(float(row[mean_col]), None if cv_col is None else float(row[cv_col]),
                              self.paper_count(exp, conf))

    def paper_groups(self, conf: str) -> pd.DataFrame:
        t3 = self.t3
        return t3[(t3["configuration"] == PAPER_CONFIGURATIONS[conf]) & (t3["group"] != "Exp3")]

    def batches(self, frames: list[pd.DataFrame]) -> set[str]:
        """The batches that timed these runs (an older store's: its runner process)."""
        out: set[str] = set()
        for g in frames:
            batch = g["batch"] if "batch" in g else pd.Series(None, index=g.index, dtype=object)
            pid = g["runner_pid"] if "runner_pid" in g else pd.Series(None, index=g.index)
            older = pid.map(lambda v: "unrecorded" if missing(v) else f"pid:{int(v)}")
            out |= set(batch.where(~batch.map(missing), older).astype(str))
        return out


@dataclass(frozen=True)
class Judged:
    """One judged claim (a row of :data:`COLUMNS` before the held-out seed and causes)."""

    claim_id: str
    claim: str
    quantity: str
    kind: str
    paper: float          # as printed (a rate in %, a mean, a ratio, a change in %)
    ours: tuple[float, float, float]
    unit: str
    diff: tuple[float, float, float]
    n_min: int
    sample: str
    time_claim: bool = False
    batches: int = 1
    preliminary: bool = False
    notes: tuple[str, ...] = ()

    @property
    def verdict(self) -> str:
        m = margin(self.quantity)
        ours, paper, tie = self.ours, self.paper, 0.0
        if m.scale == "log":
            ours, paper = _log3(self.ours, self.quantity), _log1(self.paper, self.quantity)
        v = judge_claim(self.kind, ours=ours, paper=paper, diff=self.diff, m=m.margin,
                    n_min=self.n_min, tie=tie)
        if self.time_claim and self.batches > 1 and v != "not testable":
            return "not comparable"
        return v

    def row(self, note: str) -> dict:
        m = margin(self.quantity)
        v, lo, hi = self.ours
        return dict(claim_id=self.claim_id, claim=self.claim, paper_value=self.paper,
                    our_value=v, our_ci_low=lo, our_ci_high=hi, unit=self.unit,
                    verdict=self.verdict, note=NOTE_SEP.join((note, *self.notes)),
                    quantity=self.quantity, margin=m.margin, margin_scale=m.scale,
                    diff=self.diff[0], diff_low=self.diff[1], diff_high=self.diff[2],
                    n_min=self.n_min, sample=self.sample, fitted=self.claim_id in FITTED,
                    preliminary=self.preliminary, time_claim=self.time_claim,
                    verdict_heldout="", stable="", cause="", cause_test="", cause_result="")


#: The claims the paper presets were chosen by (the fingerprint's terms).
FITTED = frozenset(TERM_CLAIMS.values())


def _to_ratio(x: float, quantity: str) -> float:
    return 1.0 + x / 100.0 if quantity == "change" else x


def _log1(x: float, quantity: str) -> float:
    r = _to_ratio(x, quantity)
    return math.log(r) if np.isfinite(r) and r > 0 else math.nan


def _log3(t: tuple[float, float, float], quantity: str) -> tuple[float, float, float]:
    return tuple(_log1(x, quantity) for x in t)  # type: ignore[return-value]


def _nan3() -> tuple[float, float, float]:
    return (math.nan, math.nan, math.nan)


# ---------------------------------------------------------------- value claims
def _rate_claim(ev: Evidence, exp: str, conf: str, what: str) -> Judged:
    """A success rate (over all runs) or a suitability (over successful runs, at our time
    or at the paper's cost per evaluation)."""
    k = experiment_number(exp)
    conf_ok = ev.group(exp, conf, ok=what != "success")
    if what == "success":
        n, hits = len(conf_ok), int(conf_ok["success"].to_numpy(bool).sum())
        paper, paper_n, text = float(ev.paper_row(exp, conf)["success_rate_pct"]), 100, "success rate"
    else:
        col = "t_calc" if what == "suitability" else "papercost"
        t = ev.values(exp, conf, col)
        hits, n = int((t < conf_ok["t_f"].to_numpy(float)).sum()), len(conf_ok)
        paper, paper_n = float(ev.paper_row(exp, conf)["suitability_pct"]), ev.paper_count(exp, conf)
        text = ("suitability (t_calc < t_f)" if what == "suitability" else
                "suitability at the paper's cost per evaluation (nFval x its t_calc / nFval < t_f)")
    lo, hi = wilson_interval(hits, n) if n else (math.nan, math.nan)
    ours = (100.0 * hits / n if n >= 2 else math.nan, 100.0 * lo, 100.0 * hi)
    diff = rate_vs_paper(hits, n, paper, paper_n, rule().difference_confidence) if n else _nan3()
    return Judged(f"t2_exp{k}_{_CODES[conf]}_{what}", f"Exp {k}: {_NAMES[conf]} {text}", "rate",
                  "value", paper, ours, "%", diff, min(n, paper_n), "two-sample",
                  time_claim=what == "suitability",
                  batches=len(ev.batches([ev.group(exp, conf)])))


def _mean_claim(ev: Evidence, exp: str, conf: str, col: str) -> Judged:
    k = experiment_number(exp)
    v = ev.values(exp, conf, col)
    lo, hi = bootstrap_mean_ci(v, n_resamples=ev.n_resamples, seed=ev.seed)
    ours = (float(v.mean()) if v.size >= 2 else math.nan, lo, hi)
    p = ev.paper_mean(exp, conf, col)
    diff = log_difference([(1, log_term(v))], [(1, p)], rule().difference_confidence)
    one = p.var == 0
    return Judged(f"t2_exp{k}_{_CODES[conf]}_{'tf' if col == 't_f' else col}",
                  f"Exp {k}: {_NAMES[conf]} mean {_WORDS[col]}", "mean", "value",
                  math.exp(p.value) if np.isfinite(p.value) else math.nan, ours,
                  "s" if col == "t_f" else "", diff, min(v.size, p.n),
                  "one-sample" if one else "two-sample", notes=(ONE_SAMPLE,) if one else ())


# ---------------------------------------------------------------- order claims
def _ratio_claim(ev: Evidence, exp: str, cid: str, text: str, pairs: list[tuple[str, str]],
                 col: str) -> Judged:
    """An ordering as the ratio of two means, against the rival closest to breaking it."""
    cands = []
    for num, den in pairs:
        a, b = ev.values(exp, num, col), ev.values(exp, den, col)
        cands.append(((num, den), a, b, bootstrap_ratio_ci(a, b, n_resamples=ev.n_resamples,
                                                           seed=ev.seed)))
    time_claim = col == "t_calc"
    confs = {c for pair in pairs for c in pair}
    batches = len(ev.batches([ev.group(exp, c) for c in confs]))
    quantity = "ratio"
    finite = [c for c in cands if np.isfinite(c[3][1])]
    if len(finite) < len(cands) or not cands:
        return Judged(cid, text, quantity, "order", math.nan, _nan3(), "x", _nan3(), 0,
                      "two-sample", time_claim, batches)
    (num, den), a, b, ours = min(finite, key=lambda c: c[3][1])
    pa, pb = ev.paper_mean(exp, num, col), ev.paper_mean(exp, den, col)
    diff = log_difference([(1, log_term(a)), (-1, log_term(b))], [(1, pa), (-1, pb)],
                          rule().difference_confidence)
    one = pa.var == 0 and pb.var == 0
    rival = _NAMES[den if len({p[0] for p in pairs}) == 1 else num]  # the side that varies
    notes = (f"closest rival: {rival}",) + ((ONE_SAMPLE,) if one else ())
    return Judged(cid, text, quantity, "order", math.exp(pa.value - pb.value), ours, "x", diff,
                  min(a.size, b.size, pa.n, pb.n), "one-sample" if one else "two-sample",
                  time_claim, batches, notes=notes)


def _gap_claim(ev: Evidence, exp: str) -> Judged:
    """DE has the highest success rate: its difference to the closest rival, in points."""
    k, de = experiment_number(exp), "paper-de"
    rivals = [c for c in PAPER_CONFIGURATIONS if c != de]
    cands = []
    for o in rivals:
        g1, g2 = ev.group(exp, de), ev.group(exp, o)
        counts = (int(g1["success"].sum()), len(g1), int(g2["success"].sum()), len(g2))
        d, lo, hi = rate_difference_ci(*counts)
        cands.append((o, counts, (100 * d, 100 * lo, 100 * hi)))
    cid, text = f"t2_exp{k}_de_most_reliable", (f"Exp {k}: DE has the highest success rate "
                                                "(difference to the closest rival)")
    finite = [c for c in cands if np.isfinite(c[2][1])]
    if len(finite) < len(cands):
        return Judged(cid, text, "rate_gap", "order", math.nan, _nan3(), "pp", _nan3(), 0,
                      "two-sample")
    o, counts, ours = min(finite, key=lambda c: c[2][1])
    p_de, p_o = (float(ev.paper_row(exp, c)["success_rate_pct"]) for c in (de, o))
    paper_counts = (int(round(p_de)), 100, int(round(p_o)), 100)
    diff = gap_difference(counts, paper_counts, rule().difference_confidence)
    return Judged(cid, text, "rate_gap", "order", p_de - p_o, ours, "pp", diff,
                  min(counts[1], counts[3], 100), "two-sample", notes=(f"closest rival: {_NAMES[o]}",))


# ---------------------------------------------------------------- Table 3
def _mixture(groups: pd.DataFrame, mean_col: str, cv_col: str) -> LogTerm:
    """The paper's Exp 4 trajectories as one sample: the size-weighted mean and spread of
    its groups."""
    n = groups["n_trajectories"].to_numpy(float)
    m = groups[mean_col].to_numpy(float)
    s = groups[cv_col].to_numpy(float) * m
    total = float(n.sum())
    mean = float((n * m).sum() / total)
    var = float((n * (s ** 2 + m ** 2)).sum() / total - mean ** 2)
    return LogTerm(math.log(mean), var / mean ** 2 / total, int(total))


def _change_claim(ev: Evidence, conf: str, col: str) -> Judged:
    """Replanning: mean Exp 4 over mean Exp 3, all runs (a change in %)."""
    e4, e3 = (ev.values(e, conf, col, ok=False) for e in (REPLANNING_EXPERIMENT, "exp3"))
    r, lo, hi = bootstrap_ratio_ci(e4, e3, n_resamples=ev.n_resamples, seed=ev.seed)
    if not np.isfinite(r) and e4.size and e3.size and e3.mean() > 0:
        r = float(e4.mean() / e3.mean())  # the change, without an interval
    mean_col, cv_col = _PAPER_COLUMNS[col]
    p4 = _mixture(ev.paper_groups(conf), mean_col, cv_col)
    p3 = ev.paper_mean("exp3", conf, col)
    diff = log_difference([(1, log_term(e4)), (-1, log_term(e3))], [(1, p4), (-1, p3)],
                          rule().difference_confidence)
    code = "nfval" if col == "nfval" else "tcalc"
    return Judged(f"t3_replan_{_CODES[conf]}_{code}",
                  f"Replanning (Exp 4, all trajectories) changes {_NAMES[conf]}'s mean "
                  f"{_WORDS[col]} against Exp 3 (all runs)", "change", "order",
                  100.0 * (math.exp(p4.value - p3.value) - 1.0),
                  (100 * (r - 1), 100 * (lo - 1), 100 * (hi - 1)), "%", diff,
                  min(e4.size, e3.size, p4.n, p3.n), "two-sample", time_claim=col == "t_calc",
                  batches=len(ev.batches([ev.group(e, conf) for e in (REPLANNING_EXPERIMENT,
                                                                        "exp3")])))


def _group_claim(ev: Evidence, group: str, what: str) -> Judged:
    """Table 3's hybrid groups: a group's share of the replans, or its mean nFval."""
    conf = "paper-hybrid"
    pg = ev.paper_groups(conf)
    prow = pg[pg["group"] == group].iloc[0]
    n_p, total_p = int(prow["n_trajectories"]), int(pg["n_trajectories"].sum())
    e4 = ev.group(REPLANNING_EXPERIMENT, conf)
    grouped = e4[e4["group"].notna()] if "group" in e4 else e4.iloc[:0]
    mine = grouped[grouped["group"] == group]
    preliminary = n_p < rule().min_runs
    notes = (f"preliminary: the paper's group has {n_p} trajectories",) if preliminary else ()
    cid = f"t3_hybrid_{group.lower()}_{what}"
    if what == "share":
        k, n = len(mine), len(grouped)
        lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
        diff = rate_vs_paper(k, n, 100.0 * n_p / total_p, total_p,
                             rule().difference_confidence) if n else _nan3()
        return Judged(cid, f"Exp 4: the hybrid's share of replans in group {group}", "rate",
                      "value", 100.0 * n_p / total_p,
                      (100.0 * k / n if n >= 2 else math.nan, 100 * lo, 100 * hi), "%", diff,
                      min(n, total_p), "two-sample", preliminary=preliminary, notes=notes)
    v = mine[mine["success"].to_numpy(bool)]["nfval"].to_numpy(float)
    lo, hi = bootstrap_mean_ci(v, n_resamples=ev.n_resamples, seed=ev.seed)
    p = paper_log_term(float(prow["nfval_mean"]), float(prow["nfval_cv"]), n_p)
    diff = log_difference([(1, log_term(v))], [(1, p)], rule().difference_confidence)
    return Judged(cid, f"Exp 4: the hybrid's mean nFval in group {group}", "mean", "value",
                  float(prow["nfval_mean"]), (float(v.mean()) if v.size >= 2 else math.nan, lo, hi),
                  "", diff, min(v.size, n_p), "two-sample", preliminary=preliminary, notes=notes)


# ---------------------------------------------------------------- the claims
Spec = Callable[[Evidence], Judged]


def _experiment_specs(exp: str) -> list[tuple[str, Spec]]:
    k = experiment_number(exp)
    ip, de = "paper-ip", "paper-de"
    others = {c: [o for o in PAPER_CONFIGURATIONS if o != c] for c in PAPER_CONFIGURATIONS}
    out: list[tuple[str, Spec]] = []
    for col, suffix in (("t_calc", ""), ("nfval", "_nfval"), ("papercost", "_papercost")):
        w = _WORDS[col]
        out.append((f"t2_exp{k}_ip_fastest{suffix}", partial(
            _ratio_claim, exp=exp, cid=f"t2_exp{k}_ip_fastest{suffix}",
            text=f"Exp {k}: IP has the lowest mean {w} (ratio of the closest rival's mean to IP's)",
            pairs=[(o, ip) for o in others[ip]], col=col)))
        out.append((f"t2_exp{k}_de_slowest{suffix}", partial(
            _ratio_claim, exp=exp, cid=f"t2_exp{k}_de_slowest{suffix}",
            text=f"Exp {k}: DE has the highest mean {w} (ratio of DE's mean to the closest rival's)",
            pairs=[(de, o) for o in others[de]], col=col)))
    out.append((f"t2_exp{k}_de_most_reliable", partial(_gap_claim, exp=exp)))
    out.append((f"t2_exp{k}_ip_longest_tf", partial(
        _ratio_claim, exp=exp, cid=f"t2_exp{k}_ip_longest_tf",
        text=f"Exp {k}: IP's designs fly the longest (ratio of IP's mean t_f to the closest rival's)",
        pairs=[(ip, o) for o in others[ip]], col="t_f")))
    for c in ("paper-hybrid", "paper-ip"):
        out.append((f"t2_exp{k}_{_CODES[c]}_tf", partial(_mean_claim, exp=exp, conf=c, col="t_f")))
    for c in PAPER_CONFIGURATIONS:
        out.append((f"t2_exp{k}_{_CODES[c]}_nfval", partial(_mean_claim, exp=exp, conf=c,
                                                               col="nfval")))
    for what in ("success", "suitability", "suitability_papercost"):
        for c in PAPER_CONFIGURATIONS:
            out.append((f"t2_exp{k}_{_CODES[c]}_{what}", partial(_rate_claim, exp=exp, conf=c,
                                                                    what=what)))
    return out


def claim_specs() -> dict[str, Spec]:
    """Every claim, in the order of ``verdict.csv``: claim id -> its spec."""
    specs: list[tuple[str, Spec]] = []
    for exp in PAPER_TABLE2_EXPERIMENTS:
        specs += _experiment_specs(exp)
    for c in ("paper-ip", "paper-hybrid"):
        for col in ("nfval", "t_calc"):
            code = "nfval" if col == "nfval" else "tcalc"
            specs.append((f"t3_replan_{_CODES[c]}_{code}", partial(_change_claim, conf=c, col=col)))
    for g in GROUPS:
        for what in ("share", "nfval"):
            specs.append((f"t3_hybrid_{g.lower()}_{what}", partial(_group_claim, group=g, what=what)))
    return dict(specs)


def paper_evidence(runs: pd.DataFrame, n_resamples: int = 2000, seed: int = 0) -> Evidence | None:
    """The :class:`Evidence` of a study's runs: its baseline runs of the paper's three
    configurations on the paper's experiments (None when it has none)."""
    df = baseline_runs(prepare_runs(runs))
    df = df[df["configuration"].isin(list(PAPER_CONFIGURATIONS))
            & df["experiment"].isin(list(PAPER_EXPERIMENTS))]
    return None if df.empty else Evidence(df, n_resamples, seed)


def _judge_all(ev: Evidence, note: str) -> pd.DataFrame:
    rows = [spec(ev).row(note) for spec in claim_specs().values()]
    return pd.DataFrame(rows, columns=list(COLUMNS))


def verdict_table(runs: pd.DataFrame, *, objective: str | None = None,
                  heldout: pd.DataFrame | None = None, n_resamples: int = 2000,
                  seed: int = 0) -> pd.DataFrame:
    """The claims of Tables 2 and 3 with the paper's figure, ours and a verdict.

    Parameters
    ----------
    runs : pandas.DataFrame
        The study's runs (raw or prepared); its baseline runs of the paper's three
        configurations on the paper's experiments (Exp 1-4) are used.
    objective : str, optional
        The study's objective; ``"paper"`` (Eq. 2 as printed) adds :data:`EQ2_NOTE`.
    heldout : pandas.DataFrame, optional
        The runs of the same configurations on held-out starts: their verdicts fill
        ``verdict_heldout`` and ``stable``.

    Returns
    -------
    pandas.DataFrame
        One row per claim, columns :data:`COLUMNS`; empty when the study has none of the
        paper's configurations on the paper's experiments. Claims that are neither
        reproduced nor indecisive carry a cause and its test (:mod:`report.stats.causes`).
    """
    from idto_study.report.stats.causes import attach_causes  # the causes judge claims again: one floor up
    ev = paper_evidence(runs, n_resamples, seed)
    if ev is None:
        return pd.DataFrame(columns=list(COLUMNS))
    note = NODES_NOTE + (NOTE_SEP + EQ2_NOTE if objective == "paper" else "")
    table = _judge_all(ev, note)
    held = paper_evidence(heldout, n_resamples, seed) if heldout is not None else None
    if held is not None:
        other = _judge_all(held, note).set_index("claim_id")["verdict"]
        table["verdict_heldout"] = table["claim_id"].map(other).fillna("")
        table["stable"] = table["verdict"] == table["verdict_heldout"]
    return attach_causes(table, ev)


def rejudge(claim_id: str, ev: Evidence) -> Judged:
    """One claim judged again on (corrected) evidence."""
    return claim_specs()[claim_id](ev)


