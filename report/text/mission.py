"""The text of the mission page: its tables as data ("Success", "Replanning and cost",
"Paired against ...", "Sensing-range sweep", "Threat split"), the sentences of its
"Findings" (:func:`mission_findings`: each names the table its numbers come from and what
they are checked against), its intro, its table captions and the notes of "Missing from
this store"."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from idto_study.report.stats.mission import (
    ALPHA,
    N_RESAMPLES,
    SEED,
    Analysis,
    PairedTest,
    Rate,
    best_configuration,
    comparable_rates,
)
from idto_study.report.stats.numbers import interval, sig3
from idto_study.report.stores.flights import BASE, CEILING, EVENTS, FLOOR, HIDDEN, ORACLE, as_number
from idto_study.report.text.sentences import difference_claim, order_claim
from idto_study.report.text.tables import TextTable, frame_table

__all__ = ["SUCCESS_ALL", "SUCCESS_WIN", "success_table", "replanning_table", "paired_table", "sweep_table",
           "threat_table", "flight_summary", "split_table", "mission_findings", "missing_notes",
           "counted", "mission_intro", "table_captions"]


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
        lat = np.array([as_number(x.get("latency")) for x in rp], float)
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
        "Verdict": t.outcome} for t in tests])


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


def split_table(df: pd.DataFrame, columns: list[str], title: str, caption_text: str = ""
           ) -> list[TextTable]:
    """``df[columns]`` as tables of at most seven columns (the first repeated in each);
    the caption goes under the last part."""
    if df.empty:
        return []
    rest = [c for c in columns[1:] if c in df.columns]
    parts = [rest[i:i + 6] for i in range(0, len(rest), 6)]
    return [frame_table(df[[columns[0], *part]], f"{title} ({k + 1} of {len(parts)})"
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


def _most_successful(a: Analysis) -> str:
    """(2) Who is most successful over winnable cases (over all without an oracle)."""
    rates, what = comparable_rates(a)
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
    differ = [t for t in a.paired if t.outcome == "differs"]
    same = [t for t in a.paired if t.outcome == "not distinguishable"]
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


def _threat_sentence(a: Analysis) -> str:
    """(6) On-route against off-route success of the best configuration and of no-replan."""
    if not a.threat:
        return ""
    src = ("routes from the no-replan flights" if a.route_source == FLOOR
           else "routes from the generator's labels")
    parts = []
    best = best_configuration(a)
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


def mission_findings(a: Analysis) -> list[str]:
    """At most seven sentences, each naming its table and what its numbers are checked
    against; a sentence without data is left out."""
    out = [_floor_ceiling(a), _most_successful(a), *_paired_sentences(a), _sweep_sentence(a),
           _threat_sentence(a), _departures(a)]
    return [s for s in out if s][:7]


def missing_notes(a: Analysis, frame: pd.DataFrame, wanted: Sequence[str]) -> list[str]:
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
    if any(t.outcome == "not testable" for t in a.paired):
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


def counted(n: int, word: str) -> str:
    """"1 entry", "3 entries", "2 flights"."""
    if n == 1:
        return f"1 {word}"
    return f"{n} {word[:-1]}ies" if word.endswith("y") else f"{n} {word}s"


def mission_intro(a: Analysis, frame: pd.DataFrame, path: Path, fl: Mapping[str, Any]) -> str:
    n_missions, n_cases = a.base["base"].nunique(), a.base["case"].nunique()
    winds = a.base.groupby("base")["wind"].nunique().max() if len(a.base) else 0
    return (
        f"{counted(len(frame), 'flight')} read from {path.name}: "
        f"{counted(len(a.base), 'base flight')} of {counted(len(a.entries), 'entry')} "
        f"({counted(len(a.configurations), 'configuration')}, "
        f"{counted(len(a.baselines), 'baseline')}) on {counted(n_cases, 'case')} "
        f"({counted(n_missions, 'mission')}, up to {counted(winds, 'paired wind')} each), and "
        f"{counted(len(a.sweep), 'sensing-range sweep flight')}. "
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


def table_captions(a: Analysis) -> dict[str, str]:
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
