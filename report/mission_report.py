"""The mission report: closed-loop flights read from a mission store (logged data only).

Per configuration: mission success (goal within the radius, no sphere entered, every
limit held at the simulator's resolution) with its Wilson interval, the parts of that
judgement, the minimum clearance, the share of replans on time (Wilson, replans pooled),
late and failed replans, the planning latency, fuel, path length and time to goal. The
Exp 3 mission with the hidden sphere gets its own table, a 3D figure of the flown paths
against the planned segments, time histories of the flown T, V, M and pitch term against
their limits, and the interactive replay (:mod:`report.replay`). Each sentence of the
"Findings" section is made from a number of the tables above it.

A partial store (no random missions, no hidden-sphere mission, one configuration, an
interrupted run) gives a report without the sections it has no data for, each named in
"Missing from this store"; a store without flights raises
:class:`report.atomic.NothingToReport`. The report is built whole or not at all
(:func:`report.atomic.building`).
"""
from __future__ import annotations

import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy.stats import binomtest  # noqa: E402

from formulations.problem import Problem  # noqa: E402
from report import palette  # noqa: E402
from report.atomic import NothingToReport, building, relocate  # noqa: E402
from report.captions import caption  # noqa: E402
from report.figures import (  # noqa: E402
    configuration_colours,
    equal_3d,
    legend_outside,
    save,
    sphere_wire,
)
from report.layout import TextTable  # noqa: E402
from report.metrics import wilson_interval  # noqa: E402
from report.page import Figure, Page, Section, sibling_links  # noqa: E402
from report.provenance import report_provenance  # noqa: E402
from report.replay import write_replay  # noqa: E402
from report.site import write_site  # noqa: E402
from report.statements import difference_claim, holm, order_claim, sig3  # noqa: E402
from runners.engine.store import ResultStore  # noqa: E402

HIDDEN = "exp3-hidden"


def _pct(k: int, n: int) -> tuple[float, float, float]:
    lo, hi = wilson_interval(k, n) if n else (float("nan"), float("nan"))
    return (100.0 * k / n if n else float("nan"), 100.0 * lo, 100.0 * hi)


def _ci(k: int, n: int) -> str:
    p, lo, hi = _pct(k, n)
    return f"{p:.1f} [{lo:.1f}, {hi:.1f}]"


def _median(flights: Sequence[dict[str, Any]], name: str, scale: float, digits: int) -> float | None:
    values = [r[name] for r in flights if name in r]
    return round(scale * float(np.median(values)), digits) if values else None


def mission_table(records: Sequence[dict[str, Any]], configurations: Sequence[str]) -> pd.DataFrame:
    """One row per configuration over the given flights."""
    rows = []
    for c in configurations:
        fl = [r for r in records if r["configuration"] == c]
        if not fl:
            continue
        n = len(fl)
        ok = sum(bool(r.get("success")) for r in fl)
        replans = [e for r in fl for e in r.get("replans", [])]
        on_time = sum(e["outcome"] == "on_time" for e in replans)
        late = sum(e["outcome"] == "late" for e in replans)
        failed = sum(e["outcome"] == "failed" for e in replans)
        lat = np.array([e["latency"] for e in replans], float)
        clear = np.array([r.get("min_clearance", np.nan) for r in fl], float)
        reached = [r for r in fl if r.get("reached_goal")]
        rows.append({
            "Configuration": c, "Flights": n,
            "Mission success [%] [95 % CI]": _ci(ok, n),
            "Goal reached [%]": round(100 * len(reached) / n, 1),
            "Sphere entered [%]": round(100 * sum(bool(r.get("entered_sphere")) for r in fl) / n, 1),
            "Hidden sphere entered [%]": round(100 * sum(r.get("min_clearance_hidden", np.inf) < 0
                                                         for r in fl) / n, 1),
            "Departed [%]": round(100 * sum(bool(r.get("departed")) for r in fl) / n, 1),
            "Limits held [%]": round(100 * sum(bool(r.get("limits_held")) for r in fl) / n, 1),
            "Min clearance, median [m]": (round(float(np.nanmedian(clear)), 2)
                                          if np.isfinite(clear).any() else None),
            "Min clearance, worst [m]": (round(float(np.nanmin(clear)), 2)
                                         if np.isfinite(clear).any() else None),
            "Replans": len(replans),
            "On time [%] [95 % CI]": _ci(on_time, len(replans)) if replans else "–",
            "Late [%]": round(100 * late / len(replans), 1) if replans else None,
            "Failed [%]": round(100 * failed / len(replans), 1) if replans else None,
            "Latency median [ms]": round(1e3 * float(np.median(lat)), 1) if lat.size else None,
            "Latency p95 [ms]": round(1e3 * float(np.percentile(lat, 95)), 1) if lat.size else None,
            "Fuel median [g]": _median(fl, "fuel", 1e3, 3),
            "Path median [m]": _median(fl, "path_length", 1.0, 1),
            "Time to goal median [s]": _median(reached, "time_to_goal", 1.0, 2),
        })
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


