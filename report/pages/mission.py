"""The mission report: closed-loop flights read from a mission store (logged data only).

Vocabulary
----------
entry
    What flies: a *configuration* (a planner preset: paper-hybrid, realtime, ...) or a
    *baseline* (:data:`BASELINES`): ``omniscient`` knows every sphere from take-off and
    plans with zero latency (the ceiling), ``oracle`` knows only what was sensed and
    plans with zero latency, ``no-replan`` flies its pre-flight plan (the floor).
case
    A (mission, wind): every entry flies the same missions in the same paired winds.
base flight, sweep flight
    A flight at the study's sensing range, or one of the sensing-range sweep
    (``sweep`` true in the record).
winnable
    A case whose ``oracle`` base flight succeeded.

Statistics
----------
The winds of one mission share its spheres, so its flights are not independent: every
interval is a 95 % percentile bootstrap over missions (:func:`rate`: each resampled
mission brings all its winds, statistic = successes / flights of the resample,
``scipy.stats.bootstrap`` with the per-mission counts as paired samples). Each
configuration is paired with :data:`BASE` (or the first configuration) on the cases both
flew (:func:`paired_tests`): per mission the mean over its winds of the success
difference, a sign-flip permutation test of a zero mean (``scipy.stats.permutation_test``,
exact when there are few missions), the difference's bootstrap interval over missions,
and Holm's adjustment over the configurations (:func:`report.text.sentences.holm`). The
threat split (:func:`case_routes`) decides from the data whether a case's hidden sphere
is on the pre-flight route: it is when the ``no-replan`` flight of the case entered it.

Page
----
Tables (each also a CSV): "Success", "Replanning and cost", "Paired against ...",
"Sensing-range sweep", "Threat split" and the ``exp3-hidden`` mission's own table; the
figures ``mission_success``, ``mission_sweep``, ``mission_threat``, the hidden-sphere
mission's flown paths (:func:`fig_hidden_paths`), time histories
(:func:`fig_hidden_histories`) and its interactive replay (:mod:`report.figures.replay`). Each
sentence of "Findings" (:func:`findings`) names the table its numbers come from and what
they are checked against.

A partial store (one entry, no baselines, no sweep, no ``exp3-hidden``, an interrupted
run, crashed flights) gives a report without the sections it has no data for, each named
in "Missing from this store"; a store without flights raises
:class:`report.atomic.NothingToReport`. The report is built whole or not at all
(:func:`report.atomic.building`).
"""
from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy.stats import bootstrap, permutation_test  # noqa: E402

from idto_study.formulations.problem import Problem  # noqa: E402
from idto_study.report.figures import palette  # noqa: E402
from idto_study.report.atomic import NothingToReport, building, relocate  # noqa: E402
from idto_study.report.figures.captions import caption  # noqa: E402
from idto_study.report.figures.study import (  # noqa: E402
    configuration_colours,
    equal_3d,
    legend_outside,
    save,
    sphere_wire,
)
from idto_study.report.text.tables import TextTable  # noqa: E402
from idto_study.report.text.page import Figure, Page, Section, sibling_links  # noqa: E402
from idto_study.report.pages.provenance import report_provenance  # noqa: E402
from idto_study.report.figures.replay import replay_page  # noqa: E402
from idto_study.report.pages.site import write_site  # noqa: E402
from idto_study.report.text.sentences import Estimate, difference_claim, holm, interval, order_claim, sig3  # noqa: E402
from idto_study.runners.engine.store import ResultStore  # noqa: E402

__all__ = ["HIDDEN", "BASE", "BASELINES", "Rate", "PairedTest", "Analysis", "flight_frame",
           "rate", "winnable_cases", "success_rates", "paired_tests", "case_routes",
           "analyse", "findings", "flight_summary", "hidden_flights", "fig_hidden_paths",
           "fig_hidden_histories", "fig_success", "fig_sweep", "fig_threat",
           "build_mission_report"]

HIDDEN = "exp3-hidden"
#: The configuration every other one is paired with (the paper's choice).
BASE = "paper-hybrid"
#: The baselines in table order; their flight settings are
#: ``runners.flight.missions.BASELINES`` (named here: the report does not load the flight code).
BASELINES = ("omniscient", "oracle", "no-replan")
CEILING, ORACLE, FLOOR = BASELINES
#: Interval level, bootstrap resamples, sign flips (every one of the 2**n, exact, up to
#: n = 13 missions) and the seed of both, fixed: the same store gives the same report.
CONFIDENCE, N_RESAMPLES, N_PERMUTATIONS, SEED = 0.95, 2000, 9999, 2026
ALPHA = 0.05
#: Replan reasons that are events (the rest are the period's).
EVENTS = ("seen", "tracking")
_FLOOR_BAND, _CEILING_BAND = palette.LEVEL_COLOURS[1], palette.LEVEL_COLOURS[2]
_ON_ROUTE, _OFF_ROUTE = palette.HIDDEN_SPHERE, palette.LEVEL_COLOURS[0]
_NAN = float("nan")


# --------------------------------------------------------------------------- flights
def _case_of(record: Mapping[str, Any]) -> tuple[str, int]:
    """(mission, wind) of a record; older records name the wind only in ``mission``
    ("random-007/w2"), or not at all (wind 0)."""
    mission = str(record.get("mission", ""))
    base = record.get("base") or mission.split("/")[0]
    wind = record.get("wind")
    if wind is None:
        m = re.search(r"/w(\d+)", mission)
        wind = int(m.group(1)) if m else 0
    return str(base), int(wind)


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return _NAN


#: The columns of :func:`flight_frame`.
FRAME = ["key", "entry", "base", "wind", "case", "sweep", "sensing_range", "threat", "flown",
         "success", "reached_goal", "entered_sphere", "entered_hidden", "hidden_clearance",
         "departed", "limits_held", "min_clearance", "fuel", "time_to_goal", "capped",
         "task_time", "replans"]


def _flight_row(r: Mapping[str, Any], default_range: float) -> dict[str, Any]:
    base, wind = _case_of(r)
    # A crashed or killed flight logs a few fields only: it is a failed flight.
    flown = r.get("status", "flown") == "flown"
    hidden = _number(r.get("min_clearance_hidden"))
    reached = bool(r.get("reached_goal")) and flown
    sensing = _number(r.get("sensing_range"))
    return dict(
        key=r.get("key"), entry=str(r["configuration"]), base=base, wind=wind,
        case=f"{base}/w{wind}", sweep=bool(r.get("sweep", False)),
        sensing_range=default_range if math.isnan(sensing) else sensing,
        threat=r.get("threat"), flown=flown, success=bool(r.get("success")) and flown,
        reached_goal=reached, entered_sphere=bool(r.get("entered_sphere")),
        entered_hidden=bool(hidden < 0), hidden_clearance=hidden,
        departed=bool(r.get("departed")), limits_held=bool(r.get("limits_held")) and flown,
        min_clearance=_number(r.get("min_clearance")), fuel=_number(r.get("fuel")),
        time_to_goal=_number(r.get("time_to_goal")) if reached else _NAN,
        capped=int(r.get("capped") or 0), task_time=_number(r.get("task_time")),
        replans=list(r.get("replans") or []))


