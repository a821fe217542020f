"""A study as data: experiments x configurations x starts (x an ablation grid), and its tasks.

:class:`Study` is what :func:`study.study_file.load_study` makes of a study file;
:func:`expand` turns it into run tasks: plain dicts holding everything a worker needs
(the resolved :class:`~formulations.problem.Problem` and
:class:`~runners.backends.preset.Preset`, the start, the seed), so any executor can ship them.
"""
from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import asdict, dataclass, field
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc

from idto_study.formulations.fields import Field, integer, text
from idto_study.formulations.problem import MAX_NODES, ConfigError, ModelOptions, Problem, ProblemFile
from idto_study.formulations.suggest import did_you_mean
from idto_study.runners.backends.base import get_backend
from idto_study.runners.backends.preset import FOLDED, Preset, fold_model_options
from idto_study.runners.engine.codec import dumps, to_jsonable
from idto_study.runners.engine.executors import Task
from idto_study.runners.engine.keys import ablation_hash, run_key
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.names import MAX_STARTS, check_name

#: Ablation keys that are model options; any other key must be ``settings.<name>`` or
#: one of :data:`PRESET_KEYS`.
MODEL_KEYS = set(ModelOptions.__dataclass_fields__)
#: Ablation keys that are preset fields: what a budget stop returns, and the evaluation
#: budget (:meth:`runners.backends.base.Backend.evaluation_budget` says where it goes).
PRESET_KEYS = {"returned", "max_evaluations"}


@dataclass(frozen=True)
class Screen:
    """A one-factor-at-a-time design: a base point, then each level of each factor alone.

    ``factors`` maps a factor to its levels, each a label and the assignments it makes
    (a plain factor ``returned = ["best"]`` has the level ``"best"`` assigning
    ``returned = "best"``; a composite one names its levels, e.g. a hybrid's local solver
    with that solver's settings). ``crossed`` factors are crossed with every point (the
    objective of the modelling grid), so their interactions with each factor are
    estimable.
    """

    base: dict[str, Any]
    factors: dict[str, dict[str, dict[str, Any]]]
    crossed: dict[str, list[Any]] = field(default_factory=dict)

    def n_points(self) -> int:
        """How many points :meth:`points` gives, counted without listing them."""
        crossed = math.prod(len(v) for v in self.crossed.values())
        return crossed * (1 + sum(len(levels) for levels in self.factors.values()))

    def points(self) -> list[tuple[dict[str, Any], str, str, str]]:
        """(point, factor, level, context) of every run point; the base is factor
        ``"base"``, the context the label of the crossed values (``"objective=fuel"``)."""
        keys = sorted(self.crossed)
        out = []
        for combo in itertools.product(*(self.crossed[k] for k in keys)):
            crossed = dict(zip(keys, combo))
            context = ablation_label(crossed)
            around = {**self.base, **crossed}
            out.append((around, "base", "base", context))
            for factor, levels in self.factors.items():
                for level, assign in levels.items():
                    out.append(({**around, **assign}, factor, level, context))
        return out


@dataclass(frozen=True)
class Experiment:
    name: str
    scenario: str
    configurations: tuple[str, ...]
    #: (experiment, configuration) whose successful final designs are the starts (Exp 4).
    starts_from: tuple[str, str] | None = None



#: The rules of a study file's ``[study]`` scalars (a mission study shares ``name``).
STUDY_FIELDS: dict[str, Field] = {
    "name": Field(check_name),
    "starts": Field(integer, lambda v: 1 <= v <= MAX_STARTS, f"must be an integer in "
                    f"1..{MAX_STARTS}", "use 100 (the paper's LHS size) or fewer"),
    "lhs_seed": Field(integer, lambda v: 0 <= v < 2**63, "must be an integer in 0..2**63-1 "
                      "(a numpy seed)", "use a seed such as 2018"),
    "problem": Field(text),
    "description": Field(text),
    "judge_nodes": Field(integer, lambda v: 8 <= v <= MAX_NODES, f"must be an integer in "
                         f"8..{MAX_NODES}", "e.g. 2000 (re-judge each design on a finer grid)"),
    # a study of the same configurations on other starts: the verdicts are judged there too
    "heldout": Field(check_name),
}


