"""The controller registry: what turns the plan in force into the plant's commands.

A controller is a Drake system with a vector output port ``command`` (the plant's 8
commands: thrust, lift, the wind-axes x and z columns), a method ``switch(context, plan)``
the flight calls when a new plan takes over (the plan gives ``commands``, its command
trajectory, ``coef`` and ``t_f``, its curves, and ``origin``, the mission time of its
tau = 0), and, if it closes a loop, a vector input port ``state`` (the plant's
[r, v, fuel]), which the flight connects. Its own continuous state, if any, is at most
3 numbers (the built-in autopilot's integrator), logged with the flight.

Built in: ``autopilot`` (the default: :class:`formulations.autopilot.Autopilot`, the
tracking loop; the only one the compiled simulator flies) and ``feedforward`` (the plan's
commands flown as planned, no feedback: the flights made before the autopilot).

A controller of another package subclasses :class:`Controller` and is registered with
:func:`register` on import or named in the ``idto_study.controllers`` entry-point group;
``controller = "NAME"`` in a mission study's ``[flight]`` table selects it
(docs/contributing.md).
"""
from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from idto_study.formulations.autopilot import Autopilot
from idto_study.formulations.plant import PlanCommands
from idto_study.formulations.problem import Aircraft, Limits
from idto_study.formulations.registry import Registry

__all__ = ["Controller", "DEFAULT", "COMPILED", "ENTRY_POINT_GROUP", "REGISTRY", "register",
           "get_controller", "controller_names"]

#: The entry-point group a package declares its controllers in.
ENTRY_POINT_GROUP = "idto_study.controllers"
#: The controller of a flight that names none.
DEFAULT = "autopilot"
#: The controller the compiled simulator (formulations.fastsim) implements.
COMPILED = "autopilot"


class Controller:
    """A controller: ``name``, a one-line ``description``, and the system it builds."""
    name: str = ""
    description: str = ""

    def system(self, aircraft: Aircraft, limits: Limits) -> LeafSystem:
        raise NotImplementedError


class Feedforward(Controller):
    name = "feedforward"
    description = "the plan's commands flown as planned (no feedback)"

    def system(self, aircraft: Aircraft, limits: Limits) -> LeafSystem:
        return PlanCommands()


class Tracking(Controller):
    name = DEFAULT
    description = ("dynamic inversion of the point mass with a PID position loop "
                   "(omega 1 rad/s, zeta 0.7), saturated, with anti-windup")

    def system(self, aircraft: Aircraft, limits: Limits) -> LeafSystem:
        return Autopilot(aircraft, limits)


REGISTRY: Registry[Controller] = Registry("controller", Controller, ENTRY_POINT_GROUP,
                                          (Tracking(), Feedforward()))
register = REGISTRY.register
controller_names = REGISTRY.names
get_controller = REGISTRY.get
