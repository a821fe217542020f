"""Reading study files into a :class:`runners.studies.study.Study`.

A study file (``study/data/paper.toml``) names a problem file and a preset file, the number
of Latin-hypercube starts and their seed, and a list of experiments; an optional
``[ablation]`` table gives lists of values for any model option or preset setting,
run as the cross product (:func:`runners.studies.study.expand` makes the run tasks).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import replace as dc_replace
from functools import cache
from pathlib import Path
from typing import Any

from idto_study.data_files import beside_or_packaged, packaged, packaged_tomls
from idto_study.formulations.fields import check_value, parse_table
from idto_study.formulations.problem import ConfigError, Problem, check_model, scenario_name
from idto_study.formulations.suggest import did_you_mean
from idto_study.preset_file import parse_presets, study_presets
from idto_study.problem_file import load_problem, read_toml, study_problem
from idto_study.runners.backends.base import get_backend, load_plugins
from idto_study.runners.backends.plugins import PluginError, resolve_all
from idto_study.runners.backends.preset import PRESET_FIELDS
from idto_study.runners.studies.names import check_name, check_task_count
from idto_study.runners.studies.study import (
    MODEL_KEYS,
    PRESET_KEYS,
    STUDY_FIELDS,
    Experiment,
    Screen,
    Study,
)
from idto_study.suite_file import load_suite_scenarios, suite_experiments

_STUDY_KEYS = {"name", "problem", "presets", "starts", "lhs_seed", "description", "plugins",
               "judge_nodes", "heldout", "scenarios", "optima", "peers"}
# A study file may also hold [model] (study-wide model options), [presets.*] (added to or
# replacing the preset file's) and [ablation] (a grid of values, run as the product).
_EXP_KEYS = {"name", "scenario", "configurations", "starts_from"}


def is_study_file(path: Path) -> bool:
    """Whether a TOML file is a study file: it has a ``[study]`` table (a problem, preset
    or latency-model file has none). An unreadable file is not one."""
    try:
        return isinstance(read_toml(path).get("study"), dict)
    except ConfigError:
        return False


@cache
def packaged_studies() -> list[str]:
    """Names of the studies shipped with the package: its TOML files with a ``[study]``
    table (``latency``, ``presets*`` and ``problem`` are data the studies read)."""
    return sorted(f.stem for f in packaged_tomls() if is_study_file(f))


def local_studies(folder: Path | None = None) -> list[str]:
    """Names of the study files in ``folder`` (default: the current folder), which win
    over packaged studies of the same name."""
    folder = Path.cwd() if folder is None else folder
    return sorted(f.stem for f in folder.glob("*.toml") if is_study_file(f))


def resolve_study_path(name_or_path: str | Path) -> Path:
    """A study by path, or by name: ``NAME.toml`` in the current folder first, then the
    packaged ``study/data/NAME.toml`` (so a user's edited copy wins over the shipped one).
    A packaged file that is not a study (``latency``) is not offered as one."""
    text = str(name_or_path)
    p = Path(text)
    if p.suffix == ".toml" or p.is_file():
        return p
    if not text.strip() or ".." in text or "/" in text or "\\" in text:
        raise ConfigError(f"study name {text!r}: not a valid name -- fix: give a study "
                          f"name such as {packaged_studies()[:3]} or a path to a .toml file")
    local = Path.cwd() / f"{text}.toml"
    if local.exists():
        return local
    if text in packaged_studies():
        return packaged(f"{text}.toml")
    names = sorted(set(packaged_studies()) | set(local_studies()))
    what = (f"study {text!r}: {packaged(text + '.toml')} is a data file the studies read, "
            "not a study" if packaged(f"{text}.toml").exists()
            else f"study {text!r} not found in {Path.cwd()} or the packaged studies")
    raise ConfigError(f"{what}{did_you_mean(text, names)} -- fix: give a path or one of "
                      f"{names} (idto-study list)")


def load_study(name_or_path: str | Path) -> Study:
    """Load and validate a study file; errors name the file, the field and the fix."""
    path = resolve_study_path(name_or_path)
    data = read_toml(path)
    where = str(path)
    unknown = sorted(set(data) - {"study", "experiments", "ablation", "screen", "presets", "model",
                                  "suite"})
    if unknown:
        raise ConfigError(f"{where}: unknown table(s) {unknown}; valid: study, experiments, "
                          "ablation, screen, presets, model, suite")
    st = data.get("study")
    if not isinstance(st, dict):
        raise ConfigError(f"{where}: study: missing table [study]")
    bad = sorted(set(st) - _STUDY_KEYS)
    if bad:
        raise ConfigError(f"{where}: study: unknown key(s) {bad}; valid: {sorted(_STUDY_KEYS)}")
    given = {k: st[k] for k in STUDY_FIELDS if k in st}
    head = parse_table(given, STUDY_FIELDS, where, "study",
                    defaults=dict(problem="problem.toml", description="", judge_nodes=None,
                                  heldout=None))
    base = path.parent
    plugins = import_plugins(st.get("plugins", []), where, base)
    problem_file = load_problem(study_problem(base, head["problem"] if "problem" in st else None, where))
    overrides = data.get("model", {})
    if overrides:  # study-wide model options, e.g. the objective
        if not isinstance(overrides, dict):
            raise ConfigError(f"{where}: model: must be a table of model options")
        bad = sorted(set(overrides) - MODEL_KEYS)
        if bad:
            raise ConfigError(f"{where}: model: unknown option(s) {bad}; valid: {sorted(MODEL_KEYS)}")
        model = check_model(dc_replace(problem_file.model, **overrides), where)
        problem_file = dc_replace(problem_file, model=model)
    presets = study_presets(st.get("presets", "presets.toml"), base, where)
    presets.update(parse_presets(data.get("presets", {}), where))  # the study's own last
    suite = None
    if "scenarios" in st:  # the scenario suite's scenarios join the problem file's
        problem_file, suite = load_suite_scenarios(base, _text(st, "scenarios", where),
                                                   problem_file, where)
    exps = data.get("experiments")
    if "suite" in data:
        if suite is None or exps is not None:
            raise ConfigError(f"{where}: suite: give study.scenarios and no [[experiments]] "
                              "-- fix: the [suite] table makes the experiments of a scenarios file")
        exps = suite_experiments(data["suite"], suite, problem_file, where)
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
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{f}.name: missing or not a string")
        check_name(name, where, f"experiments[{i}].name")  # a part of its runs' keys
        if name in [x.name for x in experiments]:
            raise ConfigError(f"{f}.name: {name!r} is already the name of an earlier experiment "
                              "-- fix: give each experiment its own name")
        scen = scenario_name(e.get("scenario", name))
        if scen not in problem_file.scenarios:
            raise ConfigError(f"{f}.scenario: {scen!r} is not in {problem_file.path}; "
                              f"valid: {sorted(problem_file.scenarios)}")
        confs = e.get("configurations")
        if not isinstance(confs, list) or not confs or not all(isinstance(c, str) for c in confs):
            raise ConfigError(f"{f}.configurations: give a non-empty list of preset names")
        dup = sorted(c for c, n in Counter(confs).items() if n > 1)  # linear: lists may be long
        if dup:
            raise ConfigError(f"{f}.configurations: {dup} listed twice -- fix: list each "
                              "configuration once")
        for c in confs:
            if c not in presets:
                raise ConfigError(f"{f}.configurations: unknown preset {c!r}"
                                  f"{did_you_mean(c, presets)}; valid: {sorted(presets)}")
        sf = e.get("starts_from")
        if sf is not None:
            if not (isinstance(sf, dict) and set(sf) == {"experiment", "configuration"}):
                raise ConfigError(f"{f}.starts_from: use {{ experiment = ..., configuration = ... }}")
            sf = (sf["experiment"], sf["configuration"])
            source = next((x for x in experiments if x.name == sf[0]), None)
            if source is None:
                raise ConfigError(f"{f}.starts_from.experiment: {sf[0]!r} must be an experiment "
                                  "listed before this one")
            if sf[1] not in source.configurations:
                raise ConfigError(f"{f}.starts_from.configuration: {sf[1]!r} is not run by "
                                  f"{sf[0]} (it runs {list(source.configurations)}) -- fix: name "
                                  "one of those, or add it to that experiment")
        experiments.append(Experiment(name, scen, tuple(confs), sf))
    ablation = data.get("ablation", {})
    if not isinstance(ablation, dict):
        raise ConfigError(f"{where}: ablation: must be a table of lists")
    if ablation and "screen" in data:
        raise ConfigError(f"{where}: ablation and screen: give one design -- fix: a grid "
                          "([ablation]) or a one-factor-at-a-time screen ([screen]), not both")
    probe = problem_file.problem(experiments[0].scenario)
    for k, vals in ablation.items():
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"{where}: ablation.{k}: must be a non-empty list of values")
        for v in vals:  # validate each value now rather than mid-run
            _check_assignment(k, v, f"{where}: ablation.{k}", probe)
    screen = _screen(data.get("screen"), where, probe) if "screen" in data else None
    study = Study(path, head["name"], problem_file, presets, head["starts"], head["lhs_seed"],
                  experiments, {k: list(vals) for k, vals in ablation.items()},
                  head["description"], plugins, screen, head["judge_nodes"], head["heldout"],
                  suite=suite, optima=(None if "optima" not in st else
                                       _data_path(base, _text(st, "optima", where), where, "optima")),
                  peers=_text(st, "peers", where) if "peers" in st else None)
    _check_size(study, where)  # before the checks below list the design's points
    _check_settings(study, where)
    _check_applies(study, where)
    return study


def _text(st: dict[str, Any], key: str, where: str) -> str:
    value = st[key]
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where}: study.{key}: must be a file or study name, got {value!r}")
    return value


def _data_path(base: Path, name: str, where: str, key: str) -> Path:
    path = beside_or_packaged(base, name)
    if not path.is_file():
        raise ConfigError(f"{where}: study.{key}: {name!r} is neither beside the study file "
                          "nor packaged -- fix: give a file that exists")
    return path


def _check_size(study: Study, where: str) -> None:
    """The study's task count, from its fields (no task or point list is built)."""
    n_confs = sum(len(e.configurations) for e in study.experiments)
    design = "[screen]" if study.screen is not None else "[ablation]"
    check_task_count(
        study.planned_tasks(),
        f"{n_confs:,} configuration(s) over {len(study.experiments):,} experiment(s) "
        f"(experiments[*].configurations) x {study.n_points():,} design point(s) ({design}) "
        f"x {study.starts:,} starts (study.starts)", where, "experiments",
        "lower study.starts, list fewer configurations or design values, or split the "
        "study into several files")


def _check_assignment(key: str, value: Any, where: str, probe: Problem) -> None:
    """One ablation or screen assignment: a known key with a valid value."""
    if key in MODEL_KEYS:
        probe.with_model(**{key: value})
    elif key in PRESET_KEYS:
        check_value(PRESET_FIELDS[key], value, where, key)
    elif not key.startswith("settings.") or key == "settings.":
        raise ConfigError(f"{where}: {key!r} is unknown -- fix: use a model option "
                          f"{sorted(MODEL_KEYS)}, one of {sorted(PRESET_KEYS)} or "
                          "'settings.<backend setting>'")


def _screen(raw: Any, where: str, probe: Problem) -> Screen:
    """The ``[screen]`` table: ``base``, ``factors`` (a list of values, or a table of
    named levels each a table of assignments) and optional ``crossed``."""
    w = f"{where}: screen"
    if not isinstance(raw, dict) or set(raw) - {"base", "factors", "crossed"} or "factors" not in raw:
        raise ConfigError(f"{w}: give base = {{...}}, [screen.factors] and optionally crossed "
                          "= {...} (no other keys)")
    base = raw.get("base", {})
    crossed = raw.get("crossed", {})
    if not isinstance(base, dict) or not isinstance(crossed, dict):
        raise ConfigError(f"{w}: base and crossed must be tables")
    for k, v in base.items():
        _check_assignment(k, v, f"{w}.base", probe)
    for k, vals in crossed.items():
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"{w}.crossed.{k}: must be a non-empty list of values")
        for v in vals:
            _check_assignment(k, v, f"{w}.crossed.{k}", probe)
    factors: dict[str, dict[str, dict[str, Any]]] = {}
    raw_f = raw["factors"]
    if not isinstance(raw_f, dict) or not raw_f:
        raise ConfigError(f"{w}.factors: give at least one factor")
    for name, spec in raw_f.items():
        f = f"{w}.factors.{name}"
        if isinstance(spec, list) and spec:
            levels = {str(v): {name: v} for v in spec}
        elif isinstance(spec, dict) and spec and all(isinstance(a, dict) and a for a in spec.values()):
            levels = {str(label): dict(a) for label, a in spec.items()}
        else:
            raise ConfigError(f"{f}: give a list of values, or a table of named levels each a "
                              "table of assignments")
        for label, assign in levels.items():
            for k, v in assign.items():
                if k in crossed:
                    raise ConfigError(f"{f}: {k!r} is also crossed -- fix: vary it in one place")
                _check_assignment(k, v, f"{f}.{label}", probe)
            if all(k in base and base[k] == v for k, v in assign.items()):
                raise ConfigError(f"{f}.{label}: equals the base point -- fix: list only the "
                                  "levels away from the base")
        factors[str(name)] = levels
    return Screen(dict(base), factors, {k: list(v) for k, v in crossed.items()})