def hidden_flights(recs: Sequence[dict[str, Any]], field: str) -> dict[str, dict[str, Any]]:
    """Configuration -> its flight of the hidden-sphere mission that logged ``field``
    (``path`` or ``history``) with at least one sample; a crashed flight logs neither."""
    out = {}
    for r in recs:
        log = r.get(field)
        samples = log.get("r", log.get("t", [])) if isinstance(log, dict) else []
        if r.get("mission") == HIDDEN and len(samples):
            out[r["configuration"]] = r
    return out


def _spheres(doc: dict[str, Any]) -> tuple[list[dict], list[dict]]:
    m = doc.get("mission", {})
    return list(m.get("scenario", {}).get("spheres", [])), list(m.get("hidden", []))


def fig_hidden_paths(recs: Sequence[dict[str, Any]], docs: dict[str, dict[str, Any]],
                     configurations: Sequence[str], out: Path) -> list[Path]:
    """3D: the flown path of each configuration on the hidden-sphere mission, against the
    plans it flew (each from its takeover to the next), one panel per configuration in
    its :mod:`report.palette` colour; [] when no flight logged a path."""
    flights = hidden_flights(recs, "path")
    if not flights:
        return []
    cols = min(3, max(1, len(flights)))
    rows = int(np.ceil(len(flights) / cols)) or 1
    fig = plt.figure(figsize=(5.2 * cols + 1.8, 4.6 * rows), layout="constrained")
    for i, c in enumerate([c for c in configurations if c in flights]):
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
    fig.suptitle(f"{HIDDEN}: flown (solid), plans in force (dashed), hidden sphere red")
    files = save(fig, out, "mission_paths")
    plt.close(fig)
    return files


def fig_hidden_histories(recs: Sequence[dict[str, Any]], configurations: Sequence[str],
                         problem: Problem, out: Path) -> list[Path]:
    """T, V (airspeed), M and the pitch term flown on the hidden-sphere mission, with
    limits; configurations beyond :data:`report.palette.MAX_CURVES` are greyed. [] when
    no flight logged its history."""
    lim, ac = problem.limits, problem.aircraft
    panels = [("T", "Thrust T [N]", (lim.thrust_min, lim.thrust_max)),
              ("V", "Airspeed V [m/s]", (ac.v_stall, lim.speed_max)),
              ("M", "Load factor M [g]", (lim.load_min, lim.load_max)),
              ("s", "Pitch term s = sin(pitch) [-]", (-lim.pitch_sin_max, lim.pitch_sin_max))]
    flights = hidden_flights(recs, "history")
    if not flights:
        return []
    fig, axes = plt.subplots(2, 2, figsize=(12.5, 7), sharex=True, layout="constrained")
    colours = configuration_colours([c for c in configurations if c in flights])
    for ax, (name, label, (lo, hi)) in zip(axes.ravel(), panels):
        for c in configurations:
            if c in flights:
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
    fig.suptitle(f"{HIDDEN}: flown time histories against their limits (dotted)")
    files = save(fig, out, "mission_histories")
    plt.close(fig)
    return files


def _text(df: pd.DataFrame, title: str, caption_text: str) -> TextTable:
    """A page table of ``df`` (its numbers as :func:`mission_table` rounded them)."""
    cells = [["–" if v is None or (isinstance(v, float) and np.isnan(v)) else str(v)
              for v in row] for row in df.itertuples(index=False)]
    return TextTable(title, list(df.columns), cells, short_header=list(df.columns),
                     caption=caption_text)


