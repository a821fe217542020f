"""Finding and certifying reference optima (``idto-study optima``).

The search, per problem (scenario x objective x N):

1. **Multistart.** scipy SLSQP at a tight tolerance (``ftol = 1e-12``) and Ipopt at
   tight tolerances with the adaptive and the monotone barrier update
   (:data:`MULTISTART`, 3000 evaluations each) from ``starts``
   Latin-hypercube designs drawn with :data:`OPTIMA_LHS_SEED` (not the studies' seed,
   so the reference does not depend on the starts the studies use), and our DE
   (feasibility-first, 300 generations, spread stops off) from three seeds. SLSQP is
   fast on the smooth fuel objective but rarely feasible on Eq. 2 as printed, where
   Ipopt is the one that finds the long flights.
2. **Polish.** The ``polish_top`` best distinct designs (more than 1e-3 apart) go
   through rounds of every polisher of :data:`POLISHERS`; a round keeps the best
   feasible result. Rounds repeat until one improves the incumbent by at most
   :data:`~formulations.quality.IMPROVEMENT_TOL` (relative), at most ``max_rounds`` times.
3. **Certification.** From the final design every polisher runs once more; the optimum
   is *certified* when it is feasible under the judge (max-aggregated C_j <= zeta_C, in
   bounds), feasible on :data:`DENSE_SAMPLES` points of its path
   (:func:`formulations.audit.audit`), and no polisher sees a feasible design better
   by more than 1e-7 relative anywhere on its path (:func:`shifted_solve`: not only where
   it stops, so the verdict does not hang on whether a polisher ends in a numerical error,
   which on Eq. 2 depends on the CPU's last bits).

The judge of a reference is the problem with its sampled constraints padded by their
sample spacing (:func:`judged`, ``padding = "spacing"``): a design feasible at the nodes
alone can cut into a sphere between them (the references of before did, by 2.6-7.5 mm),
so the reference is the best design that holds between the nodes too. A run judged at
the nodes alone may therefore come out slightly below it (a negative gap).

Every solve here sees the program's constraints shifted to ``c(x) <= zeta_C - 1e-6``,
so the reference is the best design feasible *under the judge* (formulation) with a
small margin, and the feasibility judgement itself is unchanged. Solves go through the
same :func:`runners.backends.solve.solve` as the study (counted, budgeted, judged).
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import math
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.stats import qmc

from idto_study.formulations.audit import DENSE_SAMPLES, audit
from idto_study.formulations.conditioning import objective_rounding_bound
from idto_study.formulations.model import Evaluation, TrajectoryModel
from idto_study.formulations.problem import Problem, ProblemFile, problem_key
from idto_study.formulations.quality import IMPROVEMENT_TOL, Optimum, ReferenceOptima, gap
from idto_study.runners.backends.base import get_backend
from idto_study.runners.backends.solve import program_for, solve
from idto_study.runners.engine.codec import to_jsonable
from idto_study.runners.engine.executors import Task
from idto_study.runners.engine.loop import TaskKind, run_tasks, session
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.identity import digest

OPTIMA_LHS_SEED = 1
#: Margin below zeta_C of the shifted constraints (keeps tight-solver round-off inside the judge).
JUDGE_MARGIN = 1e-6
_TIGHT_SLSQP = {"ftol": 1e-12, "maxiter": 3000}
_TIGHT_IPOPT = {"tol": 1e-8, "dual_inf_tol": 1e-8, "constr_viol_tol": 1e-8,
                "compl_inf_tol": 1e-8, "acceptable_tol": 1e-6, "acceptable_iter": 5,
                "max_iter": 3000, "mu_strategy": "adaptive"}
#: The multistart solvers: (label, backend, settings, evaluation budget). Ipopt's
#: monotone barrier explores Eq. 2's long, gliding flights further than the adaptive one.
MULTISTART: tuple[tuple[str, str, dict[str, Any], int], ...] = (
    ("scipy-slsqp", "scipy-slsqp", _TIGHT_SLSQP, 20000),
    ("ipopt-adaptive", "ipopt", _TIGHT_IPOPT, 3000),
    ("ipopt-monotone", "ipopt", {**_TIGHT_IPOPT, "mu_strategy": "monotone"}, 3000),
)

#: Polishers: name -> (backend, settings, aggregation of the program it solves).
POLISHERS: dict[str, tuple[str, dict[str, Any], str]] = {
    "scipy-slsqp/max": ("scipy-slsqp", {"ftol": 1e-15, "maxiter": 3000}, "max"),
    "scipy-slsqp/nodes": ("scipy-slsqp", {"ftol": 1e-15, "maxiter": 3000}, "nodes"),
    "nlopt-slsqp/max": ("nlopt-slsqp", {"max_eval": 5000, "constraint_tol": 1e-10,
                                        "xtol_abs": 1e-12, "xtol_rel": 1e-12}, "max"),
    "ipopt/max": ("ipopt", {"tol": 1e-10, "dual_inf_tol": 1e-10, "constr_viol_tol": 1e-10,
                            "compl_inf_tol": 1e-10, "max_iter": 3000,
                            "mu_strategy": "adaptive"}, "max"),
}
_POLISH_BUDGET = 5000  # evaluations per polishing solve
_SEARCH_TIME = 300.0  # [s] the wall-clock limit of one search solve


def judged(problem: Problem) -> Problem:
    """The problem a reference is searched, polished and certified on: its constraints
    padded by their sample spacing (same key, same objective)."""
    return problem if problem.model.padding == "spacing" else problem.with_model(padding="spacing")


class ShiftedModel:
    """A model whose program constraints are ``c(x) - shift`` (the judge is unchanged).

    A thin view of one :class:`~formulations.model.TrajectoryModel`: the equations are
    not repeated, only the constraint vector handed to the solver is offset.
    """

    def __init__(self, model: TrajectoryModel, shift: float) -> None:
        self._model = model
        self.shift = float(shift)
        self.lower, self.upper = model.lower, model.upper
        self.constraint_names = model.constraint_names
        self.program_constraint_names = model.program_constraint_names

    def evaluate(self, designs: np.ndarray, grad: bool = False) -> Evaluation:
        ev = self._model.evaluate(designs, grad)
        return Evaluation(ev.objective, ev.constraints - self.shift, ev.c_max,
                          ev.d_objective, ev.d_constraints)

    def penalty(self, c_max: np.ndarray) -> np.ndarray:
        return self._model.penalty(c_max)

    def feasible(self, designs: np.ndarray, c_max: np.ndarray) -> np.ndarray:
        return self._model.feasible(designs, c_max)


@dataclass
class Candidate:
    x: np.ndarray
    objective: float
    source: str


def _shifted(problem: Problem, aggregation: str) -> ShiftedModel:
    p = problem.with_model(aggregation=aggregation)
    return ShiftedModel(TrajectoryModel(p), p.model.feasibility_tol - JUDGE_MARGIN)


@contextlib.contextmanager
def judge_margin(margin: float):
    """Search, polish and certify with the constraints at ``zeta_C - margin`` inside the
    block (the scenario suite's second attempt at a best that fails between the nodes by
    micrometres at the default :data:`JUDGE_MARGIN`); the judge itself is unchanged."""
    global JUDGE_MARGIN
    old, JUDGE_MARGIN = JUDGE_MARGIN, float(margin)
    try:
        yield
    finally:
        JUDGE_MARGIN = old


def shifted_solve(problem: Problem, backend: str, settings: dict[str, Any], x0: np.ndarray,
                  aggregation: str = "max", seed: int | None = None,
                  max_evaluations: int = _POLISH_BUDGET) -> Candidate | None:
    """One solve of the shifted program (counted, budgeted): the best feasible design it
    *saw* (None: it saw none), wherever the solver ended.

    A search asks what lies within a solver's reach, not whether the solver ended well:
    on Eq. 2 as printed the optimum sits at the edge of the log's domain, where a polisher
    often ends in a numerical error after passing better feasible designs, and whether it
    does depends on the CPU's last bits. Counting only its end let such designs go unseen
    (the Eq. 2 references of before were improved by 3e-5 to 1e-4 this way).
    """
    pp = program_for(_shifted(problem, aggregation))
    solve(pp, backend, x0=x0, seed=seed, settings=settings, max_evaluations=max_evaluations,
          max_time=_SEARCH_TIME, trace=False)
    best = pp.evaluator.best
    if not (best.feasible and best.x is not None and np.isfinite(best.objective)):
        return None
    return Candidate(np.asarray(best.x, float), float(best.objective), backend)


def _distinct(cands: list[Candidate], k: int) -> list[Candidate]:
    out: list[Candidate] = []
    for c in sorted(cands, key=lambda c: c.objective):
        if all(np.linalg.norm(c.x - o.x) > 1e-3 for o in out):
            out.append(c)
        if len(out) == k:
            break
    return out


def polish_round(problem: Problem, x: np.ndarray) -> dict[str, tuple[float, np.ndarray | None]]:
    """(objective, design) reached by every polisher from ``x`` (NaN, None: nothing feasible)."""
    out = {}
    for name, (backend, settings, agg) in POLISHERS.items():
        c = shifted_solve(problem, backend, settings, x, agg)
        out[name] = (c.objective, c.x) if c is not None else (np.nan, None)
    return out


def certify(problem: Problem, design: np.ndarray) -> dict[str, Any]:
    """Run every polisher once from ``design``; report its objective and the improvements.

    Returns
    -------
    dict
        ``objective`` and ``max_constraint`` of ``design`` (judge), ``feasible``,
        ``improvement`` (polisher -> relative improvement, positive = better than
        ``design``), ``max_improvement`` and ``certified``.
    """
    problem = judged(problem)
    model = TrajectoryModel(problem)
    x = np.asarray(design, float)
    ev = model.evaluate(x)
    f0 = float(ev.objective[0])
    dense = audit(problem, x, DENSE_SAMPLES)
    feasible = bool(model.feasible(x, ev.c_max)[0]) and dense["feasible"]
    improvement = {}
    for name, (f, _x) in polish_round(problem, x).items():
        improvement[name] = float(-gap(f, f0)) if np.isfinite(f) else float("nan")
    finite = [v for v in improvement.values() if np.isfinite(v)]
    best = max(finite) if finite else float("nan")
    return dict(objective=f0, max_constraint=float(ev.c_max.max()), feasible=feasible,
                dense_samples=DENSE_SAMPLES, dense_max_violation=dense["max_violation"],
                improvement=improvement, max_improvement=best,
                certified=bool(feasible and finite and best <= IMPROVEMENT_TOL))


def known_candidates(problem: Problem, known: Sequence[Optimum]) -> list[Candidate]:
    """The designs of ``known`` that the judge accepts for ``problem``, with its objective."""
    problem = judged(problem)
    model = TrajectoryModel(problem)
    out = []
    for k in known:
        x = np.asarray(k.design, float)
        ev = model.evaluate(x)
        if bool(model.feasible(x, ev.c_max)[0]):
            own = "the previous reference" if k.key == problem_key(problem) else \
                f"the {k.scenario} reference"
            out.append(Candidate(x, float(ev.objective[0]), own))
    return out


def find_optimum(problem: Problem, *, starts: int = 100, de_seeds: int = 3,
                 polish_top: int = 5, max_rounds: int = 6,
                 known: Sequence[Optimum] = (),
                 log: Callable[[str], None] = lambda s: None,
                 store: ResultStore | None = None, workers: int = 1,
                 executor: str = "inline", progress: bool = False) -> Optimum:
    """The best known design of ``problem`` by the documented multistart (module doc).

    The multistart's solves are tasks of the one engine (:data:`SEARCH`): with a
    ``store`` they are kept there, so an interrupted search resumes and ``workers``
    processes share it; without one they run in a temporary store. ``known`` designs (the
    current reference, e.g. one adopted from a study run, and the references of the other
    scenarios with the same objective and N) join the candidates when the judge accepts
    them for this problem, so a re-run never loses a better design found some other way.
    This matters on Eq. 2 as printed: Exp 3 adds a sphere to Exp 2, so every Exp 3
    design is an Exp 2 candidate.
    """
    t0 = time.perf_counter()
    problem = judged(problem)
    tasks = search_tasks(problem, starts, de_seeds)
    records = run_search(tasks, store, workers=workers, executor=executor, progress=progress)
    cands: list[Candidate] = []
    counts: dict[str, int] = {}
    for t in tasks:
        r = records[search_key(t)]
        if r.get("success"):
            cands.append(Candidate(np.asarray(r["x"], float), float(r["objective"]), t["source"]))
        if t["label"] != "de":
            counts[t["label"]] = counts.get(t["label"], 0) + bool(r.get("success"))
    n_multi = sum(counts.values())
    log("  multistart: feasible from " + ", ".join(f"{n}/{starts} {k}" for k, n in counts.items())
        + f" starts, {len(cands) - n_multi}/{de_seeds} DE runs "
        f"({time.perf_counter() - t0:.1f} s)")
    accepted = known_candidates(problem, known)
    cands += accepted
    # A known design the judge rejects (a reference of before padding) is still a start.
    cands += [Candidate(np.asarray(k.design, float), math.inf, f"the {k.scenario} reference "
                        "(a start)") for k in known
              if not any(np.array_equal(np.asarray(k.design, float), c.x) for c in accepted)]
    found_by = (f"scipy-slsqp (ftol 1e-12) and ipopt (tol 1e-8, adaptive and monotone) "
                f"from {starts} LHS starts (seed {OPTIMA_LHS_SEED}) and DE (300 "
                f"generations) from {de_seeds} seeds, plus the known references the judge "
                f"accepts")
    return polish_and_certify(problem, cands, found_by, polish_top, max_rounds, t0, log)


# ----------------------------------------------------------------- the multistart as tasks
#: Version of what a search task computes: part of its identity in a store.
SEARCH_VERSION = "2"  # 2: a solve gives the best feasible design it saw
_DE_SEARCH = {"max_generations": 300, "f_tol": 0.0, "x_tol": 0.0}


def search_tasks(problem: Problem, starts: int, de_seeds: int) -> list[Task]:
    """The multistart's solves, in the order their candidates are collected."""
    model = TrajectoryModel(problem)
    unit = qmc.LatinHypercube(d=len(model.lower), seed=OPTIMA_LHS_SEED).random(starts)
    lhs = qmc.scale(unit, model.lower, model.upper)
    tasks = [dict(problem=problem, label=label, backend=backend, settings=settings,
                  budget=budget, x0=x0, seed=None, start_index=i, source=f"{label} multistart")
             for label, backend, settings, budget in MULTISTART for i, x0 in enumerate(lhs)]
    return tasks + [dict(problem=problem, label="de", backend="de", settings=_DE_SEARCH,
                         budget=10**6, x0=lhs[s], seed=s, start_index=s, source="de")
                    for s in range(de_seeds)]


