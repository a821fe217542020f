"""Reading the scenario suite's file (``study/data/suite-scenarios.toml``) into a study.

A study's ``[study] scenarios = "FILE"`` adds that file's ``[scenarios.*]`` to its problem
file's (validated as a problem file's are: a start or goal inside a sphere is refused).
Its ``[suite]`` table (written by :mod:`study.suite_build`) says which draws
were rejected and which scenarios are the replan twins. A study's own ``[suite]`` table
turns the scenarios into experiments (:func:`suite_experiments`):

- one experiment per base scenario (the file's, and the problem file's ``paper`` ones),
  running ``configurations``;
- one replanning experiment per twin ``NAMEr`` from ``NAME``'s ``replan_from`` designs,
  running ``replan_configurations``; the paper's Exp 4 (Exp 3 from Exp 2) is Exp 2's.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

from idto_study.data_files import beside_or_packaged
from idto_study.formulations.fields import refuse_unknown
from idto_study.formulations.problem import ConfigError, ProblemFile
from idto_study.formulations.scenario_suite import twin_name
from idto_study.problem_file import read_toml
from idto_study.validation import validate_scenarios

__all__ = ["SuiteScenarios", "load_suite_scenarios", "suite_experiments"]

#: The paper's own replan twin: Exp 3 adds a sphere on Exp 2's route (Exp 4).
PAPER_TWIN = ("exp2", "exp3", "exp4")


@dataclass(frozen=True)
class SuiteScenarios:
    """The suite's scenarios file, read."""

    path: Path
    seed: int
    generator_version: str
    draws: int
    rejected: tuple[dict[str, Any], ...]
    base: tuple[str, ...]  # the generated scenarios, in draw order
    twins: dict[str, str]  # base scenario -> its twin's scenario (generated and paper)


def load_suite_scenarios(base: Path, name: str, problem_file: ProblemFile,
                         where: str) -> tuple[ProblemFile, SuiteScenarios]:
    """The problem file with the suite's scenarios added, and the suite's record."""
    path = beside_or_packaged(base, name)
    data = read_toml(path)
    refuse_unknown(data, ("suite", "scenarios"), str(path), "tables")
    head = data.get("suite")
    if not isinstance(head, dict):
        raise ConfigError(f"{where}: study.scenarios: {path} has no [suite] table -- fix: "
                          "name a file written by study/suite_build.py")
    scenarios = validate_scenarios(data.get("scenarios"), problem_file.limits.sphere_margin, path)
    clash = sorted(set(scenarios) & set(problem_file.scenarios))
    if clash:
        raise ConfigError(f"{path}: scenarios: {clash} are also in {problem_file.path} -- fix: "
                          "rename them")
    twins = {n.removesuffix("r"): n for n in scenarios if n.endswith("r")}
    base_names = tuple(n for n in scenarios if not n.endswith("r"))
    for b in [*base_names, *(t.removesuffix("r") for t in head.get("paper_twins", []))]:
        if twin_name(b) not in scenarios:
            raise ConfigError(f"{path}: scenarios.{b}: its twin {twin_name(b)!r} is missing -- "
                              "fix: re-create the file with study/suite_build.py")
    suite = SuiteScenarios(path, int(head.get("seed", 0)), str(head.get("generator_version", "")),
                           int(head.get("draws", 0)), tuple(head.get("rejected", [])),
                           base_names, {**twins, PAPER_TWIN[0]: PAPER_TWIN[1]})
    merged = dc_replace(problem_file, scenarios={**problem_file.scenarios, **scenarios})
    return merged, suite


def suite_experiments(table: Any, suite: SuiteScenarios, problem_file: ProblemFile,
                      where: str) -> list[dict[str, Any]]:
    """The ``[[experiments]]`` tables a study's ``[suite]`` table stands for (module doc)."""
    t = refuse_unknown(table, ("paper", "configurations", "replan_configurations",
                               "replan_from"), where, "suite")
    paper = t.get("paper", [])
    for p in paper:
        if p not in problem_file.scenarios:
            raise ConfigError(f"{where}: suite.paper: {p!r} is not a scenario of "
                              f"{problem_file.path} -- fix: use e.g. [\"exp1\", \"exp2\", \"exp3\"]")
    confs, replan, source = (t.get("configurations"), t.get("replan_configurations", []),
                             t.get("replan_from"))
    if replan and source not in (confs or []):
        raise ConfigError(f"{where}: suite.replan_from: {source!r} must be one of "
                          f"suite.configurations -- fix: e.g. \"paper-hybrid\"")
    names = [*paper, *suite.base]
    exps = [dict(name=n, scenario=n, configurations=confs) for n in names]
    for n in names:
        twin = suite.twins.get(n)
        if replan and twin is not None:
            name = PAPER_TWIN[2] if n == PAPER_TWIN[0] else twin
            exps.append(dict(name=name, scenario=twin, configurations=replan,
                             starts_from=dict(experiment=n, configuration=source)))
    return exps
