"""The flights of a mission store as a frame: one row per flight (:func:`flight_frame`), with
its entry, case (mission, wind), sensing range and outcomes, and the flights of the
hidden-sphere mission that logged a path or a history (:func:`hidden_flights`).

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
    A case whose ``oracle`` base flight succeeded."""
from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

__all__ = ["HIDDEN", "BASE", "BASELINES", "CEILING", "ORACLE", "FLOOR", "EVENTS", "FRAME", "case_of",
           "as_number", "flight_frame", "base_flights", "hidden_flights", "mission_spheres",
           "flight_settings"]


HIDDEN = "exp3-hidden"


#: The configuration every other one is paired with (the paper's choice).
BASE = "paper-hybrid"


#: The baselines in table order; their flight settings are
#: ``runners.flight.missions.BASELINES`` (named here: the report does not load the flight code).
BASELINES = ("omniscient", "oracle", "no-replan")


CEILING, ORACLE, FLOOR = BASELINES


#: Replan reasons that are events (the rest are the period's).
EVENTS = ("seen", "tracking")


# --------------------------------------------------------------------------- flights
def case_of(record: Mapping[str, Any]) -> tuple[str, int]:
    """(mission, wind) of a record; older records name the wind only in ``mission``
    ("random-007/w2"), or not at all (wind 0)."""
    mission = str(record.get("mission", ""))
    base = record.get("base") or mission.split("/")[0]
    wind = record.get("wind")
    if wind is None:
        m = re.search(r"/w(\d+)", mission)
        wind = int(m.group(1)) if m else 0
    return str(base), int(wind)


def as_number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


#: The columns of :func:`flight_frame`.
FRAME = ["key", "entry", "base", "wind", "case", "sweep", "sensing_range", "threat", "flown",
         "success", "reached_goal", "entered_sphere", "entered_hidden", "hidden_clearance",
         "departed", "limits_held", "min_clearance", "fuel", "time_to_goal", "capped",
         "task_time", "replans"]


def _flight_row(r: Mapping[str, Any], default_range: float) -> dict[str, Any]:
    base, wind = case_of(r)
    # A crashed or killed flight logs a few fields only: it is a failed flight.
    flown = r.get("status", "flown") == "flown"
    hidden = as_number(r.get("min_clearance_hidden"))
    reached = bool(r.get("reached_goal")) and flown
    sensing = as_number(r.get("sensing_range"))
    return dict(
        key=r.get("key"), entry=str(r["configuration"]), base=base, wind=wind,
        case=f"{base}/w{wind}", sweep=bool(r.get("sweep", False)),
        sensing_range=default_range if math.isnan(sensing) else sensing,
        threat=r.get("threat"), flown=flown, success=bool(r.get("success")) and flown,
        reached_goal=reached, entered_sphere=bool(r.get("entered_sphere")),
        entered_hidden=bool(hidden < 0), hidden_clearance=hidden,
        departed=bool(r.get("departed")), limits_held=bool(r.get("limits_held")) and flown,
        min_clearance=as_number(r.get("min_clearance")), fuel=as_number(r.get("fuel")),
        time_to_goal=as_number(r.get("time_to_goal")) if reached else math.nan,
        capped=int(r.get("capped") or 0), task_time=as_number(r.get("task_time")),
        replans=list(r.get("replans") or []))


def flight_frame(records: Sequence[Mapping[str, Any]], default_range: float = math.nan
                 ) -> pd.DataFrame:
    """One row per flight (:data:`FRAME`): its entry, case, whether it is a sweep flight,
    its sensing range (``default_range`` when the record has none) and its outcomes."""
    return pd.DataFrame([_flight_row(r, default_range) for r in records], columns=FRAME)


def base_flights(frame: pd.DataFrame) -> pd.DataFrame:
    """The base flights, one per (entry, case) (the last stored, should a run repeat one)."""
    return frame[~frame["sweep"]].drop_duplicates(["entry", "case"], keep="last")


def hidden_flights(recs: Sequence[dict[str, Any]], field: str) -> dict[str, dict[str, Any]]:
    """Entry -> its base flight of the hidden-sphere mission in wind 0 that logged
    ``field`` (``path`` or ``history``) with at least one sample; a crashed flight logs
    neither."""
    out = {}
    for r in recs:
        log = r.get(field)
        samples = log.get("r", log.get("t", [])) if isinstance(log, dict) else []
        if case_of(r) == (HIDDEN, 0) and not r.get("sweep") and len(samples):
            out[r["configuration"]] = r
    return out


def mission_spheres(doc: dict[str, Any]) -> tuple[list[dict], list[dict]]:
    m = doc.get("mission", {})
    return list(m.get("scenario", {}).get("spheres", [])), list(m.get("hidden", []))


def flight_settings(recs: Sequence[dict[str, Any]], docs: Mapping[str, dict[str, Any]]
                     ) -> dict[str, Any]:
    """The flight settings of a base flight's inputs (the sweep's differ in range)."""
    for r in recs:
        if not r.get("sweep") and docs.get(r["key"], {}).get("flight"):
            return docs[r["key"]]["flight"]
    return docs.get(recs[0]["key"], {}).get("flight", {})