def search_key(task: Task) -> str:
    return f"optima/{problem_key(task['problem'])}/{task['label']}/{task['start_index']}"


def search_task(task: Task, progress: Callable | None = None) -> dict[str, Any]:
    """One multistart solve in a worker; always returns a record (a fault is no candidate)."""
    try:
        c = shifted_solve(task["problem"], task["backend"], task["settings"], np.asarray(task["x0"]),
                   seed=task["seed"], max_evaluations=task["budget"])
        rec = dict(success=c is not None, status="solved",
                   x=None if c is None else c.x, objective=None if c is None else c.objective)
    except Exception as exc:  # noqa: BLE001 -- a crashed solve is a failed task, not a crash
        rec = dict(success=False, status="crashed", message=f"{type(exc).__name__}: {exc}")
    return dict(key=search_key(task), task=task, record=rec)


def _search_failed(status: str) -> Callable[..., dict[str, Any]]:
    """A killed or lost search solve: no candidate (the engine stores it as any record)."""
    return lambda task, *_: dict(key=search_key(task), task=task,
                                 record=dict(success=False, status=status))


#: The multistart solves as a task kind of the engine (300 s each, as the solve's own limit).
SEARCH = TaskKind("solve", search_task, search_key, lambda t: _SEARCH_TIME,
                  _search_failed("killed"), _search_failed("lost"),
                  lambda t: dict(study="optima", experiment=t["problem"].scenario.name,
                                 configuration=t["label"], start_index=t["start_index"]))


