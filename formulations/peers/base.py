"""What every peer formulation provides: a program, a start, and its path at any samples.

A peer is judged on the path it defines (its own interpolant, sampled densely) and,
where it has controls, on those controls flown forward: both are :class:`PathSamples`,
which :func:`formulations.audit.judge_path` judges like an IDTO design.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import MathematicalProgram

from idto_study.formulations.problem import Problem

__all__ = ["BOUNDARY_CONDITIONS", "PathSamples", "PeerProgram"]

#: The end conditions a peer may impose: position and velocity only ("pv"), or also the
#: Bezier's pinned higher derivatives ("bezier": zero jerk at both ends, as the paper's
#: 7th-order curve has).
BOUNDARY_CONDITIONS = ("pv", "bezier")


@dataclass(frozen=True)
class PathSamples:
    """A path at ``len(t)`` equally spaced times over [0, t_f], both ends included."""

    t_f: float
    r: np.ndarray  # (S, 3) NED position
    v: np.ndarray  # (S, 3)
    a: np.ndarray  # (S, 3)


class PeerProgram(ABC):
    """One peer formulation of one problem at one size, as a Drake program.

    Attributes
    ----------
    formulation : str
        Its name (``"collocation"``, ``"bspline"``).
    size : int
        Knots or control points.
    boundary : str
        One of :data:`BOUNDARY_CONDITIONS`.
    prog : MathematicalProgram
        Variables, bounds, cost and constraints; ``variables`` in the order of the
        vectors :meth:`initial_guess` returns and :meth:`path` takes.
    evaluations : int
        Model evaluations (the callbacks' calls) so far: the peer's nFval.
    """

    formulation: str
    size: int
    boundary: str
    problem: Problem
    prog: MathematicalProgram
    variables: np.ndarray
    evaluations: int = 0

    @abstractmethod
    def initial_guess(self, start: int) -> np.ndarray:
        """Start 0: the straight line at the boundary speed; start k > 0: a seeded
        perturbation of it (``np.random.default_rng(k)``), the same for every solver."""

    @abstractmethod
    def path(self, z: np.ndarray, samples: int) -> PathSamples:
        """The formulation's own path (its interpolant) of solution ``z``."""

    def from_path(self, t_f: float, r: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The variables nearest a path sampled at equally spaced times (a converted start:
        the real-time plan, or a replan's source design)."""
        raise NotImplementedError(f"{self.formulation}: no conversion from a path; use cold starts")

    def flown(self, z: np.ndarray, samples: int) -> PathSamples | None:
        """The path its controls give when flown forward from the start state (None when
        the formulation has no controls other than its path, as a flat spline)."""
        return None
