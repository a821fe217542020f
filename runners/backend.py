"""The backend plugin interface: small solver adapters with declared parameters (cf. Benchopt).

A backend gets a built :class:`~formulations.program.PlanningProgram`, an initial guess,
validated settings and a deadline, and returns an :class:`Outcome`. Everything else —
timing, budgets, fault handling, the feasibility judgement and the uniform record — is
done once, in :func:`runners.solve.solve`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from formulations.program import PlanningProgram
from runners.result import StageRecord


@dataclass(frozen=True)
class Param:
    """A declared backend setting: default, type, meaning and, optionally, its choices."""

    default: Any
    doc: str
    type: type = float
    choices: tuple | None = None

    def coerce(self, name: str, value: Any) -> Any:
        if self.type is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            value = float(value)
        elif self.type is int and isinstance(value, float) and value.is_integer():
            value = int(value)
        if value is not None and not isinstance(value, self.type) or isinstance(value, bool) \
                and self.type is not bool:
            raise ValueError(f"setting {name} = {value!r}: expected {self.type.__name__}")
        if self.choices is not None and value not in self.choices:
            raise ValueError(f"setting {name} = {value!r}: use one of {list(self.choices)}")
        return value


@dataclass
class Outcome:
    """What a backend reports; ``hint`` is its own normalised reading of how it stopped."""

    x: np.ndarray
    native_status: str
    hint: str  # one of runners.result.STATUSES
    iterations: int | None = None
    message: str = ""
    stages: list[StageRecord] = field(default_factory=list)


class Backend:
    """Base class. Subclasses set ``name``, ``parameters`` and implement :meth:`run`."""

    name: ClassVar[str]
    description: ClassVar[str] = ""
    parameters: ClassVar[dict[str, Param]] = {}
    #: Whether the backend draws random numbers (and so takes a seed).
    stochastic: ClassVar[bool] = False

    def available(self) -> tuple[bool, str]:
        """(available, reason if not) on this machine."""
        return True, ""

    def settings(self, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        """Defaults merged with ``overrides``; unknown names and bad values are errors."""
        overrides = dict(overrides or {})
        unknown = sorted(set(overrides) - set(self.parameters))
        if unknown:
            raise ValueError(f"backend {self.name}: unknown setting(s) {unknown}; "
                             f"valid: {sorted(self.parameters)}")
        out = {k: p.default for k, p in self.parameters.items()}
        for k, v in overrides.items():
            out[k] = self.parameters[k].coerce(k, v)
        return out

    def run(self, pp: PlanningProgram, x0: np.ndarray, settings: dict[str, Any], *,
            seed: int | None, deadline: float | None) -> Outcome:
        raise NotImplementedError


_REGISTRY: dict[str, Backend] = {}


def register(cls: type[Backend]) -> type[Backend]:
    """Class decorator adding a backend instance to the registry under ``cls.name``."""
    _REGISTRY[cls.name] = cls()
    return cls


def get_backend(name: str) -> Backend:
    """The backend called ``name``; unknown names list the valid ones."""
    _load_plugins()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown backend {name!r}; valid: {sorted(_REGISTRY)}") from None


def backend_names() -> list[str]:
    _load_plugins()
    return sorted(_REGISTRY)


def _load_plugins() -> None:
    """Import the plugin modules (importing one registers its backends)."""
    import importlib
    for module in ("runners.drake_backends", "runners.evolution", "runners.scipy_backends"):
        importlib.import_module(module)
