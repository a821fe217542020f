"""The compiled DE: every numba function of :mod:`runners.backends.differential_evolution`
and a whole feasibility-mode run in one compiled call (:func:`compiled`).

One file for all of them: numba's on-disk cache checks only the file of the function it
loads, so a helper in another file could change under a stale cache (as
:mod:`runners.backends.sqp_kernel`). The Python DE imports its trial and selection steps
from here, so both DEs run one implementation of DE/rand/1/exp and of Deb's order; the
driver is :mod:`runners.backends.de_compiled`.
"""
from __future__ import annotations

import functools
import math
import time

import numpy as np
from numba import njit, objmode, typeof, types

from idto_study.formulations.kernel import VALUES_SIGNATURE

#: Stop reasons of :func:`_de` (indices into this tuple).
REASONS = ("f_spread", "x_spread", "max_generations", "deadline", "max_evaluations")
F_SPREAD, X_SPREAD, MAX_GENERATIONS, DEADLINE, MAX_EVALUATIONS = range(5)
#: Slots of ``info``: generations completed, designs evaluated, the clock's reads.
INFO = ("generations", "nfev", "clock_reads")


@njit(cache=True)
def clean(F: np.ndarray, Fp: np.ndarray) -> None:
    for i in range(F.size):
        if math.isnan(F[i]):
            F[i] = math.inf
        if math.isnan(Fp[i]):
            Fp[i] = math.inf
        elif Fp[i] < 0.0:
            Fp[i] = 0.0


# The compiled helpers take the mode as a bool (``penalty``): a str argument sends numba's
# dispatcher to its slow typing path, about 15 us a call (twice a generation).
@njit(cache=True)
def not_worse_one(f_new: float, fp_new: float, f_old: float, fp_old: float, penalty: bool) -> bool:
    feas_new, feas_old = fp_new == 0.0, fp_old == 0.0
    if penalty or not (feas_new or feas_old):
        return fp_new <= fp_old
    if feas_new and feas_old:
        return f_new <= f_old
    return feas_new


@njit(cache=True)
def not_worse_all(f_new: np.ndarray, fp_new: np.ndarray, f_old: np.ndarray,
                   fp_old: np.ndarray, penalty: bool) -> np.ndarray:
    out = np.empty(f_new.size, np.bool_)
    for i in range(f_new.size):
        out[i] = not_worse_one(f_new[i], fp_new[i], f_old[i], fp_old[i], penalty)
    return out


@njit(cache=True)
def select(pop: np.ndarray, F: np.ndarray, Fp: np.ndarray, trial: np.ndarray,
            Ft: np.ndarray, Fpt: np.ndarray, penalty: bool) -> None:
    """Greedy one-to-one selection, in place: a trial not worse than its target replaces it."""
    for i in range(F.size):
        if not_worse_one(Ft[i], Fpt[i], F[i], Fp[i], penalty):
            pop[i] = trial[i]
            F[i], Fp[i] = Ft[i], Fpt[i]


@njit(cache=True)
def best_worst_index(F: np.ndarray, Fp: np.ndarray, penalty: bool) -> tuple[int, int]:
    b = w = 0
    for i in range(F.size):
        s_i = F[i] if penalty or Fp[i] == 0.0 else 0.0
        s_b = F[b] if penalty or Fp[b] == 0.0 else 0.0
        s_w = F[w] if penalty or Fp[w] == 0.0 else 0.0
        if Fp[i] < Fp[b] or (Fp[i] == Fp[b] and s_i < s_b):
            b = i
        if Fp[i] > Fp[w] or (Fp[i] == Fp[w] and s_i >= s_w):
            w = i
    return b, w


# The trial step is compiled (numba draws from a numpy Generator exactly as numpy does, in
# the same order): in Python its small calls cost about 0.3 ms a generation, more than the
# 8-node model evaluation of the real-time planner's 70 designs.
@njit(cache=True)
def partners(rng: np.random.Generator, H: int) -> np.ndarray:
    """(H, 3) indices r1, r2, r3: mutually distinct, != row index, uniform.

    Draw k-th index uniformly from the H-1-k values not yet excluded and map it past
    the excluded ones (visited in ascending order): exact, one draw per index.
    """
    draws = np.empty((3, H), np.int64)
    for k in range(3):
        draws[k] = rng.integers(0, H - 1 - k, size=H)
    out = np.empty((H, 3), np.int64)
    excl = np.empty(4, np.int64)  # the excluded indices so far, ascending
    for i in range(H):
        excl[0] = i
        for k in range(3):
            r = draws[k, i]
            for m in range(k + 1):
                if r >= excl[m]:
                    r += 1
            out[i, k] = r
            m = k + 1  # insert r, keeping excl[: k + 2] ascending
            while m > 0 and excl[m - 1] > r:
                excl[m] = excl[m - 1]
                m -= 1
            excl[m] = r
    return out


@njit(cache=True)
def exp_crossover_mask(rng: np.random.Generator, H: int, D: int, CR: float) -> np.ndarray:
    """(H, D) mask of components taken from the mutant (exponential crossover).

    Row i: a cyclic run starting at a uniform component whose length is 1 plus the
    number of leading uniform draws < CR (so 1 <= length <= D).
    """
    start = rng.integers(0, D, size=H)
    u = rng.random((H, D - 1))
    mask = np.empty((H, D), np.bool_)
    for i in range(H):
        run = 1
        while run < D and u[i, run - 1] < CR:
            run += 1
        for j in range(D):
            mask[i, j] = (j - start[i]) % D < run  # cyclic distance from the start
    return mask


