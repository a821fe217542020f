"""Tests of runners.backends.differential_evolution (our DE/rand/1/exp), with scipy's DE as oracle."""
from __future__ import annotations

import time
import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import differential_evolution as scipy_de

from idto_study.formulations.program import Budget
from idto_study.runners.backends.differential_evolution import (
    DEOptions,
    best_worst,
    differential_evolution,
    exp_crossover_mask,
    not_worse,
    partners,
)


def de30(*args, **kwargs):
    """differential_evolution with the hybrid's 30 s stage limit unless a budget is given."""
    kwargs.setdefault("budget", Budget.within(seconds=30.0, name="max_time"))
    return differential_evolution(*args, **kwargs)


FEAS = DEOptions(mode="feasibility")


def unconstrained(fun):
    """Wrap f(X) -> (H,) as a batch evaluate with Fp = 0 everywhere."""
    return lambda X: (fun(X), np.zeros(len(X)))


def sphere(X):
    return np.sum(X ** 2, axis=-1)


def rosenbrock(X):
    return np.sum(100.0 * (X[..., 1:] - X[..., :-1] ** 2) ** 2 + (1.0 - X[..., :-1]) ** 2, axis=-1)


class Recorder:
    """Batch evaluate wrapper that records every call."""

    def __init__(self, fun):
        self.fun, self.batches = fun, []

    def __call__(self, X):
        self.batches.append(np.array(X, copy=True))
        return self.fun(X)


# ------------------------------------------------------------------ oracle vs scipy
# Both are DE/rand/1/exp with G = 1.5, CR = 0.3, uniform random init, random re-draw of
# out-of-bound components and `<=` greedy selection. scipy's popsize multiplies D, so
# popsize = H // D gives the same population H = 40. updating='deferred' makes scipy
# synchronous (one generation evaluated as a batch), like ours; tol=0 and f_tol =
# x_tol = 0 leave the generation budget as the only stop. Success = best f <= tol at the
# end of the budget (optimum f* = 0 for all three). Measured over seeds 0..14:
# sphere 15/15 vs 15/15, Rosenbrock-2D 14/15 vs 12/15, Rosenbrock-4D 14/15 vs 15/15
# (over 60 seeds Rosenbrock-4D was 54 vs 50 at tol 5e-2: no systematic difference).
ORACLE_CASES = [  # (name, function, D, generations, success tolerance on f)
    ("sphere-4D", sphere, 4, 200, 1e-8),
    ("rosenbrock-2D", rosenbrock, 2, 300, 1e-6),
    ("rosenbrock-4D", rosenbrock, 4, 1000, 5e-2),
]
ORACLE_SEEDS = range(15)
ORACLE_H = 40
ORACLE_MARGIN = 3   # allowed shortfall in successes (binomial noise on 15 seeds)


@pytest.mark.slow
@pytest.mark.parametrize("name, fun, D, gens, tol", ORACLE_CASES, ids=[c[0] for c in ORACLE_CASES])
def test_success_rate_comparable_to_scipy(name, fun, D, gens, tol):
    lo, hi = -5.0 * np.ones(D), 5.0 * np.ones(D)
    opts = replace(FEAS, population=ORACLE_H, max_generations=gens, f_tol=0.0, x_tol=0.0)
    ours = scipy = 0
    for seed in ORACLE_SEEDS:
        res = de30(unconstrained(fun), lo, hi, seed=seed, options=opts)
        assert res.generations == gens and res.stop_reason == "max_generations"
        ours += res.f <= tol
        ref = scipy_de(lambda x: fun(x.T), list(zip(lo, hi)), strategy="rand1exp", mutation=1.5,
                       recombination=0.3, popsize=ORACLE_H // D, polish=False, init="random",
                       tol=0, maxiter=gens, seed=seed, updating="deferred", vectorized=True)
        scipy += ref.fun <= tol
    print(f"{name}: ours {ours}/{len(ORACLE_SEEDS)}, scipy {scipy}/{len(ORACLE_SEEDS)}")
    assert scipy >= len(ORACLE_SEEDS) // 2          # the budget is a fair one
    assert ours >= scipy - ORACLE_MARGIN
    assert ours >= len(ORACLE_SEEDS) // 2


