"""A preset: a named solver configuration (backend, settings, budgets).

Presets are parsed from TOML by :mod:`study.preset_file`; the runner and the CLI hand them
to :func:`runners.backends.solve.solve_preset`, the one place a preset becomes a solve call.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

from idto_study.formulations.fields import Field, choice, integer, number
from idto_study.formulations.problem import GRADIENT_MODES, PADDINGS, Problem
from idto_study.formulations.program import RETURNED

__all__ = ["FOLDED", "MAX_EVALUATIONS", "MAX_TIME", "PRESET_FIELDS", "RETURNED", "Preset",
           "fold_model_options"]

#: The longest per-solve wall-clock budget a preset may set [s] (one day).
MAX_TIME = 86400.0
#: The largest per-solve evaluation budget a preset may set.
MAX_EVALUATIONS = 100_000_000

#: The rules of a preset's budget fields (one home: the TOML reader, an ablation's
#: assignments and the CLI's ``--max-time`` all check with these).
PRESET_FIELDS: dict[str, Field] = {
    "max_evaluations": Field(integer, lambda v: 1 <= v <= MAX_EVALUATIONS,
                             f"must be an integer in 1..{MAX_EVALUATIONS}",
                             "give a whole number of evaluations, e.g. 3000"),
    "max_time": Field(number, lambda v: 0 < v <= MAX_TIME,
                      f"must be a number of seconds in (0, {MAX_TIME:g}]",
                      "give a finite positive budget, e.g. 300.0"),
    "returned": Field(choice(RETURNED)),
    "gradient": Field(choice(GRADIENT_MODES)),
    "padding": Field(choice(PADDINGS)),
}
#: Preset fields that are model options of the solve (:func:`fold_model_options`).
FOLDED = ("gradient", "padding")


@dataclass(frozen=True)
class Preset:
    """A backend with settings, per-solve budgets and what a budget stop returns.

    ``returned = "best"`` (default) returns the best design seen when a budget stops the
    solve; ``"final"`` the last iterate, as fmincon does at exitflag 0. ``gradient``
    (None: the problem's model option) fixes the gradient mode of this configuration
    alone, as fmincon's forward differences belong to the paper's configurations and not
    to the other planners of a study; ``padding`` likewise (``"spacing"``: constraints
    padded by their sample spacing, so that its designs hold between the nodes).
    :func:`fold_model_options` applies both.
    """

    name: str
    backend: str
    settings: dict[str, Any] = field(default_factory=dict)
    max_evaluations: int | None = None
    max_time: float | None = None
    returned: str = "best"
    gradient: str | None = None
    padding: str | None = None

    #: Fields added after run identities were introduced (left out of one at their default).
    ADDED: ClassVar[tuple[str, ...]] = ("returned", "gradient", "padding")

    def with_settings(self, **overrides: Any) -> Preset:
        """A copy with some settings replaced (``local_settings.tol`` style keys nest)."""
        s = {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.settings.items()}
        for key, value in overrides.items():
            head, _, tail = key.partition(".")
            if tail:
                s.setdefault(head, {})[tail] = value
            else:
                s[key] = value
        return replace(self, settings=s)


def fold_model_options(problem: Problem, preset: Preset, *,
                       fixed: frozenset[str] | set[str] = frozenset()) -> tuple[Problem, Preset]:
    """The problem and preset of a solve, with the preset's model options (:data:`FOLDED`:
    gradient mode, padding) moved into the problem's, the one place a solve reads them.

    A preset's value overrides the study's ``[model]`` one; an option named in ``fixed``
    (an ablation point that sets it itself) keeps the problem's, so a screen factor still
    moves it for every configuration. The returned preset has none of its own, so a run's
    identity records each option once, in the problem.
    """
    given = {k: getattr(preset, k) for k in FOLDED if getattr(preset, k) is not None}
    if not given:
        return problem, preset
    changes = {k: v for k, v in given.items()
               if k not in fixed and getattr(problem.model, k) != v}
    if changes:
        problem = problem.with_model(**changes)
    return problem, replace(preset, **{k: None for k in given})
