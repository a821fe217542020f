"""Building the scenario suite's data: which draws enter it, their twins, their best known.

``python -m idto_study.suite_build --out DIR`` (a maintainer's command;
the packaged result is ``study/data/suite-scenarios.toml`` and ``suite-optima.json``):

1. Draws ``0, 1, 2, ...`` of :data:`SUITE_SEED` (:func:`formulations.scenario_suite.draw`)
   are searched two at a time, one process each.
2. A draw's best known is found by the documented multistart of
   :mod:`runners.studies.optimum_search` at the budget :data:`BUDGET` (8 LHS starts for
   each of scipy SLSQP and Ipopt twice, one DE, the 3 best polished up to 3 rounds) and
   certified as the packaged optima are: feasible under the judge, dense-feasible on
   2000 points of its path, and no polisher finding better anywhere on it. At this
   budget the search gives the packaged Exp 1 and Exp 3 optima to 1e-9 relative. A best
   the certificate refuses is polished again; one that fails on the 2000 points by
   micrometres is searched again with the constraints further inside
   (:data:`RETRY_MARGINS`).
3. A draw enters the suite when its best known is certified (that certificate is the
   check that the scenario has a dense-feasible design) and so is that of its replan
   twin (:func:`formulations.scenario_suite.twin_sphere` on the best path). Every other
   draw is rejected, and the file records why.
4. The suite is the first :data:`SUITE_SIZE` accepted draws in draw order.

The seed was chosen once, before any run of the suite, and no preset is tuned on it.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.problem import Problem, ProblemFile
from idto_study.formulations.quality import Optimum, ReferenceOptima
from idto_study.formulations.scenario_suite import GENERATOR_VERSION, draw, twin_sphere

#: The suite's seed: the date it was chosen (2026-12-25), written down before any run.
SUITE_SEED = 20261225
SUITE_SIZE = 30
#: The paper's scenarios given a drawn twin (Exp 2's twin is the paper's own: Exp 3, as Exp 4).
PAPER_TWINS = (1, 3)
#: The best-known search per scenario (keywords of :func:`find_optimum`).
BUDGET = dict(starts=8, de_seeds=1, polish_top=3, max_rounds=3)
#: Polish rounds of a second attempt at a best the first certificate refuses.
RETRY_ROUNDS = 10
#: Margins below zeta_C of the searches after a best that fails between the nodes.
RETRY_MARGINS = (1e-5, 1e-4)
#: Hard limit of one draw's two searches [s]: a draw over it is rejected.
DRAW_LIMIT = 600.0


def suite_problem(problem_file: ProblemFile, scenario: Any) -> Problem:
    """The suite's problem of a scenario: the problem file's with the fuel objective."""
    base = problem_file.problem(next(iter(problem_file.scenarios)))
    return replace(base, scenario=scenario).with_model(objective="fuel")


def _attempt(problem: Problem) -> Optimum:
    from idto_study.runners.studies.optimum_search import (
        Candidate,
        find_optimum,
        polish_and_certify,
    )
    opt = find_optimum(problem, **BUDGET)
    if not opt.certified:
        opt = polish_and_certify(problem, [Candidate(np.asarray(opt.design), opt.objective,
                                                     "the multistart's best")],
                                 f"{opt.found_by}; not certified, polished again",
                                 polish_top=1, max_rounds=RETRY_ROUNDS)
    return opt


def _best(problem: Problem) -> tuple[Optimum | None, str]:
    """The certified best known of ``problem``, or None and why not.

    A best the first certificate refuses is polished again for up to
    :data:`RETRY_ROUNDS` rounds. One that still fails on the 2000 points (by micrometres:
    the padded judge's optimum grazing a sphere between its nodes) is searched again
    with the constraints further inside, at each margin of :data:`RETRY_MARGINS`.
    """
    from idto_study.runners.studies.optimum_search import judge_margin
    why = ""
    for margin in (None, *RETRY_MARGINS):
        try:
            if margin is None:
                opt = _attempt(problem)
            else:
                with judge_margin(margin):
                    opt = _attempt(problem)
        except RuntimeError as exc:  # no feasible design found
            return None, str(exc)
        if opt.certified:
            return opt, ""
        c = opt.certification
        why = (f"not certified (dense-feasible {c.get('feasible')}, a polisher improves by "
               f"{c.get('max_improvement', float('nan')):.2e})")
        if c.get("feasible"):  # it holds on the points: a polisher still improves on it
            break
    return None, why


def build_draw(problem_file: ProblemFile, index: int, seed: int = SUITE_SEED) -> dict[str, Any]:
    """One draw: its scenario, twin and best known, or why it is rejected. A negative
    ``index`` is the paper's Exp ``-index`` (its twin is drawn as a draw's is)."""
    t0 = time.perf_counter()
    scen = (problem_file.scenarios[f"exp{-index}"] if index < 0
            else draw(seed, index, problem_file.limits.sphere_margin))
    out: dict[str, Any] = dict(index=index, name=scen.name, scenario=asdict(scen))
    prob = suite_problem(problem_file, scen)
    opt, why = _best(prob)
    if opt is None:
        return {**out, "accepted": False, "reason": why, "seconds": time.perf_counter() - t0}
    path = TrajectoryModel(prob).trajectory(opt.design).r
    twin = twin_sphere(scen, path, seed, index)
    opt_twin, why = _best(suite_problem(problem_file, twin))
    out.update(twin=asdict(twin), optima=[asdict(opt)] + ([asdict(opt_twin)] if opt_twin else []))
    if opt_twin is None:
        return {**out, "accepted": False, "reason": f"twin: {why}",
                "seconds": time.perf_counter() - t0}
    return {**out, "accepted": True, "reason": "", "seconds": time.perf_counter() - t0}


def _job(args: tuple[Path, int, int]) -> dict[str, Any]:
    from idto_study.problem_file import load_problem
    return build_draw(load_problem(args[0]), args[1], args[2])


def build(problem_path: Path, size: int = SUITE_SIZE, seed: int = SUITE_SEED,
          workers: int = 2, log=print, cache: Path | None = None) -> list[dict[str, Any]]:
    """Search draws until ``size`` are accepted; every draw's outcome, in draw order."""
    done: dict[int, dict[str, Any]] = {}
    if cache is not None and cache.exists():  # a resumed build: the draws already made
        for line in cache.read_text().splitlines():
            d = json.loads(line)
            done[d["index"]] = d
    ctx = mp.get_context("spawn")
    while (accepted := sum(d["accepted"] for i, d in done.items() if i >= 0)) < size:
        nxt = max([i for i in done if i >= 0], default=-1) + 1
        holes = [i for i in range(nxt) if i not in done]  # a resumed build's missing draws
        batch = holes + list(range(nxt, nxt + max(workers, size - accepted) - len(holes)))
        with ctx.Pool(workers) as pool:
            pending = {i: pool.apply_async(_job, ((problem_path, i, seed),)) for i in batch}
            for i, res in pending.items():
                try:
                    done[i] = res.get(DRAW_LIMIT)
                except mp.TimeoutError:
                    done[i] = dict(index=i, accepted=False, reason=f"over {DRAW_LIMIT:g} s")
                if cache is not None:
                    with cache.open("a") as f:
                        f.write(json.dumps(done[i]) + "\n")
                log(f"draw {i}: {'accepted' if done[i]['accepted'] else 'rejected: ' + done[i]['reason']}"
                    f" ({done[i].get('seconds', DRAW_LIMIT):.0f} s)")
    order = sorted(i for i in done if i >= 0)
    out, n = [], 0
    for i in order:  # the first `size` accepted draws and every rejection before the last
        if n >= size:
            break
        out.append(done[i])
        n += done[i]["accepted"]
    return out