# ------------------------------------------------------------------ building blocks
def test_partners_distinct_and_uniform():
    rng = np.random.default_rng(0)
    H, n = 6, 8000
    counts = np.zeros((H, H))
    for _ in range(n):
        r = partners(rng, H)
        assert np.all(r != np.arange(H)[:, None])
        assert np.all(r[:, 0] != r[:, 1]) and np.all(r[:, 0] != r[:, 2]) and np.all(r[:, 1] != r[:, 2])
        for k in range(3):
            counts[np.arange(H), r[:, k]] += 1
    # each of the H-1 candidates appears with probability 3/(H-1) per row
    off = counts[~np.eye(H, dtype=bool)] / n
    np.testing.assert_allclose(off, 3 / (H - 1), atol=0.025)


@pytest.mark.parametrize("CR", [0.0, 0.3, 0.8, 1.0])
def test_exponential_crossover_mask(CR):
    rng = np.random.default_rng(1)
    H, D = 20000, 5
    mask = exp_crossover_mask(rng, H, D, CR)
    L = mask.sum(axis=1)
    assert L.min() >= 1 and L.max() <= D
    # a single cyclic run: exactly one False->True transition (unless all True)
    rises = (mask & ~np.roll(mask, 1, axis=1)).sum(axis=1)
    assert np.all(rises[L < D] == 1)
    # E[L] = sum_{k<D} CR^k ; start uniform over components
    np.testing.assert_allclose(L.mean(), sum(CR ** k for k in range(D)), rtol=0.03)
    np.testing.assert_allclose(mask.mean(axis=0), L.mean() / D, atol=0.02)


def test_feasibility_first_comparison():
    inf = np.inf
    #                 new (F, Fp)      old (F, Fp)       new not worse?
    cases = [((10.0, 0.0), (-100.0, 1.0), True),    # feasible beats infeasible
             ((-100.0, 1.0), (10.0, 0.0), False),   # ... whatever the objective
             ((50.0, 1.0), (-50.0, 2.0), True),     # two infeasible: by Fp only
             ((-50.0, 2.0), (50.0, 1.0), False),
             ((-50.0, 1.0), (50.0, 1.0), True),     # equal Fp -> not worse
             ((1.0, 0.0), (2.0, 0.0), True),        # two feasible: by F
             ((2.0, 0.0), (1.0, 0.0), False),
             ((2.0, 0.0), (2.0, 0.0), True),        # ties are accepted (<=)
             ((inf, inf), (5.0, 3.0), False),       # NaN (as inf) never beats a number
             ((inf, 0.0), (5.0, 0.0), False)]
    fn, fpn, fo, fpo = (np.array([c[0][0] for c in cases]), np.array([c[0][1] for c in cases]),
                        np.array([c[1][0] for c in cases]), np.array([c[1][1] for c in cases]))
    expected = np.array([c[2] for c in cases])
    np.testing.assert_array_equal(not_worse(fn, fpn, fo, fpo, "feasibility"), expected)
    # penalty mode ignores F
    np.testing.assert_array_equal(not_worse(fn, fpn, fo, fpo, "penalty"), fpn <= fpo)

    F = np.array([-9.0, 3.0, 1.0, -20.0, 2.0])
    Fp = np.array([0.5, 0.0, 0.0, 2.0, 0.0])
    assert best_worst(F, Fp, "feasibility") == (2, 3)   # best feasible min F, worst max Fp
    assert best_worst(F, np.zeros(5), "feasibility") == (3, 1)
    assert best_worst(F, Fp, "penalty")[0] == 2          # Fp ties broken by F


