"""Validation of the parsed problem TOML into the dataclasses of :mod:`study.config`.

Every table is described by a *field spec* (a mapping ``key -> Field``); one generic
routine checks presence, unknown keys, types, finiteness and per-field ranges, and a
few cross-field rules (min < max, bounds order, points outside spheres) follow.
Every failure raises :class:`~study.config.ConfigError` with the message::

    <file>: <dotted.field>: <reason> -- fix: <what to change>
"""
from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from study.config import (AGGREGATIONS, DESIGN_NAMES, GRADIENT_MODES, OBJECTIVES, Aircraft,
                          BoundaryState, Bounds, ConfigError, Limits, ModelOptions,
                          ProblemFile, Scenario, Sphere, scenario_name)

__all__ = ["validate_problem_dict", "check_model"]

Parser = Callable[[Any, str, str], Any]


def _fail(where: str, field: str, reason: str, fix: str) -> ConfigError:
    """Build the uniform error ``<file>: <field>: <reason> -- fix: <fix>``."""
    return ConfigError(f"{where}: {field}: {reason} -- fix: {fix}")


def _kind(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


# --------------------------------------------------------------------------- parsers
def _number(value: Any, where: str, field: str) -> float:
    """A finite real number; ints are accepted, bools are not."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _fail(where, field, f"must be a number, got {_kind(value)}",
                    "write a plain number such as 1.0 (no quotes, not true/false)")
    if not math.isfinite(value):
        raise _fail(where, field, f"must be finite, got {value!r}",
                    "replace nan/inf by a finite number")
    return float(value)


def _integer(value: Any, where: str, field: str) -> int:
    """An integer (not a bool, not a float such as ``400.0``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise _fail(where, field, f"must be an integer, got {_kind(value)}",
                    "write a whole number without a decimal point, e.g. 400")
    return int(value)


def _choice(options: tuple[str, ...]) -> Parser:
    """Parser for a string that must be one of ``options``."""
    def parse(value: Any, where: str, field: str) -> str:
        if not isinstance(value, str):
            raise _fail(where, field, f"must be a string, got {_kind(value)}",
                        f"use one of {list(options)} (quoted)")
        if value not in options:
            raise _fail(where, field, f"unknown value {value!r}; valid: {list(options)}",
                        f"use one of {list(options)}")
        return value
    return parse


def _vector(n: int) -> Parser:
    """Parser for a list of exactly ``n`` finite numbers, returned as a tuple."""
    def parse(value: Any, where: str, field: str) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)):
            raise _fail(where, field, f"must be a list of {n} numbers, got {_kind(value)}",
                        f"write a list such as [{', '.join(['0.0'] * n)}]")
        if len(value) != n:
            raise _fail(where, field, f"must have length {n}, got length {len(value)}",
                        f"give exactly {n} components")
        return tuple(_number(v, where, f"{field}[{i}]") for i, v in enumerate(value))
    return parse


@dataclass(frozen=True)
class Field:
    """How to parse one key, plus an optional range rule on the parsed value."""

    parse: Parser = _number
    ok: Callable[[Any], bool] | None = None
    rule: str = ""
    fix: str = ""


NUMBER = Field()
POSITIVE = Field(_number, lambda v: v > 0, "must be > 0", "use a positive value")
NONNEGATIVE = Field(_number, lambda v: v >= 0, "must be >= 0", "use a value >= 0")
UNIT = Field(_number, lambda v: 0 < v <= 1, "must lie in (0, 1]",
             "use a value with 0 < value <= 1")
VEC3 = Field(_vector(3))


def _parse_table(raw: Any, spec: Mapping[str, Field], where: str, prefix: str) -> dict[str, Any]:
    """Check that ``raw`` is a table with exactly the keys of ``spec`` and parse it.

    Parameters
    ----------
    raw : Any
        The value found in the TOML data.
    spec : mapping of str to Field
        Expected keys and how to parse/check each.
    where : str
        File name used in error messages.
    prefix : str
        Dotted name of the table (``"aircraft"``, ``"scenarios.exp1.spheres[0]"``).

    Returns
    -------
    dict
        Parsed values by key.
    """
    if not isinstance(raw, dict):
        raise _fail(where, prefix, f"must be a table, got {_kind(raw)}",
                    f"write it as a TOML table with keys {list(spec)}")
    unknown = sorted(set(raw) - set(spec))
    if unknown:
        raise _fail(where, f"{prefix}.{unknown[0]}",
                    f"unknown key(s) {unknown}; valid keys: {list(spec)}",
                    "remove the key or correct its spelling")
    out: dict[str, Any] = {}
    for key, fld in spec.items():
        name = f"{prefix}.{key}"
        if key not in raw:
            raise _fail(where, name, "missing required field", f"add `{key} = ...` to {prefix}")
        value = fld.parse(raw[key], where, name)
        if fld.ok is not None and not fld.ok(value):
            raise _fail(where, name, f"{fld.rule}, got {value!r}", fld.fix)
        out[key] = value
    return out