@njit(cache=True)
def trials(rng: np.random.Generator, pop: np.ndarray, lower: np.ndarray,
            upper: np.ndarray, G: float, CR: float) -> np.ndarray:
    """DE/rand/1/exp trial vectors with out-of-bound components re-drawn in bounds."""
    H, D = pop.shape
    r = partners(rng, H)
    mask = exp_crossover_mask(rng, H, D, CR)
    trial = pop.copy()
    out = np.zeros((H, D), np.bool_)
    n_out = 0
    for i in range(H):
        for j in range(D):
            if mask[i, j]:
                v = pop[r[i, 0], j] + G * (pop[r[i, 1], j] - pop[r[i, 2], j])
                trial[i, j] = v
                # Only mutant components can leave the box (targets are inside it).
                out[i, j] = v < lower[j] or v > upper[j]
                n_out += out[i, j]
    if n_out:  # re-drawn in row-major order
        u = rng.random(n_out)
        k = 0
        for i in range(H):
            for j in range(D):
                if out[i, j]:
                    trial[i, j] = lower[j] + u[k] * (upper[j] - lower[j])
                    k += 1
    return trial



@njit(cache=True)
def now() -> float:
    """``time.perf_counter()`` from compiled code (numba's object mode; about a
    microsecond a call, runners/backends/de_compiled.py measures it)."""
    with objmode(t="float64"):
        t = time.perf_counter()
    return t


@njit(cache=True)
def clock_reads(k: int) -> float:
    """Seconds ``k`` reads of :func:`now` take in compiled code (its cost, measured)."""
    t0 = now()
    t = t0
    for _ in range(k):
        t = now()
    return t - t0


@njit(cache=True)
def _evaluate_all(fun, data, X, F, Fp, C):
    """F and Fp = sum_j max(0, C_j)^2 of the rows of ``X`` by the batch values ``fun``,
    NaN as +inf: what the Python stage's ``evaluate`` and ``clean`` give. ``X`` is a
    copy (``fun`` may not write the population)."""
    fun(X, data, F, C)
    for i in range(X.shape[0]):
        pen = 0.0
        for j in range(C.shape[1]):
            v = C[i, j]
            if math.isnan(v):
                pen = math.nan
                break
            if v > 0.0:
                pen += v * v
        if math.isnan(F[i]):
            F[i] = math.inf
        Fp[i] = math.inf if math.isnan(pen) else pen


def _de(fun, data, m, rng, lower, upper, x0, has_x0, G, CR, max_gen, f_tol, x_tol,
        max_evals, deadline, pop, F, Fp, info):
    """A feasibility-mode run of :func:`runners.backends.differential_evolution.
    differential_evolution` with ``evaluate`` the compiled batch values ``fun`` (its ``m``
    constraints, :data:`formulations.kernel.VALUES_SIGNATURE`): the same draws from
    ``rng`` in the same order, the same stopping tests in the same order (the spreads
    after each generation; then, before the next, the generations, the clock, the
    evaluations). ``pop`` (H, D) is written with the final
    population, ``F`` and ``Fp`` with its values; returns the index in :data:`REASONS`.
    The clock (:func:`now`) is read once a generation, and only with a finite deadline."""
    H, D = pop.shape
    C = np.empty((H, m))
    pop[:, :] = lower + rng.random((H, D)) * (upper - lower)
    if has_x0:
        pop[H - 1] = x0  # "member 70": the supplied initial guess
    _evaluate_all(fun, data, pop.copy(), F, Fp, C)
    nfev, gen, reads = H, 0, 0
    Ft, Fpt = np.empty(H), np.empty(H)
    timed = deadline < math.inf
    while True:
        b, w = best_worst_index(F, Fp, False)
        if Fp[b] == 0.0 and Fp[w] == 0.0 and abs(F[b] - F[w]) <= f_tol:
            reason = F_SPREAD
            break
        gap = 0.0
        for j in range(D):
            gap += (pop[b, j] - pop[w, j]) ** 2
        if math.sqrt(gap) <= x_tol:
            reason = X_SPREAD
            break
        if gen >= max_gen:
            reason = MAX_GENERATIONS
            break
        if timed:
            reads += 1
            if now() >= deadline:
                reason = DEADLINE
                break
        if nfev + H > max_evals:
            reason = MAX_EVALUATIONS
            break
        trial = trials(rng, pop, lower, upper, G, CR)
        _evaluate_all(fun, data, trial.copy(), Ft, Fpt, C)
        nfev += H
        gen += 1
        select(pop, F, Fp, trial, Ft, Fpt, False)
    info[0], info[1], info[2] = float(gen), float(nfev), float(reads)
    return reason


@functools.cache
def compiled():
    """:func:`_de` compiled on first use (the program typed as a first-class function,
    the generator as numba types numpy's)."""
    f8, i8, vec = types.float64, types.int64, types.float64[::1]
    mat = types.float64[:, ::1]
    sig = i8(types.FunctionType(VALUES_SIGNATURE), vec, i8,
             typeof(np.random.Generator(np.random.PCG64(0))), vec, vec, vec, types.boolean,
             f8, f8, i8, f8, f8, i8, f8, mat, vec, vec, vec)
    return njit(sig, cache=True)(_de)
