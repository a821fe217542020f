"""Typed problem definitions loaded from TOML (``study/problem.toml``).

The TOML file is the single source of the aircraft, limits, design bounds, model
options and scenarios. :func:`load_problem` parses and validates it into the frozen
dataclasses below; every malformed value raises :class:`ConfigError` naming the file,
the field and the reason.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

DEFAULT_PROBLEM_FILE = Path(__file__).with_name("problem.toml")

OBJECTIVES = ("paper", "fuel")
AGGREGATIONS = ("max", "nodes", "ks")
GRADIENT_MODES = ("exact", "fd")
DESIGN_NAMES = ("a_x0", "a_xf", "a_y0", "a_yf", "a_z0", "a_zf", "t_f")


class ConfigError(ValueError):
    """A configuration value is missing or invalid; the message names file and field."""


@dataclass(frozen=True)
class Aircraft:
    mass: float
    wing_area: float
    rho: float
    eta: float
    sfc: float
    v_stall: float
    g: float
    cd1: float
    cd2: float
    cd3: float


@dataclass(frozen=True)
class Limits:
    z_min: float
    z_max: float
    thrust_min: float
    thrust_max: float
    speed_max: float
    load_min: float
    load_max: float
    pitch_sin_max: float
    sphere_margin: float


@dataclass(frozen=True)
class Bounds:
    lower: tuple[float, ...]
    upper: tuple[float, ...]


@dataclass(frozen=True)
class ModelOptions:
    n_nodes: int = 400
    objective: str = "paper"
    aggregation: str = "max"
    ks_rho: float = 50.0
    gradient: str = "exact"
    feasibility_tol: float = 1e-3


@dataclass(frozen=True)
class BoundaryState:
    speed: float
    gamma_deg: float
    psi_deg: float
    phi_deg: float


@dataclass(frozen=True)
class Sphere:
    centre: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class Scenario:
    name: str
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    spheres: tuple[Sphere, ...]


@dataclass(frozen=True)
class Problem:
    """Everything that defines one IDTO planning problem except the design."""

    aircraft: Aircraft
    limits: Limits
    bounds: Bounds
    model: ModelOptions
    boundary: BoundaryState
    scenario: Scenario

    def with_model(self, **changes: Any) -> "Problem":
        """A copy with some :class:`ModelOptions` fields changed (validated)."""
        unknown = set(changes) - set(ModelOptions.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"<override>: model.{sorted(unknown)[0]}: unknown option(s) "
                              f"{sorted(unknown)}; valid keys: "
                              f"{sorted(ModelOptions.__dataclass_fields__)} "
                              f"-- fix: use one of the valid keys")
        model = _check_model(replace(self.model, **changes), "<override>")
        return replace(self, model=model)


@dataclass(frozen=True)
class ProblemFile:
    """The parsed problem file: shared data plus every scenario by name."""

    path: Path
    aircraft: Aircraft
    limits: Limits
    bounds: Bounds
    model: ModelOptions
    boundary: BoundaryState
    scenarios: dict[str, Scenario] = field(default_factory=dict)

    def problem(self, experiment: str | int) -> Problem:
        """The :class:`Problem` of a scenario, by name (``exp3``) or number (``3``)."""
        name = scenario_name(experiment)
        if name not in self.scenarios:
            raise ConfigError(f"{self.path}: unknown experiment {experiment!r}; "
                              f"valid: {sorted(self.scenarios)}")
        return Problem(self.aircraft, self.limits, self.bounds, self.model,
                       self.boundary, self.scenarios[name])


def scenario_name(experiment: str | int) -> str:
    """Normalise ``3``, ``"3"`` or ``"exp3"`` to ``"exp3"``."""
    text = str(experiment).strip().lower()
    return f"exp{text}" if text.isdigit() else text


def _check_model(model: ModelOptions, where: str) -> ModelOptions:
    """Validate (and normalise) model options; the rules live in :mod:`study.validation`."""
    from study.validation import check_model
    return check_model(model, where)


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file is a :class:`ConfigError`."""
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found -- fix: check the path") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc} -- fix: correct the syntax") from None


def load_problem(path: str | Path = DEFAULT_PROBLEM_FILE) -> ProblemFile:
    """Load and validate a problem file.

    Parameters
    ----------
    path : str or Path
        TOML file; defaults to the packaged ``study/problem.toml``.

    Returns
    -------
    ProblemFile

    Raises
    ------
    ConfigError
        On any missing, unknown or invalid field, naming file, field and reason.
    """
    path = Path(path)
    data = read_toml(path)
    # All checks (types, ranges, cross-field rules) live in study.validation.
    from study.validation import validate_problem_dict
    return validate_problem_dict(data, path)
