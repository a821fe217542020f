"""One closed-loop mission (fly), its options and its replay."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from idto_study.api.inputs import UsageError
from idto_study.api.studies import mission_study
from idto_study.formulations.fields import check_value
from idto_study.formulations.problem import ConfigError
from idto_study.formulations.suggest import did_you_mean
from idto_study.preset_file import get_preset, load_presets
from idto_study.runners.backends.solve import warm_up
from idto_study.runners.engine.codec import to_jsonable
from idto_study.runners.engine.executors import (
    deferred_interrupt,
    hard_limit,
    in_process_limit,
)

if TYPE_CHECKING:  # types only: importing them costs seconds (pandas, the report, the engine)

    from idto_study.runners.flight.missions import MissionStudy


# ------------------------------------------------------------------ closed-loop flight
@dataclass(frozen=True)
class FlyOptions:
    """What ``fly`` may change of the mission study's flight (None: the study's)."""

    replan: bool | None = None
    wind: tuple[float, float, float] | None = None
    gust_sigma: float | None = None
    simulator: str | None = None
    latency: str | None = None


#: The strongest steady wind or gust a flight is asked to fly [m/s] (a strong gale).
MAX_WIND = 30.0


def parse_wind(text: str) -> tuple[float, float, float]:
    """``--wind WX,WY,WZ`` [m/s, NED]: three finite numbers, at most ``MAX_WIND`` in all."""
    try:
        w = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        w = ()
    if len(w) != 3 or not all(math.isfinite(v) for v in w):
        raise UsageError(f"--wind {text!r}: must be three numbers WX,WY,WZ in m/s (NED) -- fix: "
                         "e.g. --wind 1,0,0")
    if float(np.linalg.norm(w)) > MAX_WIND:
        raise UsageError(f"--wind {text!r}: {np.linalg.norm(w):.3g} m/s is over {MAX_WIND:g} m/s "
                         "-- fix: give a wind of at most a strong gale, e.g. --wind 3,0,0")
    return w  # type: ignore[return-value]


def _fly_settings(st: MissionStudy, m: Any, opts: FlyOptions, preset: str) -> tuple[Any, Any]:
    """The mission and flight settings with ``opts`` applied, checked (exit 2 on a bad one)."""
    from idto_study.runners.flight.closed_loop import FLIGHT_FIELDS
    flight = st.flight
    for name in ("replan", "simulator", "latency"):
        value = getattr(opts, name)
        if value is not None:
            try:
                check_value(FLIGHT_FIELDS[name], value, "command line", "--" + name)
            except ConfigError as exc:
                raise UsageError(str(exc)) from None
            flight = dc_replace(flight, **{name: value})
    if flight.latency == "model" and preset not in st.latency_model:
        raise UsageError(f"--preset {preset!r}: the study's latency model has no quantiles for it "
                         "-- fix: --latency measured (or fixed:SECONDS)")
    try:
        flight = flight.check(str(st.path))
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    gusts = m.gusts
    if opts.wind is not None:
        gusts = dc_replace(gusts, steady=tuple(map(float, opts.wind)))
    if opts.gust_sigma is not None:
        sigma = opts.gust_sigma
        if not (math.isfinite(sigma) and 0.0 <= sigma <= 10.0):
            raise UsageError(f"--gust-sigma {sigma!r}: must be in [0, 10] m/s -- fix: e.g. "
                             "--gust-sigma 1")
        gusts = dc_replace(gusts, sigma=float(sigma))
    return dc_replace(m, gusts=gusts), flight


def fly_one(name: str = "mission", preset: str = "realtime", mission: str = "0",
            html: str | Path | None = None, options: FlyOptions = FlyOptions(),
            force: bool = False) -> tuple[Any, dict[str, Any]]:
    """One mission of a mission study flown with one configuration (or baseline):
    ``(mission, record)``. With ``html`` the flight keeps its whole history for a replay
    (written by :func:`write_fly_replay`, after the result is shown: a replay that
    cannot be written loses nothing); the target is checked before the flight."""
    from idto_study import catalogue
    from idto_study.report.atomic import check_output
    from idto_study.runners.flight.closed_loop import fly
    if html:
        check_output(html, force=force)
    st = mission_study(name)
    if st is None:
        raise UsageError(f"{name}: not a mission study (kind = \"mission\") -- fix: use "
                         "'mission' or a copy of study/data/mission.toml")
    try:
        _, m = catalogue.find_mission(st, str(mission))
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    if preset in st.baselines:
        chosen, base_flight = st.preset_of(preset), st.flight_of(preset)
    else:
        presets = st.presets if preset in st.presets else load_presets()
        if preset not in presets:
            valid = sorted(set(presets) | set(st.baselines))
            raise UsageError(f"--preset {preset!r}: unknown{did_you_mean(preset, valid)} -- "
                             f"fix: use one of {valid} (idto-study list presets --study "
                             f"{name})")
        chosen, base_flight = get_preset(preset, presets), st.flight
    m, flight = _fly_settings(dc_replace(st, flight=base_flight), m, options, preset)
    with deferred_interrupt():
        warm_up(st.problem)
    if html:  # a replay needs the whole flown history
        m = dc_replace(m, record=True)
    limit = hard_limit(st.flight_limit)
    with in_process_limit(limit, f"idto-study fly: error: the flight overran its hard limit "
                                 f"of {limit:g} s and was stopped -- fix: raise "
                                 "study.flight_limit in the mission study"):
        record = fly(st.problem, m, chosen, flight, latency_model=st.latency_model.get(preset))
    return m, record


def fly_document(record: dict[str, Any], name: str = "mission") -> dict[str, Any]:
    """The JSON of ``fly --json``: the flight record without its history, path and plans,
    its performance limits as ``limit_margins`` (``-C_j``, negative: violated, in place of
    the record's ``worst_limits``), and ``units``. ``name``: the mission study flown (its
    problem's objective is the planner's, that of ``preflight`` and each replan)."""
    from idto_study.formulations import units as u  # what a user reads (margins, units)
    st = mission_study(name)
    unit = u.objective_unit(st.problem.model.objective) if st is not None else ""
    doc = {k: v for k, v in record.items()
           if k not in ("history", "plans", "path", "worst_limits")}
    doc["limit_margins"] = u.margins(record["worst_limits"])
    doc["units"] = dict(
        limit_margins=u.margin_units(doc["limit_margins"]), goal_miss="m", min_clearance="m",
        min_clearance_known="m", min_clearance_hidden="m", fuel="kg", path_length="m",
        time_to_goal="s", flight_time="s",
        preflight=dict(t_calc="s", objective=unit, x=list(u.DESIGN_UNITS)),
        replans=dict(t="s", horizon="s", takeover="s", latency="s", measured="s", t_calc="s",
                     objective=unit, t_f="s", prediction_error="m",
                     start=dict(r="m", v="m/s", a="m/s^2")),
        revealed=["-", "s"])  # (sphere index, time it was sensed)
    return to_jsonable(doc)


def write_fly_replay(mission: Any, preset: str, record: dict[str, Any], html: str | Path,
                     name: str = "mission", force: bool = False) -> Path:
    """The 3D replay of one flight of :func:`fly_one` (``mission``, ``record``)."""
    from idto_study.report.figures.replay import write_replay
    st = mission_study(name)
    spheres = ([asdict(s) for s in mission.scenario.spheres], [asdict(s) for s in mission.hidden])
    return write_replay({preset: record}, st.problem, Path(html), spheres=spheres, force=force)


