"""Validation of a problem file: field specs per table and the cross-field checks.

:func:`validate_problem_dict` turns parsed TOML data into a
:class:`~formulations.problem.ProblemFile`; the generic parsing is
:mod:`formulations.fields`, the model options' rules live with them in
:mod:`formulations.problem` (an ablation point is checked by the same rules). Scenario
names follow the one rule of every user-given name,
:func:`runners.studies.names.check_name`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from idto_study.formulations.fields import (
    NONNEGATIVE,
    NUMBER,
    POSITIVE,
    UNIT,
    VEC3,
    Field,
    fail,
    kind,
    parse_table,
    vector,
)
from idto_study.formulations.problem import (
    ADDED_OPTIONS,
    DESIGN_NAMES,
    MODEL,
    Aircraft,
    BoundaryState,
    Bounds,
    Limits,
    ModelOptions,
    ProblemFile,
    Scenario,
    Sphere,
    check_model,
    scenario_name,
)
from idto_study.runners.studies.names import check_name

__all__ = ["validate_problem_dict", "validate_scenarios"]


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
BOUNDS: dict[str, Field] = {"lower": Field(vector(7)), "upper": Field(vector(7))}
BOUNDARY: dict[str, Field] = {
    "speed": POSITIVE, "gamma_deg": NUMBER, "psi_deg": NUMBER, "phi_deg": NUMBER,
}
SPHERE: dict[str, Field] = {"centre": VEC3, "radius": POSITIVE}


def _spheres(value: Any, where: str, field: str) -> tuple[Sphere, ...]:
    """A (possibly empty) list of ``{ centre = [x, y, z], radius = r }`` tables."""
    if not isinstance(value, list):
        raise fail(where, field, f"must be a list of tables, got {kind(value)}",
                    "write spheres = [ { centre = [x, y, z], radius = r }, ... ] "
                    "(or [] for no obstacles)")
    return tuple(Sphere(**parse_table(s, SPHERE, where, f"{field}[{i}]"))
                 for i, s in enumerate(value))


SCENARIO: dict[str, Field] = {"start": VEC3, "end": VEC3, "spheres": Field(_spheres)}
TOP_LEVEL = ("aircraft", "limits", "bounds", "model", "boundary", "scenarios")


# ---------------------------------------------------------------------- cross checks
def _check_limits(limits: Limits, aircraft: Aircraft, where: str) -> None:
    for lo, hi in LIMIT_PAIRS:
        a, b = getattr(limits, lo), getattr(limits, hi)
        if not a < b:
            raise fail(where, f"limits.{lo}", f"{lo} = {a!r} must be < {hi} = {b!r}",
                        f"make limits.{lo} smaller than limits.{hi}")
    if not limits.speed_max > aircraft.v_stall:
        raise fail(where, "limits.speed_max",
                    f"speed_max = {limits.speed_max!r} must be > aircraft.v_stall = "
                    f"{aircraft.v_stall!r}", "raise speed_max above the stall speed")


def _check_bounds(bounds: Bounds, where: str) -> None:
    for i, (name, lo, hi) in enumerate(zip(DESIGN_NAMES, bounds.lower, bounds.upper)):
        if not lo < hi:
            raise fail(where, f"bounds.lower[{i}]",
                        f"{name} bounds inverted: lower {lo!r} >= upper {hi!r}",
                        f"make bounds.lower[{i}] < bounds.upper[{i}]")
    t_f = DESIGN_NAMES.index("t_f")
    if not bounds.lower[t_f] > 0:
        raise fail(where, f"bounds.lower[{t_f}]",
                    f"t_f lower bound must be > 0 (flight time), got {bounds.lower[t_f]!r}",
                    "use a positive minimum flight time, e.g. 1.0")


def _check_clearance(scenario: Scenario, margin: float, where: str) -> None:
    prefix = f"scenarios.{scenario.name}"
    for point in ("start", "end"):
        p = getattr(scenario, point)
        for k, s in enumerate(scenario.spheres):
            d = math.dist(p, s.centre)
            if d < s.radius + margin:
                raise fail(where, f"{prefix}.{point}",
                            f"{point} point {list(p)} is inside {prefix}.spheres[{k}] "
                            f"(distance {d:.6g} < radius {s.radius!r} + sphere_margin "
                            f"{margin!r})", f"move the {point} point or sphere {k} apart")


def _scenarios(raw: Any, margin: float, where: str) -> dict[str, Scenario]:
    if not isinstance(raw, dict):
        raise fail(where, "scenarios", f"must be a table, got {kind(raw)}",
                    "define scenarios as [scenarios.exp1], [scenarios.exp2], ...")
    if not raw:
        raise fail(where, "scenarios", "empty: at least one scenario is required",
                    "add a table [scenarios.exp1] with start, end and spheres")
    out: dict[str, Scenario] = {}
    for name, table in raw.items():
        check_name(name, where, "scenarios")  # a scenario names experiments and peer keys
        if scenario_name(name) != name:
            raise fail(where, f"scenarios.{name}",
                        f"scenario name {name!r} cannot be selected by ProblemFile.problem()",
                        f"rename it to {scenario_name(name)!r}")
        scenario = Scenario(name=name, **parse_table(table, SCENARIO, where,
                                                      f"scenarios.{name}"))
        _check_clearance(scenario, margin, where)
        out[name] = scenario
    return out


def validate_scenarios(raw: Any, margin: float, path: Path) -> dict[str, Scenario]:
    """The ``[scenarios.*]`` tables of a file (a problem file's, or the suite's scenarios
    file's), validated as a problem file's are."""
    return _scenarios(raw, margin, str(path))


def validate_problem_dict(data: dict, path: Path) -> ProblemFile:
    """Validate parsed TOML data and build the :class:`~formulations.problem.ProblemFile`.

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
        raise fail(where, "<root>", f"must be a table, got {kind(data)}",
                    f"write the tables {list(TOP_LEVEL)}")
    unknown = sorted(set(data) - set(TOP_LEVEL))
    if unknown:
        raise fail(where, unknown[0], f"unknown table(s) {unknown}; valid keys: "
                    f"{list(TOP_LEVEL)}", "remove the table or correct its spelling")
    for key in TOP_LEVEL:
        if key not in data:
            raise fail(where, key, "missing required table", f"add a [{key}] table")
    aircraft = Aircraft(**parse_table(data["aircraft"], AIRCRAFT, where, "aircraft"))
    limits = Limits(**parse_table(data["limits"], LIMITS, where, "limits"))
    _check_limits(limits, aircraft, where)
    bounds = Bounds(**parse_table(data["bounds"], BOUNDS, where, "bounds"))
    _check_bounds(bounds, where)
    # Options added later may be left out of a problem file (their defaults apply).
    added = {k: getattr(ModelOptions(), k) for k in ADDED_OPTIONS}
    model = check_model(ModelOptions(**parse_table(data["model"], MODEL, where, "model", added)),
                        where)
    boundary = BoundaryState(**parse_table(data["boundary"], BOUNDARY, where, "boundary"))
    scenarios = _scenarios(data["scenarios"], limits.sphere_margin, where)
    return ProblemFile(Path(path), aircraft, limits, bounds, model, boundary, scenarios)