def _split(df: pd.DataFrame, columns: list[str], title: str) -> list[TextTable]:
    """``df[columns]`` as tables of at most seven columns after "Configuration"."""
    if df.empty:
        return []
    rest = columns[1:]
    parts = [rest[i:i + 6] for i in range(0, len(rest), 6)]
    return [_text(df[[columns[0], *part]], f"{title} ({k + 1} of {len(parts)})"
                  if len(parts) > 1 else title, "") for k, part in enumerate(parts)]


OUTCOME = ["Configuration", "Flights", "Mission success [%] [95 % CI]", "Goal reached [%]",
           "Sphere entered [%]", "Hidden sphere entered [%]", "Departed [%]", "Limits held [%]",
           "Min clearance, median [m]", "Min clearance, worst [m]"]
LOOP = ["Configuration", "Replans", "On time [%] [95 % CI]", "Late [%]", "Failed [%]",
        "Latency median [ms]", "Latency p95 [ms]", "Fuel median [g]", "Path median [m]",
        "Time to goal median [s]"]


def paired(records: Sequence[dict[str, Any]], configurations: Sequence[str],
           base: str = "paper-hybrid") -> pd.DataFrame:
    """Each configuration against ``base`` on the same missions: the missions only one of
    the two flew successfully, and the exact McNemar test on those (scipy binomtest)."""
    ok = {(r["configuration"], r.get("mission")): bool(r.get("success")) for r in records}
    missions = sorted({m for _, m in ok})
    rows = []
    for c in configurations:
        if c == base or not any((base, m) in ok for m in missions):
            continue
        both = [m for m in missions if (c, m) in ok and (base, m) in ok]
        if not both:
            continue
        only_c = sum(ok[(c, m)] and not ok[(base, m)] for m in both)
        only_b = sum(ok[(base, m)] and not ok[(c, m)] for m in both)
        p = binomtest(only_c, only_c + only_b, 0.5).pvalue if only_c + only_b else 1.0
        diff = 100.0 * (only_c - only_b) / len(both)
        rows.append({"Configuration": c, "Against": base, "Missions": len(both),
                     "Only it succeeded": only_c, f"Only {base} succeeded": only_b,
                     "Success difference [points]": round(diff, 1), "McNemar p": p})
    out = pd.DataFrame(rows)
    if len(out):  # every configuration is tested against the same base: one family
        out["Holm p"] = [round(v, 4) for v in holm(list(out["McNemar p"]))]
        out["McNemar p"] = out["McNemar p"].round(4)
    return out


def reveal_table(records: Sequence[dict[str, Any]], configurations: Sequence[str]) -> pd.DataFrame:
    """Replan outcomes before and after the hidden sphere is known (per configuration)."""
    rows = []
    for c in configurations:
        fl = [r for r in records if r["configuration"] == c]
        for phase, after in (("before", False), ("after", True)):
            es = [e for r in fl for e in r.get("replans", [])
                  if (e.get("known", 0) > _known_at_start(r)) == after]
            if not es:
                continue
            rows.append({"Configuration": c, "Hidden sphere": f"{phase} it is seen", "Replans": len(es),
                         **{f"{o.replace('_', ' ').capitalize()} [%]": round(
                             100 * sum(e["outcome"] == o for e in es) / len(es), 1)
                            for o in ("on_time", "late", "failed")}})
    return pd.DataFrame(rows)


def _known_at_start(record: dict[str, Any]) -> int:
    """Spheres known before any reveal: the first replan's count minus reveals by then."""
    replans = record.get("replans", [])
    if not replans:
        return 0
    first = replans[0]
    return first.get("known", 0) - sum(t <= first.get("t", 0.0)
                                       for _, t in record.get("revealed", []))


def _rate(cell: str) -> float:
    return float(cell.split(" ")[0])


