"""Backends that misbehave on purpose, for the runner's fault-injection tests.

Listed in a test study's ``plugins``; the workers import this module (the tests put
its folder on PYTHONPATH).
"""
from __future__ import annotations

import os
import signal
import time

import numpy as np

from idto_study.runners.backends.base import Backend, Outcome, Param, register
from idto_study.runners.backends.result import Status


@register
class Hang(Backend):
    """Evaluates a few designs (so it has a best point to report), then is stuck in its
    own code: no model callback, so no cooperative budget can stop it."""

    name = "fault-hang"
    parameters = {"evaluations": Param(3, "designs evaluated before hanging", int)}

    def run(self, pp, x0, settings, *, seed, budget):
        rng = np.random.default_rng(seed)
        for _ in range(settings["evaluations"]):
            pp.evaluator.at(np.clip(x0 + rng.normal(0, 0.1, x0.size), pp.lower, pp.upper))
        while True:
            time.sleep(0.05)


@register
class Die(Backend):
    """Kills its own process (a segfault or the OOM killer, as far as the parent sees)."""

    name = "fault-die"

    def run(self, pp, x0, settings, *, seed, budget):
        os.kill(os.getpid(), signal.SIGKILL)
        return Outcome(x0, "unreachable", Status.CRASHED)


@register
class Slow(Backend):
    """Sleeps, then returns its start: a run that takes a known time."""

    name = "fault-slow"
    parameters = {"seconds": Param(1.0, "sleep before returning")}

    def run(self, pp, x0, settings, *, seed, budget):
        pp.evaluator.at(x0)
        time.sleep(settings["seconds"])
        return Outcome(x0, "slept", Status.FEASIBLE_NOT_OPTIMAL)
