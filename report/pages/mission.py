"""The mission page: closed-loop flights read from a mission store (logged data only).

Tables (each also a CSV): "Success", "Replanning and cost", "Paired against ...",
"Sensing-range sweep", "Threat split" and the ``exp3-hidden`` mission's own table
(:mod:`report.text.mission`, from the numbers of :mod:`report.stats.mission`); the
figures ``mission_success``, ``mission_sweep``, ``mission_threat``, the hidden-sphere
mission's flown paths and time histories (:mod:`report.figures.mission`) and its
interactive replay (:mod:`report.figures.replay`). Each sentence of "Findings"
(:func:`report.text.mission.mission_findings`) names the table its numbers come from and
what they are checked against.

A partial store (one entry, no baselines, no sweep, no ``exp3-hidden``, an interrupted
run, crashed flights) gives a report without the sections it has no data for, each named
in "Missing from this store"; a store without flights raises
:class:`report.atomic.NothingToReport`. The page is published whole or not at all
(:func:`report.pages.publish.publish`).
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from idto_study.formulations.problem import Problem
from idto_study.report.figures.captions import caption
from idto_study.report.figures.mission import (
    fig_hidden_histories,
    fig_hidden_paths,
    fig_mission_success,
    fig_mission_sweep,
    fig_mission_threat,
)
from idto_study.report.figures.replay import replay_page
from idto_study.report.pages.provenance import report_provenance
from idto_study.report.pages.publish import nothing_to_report, publish
from idto_study.report.stats.mission import Analysis, analyse, success_rates
from idto_study.report.stores.flights import (
    HIDDEN,
    as_number,
    flight_frame,
    flight_settings,
    hidden_flights,
    mission_spheres,
)
from idto_study.report.stores.read import read_flights
from idto_study.report.text.mission import (
    missing_notes,
    mission_findings,
    mission_intro,
    paired_table,
    replanning_table,
    split_table,
    success_table,
    sweep_table,
    table_captions,
    threat_table,
)
from idto_study.report.text.page import Figure, Page, Section, sibling_links

__all__ = ["build_mission_report"]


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
    recs, docs, env, damaged = read_flights(path, skip_damaged)
    if not recs:
        raise nothing_to_report(path, "flights", study_name)
    info = publish(out, lambda tmp: _write_mission_report(
        recs, docs, env, path, tmp, study_name=study_name, problem=problem,
        configurations=configurations, started=started), keep=[path], force=force)
    return dict(info, damaged=damaged)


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
                                      problem, spheres=mission_spheres(doc)), encoding="utf-8")
        files.append(replay)
    else:
        missing.append(f"No {HIDDEN} flight logged its time histories (wind 0): the "
                       "time-history figure and the replay are left out.")
    return table, files, figures, replay


def _write_mission_report(recs: list[dict[str, Any]], docs: dict[str, dict[str, Any]],
                          env: dict[str, Any], path: Path, out: Path, *, study_name: str,
                          problem: Problem, configurations: Sequence[str] | None,
                          started: float) -> dict[str, Any]:
    """The body of :func:`build_mission_report` (``recs`` not empty), written into ``out``."""
    fl = flight_settings(recs, docs)
    frame = flight_frame(recs, as_number(fl.get("sensing_range")))
    a = analyse(frame, configurations)
    missing = missing_notes(a, frame, list(configurations or []))
    caps = table_captions(a)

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
    for stem, draw in (("mission_success", fig_mission_success), ("mission_sweep", fig_mission_sweep),
                       ("mission_threat", fig_mission_threat)):
        made = draw(a, out)
        if made:
            files += made
            figures.append(Figure(out / f"{stem}.png", caption(stem)))
    files += hidden_files
    figures += hidden_figures

    s, rp, pr = (tables[k] for k in ("missions_success", "missions_replanning",
                                     "missions_paired"))
    paired_title = f"Paired against {a.against}"
    page = Page("mission", f"Closed-loop missions: {study_name}", mission_intro(a, frame, path, fl),
                mission_findings(a))
    page.sections += [
        Section("Success", tables=split_table(s, list(s.columns), "Success", caps["success"])),
        Section("Replanning and cost", tables=split_table(rp, list(rp.columns), "Replanning and cost",
                                                     caps["replanning"])),
        Section(paired_title, tables=split_table(pr, [c for c in pr.columns if c != "Against"],
                                            paired_title, caps["paired"])),
        Section("Sensing-range sweep", tables=split_table(
            tables["missions_sweep"], list(tables["missions_sweep"].columns),
            "Sensing-range sweep", caps["sweep"])),
        Section("Threat split", tables=split_table(
            tables["missions_threat"], list(tables["missions_threat"].columns), "Threat split",
            caps["threat"])),
        Section(f"{HIDDEN} (Exp 3, third sphere hidden until within sensing range)",
                tables=split_table(t_hidden, list(t_hidden.columns), HIDDEN, caps["hidden"]),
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