def _estimate(cell: str) -> tuple[float, float, float]:
    """"43.6 [34.3, 53.3]" -> (43.6, 34.3, 53.3)."""
    v, lo, hi = (float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", cell)[:3])
    return v, lo, hi


def consensus(records: Sequence[dict[str, Any]],
              configurations: Sequence[str] | None = None) -> tuple[int, int, int]:
    """(missions flown by every configuration, missions every configuration flew
    successfully, missions none did). Missions that some configuration did not fly (an
    interrupted run) are not counted."""
    configurations = list(configurations or dict.fromkeys(r["configuration"] for r in records))
    by: dict[str, dict[str, bool]] = {}
    for r in records:
        by.setdefault(r.get("mission"), {})[r["configuration"]] = bool(r.get("success"))
    flags = [[v[c] for c in configurations] for v in by.values()
             if all(c in v for c in configurations)]
    return len(flags), sum(all(v) for v in flags), sum(not any(v) for v in flags)


def findings(table: pd.DataFrame, hidden: pd.DataFrame, pairs: pd.DataFrame,
             period: float | None, agree: tuple[int, int, int] | None) -> list[str]:
    """Sentences made from the tables' numbers (each names its table and column); a
    table that is empty (or ``agree`` None) gives no sentence."""
    out: list[str] = []
    if table.empty:
        return out
    n, every, none = agree or (0, 0, 0)
    if n:
        out.append(f"Of the {n} missions flown by every configuration, every configuration "
                   f"flew {every} successfully and none flew {none} (table 'Agreement'): on "
                   f"these missions any configuration's success lies between "
                   f"{100 * every / n:.1f} % and {100 * (n - none) / n:.1f} %.")
    rate = table["Mission success [%] [95 % CI]"].map(_rate)
    col = "Mission success [%] [95 % CI]"
    if len(table) == 1:
        row = table.iloc[0]
        out.append(f"Mission success (table 'All missions'): {row['Configuration']}, "
                   f"{row[col]} % of {row['Flights']} flights (the only configuration).")
    elif rate.notna().any():
        est = {row["Configuration"]: _estimate(row[col]) for _, row in table.iterrows()}
        out.append("Mission success (table 'All missions'): " + order_claim(
            est, "mission success", " %", lower_is_better=False, best_word="most successful"))
    for _, row in pairs.iterrows():
        out.append(f"{difference_claim(row['Configuration'], row['Against'], row['Holm p'])} on "
                   f"the same {row['Missions']} missions (table 'Paired'): "
                   f"{row['Only it succeeded']} missions only {row['Configuration']} flew "
                   f"successfully, {row[f'Only {row.Against} succeeded']} only "
                   f"{row['Against']}, McNemar p = {sig3(row['McNemar p'])}.")
    within = f"within the {period} s period" if period is not None else "within the period"
    for _, row in table.iterrows():
        if row["Replans"]:
            out.append(f"{row['Configuration']}: {row['On time [%] [95 % CI]']} % of "
                       f"{row['Replans']} replans on time, {row['Late [%]']} % late (not ready "
                       f"{within}), {row['Failed [%]']} % failed (ready but "
                       f"infeasible); latency median {row['Latency median [ms]']} ms, p95 "
                       f"{row['Latency p95 [ms]']} ms (table 'Replanning and cost').")
    clear = pd.to_numeric(table.set_index("Configuration")["Min clearance, median [m]"],
                          errors="coerce").dropna()
    if len(clear):
        which = (f"largest {clear.idxmax()} {clear.max()} m, smallest {clear.idxmin()} "
                 f"{clear.min()} m" if len(clear) > 1 else f"{clear.index[0]} {clear.iloc[0]} m")
        out.append(f"Median minimum clearance (table 'All missions'): {which}. Every plan keeps "
                   "the formulation's 1 m margin at its nodes, so a clearance below 1 m is the "
                   "aircraft flying closer than any plan allowed.")
    for _, row in table.iterrows():
        if row["Sphere entered [%]"]:
            out.append(f"{row['Configuration']} entered a sphere on {row['Sphere entered [%]']} % of "
                       f"its flights, the hidden one on {row['Hidden sphere entered [%]']} % "
                       "(table 'All missions').")
    if not hidden.empty:
        ok = hidden[hidden["Mission success [%] [95 % CI]"].map(_rate) == 100.0]
        out.append(f"On {HIDDEN}, {len(ok)} of {len(hidden)} configurations flew the mission "
                   f"successfully: {', '.join(ok['Configuration']) or 'none'} (table '{HIDDEN}').")
    return out


#: The configuration every other one is paired with (the paper's choice).
BASE = "paper-hybrid"


def build_mission_report(path: Path, out: Path, *, study_name: str, problem: Problem,
                         configurations: Sequence[str] | None = None,
                         skip_damaged: bool = False) -> dict[str, Any]:
    """Write the mission report (report.md, tables as CSV, figures, replay.html) to ``out``.

    A partial store (one mission, one configuration, no random missions, no
    ``exp3-hidden``, an interrupted run) gives a report without the sections it has no
    data for, each named in the section "Missing from this store" (also returned as
    ``missing``). ``configurations`` (the study's, optional) orders the tables and names
    the configurations without flights. The report is built in a temporary folder that
    replaces ``out`` whole when complete (:func:`report.atomic.building`).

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
    with building(out, keep=[path]) as tmp:
        info = _write_mission_report(recs, docs, env, path, tmp, study_name=study_name,
                                     problem=problem, configurations=configurations,
                                     started=started)
    info = dict(relocate(info, tmp, out), damaged=damaged)
    write_site(out.parent)
    return info


def _write_mission_report(recs: list[dict[str, Any]], docs: dict[str, dict[str, Any]],
                          env: dict[str, Any], path: Path, out: Path, *, study_name: str,
                          problem: Problem, configurations: Sequence[str] | None,
                          started: float) -> dict[str, Any]:
    """The body of :func:`build_mission_report` (``recs`` not empty), written into ``out``."""
    present = list(dict.fromkeys(r["configuration"] for r in recs))
    wanted = list(configurations or [])
    configs = [c for c in wanted if c in present] + [c for c in present if c not in wanted]
    missing: list[str] = []
    absent = [c for c in wanted if c not in present]
    if absent:
        missing.append(f"No flights of {', '.join(absent)} in this store: "
                       f"{'it is' if len(absent) == 1 else 'they are'} left out of every table.")
    counts = {c: sum(r["configuration"] == c for r in recs) for c in configs}
    if len(set(counts.values())) > 1:
        missing.append("The configurations flew different numbers of missions ("
                       + ", ".join(f"{c} {n}" for c, n in counts.items()) + "; an interrupted "
                       "run?): the tables over all flights compare different missions, "
                       "'Paired' and 'Agreement' only the missions both or all flew.")

    table = mission_table(recs, configs)
    randoms = [r for r in recs if r.get("mission") != HIDDEN]
    hidden_recs = [r for r in recs if r.get("mission") == HIDDEN]
    t_random = mission_table(randoms, configs)
    t_hidden = mission_table(hidden_recs, configs)
    if t_random.empty:
        missing.append("No random missions in this store: the randomised-mission tables are "
                       "left out.")
    if t_hidden.empty:
        missing.append(f"No {HIDDEN} flight in this store: its tables, the figure of flown "
                       "paths, the time histories and the replay are left out.")
    pairs = paired(recs, configs, base=BASE)
    if BASE not in configs:
        missing.append(f"No {BASE} flights in this store: the paired comparison against it "
                       "(McNemar) is left out.")
    elif len(configs) == 1:
        missing.append(f"Only {BASE} in this store, nothing to pair it with: the paired "
                       "comparison is left out.")
    else:
        unpaired = [c for c in configs if c != BASE and c not in set(pairs.get(
            "Configuration", []))]
        if pairs.empty:
            missing.append(f"No mission flown by both {BASE} and another configuration: the "
                           "paired comparison is left out.")
        elif unpaired:
            missing.append(f"{', '.join(unpaired)} flew no mission that {BASE} flew: left out "
                           "of the paired comparison.")
    reveal = reveal_table(recs, configs)
    if reveal.empty:
        missing.append("No replans in this store's flights: the table of replans before and "
                       "after the reveal is left out.")
    agree = consensus(recs, configs)
    if not agree[0]:
        missing.append("No mission flown by every configuration: the agreement table is left "
                       "out.")

    files: list[Path] = []
    for name, t in (("missions_all", table), ("missions_random", t_random),
                    ("missions_hidden", t_hidden), ("missions_paired", pairs),
                    ("missions_reveal", reveal)):
        if t.empty:
            continue  # no 1-byte CSV: the table is named in "Missing from this store"
        f = out / f"{name}.csv"
        t.to_csv(f, index=False)
        files.append(f)

    figures: list[Figure] = []
    if not t_hidden.empty:
        if hidden_flights(recs, "path"):
            files += fig_hidden_paths(recs, docs, configs, out)
            figures.append(Figure(out / "mission_paths.png", caption("mission_paths")))
        else:
            missing.append(f"No {HIDDEN} flight logged its path: the figure of flown paths "
                           "is left out.")
    replay = None
    if not t_hidden.empty:
        flights = hidden_flights(recs, "history")
        if flights:
            files += fig_hidden_histories(recs, configs, problem, out)
            figures.append(Figure(out / "mission_histories.png", caption("mission_histories")))
            doc = docs.get(hidden_recs[0]["key"], {})
            replay = write_replay({c: flights[c] for c in configs if c in flights}, problem,
                                  out / "replay.html", spheres=_spheres(doc))
            files.append(replay)
        else:
            missing.append(f"No {HIDDEN} flight logged its time histories: the time-history "
                           "figure and the replay are left out.")

    doc0 = docs.get(recs[0]["key"], {})
    fl = doc0.get("flight", {})
    n_missions = len({r.get("mission") for r in recs})
    intro = (f"{len(recs)} flights ({len(configs)} configuration"
             f"{'' if len(configs) == 1 else 's'}, {n_missions} mission"
             f"{'' if n_missions == 1 else 's'}) read from {path.name}; replanning period "
             f"{fl.get('period', '?')} s, sensing range {fl.get('sensing_range', '?')} m, goal "
             f"radius {fl.get('goal_radius', '?')} m, judged every {fl.get('sample_dt', '?')} s. "
             "Mission success = goal reached within the radius, no sphere entered (true radii), "
             "every performance limit held within 1e-3 at every sample. Intervals: Wilson 95 %; "
             "the on-time interval pools the replans of all flights (replans of one flight are "
             "not independent, so it is narrower than it should be).")
    page = Page("mission", f"Closed-loop missions: {study_name}", intro, findings(
        table, t_hidden, pairs, fl.get("period"), agree if agree[0] else None)[:7])
    page.sections += [
        Section("All missions", tables=_split(table, OUTCOME, "All missions")),
        Section("Replanning and cost", tables=_split(table, LOOP, "Replanning and cost")),
        Section("Paired", tables=[] if pairs.empty else [_text(
            pairs, "", f"Each configuration against {BASE} (the paper's choice) on the same "
                       "missions; the exact McNemar test uses only the missions where exactly "
                       "one of the two succeeded; Holm p adjusts the family of these tests.")]),
        Section("Replans before and after the reveal",
                tables=[] if reveal.empty else [_text(reveal, "", "")]),
        Section("Randomised missions", tables=[] if t_random.empty else
                _split(t_random, OUTCOME, "Randomised missions")
                + _split(t_random, LOOP, "Randomised missions")),
        Section(f"{HIDDEN} (Exp 3, third sphere hidden until within sensing range)",
                tables=[] if t_hidden.empty else _split(t_hidden, OUTCOME, HIDDEN)
                + _split(t_hidden, LOOP, HIDDEN),
                paragraphs=[f"Interactive 3D replay (Meshcat, self-contained): {replay.name}."]
                if replay is not None else []),
        Section("Agreement", tables=[_text(pd.DataFrame([{
            "Missions flown by every configuration": agree[0],
            "Flown successfully by every configuration": agree[1], "By none": agree[2]}]),
            "", "")] if agree[0] else []),
        Section("Figures", role="figure", figures=figures),
        Section("Missing from this store", role="notes", bullets=missing)]
    page.links = sibling_links(out, [p.name for p in out.iterdir()])
    page.provenance = report_provenance([env], None, started)
    md, html_page = page.write(out)
    files += [md, html_page]
    return dict(n_flights=len(recs), files=files, markdown=md, html=html_page,
                missing=missing, out_dir=out)