@dataclass
class Study:
    """A parsed, validated study file (its ``[study]`` rules: :data:`STUDY_FIELDS`)."""

    path: Path
    name: str
    problem_file: ProblemFile
    presets: dict[str, Preset]
    starts: int
    lhs_seed: int
    experiments: list[Experiment]
    ablation: dict[str, list[Any]] = field(default_factory=dict)
    description: str = ""
    #: Modules that register backends (imported by every worker before it solves).
    plugins: tuple[str, ...] = ()
    #: A one-factor-at-a-time design instead of the ``ablation`` grid.
    screen: Screen | None = None
    #: Re-judge every returned design on this many nodes (None: not done).
    judge_nodes: int | None = None
    #: The study whose runs are this one's held-out starts (its report judges each verdict
    #: there too; docs/results.md#verdicts).
    heldout: str | None = None
    #: The scenario suite's record (``study.scenarios``: :mod:`study.suite_file`), or None.
    suite: Any = None
    #: An optima file whose entries join the packaged ones (the suite's best known).
    optima: Path | None = None
    #: A peers study run beside this one into its own store (the suite's peer row).
    peers: str | None = None

    @property
    def file_hash(self) -> str:
        return hashlib.sha256(self.path.read_bytes()).hexdigest()[:16]

    def experiment(self, name: str) -> Experiment:
        for e in self.experiments:
            if e.name == name:
                return e
        raise ConfigError(f"{self.path}: no experiment {name!r}"
                          f"{did_you_mean(name, [e.name for e in self.experiments])}; valid: "
                          f"{[e.name for e in self.experiments]}")

    def lhs_starts(self) -> np.ndarray:
        """The study's fixed Latin-hypercube starts over [L, U], shape (starts, 7)."""
        b = self.problem_file.bounds
        unit = qmc.LatinHypercube(d=len(b.lower), seed=self.lhs_seed).random(self.starts)
        return qmc.scale(unit, b.lower, b.upper)

    def problem(self, scenario: str, point: dict[str, Any] | None = None) -> Problem:
        """The problem of a scenario at an ablation point (its model options applied)."""
        problem = self.problem_file.problem(scenario)
        changes = {k: v for k, v in (point or {}).items() if k in MODEL_KEYS}
        return problem.with_model(**changes) if changes else problem

    def preset(self, configuration: str, point: dict[str, Any] | None = None) -> Preset:
        """A configuration's preset at an ablation point: its ``settings.*`` (where the
        backend or its local stage declares them), ``returned`` and ``max_evaluations``."""
        preset = self.presets[configuration]
        point = point or {}
        be = get_backend(preset.backend)
        changes = {}
        for k, v in point.items():
            if k.startswith("settings."):
                path = be.setting_path(k[len("settings."):], preset.settings)
                if path is not None:
                    changes[path] = v
        if changes:
            preset = preset.with_settings(**changes)
        if "returned" in point:
            preset = dc_replace(preset, returned=point["returned"])
        if "max_evaluations" in point:
            settings, n = be.evaluation_budget(preset.settings, int(point["max_evaluations"]))
            preset = dc_replace(preset, settings=settings,
                                max_evaluations=preset.max_evaluations if n is None else n)
        return preset

    def applies(self, configuration: str, key: str) -> bool:
        """Whether an ablation key changes anything for a configuration (a backend
        setting its backend, or its local stage, does not declare does not)."""
        if not key.startswith("settings."):
            return True
        preset = self.presets[configuration]
        return get_backend(preset.backend).setting_path(key[len("settings."):],
                                                        preset.settings) is not None

    def effective(self, configuration: str, point: dict[str, Any]) -> dict[str, Any]:
        """The part of a point that applies to a configuration."""
        return {k: v for k, v in point.items() if self.applies(configuration, k)}

    def n_points(self) -> int:
        """How many points :meth:`ablation_points` gives, counted without listing them."""
        if self.screen is not None:
            return self.screen.n_points()
        return math.prod(len(v) for v in self.ablation.values())

    def planned_tasks(self) -> int:
        """The most tasks :func:`expand` can make of the whole study, counted from its
        fields: each experiment's configurations x design points x starts (fewer run when
        a point repeats for a configuration, or a replanning experiment's source has
        fewer successes)."""
        n_confs = sum(len(e.configurations) for e in self.experiments)
        return n_confs * self.n_points() * self.starts

    def ablation_points(self) -> list[dict[str, Any]]:
        """The points of the screen or of the ablation grid ([{}] when there is none)."""
        if self.screen is not None:
            return [p for p, *_ in self.screen.points()]
        if not self.ablation:
            return [{}]
        keys = sorted(self.ablation)
        return [dict(zip(keys, vals)) for vals in itertools.product(*(self.ablation[k] for k in keys))]

    def design_points(self) -> list[tuple[dict[str, Any], str | None, str | None, str | None]]:
        """(point, factor, level, context) of each point; all None but the point for a grid."""
        if self.screen is not None:
            return self.screen.points()
        return [(p, None, None, None) for p in self.ablation_points()]


def solver_seed(lhs_seed: int, experiment: str, start: int) -> int:
    """Seed of a stochastic solver for one start: shared by configurations, distinct per start."""
    exp = int("".join(ch for ch in experiment if ch.isdigit()) or 0)
    return int(np.random.SeedSequence([lhs_seed, exp, start]).generate_state(1)[0])


def ablation_label(point: dict[str, Any]) -> str:
    return "|".join(f"{k}={point[k]}" for k in sorted(point))