def flight_frame(records: Sequence[Mapping[str, Any]], default_range: float = _NAN
                 ) -> pd.DataFrame:
    """One row per flight (:data:`FRAME`): its entry, case, whether it is a sweep flight,
    its sensing range (``default_range`` when the record has none) and its outcomes."""
    return pd.DataFrame([_flight_row(r, default_range) for r in records], columns=FRAME)


def _base_flights(frame: pd.DataFrame) -> pd.DataFrame:
    """The base flights, one per (entry, case) (the last stored, should a run repeat one)."""
    return frame[~frame["sweep"]].drop_duplicates(["entry", "case"], keep="last")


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
        """"43.6 [34.3, 53.3]" (:func:`report.text.sentences.sig3`, as the sentences print)."""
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


NO_RATE = Rate(0, 0, 0, _NAN, _NAN, _NAN)


def _ratio(k: np.ndarray, n: np.ndarray, axis: int = -1) -> np.ndarray:
    """Successes / flights of a resample of missions (vectorised for scipy's bootstrap)."""
    return np.sum(k, axis=axis) / np.sum(n, axis=axis)


def rate(flights: pd.DataFrame, column: str = "success") -> Rate:
    """The share of ``flights`` with ``column`` true, and its 95 % percentile bootstrap
    interval over their missions (``base``): resampling missions with replacement, each
    with all its flights (winds), so that the interval counts missions, not flights."""
    if flights.empty:
        return NO_RATE
    per = flights.groupby("base", sort=True)[column].agg(["sum", "count"])
    k, n = per["sum"].to_numpy(float), per["count"].to_numpy(float)
    value = 100.0 * k.sum() / n.sum()
    lo = hi = _NAN
    if len(per) >= 2:  # scipy needs two observations; one mission has no spread to resample
        ci = bootstrap((k, n), _ratio, paired=True, vectorized=True, n_resamples=N_RESAMPLES,
                       confidence_level=CONFIDENCE, method="percentile",
                       random_state=SEED).confidence_interval
        lo, hi = 100.0 * float(ci.low), 100.0 * float(ci.high)
    return Rate(int(k.sum()), int(n.sum()), len(per), value, lo, hi)


def _mean_interval(d: np.ndarray) -> tuple[float, float]:
    """95 % percentile bootstrap interval of the mean of per-mission values."""
    if len(d) < 2:
        return _NAN, _NAN
    ci = bootstrap((d,), np.mean, vectorized=True, n_resamples=N_RESAMPLES,
                   confidence_level=CONFIDENCE, method="percentile",
                   random_state=SEED).confidence_interval
    return float(ci.low), float(ci.high)


def _sign_flip_p(d: np.ndarray) -> float:
    """Two-sided p of a zero mean of per-mission differences: the sign of each mission's
    difference is flipped at random (exact over all 2**n flips when that is at most
    :data:`N_PERMUTATIONS`); NaN with fewer than two missions."""
    if len(d) < 2:
        return _NAN
    return float(permutation_test((d,), np.mean, permutation_type="samples", vectorized=True,
                                  n_resamples=N_PERMUTATIONS, alternative="two-sided",
                                  random_state=SEED).pvalue)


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
    p_holm: float = _NAN

    @property
    def verdict(self) -> str:
        if math.isnan(self.p_holm):
            return "not testable"
        return "differs" if self.p_holm < ALPHA else "not distinguishable"

    def cell(self) -> str:
        """"+13.3 [0, 26.7]" (points, :func:`report.text.sentences.sig3`)."""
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
        lo, hi = _mean_interval(d)
        tests.append(PairedTest(c, against, len(d), len(both), 100.0 * float(d.mean()),
                                100.0 * lo, 100.0 * hi, _sign_flip_p(d)))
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


def _label_agreement(base: pd.DataFrame, routes: pd.Series) -> dict[tuple[str, str], int]:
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


def _order(present: Sequence[str], wanted: Sequence[str] | None) -> list[str]:
    """Configurations (the study's order, then any other), then the baselines."""
    names = [c for c in (wanted or []) if c in present] + [c for c in present
                                                           if c not in (wanted or [])]
    return [c for c in names if c not in BASELINES] + [b for b in BASELINES if b in names]


def _sweep_rates(base: pd.DataFrame, sweep: pd.DataFrame, entries: Sequence[str]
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
    base, sweep = _base_flights(frame), frame[frame["sweep"]]
    entries = _order(list(dict.fromkeys(frame["entry"])), order)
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
        base_range=float(ranges.mode().iloc[0]) if len(ranges) else _NAN,
        sweep_rates=_sweep_rates(base, sweep, entries), routes=routes, route_source=source,
        threat=threat, agreement=_label_agreement(base, routes) if source == FLOOR else {})


# --------------------------------------------------------------------------- tables
def _share(flags: pd.Series) -> float | None:
    return round(100.0 * float(flags.mean()), 1) if len(flags) else None


def _median(values: pd.Series, scale: float, digits: int) -> float | None:
    v = values.dropna()
    v = v[np.isfinite(v)]
    return round(scale * float(v.median()), digits) if len(v) else None


SUCCESS_ALL = "Success, all cases [%] [95 % CI]"
SUCCESS_WIN = "Success, winnable cases [%] [95 % CI]"


def success_table(base: pd.DataFrame, entries: Sequence[str],
                  rates: Mapping[str, Mapping[str, Rate]], winnable: bool) -> pd.DataFrame:
    """Table "Success": per entry its cases, success over all and over winnable cases
    (left out without oracle flights) and the parts of the judgement."""
    rows = []
    for e in entries:
        fl = base[base["entry"] == e]
        if fl.empty:
            continue
        row: dict[str, Any] = {"Entry": e, "Cases": len(fl), SUCCESS_ALL: rates[e]["all"].cell()}
        if winnable:
            row[SUCCESS_WIN] = rates[e]["winnable"].cell() if rates[e]["winnable"].n else "–"
        row.update({"Goal reached [%]": _share(fl["reached_goal"]),
                    "Sphere entered [%]": _share(fl["entered_sphere"]),
                    "Hidden sphere entered [%]": _share(fl["entered_hidden"]),
                    "Departed [%]": _share(fl["departed"]),
                    "Limits held [%]": _share(fl["limits_held"])})
        rows.append(row)
    return pd.DataFrame(rows)