# ----------------------------------------------------------------------------- specs
AIRCRAFT: dict[str, Field] = {
    "mass": POSITIVE, "wing_area": POSITIVE, "rho": POSITIVE, "eta": UNIT,
    "sfc": POSITIVE, "v_stall": POSITIVE, "g": POSITIVE,
    "cd1": NUMBER, "cd2": NUMBER, "cd3": NUMBER,
}
LIMITS: dict[str, Field] = {
    "z_min": NUMBER, "z_max": NUMBER, "thrust_min": NUMBER, "thrust_max": NUMBER,
    "speed_max": NUMBER, "load_min": NUMBER, "load_max": NUMBER,
    "pitch_sin_max": UNIT, "sphere_margin": NONNEGATIVE,
}
LIMIT_PAIRS = (("z_min", "z_max"), ("thrust_min", "thrust_max"), ("load_min", "load_max"))
BOUNDS: dict[str, Field] = {"lower": Field(_vector(7)), "upper": Field(_vector(7))}
MODEL: dict[str, Field] = {
    "n_nodes": Field(_integer, lambda v: v >= 8, "must be an integer >= 8",
                     "use at least 8 nodes (the paper uses 400)"),
    "objective": Field(_choice(OBJECTIVES)),
    "aggregation": Field(_choice(AGGREGATIONS)),
    "ks_rho": POSITIVE,
    "gradient": Field(_choice(GRADIENT_MODES)),
    "feasibility_tol": NONNEGATIVE,
}
BOUNDARY: dict[str, Field] = {
    "speed": POSITIVE, "gamma_deg": NUMBER, "psi_deg": NUMBER, "phi_deg": NUMBER,
}
SPHERE: dict[str, Field] = {"centre": VEC3, "radius": POSITIVE}


def _spheres(value: Any, where: str, field: str) -> tuple[Sphere, ...]:
    """A (possibly empty) list of ``{ centre = [x, y, z], radius = r }`` tables."""
    if not isinstance(value, list):
        raise _fail(where, field, f"must be a list of tables, got {_kind(value)}",
                    "write spheres = [ { centre = [x, y, z], radius = r }, ... ] "
                    "(or [] for no obstacles)")
    return tuple(Sphere(**_parse_table(s, SPHERE, where, f"{field}[{i}]"))
                 for i, s in enumerate(value))


SCENARIO: dict[str, Field] = {"start": VEC3, "end": VEC3, "spheres": Field(_spheres)}
TOP_LEVEL = ("aircraft", "limits", "bounds", "model", "boundary", "scenarios")


# ---------------------------------------------------------------------- cross checks
def _check_limits(limits: Limits, aircraft: Aircraft, where: str) -> None:
    for lo, hi in LIMIT_PAIRS:
        a, b = getattr(limits, lo), getattr(limits, hi)
        if not a < b:
            raise _fail(where, f"limits.{lo}", f"{lo} = {a!r} must be < {hi} = {b!r}",
                        f"make limits.{lo} smaller than limits.{hi}")
    if not limits.speed_max > aircraft.v_stall:
        raise _fail(where, "limits.speed_max",
                    f"speed_max = {limits.speed_max!r} must be > aircraft.v_stall = "
                    f"{aircraft.v_stall!r}", "raise speed_max above the stall speed")


def _check_bounds(bounds: Bounds, where: str) -> None:
    for i, (name, lo, hi) in enumerate(zip(DESIGN_NAMES, bounds.lower, bounds.upper)):
        if not lo < hi:
            raise _fail(where, f"bounds.lower[{i}]",
                        f"{name} bounds inverted: lower {lo!r} >= upper {hi!r}",
                        f"make bounds.lower[{i}] < bounds.upper[{i}]")
    t_f = DESIGN_NAMES.index("t_f")
    if not bounds.lower[t_f] > 0:
        raise _fail(where, f"bounds.lower[{t_f}]",
                    f"t_f lower bound must be > 0 (flight time), got {bounds.lower[t_f]!r}",
                    "use a positive minimum flight time, e.g. 1.0")


