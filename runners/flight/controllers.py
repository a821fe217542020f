"""The controller registry: what turns the plan in force into the plant's commands.

A controller is a Drake system with a vector output port ``command`` (the plant's 8
commands: thrust, lift, the wind-axes x and z columns), a method
``switch(context, commands, takeover)`` the flight calls when a new plan takes over, and,
if it closes a loop, a vector input port ``state`` (the plant's [r, v, fuel]), which the
flight connects. The flown diagram and the planner's nominal copy (its predictions) both
use it. The built-in ``feedforward`` flies the plan's commands as planned
(:class:`formulations.plant.PlanCommands`).

A controller of another package subclasses :class:`Controller` and is registered with
:func:`register` on import or named in the ``idto_study.controllers`` entry-point group;
``controller = "NAME"`` in a mission study's ``[flight]`` table selects it
(docs/contributing.md).
"""
from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from formulations.plant import PlanCommands
from formulations.problem import Aircraft
from formulations.registry import Registry

__all__ = ["Controller", "DEFAULT", "ENTRY_POINT_GROUP", "REGISTRY", "register", "get_controller",
           "controller_names"]

#: The entry-point group a package declares its controllers in.
ENTRY_POINT_GROUP = "idto_study.controllers"
#: The controller of a flight that names none (a record made with it keeps its identity).
DEFAULT = "feedforward"


class Controller:
    """A controller: ``name``, a one-line ``description``, and the system it builds."""
    name: str = ""
    description: str = ""

    def system(self, aircraft: Aircraft) -> LeafSystem:
        raise NotImplementedError


class Feedforward(Controller):
    name = DEFAULT
    description = "the plan's commands flown as planned (no feedback)"

    def system(self, aircraft: Aircraft) -> LeafSystem:
        return PlanCommands()


REGISTRY: Registry[Controller] = Registry("controller", Controller, ENTRY_POINT_GROUP,
                                          (Feedforward(),))
register = REGISTRY.register
controller_names = REGISTRY.names
get_controller = REGISTRY.get
