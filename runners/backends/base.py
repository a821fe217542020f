"""The backend plugin interface: small solver adapters with declared parameters (cf. Benchopt).

A backend gets a built :class:`~formulations.program.PlanningProgram`, an initial guess,
validated settings and a deadline, and returns an :class:`Outcome`. Everything else —
timing, budgets, fault handling, the feasibility judgement and the uniform record — is
done once, in :func:`runners.backends.solve.solve`.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from importlib.metadata import version as package_version
from typing import Any, ClassVar

import numpy as np

from idto_study.formulations.problem import Problem
from idto_study.formulations.program import Budget, PlanningProgram
from idto_study.formulations.suggest import did_you_mean
from idto_study.runners.backends.plugins import PLUGINS_ENV, env_plugins, import_plugin
from idto_study.runners.backends.preset import FOLDED, Preset, fold_model_options
from idto_study.runners.backends.result import StageRecord

#: The largest integer setting (a C ``int``: Ipopt, SNOPT and NLopt take their counts so).
MAX_INT = 2**31 - 1
#: The largest DE population: a generation is one batch of population x N nodes (at
#: N = 400, about 0.6 GiB at this size).
MAX_POPULATION = 2000


@dataclass(frozen=True)
class Param:
    """A declared backend setting: default, type, meaning, its range or its choices.

    Numbers must be finite and within ``[low, high]`` (``low`` is 0 unless declared: every
    tolerance, limit and size here is non-negative; an integer's ``high`` is
    :data:`MAX_INT` unless declared, the largest a C ``int`` holds); an integer setting
    takes integers only (``1e20`` or ``3.0`` is refused, not truncated); ``None`` is a
    value only for a setting whose default is ``None``. ``added`` marks a setting declared after run
    identities were introduced whose default does what the backend did before it: at its
    default it is left out of a run's identity, so stored runs keep theirs.
    """

    default: Any
    doc: str
    type: type = float
    choices: tuple | None = None
    low: float | None = 0.0
    high: float | None = None
    added: bool = False

    def coerce(self, name: str, value: Any) -> Any:
        if value is None:
            if self.default is None:
                return None
            raise ValueError(f"setting {name} = null: expected {self.type.__name__} "
                             f"(default {self.default!r})")
        if self.type is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, self.type) or isinstance(value, bool) and self.type is not bool:
            raise ValueError(f"setting {name} = {value!r}: expected {self.type.__name__}")
        if self.choices is not None and value not in self.choices:
            raise ValueError(f"setting {name} = {value!r}: use one of {list(self.choices)}")
        if self.type in (int, float):
            if not math.isfinite(value):
                raise ValueError(f"setting {name} = {value!r}: must be finite")
            high = MAX_INT if self.high is None and self.type is int else self.high
            if (self.low is not None and value < self.low) or (high is not None and value > high):
                raise ValueError(f"setting {name} = {value!r}: must be in {self.range_text()}")
        return value

    def describe(self) -> str:
        """Its type and what it takes: ``int in [1, 2147483647]``, ``str, one of [...]``."""
        if self.choices is not None:
            return f"{self.type.__name__}, one of {list(self.choices)}"
        if self.type in (int, float):
            return f"{self.type.__name__} in {self.range_text()}"
        return self.type.__name__ + (" or null" if self.default is None else "")

    def range_text(self) -> str:
        fmt = "{:d}" if self.type is int else "{:g}"
        lo = "-inf" if self.low is None else fmt.format(int(self.low) if self.type is int else self.low)
        high = MAX_INT if self.high is None and self.type is int else self.high
        hi = "inf" if high is None else fmt.format(int(high) if self.type is int else high)
        return f"[{lo}, {hi}]"


@dataclass
class Outcome:
    """What a backend reports; ``hint`` is its own normalised reading of how it stopped."""

    x: np.ndarray
    native_status: str
    hint: str  # one of runners.backends.result.STATUSES
    iterations: int | None = None
    message: str = ""
    stages: list[StageRecord] = field(default_factory=list)


class Backend:
    """Base class. Subclasses set ``name``, ``parameters`` and implement :meth:`run`.

    Register a subclass with :func:`register` (the class, not an instance). A backend
    in another package is found through the ``idto_study.backends`` entry-point group;
    one in a file or module of yours through ``--plugins`` (or ``IDTO_STUDY_PLUGINS``) or
    a study file's ``plugins`` list (see :func:`load_plugins`). What :meth:`run` is given
    and must return: docs/contributing.md#the-backend-contract.
    """

    name: ClassVar[str]
    description: ClassVar[str] = ""
    parameters: ClassVar[dict[str, Param]] = {}
    #: Whether the backend draws random numbers (and so takes a seed).
    stochastic: ClassVar[bool] = False
    #: The adapter's own version: bump it when a change alters what it computes.
    version: ClassVar[str] = "1"
    #: The package whose solver code the backend runs (its version joins the run identity).
    solver_library: ClassVar[str | None] = None

    def available(self) -> tuple[bool, str]:
        """(available, reason if not) on this machine."""
        return True, ""

    def unsupported(self, pp: PlanningProgram) -> str | None:
        """Why this backend cannot serve ``pp`` (None if it can); cf. Drake's
        ``ExplainUnsatisfiedProgramAttributes``. A refused program gives an
        ``unsupported`` record with the reason, not an attempt."""
        return None

    def solver_version(self, settings: dict[str, Any]) -> str:
        """What code this backend runs, e.g. ``"ipopt 1, drake 1.51.1"``: part of every
        run's identity, so that a run made by other solver code is not reused."""
        lib = self.solver_library
        return f"{self.name} {self.version}" + (f", {lib} {package_version(lib)}" if lib else "")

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

    def setting_path(self, name: str, settings: dict[str, Any]) -> str | None:
        """Where the ablation key ``settings.<name>`` goes in this backend's settings
        (``name``, or a nested path for a stage's), None if it declares no such setting."""
        return name if name in self.parameters else None

    def evaluation_budget(self, settings: dict[str, Any], n: int) -> tuple[dict[str, Any], int | None]:
        """Settings and ``max_evaluations`` for an evaluation budget of ``n`` (the ablation
        key ``max_evaluations``): the solve's budget, with ``max_iter`` (if declared) set
        to the same number, as the presets map the paper's limits (every iteration
        evaluates at least once, so it never binds first). A multi-stage backend puts it
        on its gradient stage instead."""
        if "max_iter" in self.parameters:
            settings = {**settings, "max_iter": n}
        return settings, n

    def prepare(self, problem: Problem, settings: dict[str, Any]) -> None:
        """Load what a solve of ``problem`` with these (validated) ``settings`` needs,
        before the clock: models, tables, compiled code, first calls. Never reads a start
        or the reference optimum, and leaves nothing a solve reads (a solve after it
        returns what it returns without it). Default: nothing.

        Called by :func:`prepare_preset` (``idto-study plan``, each batch run) so that a
        one-shot plan's t_calc is a warm solve's; program construction stays inside
        t_calc (the formulation's definition).
        """

    def run(self, pp: PlanningProgram, x0: np.ndarray, settings: dict[str, Any], *,
            seed: int | None, budget: Budget) -> Outcome:
        raise NotImplementedError