def task_key(t: Task) -> str:
    return run_key(study=t["study"], experiment=t["experiment"],
                   configuration=t["configuration"], ablation=ablation_hash(t["ablation"]),
                   start=t["start_index"])


def expand(study: Study, store: ResultStore | None = None, *,
           experiments: list[str] | None = None, configurations: list[str] | None = None,
           starts: int | None = None, workers: int = 1) -> dict[str, list[Task]]:
    """Tasks per experiment, in study order.

    Experiments with ``starts_from`` (Exp 4) take the successful final designs of the
    named (experiment, configuration) runs already in ``store``; they must be run after
    that experiment (the runner does so).
    """
    names = [e.name for e in study.experiments]
    if experiments:
        bad = sorted(set(experiments) - set(names))
        if bad:
            raise ValueError(f"--experiments: unknown {bad}{did_you_mean(bad[0], names)}; "
                             f"valid: {names}")
    n_starts = study.starts if starts is None else starts
    if not 1 <= n_starts <= study.starts:
        raise ValueError(f"--starts must be in 1..{study.starts} (the study's LHS size)")
    lhs = study.lhs_starts()[:n_starts]
    out: dict[str, list[Task]] = {}
    for exp in study.experiments:
        if experiments and exp.name not in experiments:
            continue
        confs = [c for c in exp.configurations if not configurations or c in configurations]
        if configurations:
            known = {c for e in study.experiments for c in e.configurations}
            bad = sorted(set(configurations) - known)
            if bad:
                raise ValueError(f"--configurations: unknown {bad}"
                                 f"{did_you_mean(bad[0], known)}; valid: {sorted(known)}")
        tasks = []
        seen: set[tuple[str, str]] = set()  # (configuration, resolved problem and preset)
        for full_point, factor, level, context in study.design_points():
            for conf in confs:
                # A key that changes nothing for this configuration is dropped, and a
                # point that then repeats one already run (the base, when a level's keys
                # do not apply to it) is not run again.
                point = study.effective(conf, full_point)
                problem, preset = fold_model_options(
                    study.problem(exp.scenario, point), study.preset(conf, point),
                    fixed={k for k in FOLDED if k in point})
                resolved = dumps(to_jsonable([asdict(problem), asdict(preset)]), canonical=True)
                if (conf, resolved) in seen:
                    continue
                seen.add((conf, resolved))
                label = ablation_label(point)
                starts_list = _starts_for(exp, lhs, store, label)
                for idx, x0 in starts_list:
                    t = dict(study=study.name, problem=problem, preset=preset,
                             plugins=study.plugins,
                             experiment=exp.name, scenario=exp.scenario, configuration=conf,
                             ablation=point, ablation_label=label,
                             start_index=idx, x0=[float(v) for v in x0],
                             seed=solver_seed(study.lhs_seed, exp.name, idx),
                             lhs_seed=study.lhs_seed, workers=workers,
                             group_from_start=exp.starts_from is not None,
                             judge_nodes=study.judge_nodes,
                             reference_nodes=study.problem_file.model.n_nodes)
                    if factor is not None:
                        t.update(ablation_factor=factor, ablation_level=level,
                                 ablation_context=context)
                    tasks.append(t)
        out[exp.name] = tasks
    return out


def withdrawn(study: Study, store: ResultStore, plan: dict[str, list[Task]], *,
              configurations: list[str] | None = None, starts: int | None = None) -> set[str]:
    """Stored runs of a replanning experiment (``starts_from``) of ``plan`` that the plan no
    longer has: their start was a source design that is no longer a successful stored
    run (the source re-ran with other inputs), so their inputs are gone."""
    have = store.keys()
    n_starts = study.starts if starts is None else starts
    out: set[str] = set()
    for exp in study.experiments:
        if exp.starts_from is None or exp.name not in plan:
            continue
        planned = {task_key(t) for t in plan[exp.name]}
        for full_point, *_ in study.design_points():
            for conf in exp.configurations:
                if configurations and conf not in configurations:
                    continue
                point = study.effective(conf, full_point)
                for idx in range(n_starts):
                    k = run_key(study=study.name, experiment=exp.name, configuration=conf,
                                ablation=ablation_hash(point), start=idx)
                    if k in have and k not in planned:
                        out.add(k)
    return out


def _starts_for(exp, lhs: np.ndarray, store: ResultStore | None, label: str):
    """LHS starts, or (Exp 4) the successful final designs of the source runs made at
    the same ablation point."""
    if exp.starts_from is None:
        return list(enumerate(lhs))
    if store is None:
        return []
    src_exp, src_conf = exp.starts_from
    df = store.to_dataframe() if len(store) else None
    if df is None or df.empty:
        return []
    sel = df[(df.experiment == src_exp) & (df.configuration == src_conf) & df.success
             & (df.ablation_label.fillna("") == label)]
    sel = sel[sel.start_index < len(lhs)].sort_values("start_index")
    return [(int(r.start_index), np.asarray(r.x, float)) for r in sel.itertuples()]


