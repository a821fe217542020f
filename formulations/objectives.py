"""The objective registry: what the planner minimises, by name (as the backend registry).

Every objective is the time integral of a per-node integrand of the specific fuel flow
``p = sfc T V / eta`` (kg/s; T thrust, V airspeed), integrated over the 400 nodes by the
trapezoidal rule. The two of the formulation are compiled into the kernel:

- ``paper``: Eq. 2 as printed, ``ln(p / 4.5)`` (its divisor and the ``log_domain`` rule);
- ``fuel``: ``p`` itself, the fuel burnt.

Each declares the :attr:`Objective.unit` every command prints beside its value: ``kg``
for ``fuel``; for ``paper`` the log of a flow in kg/s integrated over seconds,
``s ln(kg/s)`` (the paper gives Eq. 2 no unit: it is a number, not a mass).

An objective of another package is a subclass of :class:`Objective` that gives its
integrand ``g(p)`` and its derivative ``g'(p)`` on arrays (exact gradients follow by the
chain rule from the kernel's ``dp/dx``), registered with :func:`register` on import or
named in the ``idto_study.objectives`` entry-point group. Then ``objective = "NAME"`` in a
problem or study file, or ``--objective NAME``, selects it (docs/contributing.md).
"""
from __future__ import annotations

import numpy as np

from idto_study.formulations.registry import Registry

__all__ = ["Objective", "ENTRY_POINT_GROUP", "REGISTRY", "register", "get_objective", "objective_names"]

#: The entry-point group a package declares its objectives in.
ENTRY_POINT_GROUP = "idto_study.objectives"


class Objective:
    """An objective: ``name``, a one-line ``description``, and the integrand of ``p``.

    ``compiled`` marks the two built-ins that the kernel computes itself; a registered
    objective is computed from the kernel's fuel-flow integrand by :meth:`integrand`
    and :meth:`derivative`, both elementwise on arrays of any shape. ``unit`` is what
    the commands print beside its value (empty: printed as "unit not declared").
    """
    name: str = ""
    description: str = ""
    unit: str = ""
    compiled: bool = False

    def integrand(self, p: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def derivative(self, p: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Paper(Objective):
    name, compiled = "paper", True
    description = "Eq. 2 as printed: the integral of ln(sfc T V / (4.5 eta)) (ln floored)"
    # the log of a fuel flow [kg/s] integrated over time [s]: no physical quantity
    unit = "s ln(kg/s)"


class Fuel(Objective):
    name, compiled = "fuel", True
    description = "the fuel burnt: the integral of sfc T V / eta"
    unit = "kg"


REGISTRY: Registry[Objective] = Registry("objective", Objective, ENTRY_POINT_GROUP,
                                        (Paper(), Fuel()))
register = REGISTRY.register
objective_names = REGISTRY.names
get_objective = REGISTRY.get