def test_feasibility_mode_prefers_feasible_over_better_objective():
    # F rewards large x0 + x1 but only x0 + x1 <= 1 is feasible: optimum F = -1 on the line.
    ev = lambda X: (-X.sum(axis=1), np.maximum(0.0, X.sum(axis=1) - 1.0))
    res = de30(ev, [-2, -2], [2, 2], seed=3,
                                 options=replace(FEAS, population=30, max_generations=150))
    assert res.feasible and res.fp == 0.0
    assert res.f == pytest.approx(-1.0, abs=1e-3)
    assert np.all(res.population_fp == 0.0)          # feasible members took over


def test_feasibility_mode_all_infeasible_minimises_penalty():
    # Nothing is feasible; F points away from the penalty minimum and must be ignored.
    ev = lambda X: (-np.sum((X - 3.0) ** 2, axis=1), 1.0 + np.sum(X ** 2, axis=1))
    res = de30(ev, [-4, -4, -4], [4, 4, 4], seed=4,
                                 options=replace(FEAS, population=30, max_generations=200))
    assert not res.feasible
    assert res.fp == pytest.approx(1.0, abs=1e-3)
    assert np.linalg.norm(res.x) < 0.05


# ------------------------------------------------------------------ reproducibility, x0
def test_seed_reproduces_run_exactly():
    lo, hi = -5 * np.ones(4), 5 * np.ones(4)
    opts = replace(FEAS, population=20, max_generations=50, f_tol=0, x_tol=0)
    a, b = (de30(unconstrained(rosenbrock), lo, hi, seed=123, options=opts)
            for _ in range(2))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.population, b.population)
    np.testing.assert_array_equal(a.population_f, b.population_f)
    assert a.nfev == b.nfev and a.f == b.f
    c = de30(unconstrained(rosenbrock), lo, hi, seed=124, options=opts)
    assert not np.array_equal(a.population, c.population) and a.f != c.f


def test_initial_guess_is_last_member():
    lo, hi = np.zeros(7), np.ones(7)
    x0 = np.linspace(0.1, 0.7, 7)
    seen = {}
    rec = Recorder(unconstrained(sphere))

    def cb(gen, pop, F, Fp):
        seen.setdefault(gen, pop)

    de30(rec, lo, hi, x0, seed=0, callback=cb,
                           options=replace(FEAS, max_generations=1))
    for first in (rec.batches[0], seen[0]):
        assert first.shape == (70, 7)
        np.testing.assert_array_equal(first[69], x0)
        assert not np.any(np.all(first[:69] == x0, axis=1))
        assert np.all((first >= lo) & (first <= hi))
    # without x0, the first batch is exactly the uniform draw of the seeded generator
    rec = Recorder(unconstrained(sphere))
    de30(rec, lo, hi, seed=0, options=replace(FEAS, max_generations=0))
    expected = lo + np.random.Generator(np.random.PCG64(0)).random((70, 7)) * (hi - lo)
    np.testing.assert_array_equal(rec.batches[0], expected)


# ------------------------------------------------------------------ penalty mode
def ball_penalty(centre, radius):
    c = np.asarray(centre, float)
    return lambda X: (np.sum(X ** 2, axis=1),
                      np.maximum(0.0, np.linalg.norm(X - c, axis=1) - radius))


def test_penalty_mode_stops_at_first_feasible_generation():
    min_fp = []
    ev = ball_penalty([3.0, -2.0], 0.05)
    res = de30(ev, [-5, -5], [5, 5], seed=7, options=DEOptions(max_generations=10000),
                                 callback=lambda g, P, F, Fp: min_fp.append(Fp.min()))
    assert res.stop_reason == "feasible" and res.feasible and res.fp == 0.0
    assert res.generations >= 1                          # a real search happened
    assert len(min_fp) == res.generations + 1            # callback at 0..generations
    assert min_fp[-1] == 0.0 and all(m > 0.0 for m in min_fp[:-1])
    assert np.linalg.norm(res.x - [3.0, -2.0]) <= 0.05 + 1e-12
    assert res.nfev == 70 * (res.generations + 1)


