"""Plugins, backends, presets and the lists of names a user can choose from."""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from idto_study.api.inputs import UsageError, problem
from idto_study.runners.backends.base import backend_names, get_backend
from idto_study.runners.backends.solve import warm_up
from idto_study.runners.engine.executors import (
    deferred_interrupt,
    in_process_limit,
)

if TYPE_CHECKING:  # types only: importing them costs seconds (pandas, the report, the engine)

    pass


# ------------------------------------------------------------------ plugins
#: Plugin entries: a comma list (``--plugins a.py,pkg.mod``) or a list of entries.
Plugins = str | Sequence[str] | None


def use_plugins(entries: Plugins = None) -> tuple[str, ...]:
    """Import the plugins of ``--plugins`` and of ``IDTO_STUDY_PLUGINS``, each a module
    name importable from the current folder or the path of a ``.py`` file; returns their
    references (absolute paths or module names), which a study's workers import too.
    A plugin that cannot be found or imported is one :class:`UsageError` line."""
    from idto_study.runners.backends.base import load_plugins
    from idto_study.runners.backends.plugins import PluginError, env_plugins, resolve_all, split
    items = split(entries) if entries is None or isinstance(entries, str) else list(entries)
    try:
        refs = tuple(dict.fromkeys((*env_plugins(), *resolve_all(items, Path.cwd(), "--plugins"))))
        load_plugins(refs, "--plugins")
    except PluginError as exc:
        raise UsageError(str(exc)) from None
    return refs


def with_plugins(st: Any, refs: tuple[str, ...]) -> Any:
    """The study with ``refs`` before its own plugins (imported by each of its workers);
    a peers study, which runs no plugin, as it is."""
    if not refs or not hasattr(st, "plugins"):
        return st
    return dc_replace(st, plugins=tuple(dict.fromkeys((*refs, *st.plugins))))


#: The hard limit of ``check-backend``'s solves together: every solve has a budget of at
#: most 30 s, so only a backend that ignores its budget reaches it.
CHECK_LIMIT = 600.0


def check_backend(name: str, plugins: Plugins = None, experiment: str = "1",
                  say: Callable[[Any], None] | None = None) -> list[Any]:
    """The extension checks of backend ``name`` (:mod:`runners.backends.conformance`) on
    Exp ``experiment`` of the packaged problem: one ``Check`` each, told to ``say`` as it
    ends. An unknown backend or a plugin that cannot be imported is a :class:`UsageError`."""
    from idto_study.runners.backends import conformance
    use_plugins(plugins)
    try:
        get_backend(name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    prob = problem(experiment)
    with deferred_interrupt():  # the kernel's load is no solve's time
        warm_up(prob)
    with in_process_limit(CHECK_LIMIT, f"idto-study check-backend: error: the checks of {name} "
                                       f"overran {CHECK_LIMIT:g} s and were stopped: a solve "
                                       "ignores its budget -- fix: evaluate through pp.evaluator, "
                                       "whose BudgetExceeded ends the solve"):
        return conformance.check_backend(name, prob, say)


# ------------------------------------------------------------------ registries
def backend_table(verbose: bool = False) -> list[str]:
    """One line per backend (available or why not), with its declared settings."""
    lines = []
    for name in backend_names():
        be = get_backend(name)
        ok, why = be.available()
        lines.append(f"{name:20s} {'available' if ok else 'UNAVAILABLE: ' + why:12s}  "
                     f"{be.description}")
        if verbose:  # the type and range (or choices) each setting takes, from its Param
            lines += [f"    {k:24s} = {p.default!r:12}  {p.describe():26s}  {p.doc}"
                      for k, p in be.parameters.items()]
    return lines


def preset_table(study: str | None = None, verbose: bool = False) -> list[str]:
    """One line per preset (backend, budgets), with every resolved setting; then the
    flight baselines (``oracle``, ``omniscient``, ``no-replan``) a mission study flies."""
    from idto_study import catalogue
    return catalogue.preset_lines(study, verbose)


def list_lines(what: str | None = None, study: str | None = None,
               verbose: bool = False) -> list[str]:
    """The lines of ``idto-study list [studies|presets|backends|objectives|missions|STUDY]``
    (:func:`catalogue.listing`; ``backends`` is :func:`backend_table`)."""
    if what == "backends":
        return backend_table(verbose)
    from idto_study import catalogue
    return catalogue.listing(what, study, verbose)