def _check_applies(study: Study, where: str) -> None:
    """Every ``settings.*`` key of the design applies to at least one configuration."""
    confs = sorted({c for e in study.experiments for c in e.configurations})
    keys = {k for p in study.ablation_points() for k in p}
    for k in sorted(keys):
        if not any(study.applies(c, k) for c in confs):
            raise ConfigError(f"{where}: {k}: no configuration of the study has that setting "
                              f"({confs}) -- fix: check its name with 'idto-study backends -v'")


def import_plugins(value: object, where: str, base: Path) -> tuple[str, ...]:
    """A study's ``plugins``: modules that register backends, objectives, figures or
    controllers, imported now (before the tables that may name what they register).

    Each entry is a module name, found in the study file's folder ``base`` first (a
    ``NAME.py`` or package beside the study file), else on the Python path, or the path
    of a ``.py`` file relative to that folder. Returns their references (absolute paths
    or module names: :func:`runners.backends.plugins.resolve`), which every worker
    imports in turn.
    """
    if not (isinstance(value, list) and all(isinstance(m, str) and m for m in value)):
        raise ConfigError(f"{where}: study.plugins: give a list of module names or .py files, "
                          "e.g. [\"my_backends\"] or [\"my_backends.py\"]")
    try:
        origin = f"{where}: study.plugins"
        refs = resolve_all(value, base, origin)
        load_plugins(refs, origin)
    except PluginError:
        raise  # a ConfigError already: the file, the field, the plugin and the fix
    except ImportError as exc:  # an installed package's entry point
        raise ConfigError(f"{where}: study.plugins: {exc} -- fix: install the package or "
                          "correct its entry point") from None
    return refs


def _check_settings(study: Study, where: str) -> None:
    """Every configuration's backend exists and takes its settings, at every ablation
    point: a typo is an error now, not a study of crashed runs."""
    confs = sorted({c for e in study.experiments for c in e.configurations})
    for point in study.ablation_points():
        for conf in confs:
            try:
                preset = study.preset(conf, point)
                get_backend(preset.backend).settings(preset.settings)
            except ValueError as exc:
                at = f" at ablation point {point}" if point else ""
                fix = ("" if " -- fix: " in str(exc)  # the backend registry's own fix
                       else " -- fix: correct the preset (see 'idto-study backends -v')")
                raise ConfigError(f"{where}: presets.{conf}: {exc}{at}{fix}") from None
