"""Plugin identity: the source of a plugin's backend, recorded beside each of its runs.

A run's identity names its backend's code by the backend's ``version``
(:meth:`~runners.backends.base.Backend.solver_version`), not by its source: the stored
runs of the built-in backends, whose code the commit stands for, keep their identity,
and a comment edited in a plugin does not re-run a study. What a version cannot show is
an edit made without bumping it. So each run of a plugin's backend records the hash of
the file that defines it (:func:`runners.backends.plugins.source_hash`) as
``backend_source``, beside the run and outside its identity; :func:`edited` finds the
stored runs a study would reuse that were made by other source under the same version.
``run`` names them in a warning and ``--rerun-changed`` re-runs them.

We chose a warning over putting the hash in the identity: every committed run and every
built-in identity stays as it is, a cosmetic edit costs no re-run, and an edit that does
change results is still never reused in silence.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

from idto_study.runners.backends.base import get_backend
from idto_study.runners.backends.plugins import source_hash
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.study import Task, task_key

__all__ = ["SOURCE_FIELD", "Edited", "edited", "record_source"]

#: The record field that holds the source hash of a plugin backend's file.
SOURCE_FIELD = "backend_source"


def _current(backend: str) -> str | None:
    """The source hash of ``backend``'s file as this process imported it (None: built in)."""
    return source_hash(type(get_backend(backend)))


def record_source(record: dict[str, Any], backend: str) -> dict[str, Any]:
    """``record`` with the source hash of its plugin backend (a built-in's: unchanged)."""
    digest = _current(backend)
    if digest is not None:
        record[SOURCE_FIELD] = digest
    return record


@dataclass
class Edited:
    """Stored runs of one plugin backend made by other source under the same version."""

    backend: str
    keys: list[str] = field(default_factory=list)

    def line(self) -> str:
        be = get_backend(self.backend)
        cls = type(be)
        file = getattr(sys.modules.get(cls.__module__), "__file__", cls.__module__)
        n = len(self.keys)
        return (f"idto-study: warning: {n} stored run{'s' if n != 1 else ''} of backend "
                f"{self.backend} {'were' if n != 1 else 'was'} made by other source of {file} "
                f"under the same version {be.version!r}: kept as stored -- fix: bump "
                f"{cls.__name__}.version if the edit changes what it computes (its runs then "
                "re-run with --rerun-changed), or re-run these with --rerun-changed")


def edited(store: ResultStore, plan: dict[str, list[Task]], keys: set[str]) -> list[Edited]:
    """The stored runs among ``keys`` (those the plan reuses) of a plugin backend whose
    recorded source differs from its source now, by backend. Only runs of plugin
    backends are read (a built-in's records are never opened)."""
    out: dict[str, Edited] = {}
    now: dict[str, str | None] = {}
    for tasks in plan.values():
        for t in tasks:
            key, backend = task_key(t), t["preset"].backend
            if key not in keys:
                continue
            if backend not in now:
                now[backend] = _current(backend)
            if now[backend] is None:
                continue
            old = store.get(key).get(SOURCE_FIELD)
            if old is not None and old != now[backend]:
                out.setdefault(backend, Edited(backend)).keys.append(key)
    return list(out.values())
