"""A study as data: experiments x configurations x starts (x an ablation grid), and its tasks.

:class:`Study` is what :func:`study.definition.load_study` makes of a study file;
:func:`expand` turns it into run tasks: plain dicts holding everything a worker needs
(the resolved :class:`~formulations.problem.Problem` and
:class:`~runners.preset.Preset`, the start, the seed), so any executor can ship them.
"""
from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc

from formulations.problem import ConfigError, ModelOptions, Problem, ProblemFile
from runners.keys import ablation_hash, run_key
from runners.preset import Preset
from runners.store import ResultStore

Task = dict[str, Any]

#: Ablation keys that are model options; any other key must be ``settings.<name>``.
MODEL_KEYS = set(ModelOptions.__dataclass_fields__)


@dataclass(frozen=True)
class Experiment:
    name: str
    scenario: str
    configurations: tuple[str, ...]
    #: (experiment, configuration) whose successful final designs are the starts (Exp 4).
    starts_from: tuple[str, str] | None = None


@dataclass
class Study:
    """A parsed, validated study file."""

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

    @property
    def file_hash(self) -> str:
        return hashlib.sha256(self.path.read_bytes()).hexdigest()[:16]

    def experiment(self, name: str) -> Experiment:
        for e in self.experiments:
            if e.name == name:
                return e
        raise ConfigError(f"{self.path}: no experiment {name!r}; valid: "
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
        """A configuration's preset at an ablation point (its ``settings.*`` applied)."""
        changes = {k[len("settings."):]: v for k, v in (point or {}).items()
                   if k.startswith("settings.")}
        preset = self.presets[configuration]
        return preset.with_settings(**changes) if changes else preset

    def ablation_points(self) -> list[dict[str, Any]]:
        """The cross product of the ablation grid ([{}] when there is none)."""
        if not self.ablation:
            return [{}]
        keys = sorted(self.ablation)
        return [dict(zip(keys, vals)) for vals in itertools.product(*(self.ablation[k] for k in keys))]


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
            raise ValueError(f"--experiments: unknown {bad}; valid: {names}")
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
                raise ValueError(f"--configurations: unknown {bad}; valid: {sorted(known)}")
        tasks = []
        for point in study.ablation_points():
            starts_list = _starts_for(exp, lhs, store, ablation_label(point))
            problem = study.problem(exp.scenario, point)
            for conf in confs:
                preset = study.preset(conf, point)
                for idx, x0 in starts_list:
                    tasks.append(dict(
                        study=study.name, problem=problem, preset=preset,
                        plugins=study.plugins,
                        experiment=exp.name, scenario=exp.scenario, configuration=conf,
                        ablation=point, ablation_label=ablation_label(point),
                        start_index=idx, x0=[float(v) for v in x0],
                        seed=solver_seed(study.lhs_seed, exp.name, idx),
                        lhs_seed=study.lhs_seed, workers=workers,
                        group_from_start=exp.starts_from is not None))
        out[exp.name] = tasks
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


