"""The mission statistics (numbers only): success rates with their bootstrap intervals over
missions, the paired tests of each configuration against one, the threat split and the
sensing-range sweep, gathered in :class:`Analysis`.

The winds of one mission share its spheres, so its flights are not independent: every
interval is a 95 % percentile bootstrap over missions (:func:`rate`, through
:func:`report.stats.intervals.cluster_ratio_interval`). Each configuration is paired with
:data:`report.stores.flights.BASE` (or the first configuration) on the cases both flew
(:func:`paired_tests`): per mission the mean over its winds of the success difference, a
sign-flip permutation test of a zero mean (:func:`report.stats.hypotheses.sign_flip_p`),
the difference's bootstrap interval over missions, and Holm's adjustment over the
configurations. The threat split (:func:`case_routes`) decides from the data whether a
case's hidden sphere is on the pre-flight route: it is when the ``no-replan`` flight of
the case entered it."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from idto_study.report.stats.hypotheses import Estimate, holm, sign_flip_p
from idto_study.report.stats.intervals import cluster_ratio_interval, percentile_mean_interval
from idto_study.report.stats.numbers import interval, sig3
from idto_study.report.stores.flights import BASE, BASELINES, FLOOR, ORACLE, base_flights

__all__ = ["CONFIDENCE", "N_RESAMPLES", "N_PERMUTATIONS", "SEED", "ALPHA", "Rate", "NO_RATE", "rate",
           "winnable_cases", "success_rates", "PairedTest", "paired_tests", "case_routes",
           "label_agreement", "Analysis", "entry_order", "rates_by_range", "analyse",
           "comparable_rates", "best_configuration"]


#: Interval level, bootstrap resamples, sign flips (every one of the 2**n, exact, up to
#: n = 13 missions) and the seed of both, fixed: the same store gives the same report.
CONFIDENCE, N_RESAMPLES, N_PERMUTATIONS, SEED = 0.95, 2000, 9999, 2026


ALPHA = 0.05


# --------------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class Rate:
    """A share of flights [%] with its 95 % bootstrap interval over ``missions`` missions
    (NaN bounds with fewer than two missions)."""

    k: int
    n: int
    missions: int
    value: float
    lo: float
    hi: float

    def estimate(self) -> Estimate:
        return (self.value, self.lo, self.hi)

    def cell(self) -> str:
        """"43.6 [34.3, 53.3]" (:func:`report.stats.numbers.sig3`, as the sentences print)."""
        ci = interval(self.lo, self.hi)
        return sig3(self.value) + (f" {ci}" if ci else "")

    def text(self) -> str:
        """"43.6 % [34.3, 53.3]" (as :func:`report.text.sentences.order_claim` prints)."""
        ci = interval(self.lo, self.hi)
        return f"{sig3(self.value)} %" + (f" {ci}" if ci else "")

    def compared(self, other: Rate) -> str:
        """Whether the two intervals separate, as words for a sentence."""
        if any(math.isnan(v) for v in (self.lo, self.hi, other.lo, other.hi)):
            return "not compared: one has no interval, from fewer than two missions"
        return ("intervals separate" if self.separates(other)
                else "intervals overlap: not distinguishable")

    def separates(self, other: Rate) -> bool:
        """Whether the two intervals do not overlap (False when either is missing)."""
        if any(math.isnan(v) for v in (self.lo, self.hi, other.lo, other.hi)):
            return False
        return self.lo > other.hi or other.lo > self.hi


NO_RATE = Rate(0, 0, 0, math.nan, math.nan, math.nan)


def rate(flights: pd.DataFrame, column: str = "success") -> Rate:
    """The share of ``flights`` with ``column`` true, and its 95 % percentile bootstrap
    interval over their missions (``base``): resampling missions with replacement, each
    with all its flights (winds), so that the interval counts missions, not flights
    (:func:`report.stats.intervals.cluster_ratio_interval`)."""
    if flights.empty:
        return NO_RATE
    per = flights.groupby("base", sort=True)[column].agg(["sum", "count"])
    k, n = per["sum"].to_numpy(float), per["count"].to_numpy(float)
    lo, hi = cluster_ratio_interval(k, n, CONFIDENCE, N_RESAMPLES, SEED)
    return Rate(int(k.sum()), int(n.sum()), len(per), 100.0 * k.sum() / n.sum(), 100.0 * lo,
                100.0 * hi)


def winnable_cases(base: pd.DataFrame) -> set[str] | None:
    """The cases whose oracle base flight succeeded; None when the oracle flew none."""
    oracle = base[base["entry"] == ORACLE]
    return None if oracle.empty else set(oracle.loc[oracle["success"], "case"])


def success_rates(base: pd.DataFrame, entries: Sequence[str],
                  winnable: set[str] | None) -> dict[str, dict[str, Rate]]:
    """Entry -> {"all": success over its cases, "winnable": over its winnable cases}."""
    out = {}
    for e in entries:
        fl = base[base["entry"] == e]
        if fl.empty:
            continue
        out[e] = {"all": rate(fl), "winnable": NO_RATE if winnable is None
                  else rate(fl[fl["case"].isin(winnable)])}
    return out


@dataclass(frozen=True)
class PairedTest:
    """One configuration against another on the cases both flew; ``difference`` and its
    interval in points of success (per-mission means, averaged over missions)."""

    configuration: str
    against: str
    missions: int
    cases: int
    difference: float
    lo: float
    hi: float
    p: float
    p_holm: float = math.nan

    @property
    def outcome(self) -> str:
        """"differs", "not distinguishable" (Holm-adjusted, at :data:`ALPHA`) or "not testable"."""
        if math.isnan(self.p_holm):
            return "not testable"
        return "differs" if self.p_holm < ALPHA else "not distinguishable"

    def cell(self) -> str:
        """"+13.3 [0, 26.7]" (points, :func:`report.stats.numbers.sig3`)."""
        ci = interval(self.lo, self.hi)
        sign = "+" if self.difference > 0 else ""
        return f"{sign}{sig3(self.difference)}" + (f" {ci}" if ci else "")


def paired_tests(base: pd.DataFrame, configurations: Sequence[str],
                 against: str) -> list[PairedTest]:
    """Each of ``configurations`` (but ``against``) paired with ``against`` on the cases
    both flew: d_i = mean over mission i's winds of (success - success of ``against``);
    the sign-flip permutation p of mean d = 0, Holm-adjusted over the family."""
    if base.empty:
        return []
    ok = base.assign(s=base["success"].astype(float)).pivot_table(
        index=["base", "wind"], columns="entry", values="s", aggfunc="mean")
    tests = []
    for c in configurations:
        if c == against or c not in ok or against not in ok:
            continue
        both = ok[[c, against]].dropna()
        if both.empty:
            continue
        d = (both[c] - both[against]).groupby(level="base").mean().to_numpy()
        lo, hi = percentile_mean_interval(d, CONFIDENCE, N_RESAMPLES, SEED)
        tests.append(PairedTest(c, against, len(d), len(both), 100.0 * float(d.mean()),
                                100.0 * lo, 100.0 * hi,
                                sign_flip_p(d, N_PERMUTATIONS, SEED)))
    # one family: every configuration against the same one; an untestable p stays out
    finite = [i for i, t in enumerate(tests) if not math.isnan(t.p)]
    adjusted = holm([tests[i].p for i in finite])
    for i, p in zip(finite, adjusted):
        tests[i] = replace(tests[i], p_holm=p)
    return tests


def case_routes(base: pd.DataFrame) -> tuple[pd.Series, str]:
    """Case -> "on" (the hidden sphere is on the pre-flight route) or "off", and where
    that comes from: ``"no-replan"`` (on when its base flight of the case entered the
    hidden sphere; a case it did not fly, or crashed on, is left out), ``"label"`` (no
    no-replan flights: the generator's ``threat`` label) or ``""`` (neither)."""
    floor = base[(base["entry"] == FLOOR) & base["flown"] & base["hidden_clearance"].notna()]
    if not (base["entry"] == FLOOR).any():
        labels = base[base["threat"].isin(["on", "off"])].drop_duplicates("case")
        return (pd.Series(labels["threat"].to_numpy(), index=labels["case"].to_numpy()),
                "label" if len(labels) else "")
    return (pd.Series(np.where(floor["hidden_clearance"] < 0, "on", "off"),
                      index=floor["case"].to_numpy()), FLOOR)


def label_agreement(base: pd.DataFrame, routes: pd.Series) -> dict[tuple[str, str], int]:
    """(generator's label, data-driven route) -> number of cases."""
    labels = base[base["threat"].isin(["on", "off"])].drop_duplicates("case")
    labels = labels.set_index("case")["threat"]
    both = pd.DataFrame({"label": labels, "route": routes}).dropna()
    return {(str(a), str(b)): int(n) for (a, b), n in both.value_counts().items()}


# --------------------------------------------------------------------------- analysis
@dataclass
class Analysis:
    """Everything the tables, figures and sentences of the report are made from."""

    entries: list[str]
    configurations: list[str]
    base: pd.DataFrame
    sweep: pd.DataFrame
    winnable: set[str] | None
    success: dict[str, dict[str, Rate]]
    against: str | None
    paired: list[PairedTest]
    base_range: float
    sweep_rates: dict[str, dict[float, tuple[Rate, str]]]
    routes: pd.Series
    route_source: str
    threat: dict[str, dict[str, Rate]]
    agreement: dict[tuple[str, str], int] = field(default_factory=dict)

    @property
    def baselines(self) -> list[str]:
        return [e for e in self.entries if e in BASELINES]


def entry_order(present: Sequence[str], wanted: Sequence[str] | None) -> list[str]:
    """Configurations (the study's order, then any other), then the baselines."""
    names = [c for c in (wanted or []) if c in present] + [c for c in present
                                                           if c not in (wanted or [])]
    return [c for c in names if c not in BASELINES] + [b for b in BASELINES if b in names]


def rates_by_range(base: pd.DataFrame, sweep: pd.DataFrame, entries: Sequence[str]
                 ) -> dict[str, dict[float, tuple[Rate, str]]]:
    """Sweep entry -> range -> (success over its flights at that range, "sweep" or
    "base"): the sweep's ranges, plus the base range from the entry's base flights."""
    out: dict[str, dict[float, tuple[Rate, str]]] = {}
    for e in entries:
        fl = sweep[sweep["entry"] == e]
        if fl.empty:
            continue
        rows = {float(r): (rate(g), "sweep") for r, g in fl.groupby("sensing_range")}
        for r, g in base[base["entry"] == e].groupby("sensing_range"):
            rows.setdefault(float(r), (rate(g), "base"))
        out[e] = dict(sorted(rows.items()))
    return out


def analyse(frame: pd.DataFrame, order: Sequence[str] | None = None) -> Analysis:
    """The report's numbers from the flights of :func:`flight_frame`; ``order`` (the
    study's entries) orders the configurations."""
    base, sweep = base_flights(frame), frame[frame["sweep"]]
    entries = entry_order(list(dict.fromkeys(frame["entry"])), order)
    configs = [e for e in entries if e not in BASELINES]
    winnable = winnable_cases(base)
    against = BASE if BASE in configs else (configs[0] if configs else None)
    routes, source = case_routes(base)
    threat = {}
    for e in entries:
        fl = base[base["entry"] == e]
        side = fl["case"].map(routes)
        if side.notna().any():
            threat[e] = {s: rate(fl[side == s]) for s in ("on", "off")}
    ranges = base["sensing_range"].dropna()
    return Analysis(
        entries=entries, configurations=configs, base=base, sweep=sweep, winnable=winnable,
        success=success_rates(base, entries, winnable), against=against,
        paired=paired_tests(base, configs, against) if against else [],
        base_range=float(ranges.mode().iloc[0]) if len(ranges) else math.nan,
        sweep_rates=rates_by_range(base, sweep, entries), routes=routes, route_source=source,
        threat=threat, agreement=label_agreement(base, routes) if source == FLOOR else {})


def comparable_rates(a: Analysis) -> tuple[dict[str, Rate], str]:
    """The configurations' success over winnable cases (over all without an oracle), and
    what it is over: when they flew different cases (an interrupted run), over the cases
    every one of them flew, so that the order compares the same cases."""
    which = "winnable" if a.winnable is not None else "all"
    what = "success over winnable cases" if which == "winnable" else "success over all cases"
    confs = [c for c in a.configurations if c in a.success]
    flown = [set(a.base.loc[a.base["entry"] == c, "case"]) for c in confs]
    if not flown or all(f == flown[0] for f in flown):
        return {c: a.success[c][which] for c in confs}, what
    common = set.intersection(*flown) & (a.winnable if a.winnable is not None else set.union(*flown))
    rates = {c: rate(a.base[(a.base["entry"] == c) & a.base["case"].isin(common)])
             for c in confs}
    kind = "winnable " if which == "winnable" else ""
    return rates, f"success over the {len(common)} {kind}cases every configuration flew"


def best_configuration(a: Analysis) -> str | None:
    """The configuration of highest success (as sentence (2) compares them) with a split."""
    rates, _ = comparable_rates(a)
    values = {c: r.value for c, r in rates.items() if c in a.threat and not math.isnan(r.value)}
    return max(values, key=lambda c: values[c]) if values else None