def replanning_table(base: pd.DataFrame, entries: Sequence[str]) -> pd.DataFrame:
    """Table "Replanning and cost": replan outcomes (replans of all base flights pooled),
    the latency the flights used, the share of replans an event started, and medians of
    fuel, time to goal (flights that reached it) and minimum clearance."""
    rows = []
    for e in entries:
        fl = base[base["entry"] == e]
        if fl.empty:
            continue
        rp = [x for lst in fl["replans"] for x in lst]
        outcome = pd.Series([x.get("outcome") for x in rp], dtype=object)
        lat = np.array([_number(x.get("latency")) for x in rp], float)
        lat = lat[np.isfinite(lat)]
        rows.append({
            "Entry": e, "Replans": len(rp), "On time [%]": _share(outcome == "on_time"),
            "Late [%]": _share(outcome == "late"), "Failed [%]": _share(outcome == "failed"),
            "Capped": int(fl["capped"].sum()),
            "Latency median [ms]": round(1e3 * float(np.median(lat)), 1) if lat.size else None,
            "Latency p95 [ms]": round(1e3 * float(np.percentile(lat, 95)), 1) if lat.size else None,
            "Started by an event [%]": _share(pd.Series([x.get("reason") in EVENTS for x in rp])),
            "Fuel median [g]": _median(fl["fuel"], 1e3, 3),
            "Time to goal median [s]": _median(fl["time_to_goal"], 1.0, 2),
            "Min clearance median [m]": _median(fl["min_clearance"], 1.0, 2)})
    return pd.DataFrame(rows)


def paired_table(tests: Sequence[PairedTest]) -> pd.DataFrame:
    """Table "Paired against ...": one row per test."""
    return pd.DataFrame([{
        "Configuration": t.configuration, "Against": t.against, "Missions": t.missions,
        "Cases": t.cases, "Success difference [points] [95 % CI]": t.cell(),
        "Sign-flip p": None if math.isnan(t.p) else round(t.p, 4),
        "Holm p": None if math.isnan(t.p_holm) else round(t.p_holm, 4),
        "Verdict": t.verdict} for t in tests])


def sweep_table(a: Analysis) -> pd.DataFrame:
    """Table "Sensing-range sweep": success per sweep entry and sensing range."""
    return pd.DataFrame([{
        "Entry": e, "Sensing range [m]": r, "Flights from": src, "Flights": rt.n,
        "Missions": rt.missions, "Success [%] [95 % CI]": rt.cell()}
        for e, by in a.sweep_rates.items() for r, (rt, src) in by.items()])


def threat_table(a: Analysis) -> pd.DataFrame:
    """Table "Threat split": success on cases whose hidden sphere is on / off the route."""
    rows = []
    for e, by in a.threat.items():
        rows.append({"Entry": e, "On-route cases": by["on"].n,
                     "On route: success [%] [95 % CI]": by["on"].cell() if by["on"].n else "–",
                     "Off-route cases": by["off"].n,
                     "Off route: success [%] [95 % CI]": by["off"].cell() if by["off"].n else "–"})
    return pd.DataFrame(rows)


def flight_summary(df: pd.DataFrame) -> pd.DataFrame:
    """A short overview of a mission store's flights (the ``run`` command prints it)."""
    if df.empty:
        return pd.DataFrame()
    g = df.groupby("configuration", sort=False)
    return pd.DataFrame({"flights": g.size(),
                         "success_pct": g["success"].mean().mul(100).round(1),
                         "replans_on_time": g["on_time"].sum(),
                         "replans": g["n_replans"].sum()}).reset_index()


def _text(df: pd.DataFrame, title: str, caption_text: str) -> TextTable:
    """A page table of ``df`` (its numbers as the table functions rounded them)."""
    cells = [["–" if v is None or (isinstance(v, float) and np.isnan(v)) else str(v)
              for v in row] for row in df.itertuples(index=False)]
    return TextTable(title, list(df.columns), cells, short_header=list(df.columns),
                     caption=caption_text)


def _split(df: pd.DataFrame, columns: list[str], title: str, caption_text: str = ""
           ) -> list[TextTable]:
    """``df[columns]`` as tables of at most seven columns (the first repeated in each);
    the caption goes under the last part."""
    if df.empty:
        return []
    rest = [c for c in columns[1:] if c in df.columns]
    parts = [rest[i:i + 6] for i in range(0, len(rest), 6)]
    return [_text(df[[columns[0], *part]], f"{title} ({k + 1} of {len(parts)})"
                  if len(parts) > 1 else title, caption_text if k == len(parts) - 1 else "")
            for k, part in enumerate(parts)]


# --------------------------------------------------------------------------- findings
def _missions(r: Rate) -> str:
    return f"95 % bootstrap interval over {r.missions} mission{'' if r.missions == 1 else 's'}"


def _floor_ceiling(a: Analysis) -> str:
    """(1) The floor's and the ceiling's success, and the share of winnable cases."""
    s, parts = a.success, []
    if FLOOR in s:
        parts.append(f"{FLOOR} (the floor) succeeds on {s[FLOOR]['all'].text()} of its "
                     f"{s[FLOOR]['all'].n} cases")
    if CEILING in s:
        parts.append(f"{CEILING} (the ceiling) on {s[CEILING]['all'].text()} of "
                     f"{s[CEILING]['all'].n}")
    if FLOOR in s and CEILING in s:
        parts[-1] += f" ({s[CEILING]['all'].compared(s[FLOOR]['all'])})"
    if a.winnable is not None and ORACLE in s:
        n = s[ORACLE]["all"].n
        parts.append(f"{len(a.winnable)} of the {n} cases the oracle flew are winnable "
                     f"({sig3(100 * len(a.winnable) / n)} %: the oracle succeeded on them)")
    if not parts:
        return ""
    ref = next(s[b]["all"] for b in (FLOOR, CEILING, ORACLE) if b in s)
    return f"Floor and ceiling (table 'Success', {_missions(ref)}): " + "; ".join(parts) + "."


def _comparable(a: Analysis) -> tuple[dict[str, Rate], str]:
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


