"""Reading a peers study file (``kind = "peers"``): formulations x sizes x solvers.

Tables: ``[study]`` (kind, name, problem, presets, description, experiments, objective,
starts, lhs_seed, max_time, and ``scenarios``: a suite's scenarios file, whose generated
scenarios join the problem file's and follow ``experiments``) and ``[[rows]]``, each
with ``formulation``, ``sizes`` (a list), ``solvers`` (a list: Drake solvers for the
peers, preset names for ``idto``), optional ``variant`` (``ks`` / ``nodes`` for
``casadi-idto``, boundary ``pv`` for the peers) and ``padding`` (``none`` /
``spacing``). Every error is one line naming the file, the field and the fix, before
anything runs.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from idto_study.formulations.fields import (
    ConfigError,
    Field,
    choice,
    integer,
    number,
    parse_table,
    refuse_unknown,
)
from idto_study.formulations.problem import PADDINGS, scenario_name
from idto_study.preset_file import study_presets
from idto_study.problem_file import load_problem, read_toml, study_problem
from idto_study.runners.studies.names import check_task_count
from idto_study.runners.studies.peers import FORMULATIONS, STARTS, WARM_PRESET, PeersStudy, Replan, Row
from idto_study.runners.studies.study import STUDY_FIELDS
from idto_study.suite_file import load_suite_scenarios

__all__ = ["is_peers_study", "load_peers_study"]

_STUDY_KEYS = {"kind", "name", "problem", "presets", "description", "experiments", "objective",
               "starts", "lhs_seed", "lhs_size", "max_time", "lower_bound_starts", "scenarios"}
_ROW_KEYS = {"formulation", "sizes", "solvers", "variant", "padding", "starts", "start_kinds"}
_REPLAN_KEYS = ("name", "scenario", "study", "experiment", "configuration")
_MAX_TIME = Field(number, lambda v: 0 < v <= 3600, "must be a number of seconds in (0, 3600]",
                  "give each solve a finite budget, e.g. 120")


def is_peers_study(path: Path) -> bool:
    st = read_toml(path).get("study")
    return isinstance(st, dict) and st.get("kind") == "peers"


def _list(value: Any, where: str, field: str, kind: type, example: str) -> list:
    if not isinstance(value, list) or not value or not all(isinstance(v, kind) for v in value):
        raise ConfigError(f"{where}: {field}: give a non-empty list -- fix: e.g. {example}")
    return value


def load_peers_study(path: Path) -> PeersStudy:
    """Load and validate a peers study file."""
    where = str(path)
    data = refuse_unknown(read_toml(path), ("study", "rows", "replan"), where, "tables")
    st = refuse_unknown(data.get("study", {}), _STUDY_KEYS, where, "study")
    keys = ("name", "problem", "description", "starts", "lhs_seed")
    head = parse_table({k: st[k] for k in keys if k in st}, {k: STUDY_FIELDS[k] for k in keys},
                       where, "study", defaults=dict(problem="problem.toml", description="",
                                                     starts=30, lhs_seed=2018))
    lhs_size = parse_table({"starts": st.get("lhs_size", 100)}, {"starts": STUDY_FIELDS["starts"]},
                           where, "study.lhs_size")["starts"]
    bound = parse_table({"n": st.get("lower_bound_starts", 0)},
                        {"n": Field(integer, lambda v: 0 <= v <= 100, "must be an integer in 0..100",
                                    "use a few starts, e.g. 5, or 0 for none")},
                        where, "study.lower_bound_starts")["n"]
    max_time = parse_table({"max_time": st.get("max_time", 120.0)}, {"max_time": _MAX_TIME},
                           where, "study")["max_time"]
    base = path.parent
    problem_file = load_problem(study_problem(base, head["problem"] if "problem" in st else None, where))
    exps = [scenario_name(e) for e in _list(st.get("experiments", ["exp3"]), where,
                                             "study.experiments", (str, int), '["exp3"]')]
    if "scenarios" in st:  # the suite's: its generated scenarios follow the experiments
        if not isinstance(st["scenarios"], str) or not st["scenarios"]:
            raise ConfigError(f"{where}: study.scenarios: give a scenarios file name, e.g. "
                              '"suite-scenarios.toml"')
        problem_file, suite = load_suite_scenarios(base, st["scenarios"], problem_file, where)
        exps += [e for e in suite.base if e not in exps]
    for e in exps:
        if e not in problem_file.scenarios:
            raise ConfigError(f"{where}: study.experiments: {e!r} is not in {problem_file.path} "
                              f"-- fix: use one of {sorted(problem_file.scenarios)}")
    objective = st.get("objective", "fuel")
    if objective != "fuel":
        raise ConfigError(f"{where}: study.objective: {objective!r} -- fix: use \"fuel\" (the "
                          "peers are written for the fuel objective)")
    presets = study_presets(st.get("presets", "presets.toml"), base, where)
    rows: list[Row] = []
    planned = 0  # solves, counted as rows are read: the rows' product is never built past it
    raw_rows = data.get("rows")
    if not isinstance(raw_rows, list) or not raw_rows:
        raise ConfigError(f"{where}: rows: none given -- fix: add [[rows]] tables")
    for i, r in enumerate(raw_rows):
        f = f"rows[{i}]"
        refuse_unknown(r, _ROW_KEYS, where, f)
        form = parse_table({"formulation": r.get("formulation")},
                           {"formulation": Field(choice(tuple(FORMULATIONS)))}, where, f)["formulation"]
        sizes = _list(r.get("sizes", [7] if form.endswith("idto") else None), where,
                      f"{f}.sizes", int, "[20, 40]")
        for n in sizes:
            parse_table({"size": n}, {"size": Field(integer, lambda v: 4 <= v <= 400,
                                                    "must be an integer in 4..400",
                                                    "use a few knots or control points")},
                        where, f)
        if form.endswith("idto") and sizes != [7]:
            raise ConfigError(f"{where}: {f}.sizes: the IDTO design has 7 variables -- fix: "
                              "give [7] or leave it out")
        solvers = _list(r.get("solvers"), where, f"{f}.solvers", str,
                        '["realtime"]' if form == "idto" else '["ipopt", "snopt"]')
        valid = tuple(presets) if form == "idto" else FORMULATIONS[form]
        for s in solvers:
            if s not in valid:
                raise ConfigError(f"{where}: {f}.solvers: {s!r} -- fix: use one of {sorted(valid)}")
        variant = r.get("variant", "")
        if form == "casadi-idto" and variant not in ("ks", "nodes"):
            raise ConfigError(f"{where}: {f}.variant: {variant!r} -- fix: use \"ks\" or \"nodes\"")
        if form == "casadi-collocation" and variant not in ("", "refined"):
            raise ConfigError(f"{where}: {f}.variant: {variant!r} -- fix: use \"refined\" (the "
                              "jerk-controlled mesh refined until the dense judge holds) or leave it out")
        if form == "casadi-bspline" and variant:
            raise ConfigError(f"{where}: {f}.variant: {variant!r} -- fix: leave it out")
        kinds = _list(r.get("start_kinds", ["cold"]), where, f"{f}.start_kinds", str, '["cold", "warm"]')
        for kind in kinds:
            if kind not in STARTS:
                raise ConfigError(f"{where}: {f}.start_kinds: {kind!r} -- fix: use one of {list(STARTS)}")
        if "warm" in kinds and (form == "idto" or form == "collocation"
                                or form == "casadi-collocation" and variant != "refined"):
            raise ConfigError(f"{where}: {f}.start_kinds: {form} rows start cold only -- fix: "
                              "give [\"cold\"] (a warm start converts the real-time plan to a "
                              "B-spline, a refined collocation or the CasADi IDTO design)")
        if "warm" in kinds and WARM_PRESET not in presets:
            raise ConfigError(f"{where}: {f}.start_kinds: a warm start is the {WARM_PRESET!r} "
                              "preset's plan -- fix: add it to the study's presets file")
        if form in ("bspline", "collocation") and variant not in ("", "pv"):
            raise ConfigError(f"{where}: {f}.variant: {variant!r} -- fix: use \"pv\" (position "
                              "and velocity pinned at the ends)")
        padding = r.get("padding", "none")
        if padding not in PADDINGS:
            raise ConfigError(f"{where}: {f}.padding: {padding!r} -- fix: use one of {list(PADDINGS)}")
        row_starts = None
        if "starts" in r:
            row_starts = parse_table({"starts": r["starts"]}, {"starts": STUDY_FIELDS["starts"]},
                                     where, f)["starts"]
        # As runners.studies.peers.peer_tasks: each experiment's starts, and (at most) its
        # lower-bound starts of the no-sphere experiment.
        n_row = int(head["starts"]) if row_starts is None else min(int(head["starts"]), row_starts)
        planned += len(exps) * len(sizes) * len(solvers) * len(kinds) * (n_row + min(n_row, bound))
        check_task_count(
            planned, f"{len(exps)} experiment(s) (study.experiments) x the sizes x solvers x "
            f"starts (study.starts, study.lower_bound_starts) of rows[0..{i}]", where, f,
            "lower study.starts, give fewer sizes or solvers, or split the study into several "
            "files")
        rows += [Row(form, int(n), s, variant, padding, row_starts, k)
                 for k in kinds for n in sizes for s in solvers]
    labels = [r.label for r in rows]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"{where}: rows: a row is listed twice -- fix: list each once")
    return PeersStudy(head["name"], path, problem_file, tuple(exps), objective,
                      int(head["starts"]), int(head["lhs_seed"]), float(max_time), tuple(rows),
                      presets, head["description"], int(lhs_size), int(bound),
                      _replan(data.get("replan"), where, problem_file, exps))


def _replan(table: Any, where: str, problem_file: Any, exps: list[str]) -> Replan | None:
    """The ``[replan]`` table (Exp 4): every key a non-empty string, its scenario known."""
    if table is None:
        return None
    table = refuse_unknown(table, set(_REPLAN_KEYS), where, "replan")
    for key in _REPLAN_KEYS:
        if not isinstance(table.get(key), str) or not table[key]:
            raise ConfigError(f"{where}: replan.{key}: give a name -- fix: e.g. "
                              + dict(name='"exp4"', scenario='"exp3"', study='"paper-fuel"',
                                     experiment='"exp2"', configuration='"paper-hybrid"')[key])
    if table["scenario"] not in problem_file.scenarios:
        raise ConfigError(f"{where}: replan.scenario: {table['scenario']!r} is not in "
                          f"{problem_file.path} -- fix: use one of {sorted(problem_file.scenarios)}")
    if table["name"] in exps:
        raise ConfigError(f"{where}: replan.name: {table['name']!r} is also in study.experiments "
                          "-- fix: give the replanning experiment its own name")
    return Replan(*(table[k] for k in _REPLAN_KEYS))