def _search_identity(task: Task) -> tuple[str, str, dict[str, Any]]:
    doc = to_jsonable(dict(problem=asdict(task["problem"]), backend=task["backend"],
                           settings=task["settings"], budget=task["budget"],
                           solver=get_backend(task["backend"]).solver_version(task["settings"]),
                           search_version=SEARCH_VERSION, lhs_seed=OPTIMA_LHS_SEED,
                           judge_margin=JUDGE_MARGIN))
    config = digest(doc)
    return digest(dict(config=config, x0=to_jsonable(task["x0"]), seed=task["seed"])), config, doc


def run_search(tasks: list[Task], store: ResultStore | None = None, *, workers: int = 1,
               executor: str = "inline", progress: bool = False) -> dict[str, dict[str, Any]]:
    """Run the search tasks on the engine; ``key -> record`` of every task. A stored task
    whose inputs changed is run again (the store is the search's cache, not a result)."""
    with contextlib.ExitStack() as stack:
        if store is None:
            folder = stack.enter_context(tempfile.TemporaryDirectory(prefix="idto-optima-"))
            store = stack.enter_context(ResultStore(Path(folder) / "search.sqlite"))
        ids = {search_key(t): _search_identity(t) for t in tasks}
        stored = store.identities()
        stale = {k for k, (ih, _, _) in ids.items() if k in stored and stored[k][0] != ih}
        todo = sum(k not in stored or k in stale for k in ids)
        with session(SEARCH, store, executor, todo, workers, tasks[0]["problem"],
                     lambda w: dict(kind="optima search", workers=w), total=len(tasks),
                     progress=progress) as run:
            run_tasks(SEARCH, tasks, store, run.executor, identities=ids, rerun=stale,
                      summary=run.summary, claims=run.claims, bar=run.bar)
        return {k: store.get(k) for k in ids}


