"""Run identity: a hash of every resolved input of a run, so a stale result is never reused.

A run's *configuration document* holds everything that reaches the solve except the
start and the seed:
the problem (every field of :class:`~formulations.problem.Problem`), the preset (backend,
settings resolved against the backend's defaults, budgets), the solver code's version
(:meth:`runners.backends.base.Backend.solver_version`), the model's
(:data:`formulations.model.MODEL_VERSION`) and the study's LHS seed. Its hash is the
``config_hash`` (runs that share a configuration); the hash of the config hash, the start
``x0`` and the solver seed is the ``input_hash``: all of a run's inputs, its identity.
The store keeps each document once, so :func:`changes` can name what differs
(``presets.paper-ip.settings.tol``), not only that something does.
"""
from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from idto_study.formulations.kernel import LOG_NAN_RULE
from idto_study.formulations.model import MODEL_VERSION
from idto_study.formulations.problem import ADDED_OPTIONS, ModelOptions
from idto_study.formulations.program import FD_STEP_RULE
from idto_study.runners.backends.base import Backend, get_backend
from idto_study.runners.backends.preset import Preset
from idto_study.runners.engine.codec import dumps, to_jsonable
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.study import Task, task_key

__all__ = ["Identity", "Changes", "identity", "changes", "differences"]


@dataclass(frozen=True)
class Identity:
    #: All of the run's inputs: config hash, start and seed (equal hash, equal run).
    input_hash: str
    #: The configuration document's hash (shared by the runs of one configuration).
    config_hash: str
    #: The configuration document itself (stored once per config hash).
    config: dict[str, Any]


def digest(data: Any) -> str:
    """16 hex digits of the SHA-256 of ``data``'s canonical JSON (every hash of the store)."""
    return hashlib.sha256(dumps(data, canonical=True).encode("ascii")).hexdigest()[:16]


def recorded_settings(be: Backend, settings: dict[str, Any]) -> dict[str, Any]:
    """Resolved settings without the ``added`` ones at their default (and so for the
    local stage's settings of a multi-stage backend)."""
    out = {}
    for k, v in settings.items():
        p = be.parameters.get(k)
        if p is not None and p.added and v == p.default:
            continue
        if k == "local_settings" and isinstance(v, dict) and "local" in settings:
            v = recorded_settings(get_backend(settings["local"]), v)
        out[k] = v
    return out


def config_document(task: Task) -> dict[str, Any]:
    """Everything of ``task`` that fixes its result, except the start and the seed.

    What was added after identities were introduced (model options, preset fields and
    backend settings so marked) enters only away from its default, whose results are
    those of the code before it: stored runs keep their identity.
    """
    preset, problem = task["preset"], task["problem"]
    be = get_backend(preset.backend)
    settings = be.settings(preset.settings)
    doc_problem = asdict(problem)
    defaults = ModelOptions()
    for name in ADDED_OPTIONS:
        if getattr(problem.model, name) == getattr(defaults, name):
            del doc_problem["model"][name]
    if problem.scenario.start_velocity is None:  # added with replanning; None is Exp 1-4's
        del doc_problem["scenario"]["start_velocity"]
    doc_preset = dict(backend=preset.backend, settings=recorded_settings(be, settings),
                      max_evaluations=preset.max_evaluations, max_time=preset.max_time,
                      solver_version=be.solver_version(settings))
    for name in Preset.ADDED:
        value = getattr(preset, name)
        if value != Preset.__dataclass_fields__[name].default:
            doc_preset[name] = value
    doc = {"problem": doc_problem, "presets": {task["configuration"]: doc_preset},
           "model_version": MODEL_VERSION, "study": {"lhs_seed": task.get("lhs_seed")}}
    if problem.model.gradient == "fd":  # the step rule is code, not data: name it
        doc["fd_step"] = FD_STEP_RULE
    if problem.model.objective == "paper" and problem.model.log_domain == "nan":
        doc["log_nan"] = LOG_NAN_RULE  # changed with the rule: only these runs re-run
    return to_jsonable(doc)


def identity(task: Task) -> Identity:
    doc = config_document(task)
    config_hash = digest(doc)
    per_run = {"config": config_hash, "x0": to_jsonable(task["x0"]), "seed": task["seed"]}
    return Identity(digest(per_run), config_hash, doc)


def differences(old: Any, new: Any, path: str = "") -> list[str]:
    """Dotted paths where two JSON documents differ (``problem.scenario.spheres.2.radius``)."""
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        out: list[str] = []
        for k in sorted(set(old) | set(new), key=str):
            sub = f"{path}.{k}" if path else str(k)
            if k not in old or k not in new:
                out.append(sub)
            else:
                out += differences(old[k], new[k], sub)
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [d for i, (a, b) in enumerate(zip(old, new))
                for d in differences(a, b, f"{path}.{i}")]
    return [] if old == new else [path or "(document)"]


@dataclass
class Changes:
    """Stored runs of a plan whose inputs differ from the plan's, and what differs."""

    changed: list[str] = field(default_factory=list)  # keys
    unrecorded: list[str] = field(default_factory=list)  # keys stored without an identity
    what: Counter = field(default_factory=Counter)  # path -> number of runs

    def __bool__(self) -> bool:
        return bool(self.changed or self.unrecorded)

    def summary(self, limit: int = 4) -> str:
        parts = []
        if self.changed:
            top = ", ".join(f"{p} ({n})" for p, n in self.what.most_common(limit))
            more = len(self.what) - limit
            parts.append(f"{len(self.changed)} stored run{'s' if len(self.changed) != 1 else ''} "
                         f"made with other inputs: {top}{f' and {more} more' if more > 0 else ''}")
        if self.unrecorded:
            parts.append(f"{len(self.unrecorded)} stored without recorded inputs (an older "
                         "idto-study)")
        return "; ".join(parts)


def changes(store: ResultStore, tasks: Iterable[Task],
            ids: Mapping[str, Identity] | None = None) -> Changes:
    """Compare ``tasks`` with the runs stored under their keys."""
    stored = store.identities()
    out = Changes()
    docs: dict[str, dict[str, Any] | None] = {}
    for t in tasks:
        key = task_key(t)
        if key not in stored:
            continue
        old_input, old_config = stored[key]
        new = ids[key] if ids is not None else identity(t)
        if old_input is None:
            out.unrecorded.append(key)
            continue
        if old_input == new.input_hash:
            continue
        out.changed.append(key)
        paths: list[str] = []
        if old_config != new.config_hash:
            if old_config not in docs:  # as written (the store decodes "nan" to a float)
                old = store.inputs(old_config)
                docs[old_config] = to_jsonable(old) if old is not None else None
            old_doc = docs[old_config]
            paths = differences(old_doc, new.config) if old_doc is not None else ["inputs"]
        else:  # same problem and preset: the start or the seed
            rec = store.get(key)
            if list(rec.get("x0", [])) != list(t["x0"]):
                paths.append("x0")
            if rec.get("seed") != t["seed"]:
                paths.append("seed")
            paths = paths or ["x0 or seed"]
        out.what.update(paths)
    return out