def _check_clearance(scenario: Scenario, margin: float, where: str) -> None:
    prefix = f"scenarios.{scenario.name}"
    for point in ("start", "end"):
        p = getattr(scenario, point)
        for k, s in enumerate(scenario.spheres):
            d = math.dist(p, s.centre)
            if d < s.radius + margin:
                raise _fail(where, f"{prefix}.{point}",
                            f"{point} point {list(p)} is inside {prefix}.spheres[{k}] "
                            f"(distance {d:.6g} < radius {s.radius!r} + sphere_margin "
                            f"{margin!r})", f"move the {point} point or sphere {k} apart")


def _scenarios(raw: Any, margin: float, where: str) -> dict[str, Scenario]:
    if not isinstance(raw, dict):
        raise _fail(where, "scenarios", f"must be a table, got {_kind(raw)}",
                    "define scenarios as [scenarios.exp1], [scenarios.exp2], ...")
    if not raw:
        raise _fail(where, "scenarios", "empty: at least one scenario is required",
                    "add a table [scenarios.exp1] with start, end and spheres")
    out: dict[str, Scenario] = {}
    for name, table in raw.items():
        if scenario_name(name) != name:
            raise _fail(where, f"scenarios.{name}",
                        f"scenario name {name!r} cannot be selected by ProblemFile.problem()",
                        f"rename it to {scenario_name(name)!r}")
        scenario = Scenario(name=name, **_parse_table(table, SCENARIO, where,
                                                      f"scenarios.{name}"))
        _check_clearance(scenario, margin, where)
        out[name] = scenario
    return out


# ------------------------------------------------------------------------ public API
def check_model(model: ModelOptions, where: str) -> ModelOptions:
    """Validate model options (from a file or a :meth:`Problem.with_model` override).

    Parameters
    ----------
    model : ModelOptions
        Options to check.
    where : str
        Origin used in error messages (file name or ``"<override>"``).

    Returns
    -------
    ModelOptions
        The same options with numbers normalised to ``int``/``float``.

    Raises
    ------
    ConfigError
        On a wrong type, unknown name or out-of-range value.
    """
    return ModelOptions(**_parse_table(asdict(model), MODEL, where, "model"))


def validate_problem_dict(data: dict, path: Path) -> ProblemFile:
    """Validate parsed TOML data and build the :class:`~study.config.ProblemFile`.

    Parameters
    ----------
    data : dict
        Output of :func:`tomllib.loads` for a problem file.
    path : Path
        The file the data came from (named in every error message).

    Returns
    -------
    ProblemFile
        Aircraft, limits, bounds, model options, boundary state and all scenarios.

    Raises
    ------
    ConfigError
        On a missing table or field, an unknown key, a wrong type, a non-finite or
        out-of-range value, inconsistent limits or bounds, a scenario start/end point
        inside a keep-out sphere, or an empty ``scenarios`` table. The message has the
        form ``<file>: <dotted.field>: <reason> -- fix: <fix>``.
    """
    where = str(path)
    if not isinstance(data, dict):
        raise _fail(where, "<root>", f"must be a table, got {_kind(data)}",
                    f"write the tables {list(TOP_LEVEL)}")
    unknown = sorted(set(data) - set(TOP_LEVEL))
    if unknown:
        raise _fail(where, unknown[0], f"unknown table(s) {unknown}; valid keys: "
                    f"{list(TOP_LEVEL)}", "remove the table or correct its spelling")
    for key in TOP_LEVEL:
        if key not in data:
            raise _fail(where, key, "missing required table", f"add a [{key}] table")
    aircraft = Aircraft(**_parse_table(data["aircraft"], AIRCRAFT, where, "aircraft"))
    limits = Limits(**_parse_table(data["limits"], LIMITS, where, "limits"))
    _check_limits(limits, aircraft, where)
    bounds = Bounds(**_parse_table(data["bounds"], BOUNDS, where, "bounds"))
    _check_bounds(bounds, where)
    model = ModelOptions(**_parse_table(data["model"], MODEL, where, "model"))
    boundary = BoundaryState(**_parse_table(data["boundary"], BOUNDARY, where, "boundary"))
    scenarios = _scenarios(data["scenarios"], limits.sphere_margin, where)
    return ProblemFile(Path(path), aircraft, limits, bounds, model, boundary, scenarios)