def improve(problem: Problem, known: Sequence[Optimum], *, polish_top: int = 5,
            max_rounds: int = 6, log: Callable[[str], None] = lambda s: None) -> Optimum:
    """Polish and certify only the ``known`` designs the judge accepts for ``problem``
    (``idto-study optima --starts 0``): a cheap update after another scenario's or a
    study's design turned out better."""
    return polish_and_certify(problem, known_candidates(problem, known),
                               "the known references the judge accepts (no multistart)",
                               polish_top, max_rounds, time.perf_counter(), log)


def polish_and_certify(problem: Problem, cands: list[Candidate], searched: str,
                       polish_top: int = 5, max_rounds: int = 6, t0: float | None = None,
                       log: Callable[[str], None] = lambda s: None) -> Optimum:
    """Polish the best distinct ``cands`` in rounds, certify the best, and describe it.

    ``searched`` says where the candidates came from (it opens ``found_by``).
    """
    t0 = time.perf_counter() if t0 is None else t0
    problem = judged(problem)
    if not cands:
        raise RuntimeError(f"{problem.scenario.name}: no feasible design found")
    model = TrajectoryModel(problem)
    best: Candidate | None = None
    for cand in _distinct(cands, polish_top):
        x, f = cand.x, cand.objective
        ev0 = model.evaluate(x)
        if not model.feasible(x, ev0.c_max)[0]:  # a start only (e.g. a reference of before
            f = math.inf                         # padding): any feasible polish replaces it
        for _ in range(max_rounds):
            results = polish_round(problem, x)
            fin = [(fv, xv) for fv, xv in results.values() if np.isfinite(fv)]
            if not fin:
                break
            f_new, x_new = min(fin, key=lambda t: t[0])
            improved = math.inf if math.isinf(f) else -gap(f_new, f)
            if f_new < f:
                x, f = x_new, f_new
            if not improved > IMPROVEMENT_TOL:
                break
        if math.isfinite(f) and (best is None or f < best.objective):
            best = Candidate(x, f, cand.source)
    if best is None:
        raise RuntimeError(f"{problem.scenario.name}: no polish of the candidates is feasible")
    cert = certify(problem, best.x)
    ev = model.evaluate(best.x)
    log(f"  best F* = {best.objective:.10g} at t_f = {best.x[6]:.4f} s "
        f"(from {best.source}); certification: max improvement "
        f"{cert['max_improvement']:.2e}, certified {cert['certified']} "
        f"({time.perf_counter() - t0:.1f} s)")
    found_by = (f"{searched}; the {polish_top} best distinct designs polished by "
                f"{', '.join(POLISHERS)} (up to {max_rounds} rounds); the best came from "
                f"{best.source}; constraints solved as c <= zeta_C - {JUDGE_MARGIN:g}")
    return Optimum(
        key=problem_key(problem), scenario=problem.scenario.name,
        objective_name=problem.model.objective, n_nodes=problem.model.n_nodes,
        objective=float(ev.objective[0]), design=[float(v) for v in best.x],
        max_constraint=float(ev.c_max.max()),
        constraints=dict(zip(model.constraint_names, map(float, ev.c_max[0]))),
        found_by=found_by, certification={**cert, "seconds": time.perf_counter() - t0},
        certified=cert["certified"], commit=_commit(),
        date=_dt.date.today().isoformat())


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).parent, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