def test_penalty_mode_feasible_initial_guess_stops_at_generation_zero():
    x0 = np.array([1.0, 2.0, -3.0])
    rec = Recorder(ball_penalty(x0, 1e-6))
    res = de30(rec, -5 * np.ones(3), 5 * np.ones(3), x0, seed=0)
    assert res.stop_reason == "feasible" and res.generations == 0 and res.nfev == 70
    assert len(rec.batches) == 1
    np.testing.assert_array_equal(res.x, x0)


# ------------------------------------------------------------------ stopping rules
def test_f_spread_on_constant_objective():
    ev = lambda X: (np.ones(len(X)), np.zeros(len(X)))
    res = de30(ev, -np.ones(3), np.ones(3), seed=0, options=FEAS)
    assert res.stop_reason == "f_spread" and res.generations == 0 and res.nfev == 70


def test_f_spread_needs_feasible_best_and_worst():
    # constant F, but x0 > 0 is infeasible: no f_spread until all members are feasible
    ev = lambda X: (np.ones(len(X)), np.maximum(0.0, X[:, 0]))
    gens = []
    res = de30(ev, -np.ones(3), np.ones(3), seed=0, options=FEAS,
                                 callback=lambda g, P, F, Fp: gens.append(np.all(Fp == 0)))
    assert res.stop_reason == "f_spread" and res.generations >= 1
    assert gens[-1] and not any(gens[:-1])


def test_x_spread_on_tiny_box():
    ev = unconstrained(lambda X: 1e6 * X.sum(axis=1))    # F spread >> f_tol
    res = de30(ev, np.zeros(3), 1e-5 * np.ones(3), seed=0, options=FEAS)
    assert res.stop_reason == "x_spread" and res.generations == 0


def test_max_generations_and_feasibility_default():
    opts = replace(FEAS, max_generations=5, f_tol=0, x_tol=0)
    rec = Recorder(unconstrained(sphere))
    res = de30(rec, -5 * np.ones(7), 5 * np.ones(7), seed=0, options=opts)
    assert res.stop_reason == "max_generations" and res.generations == 5
    assert res.nfev == 6 * 70 == sum(len(b) for b in rec.batches)
    res = de30(unconstrained(sphere), -5 * np.ones(7), 5 * np.ones(7), seed=0,
                                 options=replace(FEAS, f_tol=0, x_tol=0))
    assert res.stop_reason == "max_generations" and res.generations == 100


def test_one_batch_call_per_generation():
    rec = Recorder(unconstrained(rosenbrock))
    res = de30(rec, -5 * np.ones(7), 5 * np.ones(7), seed=2,
                                 options=replace(FEAS, max_generations=30, f_tol=0, x_tol=0))
    assert len(rec.batches) == res.generations + 1 == 31
    assert all(b.shape == (70, 7) for b in rec.batches)
    assert res.nfev == 70 * len(rec.batches)


def test_out_of_bound_components_redrawn_inside():
    lo, hi = np.zeros(4), np.ones(4)
    rec = Recorder(unconstrained(sphere))
    opts = replace(FEAS, weight=5.0, crossover=0.9, population=20, max_generations=50,
                   f_tol=0, x_tol=0)
    de30(rec, lo, hi, seed=0, options=opts)
    X = np.concatenate(rec.batches)
    assert np.all((X >= lo) & (X <= hi))
    # re-drawn, not clipped: no pile-up of components exactly on the bounds
    assert not np.any((X == lo) | (X == hi))
    # and G = 5 really does push mutant components outside (sanity of the test)
    rng = np.random.default_rng(0)
    P = rng.random((20, 4))
    r = partners(rng, 20)
    V = P[r[:, 0]] + 5.0 * (P[r[:, 1]] - P[r[:, 2]])
    assert np.mean((V < 0) | (V > 1)) > 0.5


