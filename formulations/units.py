"""What a user reads: the unit of every printed quantity, and constraints as margins.

The library keeps the formulation's convention, a constraint value ``C_j`` with
``C_j <= 0`` satisfied (the judge accepts ``C_j <= zeta_C``). Every command and API
result shown to a user turns it into a *margin*, ``-C_j`` in the constraint's own unit:
positive is room left, **negative is violated** (the audit table's convention, and the
flight's clearance). One home for both rules, so that ``evaluate``, ``trajectory``,
``plan`` and ``fly`` print the same thing the same way.

Units are SI (docs/formulation.md): the constraint's unit is that of its quantity (m, N,
m/s, g; ``-`` for the sine of the flight-path angle, which has none); the objective's
is declared by the objective itself (:attr:`~idto_study.formulations.objectives.Objective.unit`).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from idto_study.formulations.objectives import get_objective

__all__ = ["CONSTRAINT_UNITS", "DESIGN_UNITS", "AUDIT_UNITS", "constraint_unit", "objective_unit",
           "bracket", "margins", "margin_units", "least_margin", "margin_state", "margin_lines"]

#: A constraint's unit by the quantity its name starts with (``z_min`` -> ``z``):
#: altitude, thrust, airspeed, load factor, the sine of the flight-path angle, the
#: distance to a sphere's keep-out surface.
CONSTRAINT_UNITS = {"z": "m", "T": "N", "V": "m/s", "M": "g", "pitch": "-", "sphere": "m"}
#: The design a_x0, a_xf, a_y0, a_yf, a_z0, a_zf (accelerations), t_f.
DESIGN_UNITS = ("m/s^2",) * 6 + ("s",)
#: The audit table's state and control columns (``idto_study.formulations.audit``).
AUDIT_UNITS = {"t": "s", "x": "m", "y": "m", "z": "m", "vx": "m/s", "vy": "m/s", "vz": "m/s",
               "V": "m/s", "T": "N", "CL": "-", "bank_deg": "deg", "pitch_deg": "deg",
               "heading_deg": "deg", "load_factor": "g"}


def constraint_unit(name: str) -> str:
    """The unit of a constraint and of its margin (``sphere_2`` -> ``m``); "" if unknown."""
    return CONSTRAINT_UNITS.get(name.rsplit("_", 1)[0], "")


def objective_unit(name: str) -> str:
    """The unit an objective declares ("" if a registered one declares none)."""
    return get_objective(name).unit


def bracket(unit: str) -> str:
    """``"kg"`` -> ``"[kg]"``; a quantity whose unit nobody declared says so."""
    return f"[{unit}]" if unit else "[unit not declared]"


def margins(constraints: Mapping[str, float]) -> dict[str, float]:
    """Constraint values ``C_j`` (``<= 0`` satisfied) as margins ``-C_j`` (negative: violated).

    NaN (a constraint a failed solve could not evaluate) stays NaN.
    """
    return {name: -float(c) for name, c in constraints.items()}


def margin_units(names: Iterable[str]) -> dict[str, str]:
    """The unit of each named margin (a mapping gives its keys), as a JSON document
    carries it beside the values."""
    return {name: constraint_unit(name) for name in names}


def least_margin(margin: Mapping[str, float]) -> tuple[str, float]:
    """The constraint with the smallest margin and that margin (NaN first: a constraint
    that could not be evaluated is the worst); ``("", nan)`` when there are none."""
    if not margin:
        return "", math.nan
    name = min(margin, key=lambda n: (not math.isnan(margin[n]), margin[n]))
    return name, float(margin[name])


def margin_state(margin: float, tol: float) -> str:
    """``"ok"`` if the judge accepts this margin (``-C_j >= -zeta_C``), else ``"VIOLATED"``
    (NaN is violated: the judge refuses what it cannot evaluate)."""
    return "ok" if margin >= -tol else "VIOLATED"


def margin_lines(margin: Mapping[str, float], tol: float, label: str = "margin") -> list[str]:
    """One aligned line per constraint: ``label``, name, margin, unit, ok / VIOLATED."""
    return [f"  {label} {name:<10s} {m:12.5g} {bracket(constraint_unit(name)):7s} "
            f"{margin_state(m, tol)}" for name, m in margin.items()]