def _most_successful(a: Analysis) -> str:
    """(2) Who is most successful over winnable cases (over all without an oracle)."""
    rates, what = _comparable(a)
    if not rates:
        return ""
    note = "" if a.winnable is not None else "; no oracle flights, so over all cases"
    if len(rates) == 1:
        (c, r), = rates.items()
        return (f"{c} is the only configuration (table 'Success'{note}): {what} "
                f"{r.text()} over {r.n} cases ({_missions(r)}).")
    claim = order_claim({c: r.estimate() for c, r in rates.items()}, what, " %",
                        lower_is_better=False, best_word="most successful")
    if not claim:  # fewer than two configurations with a value
        return ""
    return (f"Configurations (table 'Success'{note}; 95 % bootstrap intervals over missions): "
            + claim)


def _paired_sentences(a: Analysis) -> list[str]:
    """(3)-(4) The paired tests that differ, then one sentence for those that do not,
    with the widest interval (how large a difference the store rules out)."""
    table = f"table 'Paired against {a.against}'"
    out = []
    differ = [t for t in a.paired if t.verdict == "differs"]
    same = [t for t in a.paired if t.verdict == "not distinguishable"]
    if differ:
        out.append("; ".join(
            f"{difference_claim(t.configuration, t.against, t.p_holm)}: success difference "
            f"{t.cell()} points on the same {t.cases} cases of {t.missions} missions, "
            f"sign-flip p = {sig3(t.p)}" for t in differ) + f" ({table}).")
    if same:
        out.append(_not_distinguishable(same, a.against, table))
    return out


def _not_distinguishable(same: Sequence[PairedTest], against: str | None, table: str) -> str:
    """One sentence for the tests that find no difference, with the widest interval: the
    size of difference this store rules out (at 95 %) and the size it cannot."""
    wide = max(same, key=lambda t: -1.0 if math.isnan(t.hi - t.lo) else t.hi - t.lo)
    if len(same) == 1:
        head = (f"{wide.configuration} is not distinguishable from {against} ({table}: "
                f"Holm-adjusted p = {sig3(wide.p_holm)}): success difference {wide.cell()} "
                f"points on the same {wide.cases} cases of {wide.missions} missions")
    else:
        head = (f"{', '.join(t.configuration for t in same)} are not distinguishable from "
                f"{against} ({table}: Holm-adjusted p >= {ALPHA} for each); the widest "
                f"difference interval is {wide.configuration}'s, {wide.cell()} points")
    if wide.hi - wide.lo == 0:  # a percentile bootstrap of identical per-mission differences
        return (head + ": every mission gave the same difference, so the interval has no "
                "width and rules out nothing beyond these missions.")
    lo, hi = min(t.lo for t in same), max(t.hi for t in same)
    return (head + f": a difference outside {interval(lo, hi)} points is ruled out at 95 %, "
            "one inside it is not.")


def _sweep_sentence(a: Analysis) -> str:
    """(5) Each sweep entry's success at the smallest and the largest sensing range."""
    parts = []
    for e, by in a.sweep_rates.items():
        if len(by) < 2:
            continue
        (r0, (lo, _)), (r1, (hi, _)) = next(iter(by.items())), list(by.items())[-1]
        parts.append(f"{e} {lo.text()} at {sig3(r0)} m and {hi.text()} at {sig3(r1)} m "
                     f"({lo.compared(hi)})")
    if not parts:
        return ""
    return ("Sensing range (table 'Sensing-range sweep', 95 % bootstrap intervals over "
            "missions): " + "; ".join(parts) + ".")


def _best_configuration(a: Analysis) -> str | None:
    """The configuration of highest success (as sentence (2) compares them) with a split."""
    rates, _ = _comparable(a)
    values = {c: r.value for c, r in rates.items() if c in a.threat and not math.isnan(r.value)}
    return max(values, key=lambda c: values[c]) if values else None


def _threat_sentence(a: Analysis) -> str:
    """(6) On-route against off-route success of the best configuration and of no-replan."""
    if not a.threat:
        return ""
    src = ("routes from the no-replan flights" if a.route_source == FLOOR
           else "routes from the generator's labels")
    parts = []
    best = _best_configuration(a)
    if best is not None:
        on, off = a.threat[best]["on"], a.threat[best]["off"]
        parts.append(f"{best} (the configuration of highest success) succeeds on {on.text()} "
                     f"of {on.n} on-route cases and {off.text()} of {off.n} off-route cases "
                     f"({on.compared(off)})")
    if FLOOR in a.threat:
        on, off = a.threat[FLOOR]["on"], a.threat[FLOOR]["off"]
        by = " (by construction: it entered the sphere)" if a.route_source == FLOOR else ""
        parts.append(f"{FLOOR} on {on.text()} on route{by} and {off.text()} off route")
    return f"Threat split (table 'Threat split', {src}): " + "; ".join(parts) + "." if parts else ""


def _departures(a: Analysis) -> str:
    """(7) How many flights departed (the record's ``departed`` flag), and whose."""
    base, sweep = a.base, a.sweep
    if base.empty:
        return ""
    k = int(base["departed"].sum())
    who = base[base["departed"]].groupby("entry").size()
    by = ("" if not k else " (" + ", ".join(f"{e} {n}" for e, n in who.items()) + ")")
    text = f"Departures (table 'Success'): {k} of {len(base)} base flights departed{by}"
    if len(sweep):
        text += f", and {int(sweep['departed'].sum())} of {len(sweep)} sweep flights"
    return text + "."


def findings(a: Analysis) -> list[str]:
    """At most seven sentences, each naming its table and what its numbers are checked
    against; a sentence without data is left out."""
    out = [_floor_ceiling(a), _most_successful(a), *_paired_sentences(a), _sweep_sentence(a),
           _threat_sentence(a), _departures(a)]
    return [s for s in out if s][:7]


# --------------------------------------------------------------------------- figures
def _style(entry: str, colours: Mapping[str, str]) -> tuple[str, str]:
    """(colour, marker): a configuration's colour as drawn, a baseline's palette grey."""
    return colours.get(entry, palette.colour(entry)), palette.style(entry).marker


def _yerr(rates: Sequence[Rate]) -> np.ndarray:
    """Asymmetric error bars (0 where an interval is missing)."""
    lo = [r.value - r.lo if not math.isnan(r.lo) else 0.0 for r in rates]
    hi = [r.hi - r.value if not math.isnan(r.hi) else 0.0 for r in rates]
    return np.array([lo, hi])


