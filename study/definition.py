"""Study files: experiments x configurations x starts (x an optional ablation grid), as data.

A study file (``study/paper.toml``) names a problem file and a preset file, the number
of Latin-hypercube starts and their seed, and a list of experiments; an optional
``[ablation]`` table gives lists of values for any model option or preset setting,
run as the cross product. :func:`expand` turns it into run tasks (plain dicts, so any
executor can ship them to a worker).
"""
from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass, field
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc

from study.config import (ConfigError, ModelOptions, ProblemFile, load_problem, read_toml,
                          scenario_name)
from study.presets import Preset, load_presets, parse_presets
from study.validation import check_model

STUDY_DIR = Path(__file__).parent
_STUDY_KEYS = {"name", "problem", "presets", "starts", "lhs_seed", "description"}
# A study file may also hold [model] (study-wide model options), [presets.*] (added to or
# replacing the preset file's) and [ablation] (a grid of values, run as the product).
_EXP_KEYS = {"name", "scenario", "configurations", "starts_from"}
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


def resolve_study_path(name_or_path: str | Path) -> Path:
    """A study by path, or by name of a file in ``study/`` (``paper`` -> study/paper.toml)."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    cand = STUDY_DIR / f"{name_or_path}.toml"
    if cand.exists():
        return cand
    known = sorted(f.stem for f in STUDY_DIR.glob("*.toml")
                   if f.stem not in ("problem", "presets", "backend-presets"))
    raise ConfigError(f"study {name_or_path!r} not found; give a path or one of {known}")


def load_study(name_or_path: str | Path) -> Study:
    """Load and validate a study file; errors name the file, the field and the fix."""
    path = resolve_study_path(name_or_path)
    data = read_toml(path)
    where = str(path)
    unknown = sorted(set(data) - {"study", "experiments", "ablation", "presets", "model"})
    if unknown:
        raise ConfigError(f"{where}: unknown table(s) {unknown}; valid: study, experiments, "
                          "ablation, presets, model")
    st = data.get("study")
    if not isinstance(st, dict):
        raise ConfigError(f"{where}: study: missing table [study]")
    bad = sorted(set(st) - _STUDY_KEYS)
    if bad:
        raise ConfigError(f"{where}: study: unknown key(s) {bad}; valid: {sorted(_STUDY_KEYS)}")
    for key, typ in (("name", str), ("starts", int), ("lhs_seed", int)):
        if not isinstance(st.get(key), typ) or isinstance(st.get(key), bool):
            raise ConfigError(f"{where}: study.{key}: missing or not a {typ.__name__}")
    if st["starts"] < 1:
        raise ConfigError(f"{where}: study.starts: must be >= 1")
    base = path.parent
    problem_file = load_problem(base / st.get("problem", "problem.toml"))
    overrides = data.get("model", {})
    if overrides:  # study-wide model options, e.g. the objective
        if not isinstance(overrides, dict):
            raise ConfigError(f"{where}: model: must be a table of model options")
        bad = sorted(set(overrides) - MODEL_KEYS)
        if bad:
            raise ConfigError(f"{where}: model: unknown option(s) {bad}; valid: {sorted(MODEL_KEYS)}")
        try:
            model = check_model(dc_replace(problem_file.model, **overrides), where)
        except ConfigError as exc:
            raise ConfigError(f"{where}: model: {exc}") from None
        problem_file = dc_replace(problem_file, model=model)
    preset_files = st.get("presets", "presets.toml")
    if isinstance(preset_files, str):
        preset_files = [preset_files]
    if not (isinstance(preset_files, list) and preset_files
            and all(isinstance(f, str) for f in preset_files)):
        raise ConfigError(f"{where}: study.presets: give a preset file or a list of them")
    presets: dict[str, Preset] = {}
    for f in preset_files:  # later files override earlier ones, the study's own last
        presets.update(load_presets(base / f))
    presets.update(parse_presets(data.get("presets", {}), where))
    exps = data.get("experiments")
    if not isinstance(exps, list) or not exps:
        raise ConfigError(f"{where}: experiments: give at least one [[experiments]] table")
    experiments: list[Experiment] = []
    for i, e in enumerate(exps):
        f = f"{where}: experiments[{i}]"
        if not isinstance(e, dict):
            raise ConfigError(f"{f}: must be a table")
        bad = sorted(set(e) - _EXP_KEYS)
        if bad:
            raise ConfigError(f"{f}: unknown key(s) {bad}; valid: {sorted(_EXP_KEYS)}")
        name = e.get("name")
        if not isinstance(name, str):
            raise ConfigError(f"{f}.name: missing or not a string")
        scen = scenario_name(e.get("scenario", name))
        if scen not in problem_file.scenarios:
            raise ConfigError(f"{f}.scenario: {scen!r} is not in {problem_file.path}; "
                              f"valid: {sorted(problem_file.scenarios)}")
        confs = e.get("configurations")
        if not isinstance(confs, list) or not confs or not all(isinstance(c, str) for c in confs):
            raise ConfigError(f"{f}.configurations: give a non-empty list of preset names")
        for c in confs:
            if c not in presets:
                raise ConfigError(f"{f}.configurations: unknown preset {c!r}; "
                                  f"valid: {sorted(presets)}")
        sf = e.get("starts_from")
        if sf is not None:
            if not (isinstance(sf, dict) and set(sf) == {"experiment", "configuration"}):
                raise ConfigError(f"{f}.starts_from: use {{ experiment = ..., configuration = ... }}")
            sf = (sf["experiment"], sf["configuration"])
            if sf[0] not in [x.name for x in experiments]:
                raise ConfigError(f"{f}.starts_from.experiment: {sf[0]!r} must be an experiment "
                                  "listed before this one")
        experiments.append(Experiment(name, scen, tuple(confs), sf))
    ablation = data.get("ablation", {})
    if not isinstance(ablation, dict):
        raise ConfigError(f"{where}: ablation: must be a table of lists")
    for k, vals in ablation.items():
        if k not in MODEL_KEYS and not k.startswith("settings."):
            raise ConfigError(f"{where}: ablation.{k}: unknown; use a model option "
                              f"{sorted(MODEL_KEYS)} or 'settings.<backend setting>'")
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"{where}: ablation.{k}: must be a non-empty list of values")
        if k in MODEL_KEYS:
            for v in vals:  # validate each value now rather than mid-run
                problem_file.problem(experiments[0].scenario).with_model(**{k: v})
    return Study(path, st["name"], problem_file, presets, st["starts"], st["lhs_seed"],
                 experiments, {k: list(v) for k, v in ablation.items()},
                 st.get("description", ""))