def _toml_point(p: Any) -> str:
    return "[" + ", ".join(repr(float(v)) for v in p) + "]"


def _toml_scenario(s: dict[str, Any]) -> list[str]:
    lines = [f"[scenarios.{s['name']}]", f"start = {_toml_point(s['start'])}",
             f"end = {_toml_point(s['end'])}", "spheres = ["]
    lines += [f"    {{ centre = {_toml_point(o['centre'])}, radius = {float(o['radius'])!r} }},"
              for o in s["spheres"]]
    return lines + ["]", ""]


def write(draws: list[dict[str, Any]], out: Path, seed: int = SUITE_SEED) -> None:
    """``suite-scenarios.toml`` (the accepted scenarios and twins, and every rejection)
    and ``suite-optima.json`` (their best known) in ``out``; an existing file is refused."""
    toml, optima = out / "suite-scenarios.toml", out / "suite-optima.json"
    for f in (toml, optima):
        if f.exists():
            raise SystemExit(f"{f}: exists -- fix: give an empty --out folder")
    out.mkdir(parents=True, exist_ok=True)
    paper = [d for d in draws if d["index"] < 0]
    draws = [d for d in draws if d["index"] >= 0]
    rejected = [d for d in draws if not d["accepted"]]
    lines = ["# The scenario suite (formulations/scenario_suite.py; written by",
             "# study/suite_build.py; do not edit by hand).",
             f"# Seed {seed}, generator version {GENERATOR_VERSION}: {len(draws)} draws, "
             f"{len(draws) - len(rejected)} accepted, {len(rejected)} rejected.",
             f"# Best-known search per scenario: {json.dumps(BUDGET)}; certified on 2000 points.",
             "", "[suite]", f"seed = {seed}", f'generator_version = "{GENERATOR_VERSION}"',
             f"draws = {len(draws)}", "rejected = ["]
    lines += [f'    {{ index = {d["index"]}, reason = {json.dumps(d["reason"])} }},' for d in rejected]
    lines += ["]", f"paper_twins = {json.dumps([d['twin']['name'] for d in paper if d['accepted']])}",
              "paper_rejected = ["]
    lines += [f'    {{ scenario = "exp{-d["index"]}", reason = {json.dumps(d["reason"])} }},'
              for d in paper if not d["accepted"]]
    lines += ["]", ""]
    ref = ReferenceOptima(optima)
    for d in draws + paper:
        if d["accepted"]:
            # a paper scenario keeps its packaged optimum: only its twin is written here
            lines += ([] if d["index"] < 0 else _toml_scenario(d["scenario"])) + _toml_scenario(d["twin"])
            for o in d["optima"][d["index"] < 0:]:
                ref.put(Optimum(**o))
    toml.write_text("\n".join(lines))
    ref.save()


def main(argv: list[str] | None = None) -> int:
    from idto_study.problem_file import DEFAULT_PROBLEM_FILE
    ap = argparse.ArgumentParser(prog="suite_build", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the two files")
    ap.add_argument("--size", type=int, default=SUITE_SIZE)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    cache = args.out / "draws.jsonl"  # resumable: a killed build keeps its draws
    draws = build(DEFAULT_PROBLEM_FILE, args.size, workers=args.workers, cache=cache,
                  log=lambda s: print(s, flush=True))
    with mp.get_context("spawn").Pool(args.workers) as pool:  # the paper's Exp 1 and 3 twins
        draws += pool.map(_job, [(DEFAULT_PROBLEM_FILE, -k, SUITE_SEED) for k in PAPER_TWINS])
    write(draws, args.out)
    made = [d for d in draws if d["index"] >= 0]
    print(f"{sum(d['accepted'] for d in made)} accepted of {len(made)} draws (and "
          f"{len(draws) - len(made)} twins of the paper's) in {time.perf_counter() - t0:.0f} s "
          f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