def _legend_below(fig: Any, ax: Any) -> None:
    """One legend under the panel (a title and a legend on the right would collide)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(3, len(handles)),
                   fontsize=8, frameon=False)


def _band(ax: Any, r: Rate, colour: str, label: str) -> None:
    if math.isnan(r.value):
        return
    if not math.isnan(r.lo):
        ax.axhspan(r.lo, r.hi, color=colour, alpha=0.15, lw=0)
    ax.axhline(r.value, color=colour, ls="--", lw=1.2, label=f"{label} {r.text()}")


def fig_success(a: Analysis, out: Path) -> list[Path]:
    """Success over all and over winnable cases per entry with their intervals, the floor
    and the ceiling as horizontal bands; [] without flights."""
    entries = [e for e in a.entries if e in a.success]
    if not entries:
        return []
    panels = [("all", "all cases")] + ([("winnable", "winnable cases")]
                                       if a.winnable is not None else [])
    fig, axes = plt.subplots(1, len(panels), figsize=(1.0 + 4.2 * len(panels)
                                                      + 0.45 * len(entries), 4.4),
                             sharey=True, squeeze=False, layout="constrained")
    colours = configuration_colours(a.configurations)
    x = np.arange(len(entries))
    for ax, (which, title) in zip(axes[0], panels):
        for name, colour, label in ((FLOOR, _FLOOR_BAND, "floor"),
                                    (CEILING, _CEILING_BAND, "ceiling")):
            if name in a.success:
                _band(ax, a.success[name][which], colour, f"{label} ({name})")
        for i, e in enumerate(entries):
            r = a.success[e][which]
            c, m = _style(e, colours)
            ax.errorbar([x[i]], [r.value], yerr=_yerr([r]), color=c, marker=m, ms=7,
                        capsize=4, lw=1.5, ls="none")
        n_conf = sum(e not in BASELINES for e in entries)
        if 0 < n_conf < len(entries):  # configurations left, baselines right
            ax.axvline(n_conf - 0.5, color="0.7", lw=0.8)
        ax.set_xticks(x, entries, rotation=35, ha="right")
        ax.set_title(f"Success over {title}", fontsize=10)
        ax.set_ylim(-3, 103)
        ax.grid(axis="y", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower left", frameon=False)
    axes[0, 0].set_ylabel("Mission success [%]")
    fig.suptitle("Base flights, 95 % bootstrap intervals over missions; floor and ceiling "
                 "as bands", fontsize=10)
    files = save(fig, out, "mission_success")
    plt.close(fig)
    return files


def fig_sweep(a: Analysis, out: Path) -> list[Path]:
    """Success against sensing range per sweep entry, the base range marked; [] without
    sweep flights."""
    if not a.sweep_rates:
        return []
    fig, ax = plt.subplots(figsize=(7.5, 4.4), layout="constrained")
    colours = configuration_colours([e for e in a.sweep_rates if e not in BASELINES])
    n = len(a.sweep_rates)
    for k, (e, by) in enumerate(a.sweep_rates.items()):
        ranges = np.array(list(by), float)
        rates = [rt for rt, _ in by.values()]
        c, m = _style(e, colours)
        dx = (k - (n - 1) / 2) * 1.5  # a small offset: overlapping error bars stay readable
        ax.errorbar(ranges + dx, [r.value for r in rates], yerr=_yerr(rates), color=c,
                    marker=m, capsize=4, lw=1.5, label=e)
    if not math.isnan(a.base_range):
        ax.axvline(a.base_range, color="0.3", ls=":", lw=1.0,
                   label=f"base range {sig3(a.base_range)} m")
    ax.set_xlabel("Sensing range [m]")
    ax.set_ylabel("Mission success, all cases [%]")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    _legend_below(fig, ax)
    fig.suptitle("Success against sensing range (95 % bootstrap intervals over missions)",
                 fontsize=10)
    files = save(fig, out, "mission_sweep")
    plt.close(fig)
    return files


def fig_threat(a: Analysis, out: Path) -> list[Path]:
    """Grouped bars: on-route and off-route success per entry with their intervals; []
    without a threat split."""
    entries = [e for e in a.entries if e in a.threat]
    if not entries:
        return []
    fig, ax = plt.subplots(figsize=(2.5 + 0.9 * len(entries), 4.4), layout="constrained")
    x, w = np.arange(len(entries)), 0.38
    for side, dx, colour, label in (("on", -w / 2, _ON_ROUTE, "on the pre-flight route"),
                                    ("off", w / 2, _OFF_ROUTE, "off the route")):
        rates = [a.threat[e][side] for e in entries]
        heights = [0.0 if math.isnan(r.value) else r.value for r in rates]
        ax.bar(x + dx, heights, w, color=colour, alpha=0.85, label=f"hidden sphere {label}")
        ax.errorbar(x + dx, heights, yerr=_yerr(rates), color="k", capsize=3, lw=1, ls="none")
        for xi, r in zip(x + dx, rates):
            ax.text(xi, 1.5, f"n={r.n}", ha="center", va="bottom", fontsize=7, color="w"
                    if r.value > 8 else "k")
    ax.set_xticks(x, entries, rotation=35, ha="right")
    ax.set_ylabel("Mission success [%]")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    _legend_below(fig, ax)
    src = "no-replan flights" if a.route_source == FLOOR else "generator's labels"
    fig.suptitle(f"Threat split (routes from the {src}; 95 % bootstrap intervals)",
                 fontsize=10)
    files = save(fig, out, "mission_threat")
    plt.close(fig)
    return files


def hidden_flights(recs: Sequence[dict[str, Any]], field: str) -> dict[str, dict[str, Any]]:
    """Entry -> its base flight of the hidden-sphere mission in wind 0 that logged
    ``field`` (``path`` or ``history``) with at least one sample; a crashed flight logs
    neither."""
    out = {}
    for r in recs:
        log = r.get(field)
        samples = log.get("r", log.get("t", [])) if isinstance(log, dict) else []
        if _case_of(r) == (HIDDEN, 0) and not r.get("sweep") and len(samples):
            out[r["configuration"]] = r
    return out


def _spheres(doc: dict[str, Any]) -> tuple[list[dict], list[dict]]:
    m = doc.get("mission", {})
    return list(m.get("scenario", {}).get("spheres", [])), list(m.get("hidden", []))


def fig_hidden_paths(recs: Sequence[dict[str, Any]], docs: dict[str, dict[str, Any]],
                     configurations: Sequence[str], out: Path) -> list[Path]:
    """3D: the flown path of each entry on the hidden-sphere mission (wind 0), against the
    plans it flew (each from its takeover to the next), one panel per entry in its
    :mod:`report.figures.palette` colour; [] when no flight logged a path."""
    flights = hidden_flights(recs, "path")
    if not flights:
        return []
    names = [c for c in configurations if c in flights] + [c for c in flights
                                                          if c not in configurations]
    cols = min(3, max(1, len(names)))
    rows = int(np.ceil(len(names) / cols)) or 1
    fig = plt.figure(figsize=(5.2 * cols + 1.8, 4.6 * rows), layout="constrained")
    for i, c in enumerate(names):
        r = flights[c]
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        known, hidden = _spheres(docs.get(r["key"], {}))
        for s in known:
            sphere_wire(ax, s["centre"], s["radius"])
        for s in hidden:
            sphere_wire(ax, s["centre"], s["radius"], colour=palette.HIDDEN_SPHERE)
        plans = r.get("plans", [])
        for k, p in enumerate(plans):
            t_next = plans[k + 1]["takeover"] if k + 1 < len(plans) else np.inf
            t, pr = np.array(p["nodes"]["t"]), np.array(p["nodes"]["r"])
            sel = t <= t_next + 1e-9
            ax.plot(pr[sel, 1], pr[sel, 0], -pr[sel, 2], color="0.55", lw=0.8, ls="--",
                    label="planned (in force)" if k == 0 else None)
        path = np.array(r["path"]["r"])
        ax.plot(path[:, 1], path[:, 0], -path[:, 2], color=palette.colour(c), lw=1.8,
                label=f"{c} (flown)")
        ax.set_title(f"{c}: {'success' if r.get('success') else 'failed'}, "
                     f"{r.get('on_time', 0)}/{r.get('n_replans', 0)} on time", fontsize=9)
        ax.set_xlabel("East [m]")
        ax.set_ylabel("North [m]")
        ax.set_zlabel("Altitude [m]")
        pts = np.vstack([path[:, [1, 0, 2]] * [1, 1, -1]] + [
            np.array([[s["centre"][1], s["centre"][0], -s["centre"][2]]]) for s in known + hidden])
        equal_3d(ax, pts)
    legend_outside(fig, [h for ax in fig.axes for h in ax.get_legend_handles_labels()[0]])
    fig.suptitle(f"{HIDDEN} (wind 0): flown (solid), plans in force (dashed), hidden sphere red")
    files = save(fig, out, "mission_paths")
    plt.close(fig)
    return files


def fig_hidden_histories(recs: Sequence[dict[str, Any]], configurations: Sequence[str],
                         problem: Problem, out: Path) -> list[Path]:
    """T, V (airspeed), M and the pitch term flown on the hidden-sphere mission (wind 0),
    with limits; entries beyond :data:`report.figures.palette.MAX_CURVES` are greyed. [] when no
    flight logged its history."""
    lim, ac = problem.limits, problem.aircraft
    panels = [("T", "Thrust T [N]", (lim.thrust_min, lim.thrust_max)),
              ("V", "Airspeed V [m/s]", (ac.v_stall, lim.speed_max)),
              ("M", "Load factor M [g]", (lim.load_min, lim.load_max)),
              ("s", "Pitch term s = sin(pitch) [-]", (-lim.pitch_sin_max, lim.pitch_sin_max))]
    flights = hidden_flights(recs, "history")
    if not flights:
        return []
    names = [c for c in configurations if c in flights] + [c for c in flights
                                                          if c not in configurations]
    fig, axes = plt.subplots(2, 2, figsize=(12.5, 7), sharex=True, layout="constrained")
    colours = configuration_colours(names)
    for ax, (name, label, (lo, hi)) in zip(axes.ravel(), panels):
        for c in names:
            h = flights[c]["history"]
            grey = colours[c] == palette.GREY
            ax.plot(h["t"], h[name], color=colours[c], lw=0.7 if grey else 1.0,
                    zorder=1 if grey else 2, label=palette.GREY_LABEL if grey else c)
        for v in (lo, hi):
            ax.axhline(v, color="k", ls=":", lw=0.9)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("Mission time [s]")
    legend_outside(fig, axes[0, 0].get_legend_handles_labels()[0])
    fig.suptitle(f"{HIDDEN} (wind 0): flown time histories against their limits (dotted)")
    files = save(fig, out, "mission_histories")
    plt.close(fig)
    return files


# --------------------------------------------------------------------------- the page
def _records(path: Path, skip_damaged: bool = False
             ) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]], dict[str, Any], list[str]]:
    if not Path(path).exists():
        raise FileNotFoundError(f"mission store not found: {path}")
    with ResultStore(path, readonly=True, skip_damaged=skip_damaged) as store:
        recs = store.records()
        damaged = list(store.damaged)
        docs = {r["key"]: (store.inputs(r["config_hash"]) if r.get("config_hash") else None) or {}
                for r in recs}
        env = store.environment()
    return recs, docs, env, damaged


def build_mission_report(path: Path, out: Path, *, study_name: str, problem: Problem,
                         configurations: Sequence[str] | None = None,
                         skip_damaged: bool = False, force: bool = False) -> dict[str, Any]:
    """Write the mission report (report.md, tables as CSV, figures, replay.html) to ``out``.

    A partial store (one entry, no baselines, no sweep, no ``exp3-hidden``, an
    interrupted run, crashed flights) gives a report without the sections it has no data
    for, each named in the section "Missing from this store" (also returned as
    ``missing``). ``configurations`` (the study's entries, configurations then baselines)
    orders the tables and names the entries without flights. The report is built in a
    temporary folder that replaces ``out`` whole when complete
    (:func:`report.atomic.building`).

    Returns
    -------
    dict
        ``n_flights``, ``files``, ``markdown``, ``html``, ``missing``, ``out_dir`` and
        ``damaged`` (the keys of damaged records left out with ``skip_damaged``).

    Raises
    ------
    FileNotFoundError
        No store at ``path``.
    NothingToReport
        The store holds no flights (a run interrupted before its first flight); nothing is
        written.
    """
    path, out = Path(path), Path(out)
    started = time.perf_counter()
    recs, docs, env, damaged = _records(path, skip_damaged)
    if not recs:
        raise NothingToReport(f"{path} holds no flights: nothing to report; run "
                              f"'idto-study run {study_name}' first")
    with building(out, keep=[path], force=force) as tmp:
        info = _write_mission_report(recs, docs, env, path, tmp, study_name=study_name,
                                     problem=problem, configurations=configurations,
                                     started=started)
    info = dict(relocate(info, tmp, out), damaged=damaged)
    write_site(out.parent)
    return info


def _flight_settings(recs: Sequence[dict[str, Any]], docs: Mapping[str, dict[str, Any]]
                     ) -> dict[str, Any]:
    """The flight settings of a base flight's inputs (the sweep's differ in range)."""
    for r in recs:
        if not r.get("sweep") and docs.get(r["key"], {}).get("flight"):
            return docs[r["key"]]["flight"]
    return docs.get(recs[0]["key"], {}).get("flight", {})


def _missing(a: Analysis, frame: pd.DataFrame, wanted: Sequence[str]) -> list[str]:
    """The sentences of "Missing from this store" about the flights and entries."""
    out: list[str] = []
    absent = [c for c in wanted if c not in a.entries]
    if absent:
        out.append(f"No flights of {', '.join(absent)} in this store: "
                   f"{'it is' if len(absent) == 1 else 'they are'} left out of every table.")
    counts = a.base.groupby("entry").size().reindex(a.entries).dropna().astype(int)
    if counts.nunique() > 1:
        out.append("The entries flew different numbers of cases (" + ", ".join(
            f"{e} {n}" for e, n in counts.items()) + "; an interrupted run?): each rate in the tables "
            "is over the cases its entry flew; the paired tests use only the cases both flew, and the "
            "order of the configurations in the findings the cases all of them flew.")
    crashed = frame[~frame["flown"]]
    if len(crashed):
        out.append(f"{len(crashed)} flight{'s' if len(crashed) != 1 else ''} crashed or "
                   "was killed before its end (" + ", ".join(crashed["key"].astype(str)[:3])
                   + (" ..." if len(crashed) > 3 else "") + "): counted as failed, without "
                   "cost or clearance.")
    if a.winnable is None:
        out.append(f"No {ORACLE} flights: success over winnable cases is left out.")
    if FLOOR not in a.entries:
        out.append(f"No {FLOOR} flights: the floor is left out, and the threat split uses "
                   "the generator's labels.")
    if CEILING not in a.entries:
        out.append(f"No {CEILING} flights: the ceiling is left out.")
    if not a.configurations:
        out.append("No configuration flights (baselines only): the paired tests are left out.")
    elif len(a.configurations) == 1:
        out.append(f"Only one configuration ({a.configurations[0]}), nothing to pair it with: "
                   "the paired tests are left out.")
    elif BASE not in a.configurations:
        out.append(f"No {BASE} flights: the configurations are paired against "
                   f"{a.against} instead.")
    unpaired = [c for c in a.configurations if c != a.against
                and c not in {t.configuration for t in a.paired}]
    if a.against and unpaired:
        out.append(f"{', '.join(unpaired)} flew no case that {a.against} flew: left out of "
                   "the paired tests.")
    if any(t.verdict == "not testable" for t in a.paired):
        out.append("Fewer than two missions in some paired comparison: no test for it "
                   "(the permutation test needs two missions).")
    if a.base["base"].nunique() < 2:
        out.append("Fewer than two missions: no interval (the bootstrap resamples missions).")
    if a.sweep.empty:
        out.append("No sensing-range sweep flights: the sweep table and figure are left out.")
    if not a.threat:
        out.append(f"No {FLOOR} flights and no threat labels: the threat split is left out."
                   if a.route_source != FLOOR else f"No {FLOOR} flight flew to its end: the "
                   "threat split is left out.")
    if a.base["replans"].map(len).sum() == 0:
        out.append("No replans in this store's base flights: the replanning columns are empty.")
    return out


def _hidden_section(recs: list[dict[str, Any]], docs: dict[str, dict[str, Any]],
                    a: Analysis, problem: Problem, out: Path, missing: list[str]
                    ) -> tuple[pd.DataFrame, list[Path], list[Figure], Path | None]:
    """The exp3-hidden table, its two figures and its replay (wind 0's flights)."""
    base = a.base[a.base["base"] == HIDDEN]
    if base.empty:
        missing.append(f"No {HIDDEN} flight in this store: its table, the figure of flown "
                       "paths, the time histories and the replay are left out.")
        return pd.DataFrame(), [], [], None
    winnable = a.winnable if a.winnable is None else a.winnable & set(base["case"])
    table = success_table(base, a.entries, success_rates(base, a.entries, winnable),
                          a.winnable is not None)
    files: list[Path] = []
    figures: list[Figure] = []
    if hidden_flights(recs, "path"):
        files += fig_hidden_paths(recs, docs, a.entries, out)
        figures.append(Figure(out / "mission_paths.png", caption("mission_paths")))
    else:
        missing.append(f"No {HIDDEN} flight logged its path (wind 0): the figure of flown "
                       "paths is left out.")
    replay = None
    flights = hidden_flights(recs, "history")
    if flights:
        files += fig_hidden_histories(recs, a.entries, problem, out)
        figures.append(Figure(out / "mission_histories.png", caption("mission_histories")))
        doc = docs.get(next(iter(flights.values()))["key"], {})
        replay = out / "replay.html"  # inside the report's own fresh folder
        replay.write_text(replay_page({e: flights[e] for e in a.entries if e in flights},
                                      problem, spheres=_spheres(doc)), encoding="utf-8")
        files.append(replay)
    else:
        missing.append(f"No {HIDDEN} flight logged its time histories (wind 0): the "
                       "time-history figure and the replay are left out.")
    return table, files, figures, replay


def _count(n: int, word: str) -> str:
    """"1 entry", "3 entries", "2 flights"."""
    if n == 1:
        return f"1 {word}"
    return f"{n} {word[:-1]}ies" if word.endswith("y") else f"{n} {word}s"


def _intro(a: Analysis, frame: pd.DataFrame, path: Path, fl: Mapping[str, Any]) -> str:
    n_missions, n_cases = a.base["base"].nunique(), a.base["case"].nunique()
    winds = a.base.groupby("base")["wind"].nunique().max() if len(a.base) else 0
    return (
        f"{_count(len(frame), 'flight')} read from {path.name}: "
        f"{_count(len(a.base), 'base flight')} of {_count(len(a.entries), 'entry')} "
        f"({_count(len(a.configurations), 'configuration')}, "
        f"{_count(len(a.baselines), 'baseline')}) on {_count(n_cases, 'case')} "
        f"({_count(n_missions, 'mission')}, up to {_count(winds, 'paired wind')} each), and "
        f"{_count(len(a.sweep), 'sensing-range sweep flight')}. "
        f"Replanning period {fl.get('period', '?')} s, base sensing range "
        f"{fl.get('sensing_range', '?')} m, goal radius {fl.get('goal_radius', '?')} m, "
        f"judged every {fl.get('sample_dt', '?')} s. "
        "Success: goal reached within the radius, no sphere entered (true radii), every "
        "limit held within 1e-3 at every sample; a crashed flight has failed. "
        "Baselines: omniscient knows every sphere from take-off, zero latency (the "
        "ceiling); oracle knows only what was sensed, zero latency; no-replan flies its "
        "pre-flight plan (the floor). A case is a (mission, wind): every entry flies the "
        "same ones. A case is winnable when the oracle's flight of it succeeded. "
        f"Intervals: 95 % percentile bootstrap over missions ({N_RESAMPLES} resamples, "
        f"seed {SEED}): a resampled mission brings all its winds, which share its spheres "
        "and are not independent; an entry that succeeded on every mission gets a "
        "zero-width interval (the bootstrap resamples only what happened). Paired tests: "
        "per mission the mean over its winds of the success difference, a sign-flip "
        "permutation test of a zero mean (exact for few missions), Holm-adjusted over the "
        "configurations. 'Not distinguishable' is not 'equal': the interval says how large "
        "a difference is ruled out.")


def _captions(a: Analysis) -> dict[str, str]:
    """The table captions that depend on the data."""
    against = a.against or "?"
    agree = ""
    if a.agreement:
        n = sum(a.agreement.values())
        same = a.agreement.get(("on", "on"), 0) + a.agreement.get(("off", "off"), 0)
        agree = (f" The generator's label and this split agree on {same} of {n} cases (label "
                 f"on, no-replan missed the sphere: {a.agreement.get(('on', 'off'), 0)}; label "
                 f"off, no-replan entered it: {a.agreement.get(('off', 'on'), 0)}).")
    route = ("A case is on the route when the no-replan flight of it entered the hidden "
             "sphere (min_clearance_hidden < 0), else off; cases it did not fly are left out."
             if a.route_source == FLOOR else
             "No no-replan flights: the split uses the generator's threat label of each "
             "case, not the flown pre-flight route.")
    winnable = (" and over winnable cases (those the oracle flew successfully)"
                if a.winnable is not None else "")
    return {
        "success": (f"Base flights. Success over all cases{winnable}, 95 % bootstrap interval "
                    "over missions; the other columns are shares of the entry's cases."),
        "replanning": ("Base flights, replans pooled per entry. Late = not ready within the "
                       "period; failed = ready but infeasible; capped = solves stopped at the "
                       "solve cap; latency = the latency the flight used (modelled or "
                       "measured, as the study set it); started by an event = a sphere seen "
                       "or a tracking error. Medians over flights (time to goal: those that "
                       "reached it)."),
        "paired": (f"Each configuration against {against} on the cases both flew. Difference "
                   "= mean over missions of the per-mission mean (over winds) success "
                   "difference, in points, with its 95 % bootstrap interval over missions; "
                   "sign-flip permutation p of a zero mean; Holm p adjusts the family; "
                   f"verdict at {ALPHA}."),
        "sweep": ("Success over all cases per sensing range; 'base' rows are the entry's "
                  "base flights, at the study's sensing range. 95 % bootstrap interval over "
                  "missions."),
        "threat": route + agree + " 95 % bootstrap intervals over missions.",
        "hidden": (f"The Success columns over the {HIDDEN} cases (its winds): one mission, so "
                   "no interval over missions."),
    }


def _write_mission_report(recs: list[dict[str, Any]], docs: dict[str, dict[str, Any]],
                          env: dict[str, Any], path: Path, out: Path, *, study_name: str,
                          problem: Problem, configurations: Sequence[str] | None,
                          started: float) -> dict[str, Any]:
    """The body of :func:`build_mission_report` (``recs`` not empty), written into ``out``."""
    fl = _flight_settings(recs, docs)
    frame = flight_frame(recs, _number(fl.get("sensing_range")))
    a = analyse(frame, configurations)
    missing = _missing(a, frame, list(configurations or []))
    caps = _captions(a)

    tables = {
        "missions_success": success_table(a.base, a.entries, a.success, a.winnable is not None),
        "missions_replanning": replanning_table(a.base, a.entries),
        "missions_paired": paired_table(a.paired),
        "missions_sweep": sweep_table(a),
        "missions_threat": threat_table(a),
    }
    t_hidden, hidden_files, hidden_figures, replay = _hidden_section(recs, docs, a, problem,
                                                                     out, missing)
    tables["missions_hidden"] = t_hidden
    files: list[Path] = []
    for name, t in tables.items():
        if t.empty:
            continue  # no 1-byte CSV: the table is named in "Missing from this store"
        f = out / f"{name}.csv"
        t.to_csv(f, index=False)
        files.append(f)

    figures: list[Figure] = []
    for stem, draw in (("mission_success", fig_success), ("mission_sweep", fig_sweep),
                       ("mission_threat", fig_threat)):
        made = draw(a, out)
        if made:
            files += made
            figures.append(Figure(out / f"{stem}.png", caption(stem)))
    files += hidden_files
    figures += hidden_figures

    s, rp, pr = (tables[k] for k in ("missions_success", "missions_replanning",
                                     "missions_paired"))
    paired_title = f"Paired against {a.against}"
    page = Page("mission", f"Closed-loop missions: {study_name}", _intro(a, frame, path, fl),
                findings(a))
    page.sections += [
        Section("Success", tables=_split(s, list(s.columns), "Success", caps["success"])),
        Section("Replanning and cost", tables=_split(rp, list(rp.columns), "Replanning and cost",
                                                     caps["replanning"])),
        Section(paired_title, tables=_split(pr, [c for c in pr.columns if c != "Against"],
                                            paired_title, caps["paired"])),
        Section("Sensing-range sweep", tables=_split(
            tables["missions_sweep"], list(tables["missions_sweep"].columns),
            "Sensing-range sweep", caps["sweep"])),
        Section("Threat split", tables=_split(
            tables["missions_threat"], list(tables["missions_threat"].columns), "Threat split",
            caps["threat"])),
        Section(f"{HIDDEN} (Exp 3, third sphere hidden until within sensing range)",
                tables=_split(t_hidden, list(t_hidden.columns), HIDDEN, caps["hidden"]),
                paragraphs=[f"Interactive 3D replay of its wind-0 flights (Meshcat, "
                            f"self-contained): {replay.name}."] if replay is not None else []),
        Section("Figures", role="figure", figures=figures),
        Section("Missing from this store", role="notes", bullets=missing)]
    page.links = sibling_links(out, [p.name for p in out.iterdir()])
    page.provenance = report_provenance([env], pd.DataFrame({"task_time": frame["task_time"]}),
                                        started)
    md, html_page = page.write(out)
    files += [md, html_page]
    return dict(n_flights=len(recs), files=files, markdown=md, html=html_page,
                missing=missing, out_dir=out)