# ------------------------------------------------------------------ NaN, budgets
def test_nan_never_crashes_and_never_wins():
    def ev(X):
        F = np.sum(X ** 2, axis=1)
        F[X[:, 0] > 0] = np.nan                     # half the box evaluates to NaN
        Fp = np.zeros(len(X))
        Fp[X[:, 1] > 0.8] = np.nan                  # and a NaN penalty stripe
        return F, Fp

    finite_counts = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")              # no RuntimeWarning either
        res = de30(
            ev, -np.ones(3), np.ones(3), seed=5, options=replace(FEAS, population=30),
            callback=lambda g, P, F, Fp: finite_counts.append(np.isfinite(F + Fp).sum()))
        assert np.isfinite(res.f) and res.feasible and res.x[0] <= 0 and res.x[1] <= 0.8
        assert all(b >= a for a, b in zip(finite_counts, finite_counts[1:]))

        all_nan = lambda X: (np.full(len(X), np.nan), np.full(len(X), np.nan))
        for mode in ("penalty", "feasibility"):
            res = de30(all_nan, -np.ones(2), np.ones(2), seed=0,
                                         options=DEOptions(mode=mode, population=10,
                                                           max_generations=5))
            assert res.stop_reason == "max_generations" and not res.feasible
            assert res.fp == np.inf

        # penalty mode: NaN penalties must not stop the search as "feasible"
        pen = lambda X: (np.zeros(len(X)), np.where(X[:, 0] > 0, np.nan, 1.0 + X[:, 1] ** 2))
        res = de30(pen, -np.ones(2), np.ones(2), seed=0,
                                     options=DEOptions(population=10, max_generations=20))
        assert res.stop_reason == "max_generations" and res.x[0] <= 0


def slow_never_feasible(X):
    time.sleep(0.005)
    return np.zeros(len(X)), np.ones(len(X))


def test_max_time_stop():
    res = de30(slow_never_feasible, -np.ones(2), np.ones(2), seed=0,
                                 options=DEOptions(population=10),
                                 budget=Budget.within(seconds=1.0, name="max_time"))
    # no wall-clock assertion (the DE stops short of the deadline when its next generation
    # would pass it, and a cold process's first batch may take a good part of a second):
    # the stop reason says the clock stopped it, after whole generations
    assert res.stop_reason == "max_time" and res.generations >= 1
    assert res.nfev == 10 * (res.generations + 1)


def test_deadline_stop():
    res = de30(slow_never_feasible, -np.ones(2), np.ones(2), seed=0,
                                 options=DEOptions(population=10),
                                 budget=Budget(deadline=time.perf_counter() + 0.05))
    assert res.stop_reason == "deadline" and res.generations >= 1
    # composed budgets: an earlier deadline wins over a later stage limit (max_time)
    res = de30(slow_never_feasible, -np.ones(2), np.ones(2), seed=0,
                                 options=DEOptions(population=10),
                                 budget=Budget.within(seconds=30.0, name="max_time")
                                 & Budget(deadline=time.perf_counter() + 0.05))
    assert res.stop_reason == "deadline" and res.elapsed < 2.0


@pytest.mark.parametrize("limit, generations", [(55, 4), (5, 0)],
                         ids=["stops-before-the-generation-that-would-exceed",
                              "below-the-population-the-initial-one-is-still-evaluated"])
def test_max_evaluations_stop(limit, generations):
    rec = Recorder(lambda X: (np.zeros(len(X)), np.ones(len(X))))
    res = differential_evolution(rec, -np.ones(2), np.ones(2), seed=0,
                                 options=DEOptions(population=10),
                                 budget=Budget(max_evaluations=limit))
    assert res.stop_reason == "max_evaluations"
    assert res.generations == generations and res.nfev == 10 * (generations + 1)
    assert len(rec.batches) == generations + 1


