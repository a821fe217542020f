"""The seeded scenario generator of the suite (formulation, "The scenario suite").

A draw is a scenario around the paper's: the same aircraft, limits, design bounds and
boundary state (Table 1, at both ends), the paper's start point, a goal at a drawn
distance, climb and bearing, and 0-4 keep-out spheres placed *on*, *beside* or *off* the
straight route. Draws are a pure function of ``(seed, index)``: draw ``k`` of a seed is
the same on every machine, whatever was drawn before it, so a rejected draw (no
dense-feasible design found, :mod:`study.suite_build`) leaves the others alone.

The distribution (every value uniform on its range):

============  ==========================================================================
distance      |goal - start| in [100, 350] m (the paper's 171 m and 345 m inside)
climb         the route's elevation above the horizon in [10, 45] deg (the paper's 35.3)
bearing       the route's heading in 45 deg + [-45, 45] deg (the paper's 45)
spheres       0, 1, 2, 3 or 4 of them, radius in [5, 15] m (the paper's 10)
placement     each sphere on (centre within 0.3 R of the route), beside (the route
              passes 0.8-1.5 R from its centre) or off (2-4 R away), at 20-80 % of the
              route, on a random side; a sphere within R + margin + 10 m of the start or
              goal is drawn again
============  ==========================================================================

The *turn* of a scenario is the angle between the boundary velocity (the same at both
ends) and the straight route: the paper's scenarios fly the route's own direction (0 deg).
A replan *twin* adds one sphere centred on the scenario's best-known path
(:func:`twin_sphere`), as Exp 3 adds a sphere on Exp 2's route.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from idto_study.formulations.kinematics import boundary_velocity
from idto_study.formulations.problem import BoundaryState, Scenario, Sphere

__all__ = ["GENERATOR_VERSION", "PLACEMENTS", "PAPER_START", "Features", "draw", "features",
           "twin_name", "twin_sphere"]

#: Version of the distribution: part of the suite's file, so a change is seen.
GENERATOR_VERSION = "1"
#: The paper's start point (every Exp 1-3 scenario starts here).
PAPER_START = (1.0, 1.0, -1.0)
DISTANCE = (100.0, 350.0)
CLIMB_DEG = (10.0, 45.0)
BEARING_DEG = (0.0, 90.0)
RADIUS = (5.0, 15.0)
PLACEMENTS = {"on": (0.0, 0.3), "beside": (0.8, 1.5), "off": (2.0, 4.0)}
ALONG = (0.2, 0.8)
CLEAR = 10.0  # m beyond R + margin from the start and the goal
TWIN_ALONG = (0.35, 0.65)  # where on the best path (a share of its flight time) the twin's sphere sits
TWIN_RADIUS = (8.0, 12.0)


@dataclass(frozen=True)
class Features:
    """What the report groups claims by."""

    spheres: int
    blocked: bool  # the straight route cuts a sphere (R + margin)
    turn_deg: float
    distance: float
    climb_deg: float


def _rng(seed: int, index: int, stream: int = 0) -> np.random.Generator:
    # a negative index (the paper's Exp -index, given a drawn twin) gets streams of its own
    return np.random.default_rng([int(seed), abs(int(index)), stream + 2 * (index < 0)])


def _unit_perpendicular(u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    a = np.cross(u, [0.0, 0.0, 1.0])
    b = np.cross(u, a)
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    phi = rng.uniform(0.0, 2.0 * np.pi)
    return np.cos(phi) * a + np.sin(phi) * b


def draw(seed: int, index: int, margin: float, name: str | None = None) -> Scenario:
    """Draw ``index`` of ``seed`` (module doc): a :class:`Scenario` named ``name``
    (default ``s{index:03d}``). ``margin`` is the problem's sphere margin (clearance)."""
    rng = _rng(seed, index)
    d = rng.uniform(*DISTANCE)
    climb, bearing = np.radians(rng.uniform(*CLIMB_DEG)), np.radians(rng.uniform(*BEARING_DEG))
    u = np.array([np.cos(climb) * np.cos(bearing), np.cos(climb) * np.sin(bearing),
                  -np.sin(climb)])  # NED: up is -z
    start = np.asarray(PAPER_START)
    end = start + d * u
    spheres = []
    for _ in range(int(rng.integers(0, 5))):
        kind = list(PLACEMENTS)[int(rng.integers(0, 3))]
        while True:
            radius = rng.uniform(*RADIUS)
            centre = (start + rng.uniform(*ALONG) * d * u
                      + rng.uniform(*PLACEMENTS[kind]) * radius * _unit_perpendicular(u, rng))
            clear = radius + margin + CLEAR
            if min(np.linalg.norm(centre - start), np.linalg.norm(centre - end)) > clear:
                break
        spheres.append(Sphere(tuple(float(round(c, 3)) for c in centre), float(round(radius, 3))))
    return Scenario(name or f"s{index:03d}", tuple(float(round(c, 3)) for c in start),
                    tuple(float(round(c, 3)) for c in end), tuple(spheres))


def features(scenario: Scenario, boundary: BoundaryState, margin: float) -> Features:
    """The scenario's features (:class:`Features`) under its boundary state."""
    start, end = np.asarray(scenario.start, float), np.asarray(scenario.end, float)
    route = end - start
    d = float(np.linalg.norm(route))
    u = route / d
    v = boundary_velocity(boundary.speed, boundary.gamma_deg, boundary.psi_deg)
    turn = float(np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(v), -1.0, 1.0))))
    blocked = False
    for s in scenario.spheres:
        c = np.asarray(s.centre, float)
        t = np.clip((c - start) @ u, 0.0, d)
        blocked |= bool(np.linalg.norm(start + t * u - c) < s.radius + margin)
    return Features(len(scenario.spheres), blocked, round(turn, 6), round(d, 6),
                    round(float(np.degrees(np.arcsin(-u[2]))), 6))


def twin_name(name: str) -> str:
    """The replan twin's scenario name."""
    return f"{name}r"


def twin_sphere(scenario: Scenario, path: np.ndarray, seed: int, index: int) -> Scenario:
    """The replan twin: ``scenario`` plus one sphere centred on ``path`` ((N, 3) equally
    spaced in time, the best-known plan) at a drawn share of its flight time."""
    rng = _rng(seed, index, stream=1)
    path = np.asarray(path, float)
    k = int(round(rng.uniform(*TWIN_ALONG) * (len(path) - 1)))
    sphere = Sphere(tuple(float(round(c, 3)) for c in path[k]),
                    float(round(rng.uniform(*TWIN_RADIUS), 3)))
    return replace(scenario, name=twin_name(scenario.name), spheres=(*scenario.spheres, sphere))


def same_scenarios(a: Sequence[Scenario], b: Sequence[Scenario]) -> bool:
    """Whether two lists hold the same scenarios (names, points and spheres)."""
    return [(s.name, s.start, s.end, s.spheres) for s in a] == \
        [(s.name, s.start, s.end, s.spheres) for s in b]