# ----------------------------------------------------------------- the optima commands
Say = Callable[[str], None]


def check_all(problems: Sequence[Problem], ref: ReferenceOptima, say: Say) -> bool:
    """Re-certify the stored optimum of each problem; False if any is missing or fails."""
    bad = 0
    for prob in problems:
        opt = ref.get(prob)
        if opt is None:
            say(ref.describe(prob))
            bad += 1
            continue
        c = certify(prob, opt.design)
        bound = objective_rounding_bound(TrajectoryModel(judged(prob)), np.asarray(opt.design))
        ok = c["certified"] and abs(c["objective"] - opt.objective) <= bound
        bad += not ok
        say(f"{prob.scenario.name} {prob.model.objective:5s} N={prob.model.n_nodes}: "
            f"F* = {opt.objective:.10g}, max C_j = {c['max_constraint']:.3g}, "
            f"max improvement {c['max_improvement']:.2e} -> "
            f"{'certified' if ok else 'NOT certified'}")
    return not bad


def _known(ref: ReferenceOptima, prob: Problem) -> list[Optimum]:
    return [o for o in ref.entries.values() if o.objective_name == prob.model.objective
            and o.n_nodes == prob.model.n_nodes]


def _keep_better(ref: ReferenceOptima, prob: Problem, opt: Optimum, path: Path, say: Say) -> None:
    old = ref.get(prob)
    if old is not None and not known_candidates(prob, [old]):
        say(f"  previous reference {old.objective:.10g} fails the judge (between the "
            "nodes): replaced")
        old = None
    if old is not None:
        change = gap(opt.objective, old.objective)
        say(f"  previous reference {old.objective:.10g}: relative change {change:+.2e}"
            + ("" if change < -IMPROVEMENT_TOL else " (kept the previous entry)"))
        if not change < -IMPROVEMENT_TOL:
            return
    ref.put(opt)
    ref.save(path)