# ------------------------------------------------------------------ validation, speed
@pytest.mark.parametrize("kwargs, match", [
    (dict(options=DEOptions(population=3)), "population"),
    (dict(options=DEOptions(crossover=1.2)), "crossover"),
    (dict(options=DEOptions(crossover=-0.1)), "crossover"),
    (dict(options=DEOptions(weight=0.0)), "weight"),
    (dict(options=DEOptions(mode="bogus")), "mode"),
    (dict(options=DEOptions()), "budget"),        # penalty mode, no limit at all
    (dict(lower=[0.0, 1.5]), "lower"),                           # lower[1] > upper[1]
    (dict(lower=[0.0, 0.0, 0.0]), "lower"),                      # length mismatch
    (dict(x0=[0.5]), "x0"),
    (dict(x0=[0.5, 1.5]), "x0"),
])
def test_validation_errors(kwargs, match):
    args = dict(lower=[0.0, 0.0], upper=[1.0, 1.0], x0=None)
    args.update({k: kwargs[k] for k in ("lower", "x0") if k in kwargs})
    with pytest.raises(ValueError, match=match):
        differential_evolution(unconstrained(sphere), args["lower"], args["upper"], args["x0"],
                               options=kwargs.get("options", DEOptions(max_generations=50)),
                               budget=kwargs.get("budget"))


def test_equal_bounds_fix_a_component_exactly():
    """A replan pins its start accelerations by equal bounds: every member keeps them."""
    seen = []

    def ev(X):
        seen.append(X.copy())
        return sphere(X), np.zeros(len(X))
    lo, hi = np.array([-1.0, 0.3, -1.0]), np.array([1.0, 0.3, 1.0])
    res = de30(ev, lo, hi, seed=3, options=replace(FEAS, max_generations=20))
    members = np.vstack(seen)
    assert np.all(members[:, 1] == 0.3) and res.x[1] == 0.3
    assert members[:, 0].std() > 0.1  # the free components do move


def test_generation_overhead_under_one_millisecond():
    ev = lambda X: (X[:, 0], np.zeros(len(X)))       # negligible evaluation cost
    opts = replace(FEAS, max_generations=500, f_tol=0, x_tol=0)
    de30(ev, np.zeros(7), np.ones(7), seed=0, options=opts)  # warm-up
    res = de30(ev, np.zeros(7), np.ones(7), seed=0, options=opts)
    assert res.generations == 500 and res.elapsed / 500 < 1e-3


def _numpy_trials(rng, pop, lower, upper, G, CR):
    """The trial step written with numpy calls (the reference the compiled one replaced)."""
    H, D = pop.shape
    excl = np.arange(H)[:, None]
    for k in range(3):
        r = rng.integers(0, H - 1 - k, size=H)
        for e in np.sort(excl, axis=1).T:
            r += r >= e
        excl = np.column_stack((excl, r))
    r = excl[:, 1:]
    start = rng.integers(0, D, size=H)
    run = 1 + np.cumprod(rng.random((H, D - 1)) < CR, axis=1).sum(axis=1)
    mask = (np.arange(D) - start[:, None]) % D < run[:, None]
    trial = np.where(mask, pop[r[:, 0]] + G * (pop[r[:, 1]] - pop[r[:, 2]]), pop)
    rows, cols = np.nonzero((trial < lower) | (trial > upper))
    if rows.size:
        trial[rows, cols] = lower[cols] + rng.random(rows.size) * (upper - lower)[cols]
    return trial


def test_the_compiled_trial_step_draws_what_numpy_draws():
    """Same seed, same trials and the same generator state after, bit for bit: numba draws
    from a numpy Generator in numpy's order (oracle: the step in numpy calls)."""
    from idto_study.runners.backends.differential_evolution import trials
    for seed in range(60):
        rng = np.random.default_rng(seed)
        H, D = int(rng.integers(4, 80)), int(rng.integers(2, 9))
        lo, hi = -rng.random(D), rng.random(D)
        hi[0] = lo[0] if seed % 5 == 0 else hi[0]  # a fixed component
        pop = lo + rng.random((H, D)) * (hi - lo)
        a, b = np.random.default_rng(seed + 100), np.random.default_rng(seed + 100)
        for _ in range(3):
            G, CR = 0.5 + seed % 3 * 0.5, 0.3
            np.testing.assert_array_equal(trials(a, pop, lo, hi, G, CR),
                                          _numpy_trials(b, pop, lo, hi, G, CR))
        assert a.random() == b.random()
