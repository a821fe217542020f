"""A preset: a named solver configuration (backend, settings, budgets).

Presets are parsed from TOML by :mod:`study.preset_file`; the runner and the CLI hand them
to :func:`runners.backends.solve.solve_preset`, the one place a preset becomes a solve call.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

from formulations.fields import Field, choice, integer, number
from formulations.problem import GRADIENT_MODES, Problem
from formulations.program import RETURNED

__all__ = ["MAX_EVALUATIONS", "MAX_TIME", "PRESET_FIELDS", "RETURNED", "Preset", "fold_gradient"]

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
}


@dataclass(frozen=True)
class Preset:
    """A backend with settings, per-solve budgets and what a budget stop returns.

    ``returned = "best"`` (default) returns the best design seen when a budget stops the
    solve; ``"final"`` the last iterate, as fmincon does at exitflag 0. ``gradient``
    (None: the problem's model option) fixes the gradient mode of this configuration
    alone, as fmincon's forward differences belong to the paper's configurations and not
    to the other planners of a study; :func:`fold_gradient` applies it.
    """

    name: str
    backend: str
    settings: dict[str, Any] = field(default_factory=dict)
    max_evaluations: int | None = None
    max_time: float | None = None
    returned: str = "best"
    gradient: str | None = None

    #: Fields added after run identities were introduced (left out of one at their default).
    ADDED: ClassVar[tuple[str, ...]] = ("returned", "gradient")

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


def fold_gradient(problem: Problem, preset: Preset, *, fixed: bool = False) -> tuple[Problem, Preset]:
    """The problem and preset of a solve, with the preset's gradient mode moved into the
    problem's model options, the one place a solve reads it.

    A preset's ``gradient`` overrides the study's ``[model]`` value; ``fixed`` (an
    ablation point that sets ``gradient`` itself) keeps the problem's, so a screen factor
    still moves the gradient mode of every configuration. The returned preset has no
    gradient of its own, so a run's identity records the mode once, in the problem.
    """
    if preset.gradient is None:
        return problem, preset
    if not fixed and problem.model.gradient != preset.gradient:
        problem = problem.with_model(gradient=preset.gradient)
    return problem, replace(preset, gradient=None)