def search_all(problems: Sequence[Problem], ref: ReferenceOptima, path: Path,
               starts: int | None, say: Say, *, store: ResultStore | None = None,
               workers: int = 1, executor: str = "inline") -> None:
    """Search each problem's optimum (``starts`` multistart, default 100; 0: none; its
    solves kept in ``store``), keep it where it beats the stored one, then cross-check
    every problem against the designs of the others, so that the result does not depend
    on the order of the search."""
    if starts != 0:
        for prob in problems:
            say(f"{prob.scenario.name}, objective {prob.model.objective}, N = {prob.model.n_nodes}:")
            opt = find_optimum(prob, starts=starts or 100, known=_known(ref, prob), log=say,
                               store=store, workers=workers, executor=executor)
            _keep_better(ref, prob, opt, path, say)
    # A design of another scenario that the judge accepts here and that beats this
    # reference (e.g. Exp 3's on Exp 2, which lacks one sphere) is polished and certified.
    for prob in problems:
        cur = ref.get(prob)
        if cur is None:
            continue
        better = [c for c in known_candidates(prob, _known(ref, prob))
                  if gap(c.objective, cur.objective) < -IMPROVEMENT_TOL]
        if better:
            say(f"{prob.scenario.name}, objective {prob.model.objective}: {better[0].source} "
                f"is better here ({better[0].objective:.10g}); polishing it")
            opt = improve(prob, _known(ref, prob), log=say)
            opt.found_by = f"{cur.found_by.split(';')[0]}; then {opt.found_by}"
            _keep_better(ref, prob, opt, path, say)


def adopt(runs: pd.DataFrame, problem_file: ProblemFile, study_name: str,
          ref: ReferenceOptima, say: Say) -> int:
    """Adopt the better designs a study's runs found (polished and certified first);
    returns how many reference optima changed (the caller saves ``ref``)."""
    if "gap" not in runs.columns:
        say(f"{study_name}: no run records a gap; nothing to adopt")
        return 0
    better = runs[runs.success.astype(bool) & (runs.gap < -IMPROVEMENT_TOL)]
    if better.empty:
        say(f"{study_name}: no run beats its reference optimum by more than "
            f"{IMPROVEMENT_TOL:g} (relative); nothing to adopt")
        return 0
    adopted = 0
    for key, grp in better.groupby("reference_key"):
        row = grp.sort_values("gap").iloc[0]
        old = ref.entries[key]
        prob = problem_file.problem(old.scenario).with_model(
            objective=old.objective_name, n_nodes=old.n_nodes)
        if problem_key(prob) != key:
            say(f"  {old.scenario} {old.objective_name}: the study's problem differs from "
                "the reference's; skipped")
            continue
        cand = Candidate(np.asarray(row.x, float), float(row.objective),
                         f"study {study_name} run {row.key}")
        new = polish_and_certify(prob, [cand], f"adopted from study {study_name}; "
                                               f"previously: {old.found_by}")
        if new.certified and new.objective < old.objective:
            ref.put(new)
            adopted += 1
            say(f"  {old.scenario} {old.objective_name}: {old.objective:.10g} -> "
                f"{new.objective:.10g} (adopted)")
    if adopted:
        say(f"{adopted} reference optim{'um' if adopted == 1 else 'a'} updated")
    return adopted