#: (problem, backend, settings) already prepared in this process (:func:`prepare_preset`).
_PREPARED: set[tuple[Problem, str, str]] = set()


def prepare_preset(problem: Problem, preset: Preset) -> None:
    """:meth:`Backend.prepare` for a solve of ``preset`` on ``problem``, once per process
    for each problem and settings (a study's worker runs many starts of one configuration).

    The problem is the solve's own, the preset's model options folded in as
    :func:`runners.backends.solve.solve_preset` folds them. Bad settings are left for the
    solve to refuse (its record or its error), so this never raises on them.
    """
    if any(getattr(preset, k) is not None for k in FOLDED):
        problem, preset = fold_model_options(problem, preset)
    be = get_backend(preset.backend)
    try:
        settings = be.settings(preset.settings)
    except ValueError:  # the solve itself reports it
        return
    key = (problem, be.name, repr(sorted(settings.items())))
    if key not in _PREPARED:
        be.prepare(problem, settings)
        _PREPARED.add(key)


#: name -> backend class (a registry of classes, cf. nevergrad's).
_REGISTRY: dict[str, type[Backend]] = {}
#: The entry-point group a package declares its backends in.
ENTRY_POINT_GROUP = "idto_study.backends"
_BUILTIN = ("idto_study.runners.backends.drake_solvers", "idto_study.runners.backends.de_hybrid",
            "idto_study.runners.backends.scipy_methods", "idto_study.runners.backends.realtime")
_loaded = False
_env_loaded = False


def register(cls: type[Backend]) -> type[Backend]:
    """Class decorator adding a backend class to the registry under ``cls.name``."""
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise TypeError(f"register: {cls!r} is not a Backend subclass")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"register: {cls.__name__} has no name")
    old = _REGISTRY.get(name)
    if old is not None and old is not cls and old.__qualname__ != cls.__qualname__:
        raise ValueError(f"register: backend name {name!r} is taken by "
                         f"{old.__module__}.{old.__qualname__}")
    _REGISTRY[name] = cls
    return cls


def get_backend(name: str) -> Backend:
    """An instance of the backend called ``name``; unknown names list the valid ones."""
    load_plugins()
    try:
        return _REGISTRY[name]()
    except KeyError:
        raise ValueError(f"unknown backend {name!r}{did_you_mean(name, _REGISTRY)}; valid: "
                         f"{sorted(_REGISTRY)} -- fix: name "
                         f"one of those; a backend of your own: --plugins FILE.py or MODULE "
                         f"(or {PLUGINS_ENV}), or the study file's plugins; of another "
                         f"package: install it") from None


def backend_names() -> list[str]:
    load_plugins()
    return sorted(_REGISTRY)


def load_plugins(modules: tuple[str, ...] | list[str] = (), origin: str = "plugin") -> None:
    """Import the built-in backends, the ``idto_study.backends`` entry points and the
    plugins of :data:`~runners.backends.plugins.PLUGINS_ENV` (once), and ``modules``
    (references, :func:`runners.backends.plugins.resolve`: a study's ``plugins``,
    ``--plugins``; ``origin`` says where they were given, in messages). An entry point
    names a Backend class (registered here) or a module (registering its own on import).

    Raises
    ------
    ImportError
        A plugin that cannot be imported, with its name (a
        :class:`~runners.backends.plugins.PluginError` for a reference).
    """
    global _loaded, _env_loaded
    if not _loaded:
        _loaded = True
        for module in _BUILTIN:
            importlib.import_module(module)
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            try:
                obj = ep.load()
            except Exception as exc:  # a broken plugin must say which one it is
                raise ImportError(f"backend plugin {ep.name} = {ep.value}: {exc}") from exc
            if isinstance(obj, type) and issubclass(obj, Backend):
                register(obj)
    if not _env_loaded:  # after the built-ins: a plugin may import them
        for ref in env_plugins():
            import_plugin(ref, PLUGINS_ENV)
        _env_loaded = True
    for module in modules:
        import_plugin(module, origin)
