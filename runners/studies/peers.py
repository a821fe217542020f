"""The peers study: the same mission solved by other formulations, judged alike.

A *row* is one formulation at one size solved one way: the IDTO design by a preset of
the study (``realtime``, ``converged-ip``), the B-spline and collocation peers
(:mod:`formulations.peers`) by a Drake solver (Ipopt, SNOPT), and the CasADi programs
(:mod:`formulations.peers.casadi_peers`, the ``peers`` extra) by CasADi's Ipopt with the
exact Hessian. Each (row, experiment, start) is a task of the one engine
(:mod:`runners.engine.loop`): stored with its identity, time-limited, claimed
race-safely, resumable.

Every returned path is judged by the one dense judge (:func:`formulations.audit.judge_path`
on :data:`~formulations.audit.DENSE_SAMPLES` equally spaced samples, the same fuel
integral and constraints for all), kept in the record beside the solver's own figures;
a collocation is judged on its interpolant and on its controls flown forward.

Starts: the IDTO rows start from the study's Latin-hypercube designs (the planners'
own starts); the peers from their own straight line (start 0) and seeded perturbations
of it (start k), since an IDTO design is not a peer's variable.
"""
from __future__ import annotations

import functools
import math
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc

from idto_study.formulations.audit import DENSE_SAMPLES, dense_judge, judge_path
from idto_study.formulations.model import model_for
from idto_study.formulations.peers.base import PathSamples
from idto_study.formulations.problem import Problem, ProblemFile
from idto_study.runners.backends.preset import Preset
from idto_study.runners.backends.solve import solve_preset
from idto_study.runners.engine.codec import to_jsonable
from idto_study.runners.engine.executors import DEFAULT_GRACE, Task
from idto_study.runners.engine.loop import InputsChanged, RunSummary, TaskKind, run_tasks, session
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.identity import digest

__all__ = ["FORMULATIONS", "MAX_KNOTS", "PEERS", "PEERS_VERSION", "PeersStudy", "Replan", "Row",
           "STARTS", "SourcesMissing", "WARM_PRESET", "peer_identity", "peer_key", "peer_task",
           "peer_tasks", "peers_status", "replan_sources", "run_peers"]

#: Version of what a peer task computes: part of its identity.
PEERS_VERSION = "1"
#: The suffix of an experiment without its spheres (the lower bound's tasks).
FREE = "-free"
#: The formulations a row may name, and their solvers.
FORMULATIONS: dict[str, tuple[str, ...]] = {
    "idto": (),  # a preset of the study names the solver
    "bspline": ("ipopt", "snopt"),
    "collocation": ("ipopt", "snopt"),
    "casadi-idto": ("ipopt-exact",),
    "casadi-bspline": ("ipopt-exact",),
    "casadi-collocation": ("ipopt-exact",),
}
#: The starts a row may take: its own (``cold``: a peer's straight line and perturbations
#: of it, an IDTO row's Latin-hypercube design) or the real-time planner's plan from that
#: start converted to the row's variables (``warm``, the planner's time counted).
STARTS = ("cold", "warm")
#: The preset whose plan is a warm start (it must be among the study's presets).
WARM_PRESET = "realtime"
#: Knots past which a refined collocation (variant ``refined``) stops doubling its mesh.
MAX_KNOTS = 321


@dataclass(frozen=True)
class Row:
    """One formulation x size x solver of the study.

    ``variant``: the CasADi IDTO aggregation (``ks``, ``nodes``) or a peer's boundary
    conditions (``pv``); ``padding``: the model option the row solves with (``none`` or
    ``spacing``; the judge never pads).
    """

    formulation: str
    size: int
    solver: str
    variant: str = ""
    padding: str = "none"
    #: This row's number of starts (None: the study's); not part of a solve's identity.
    starts: int | None = None
    #: ``cold`` or ``warm`` (:data:`STARTS`).
    start: str = "cold"

    @property
    def label(self) -> str:
        extra = f"/{self.variant}" if self.variant else ""
        pad = "+pad" if self.padding == "spacing" else ""
        warm = "@warm" if self.start == "warm" else ""
        return f"{self.formulation}{extra}-{self.size}/{self.solver}{pad}{warm}"


@dataclass(frozen=True)
class Replan:
    """A replanning experiment (Exp 4): ``scenario``'s layout, each start the design of a
    successful stored run of ``study``'s (``experiment``, ``configuration``), converted to
    each row's variables, in start order."""

    name: str
    scenario: str
    study: str
    experiment: str
    configuration: str


def peer_key(task: Task) -> str:
    return f"{task['experiment']}/{task['row'].label}/{task['start_index']}"


# ------------------------------------------------------------------ building (per process)
@functools.lru_cache(maxsize=32)
def _drake_peer(problem: Problem, formulation: str, size: int, variant: str):
    if formulation == "bspline":
        from idto_study.formulations.peers.bspline import build
    else:
        from idto_study.formulations.peers.collocation import build
    return build(problem, size, boundary=variant or "pv")


@functools.lru_cache(maxsize=16)
def _casadi_program(problem: Problem, formulation: str, size: int, variant: str):
    from idto_study.formulations.peers import casadi_peers as cp
    if formulation == "casadi-idto":
        return cp.casadi_idto(problem, aggregation=variant or "ks")
    if formulation == "casadi-bspline":
        from idto_study.formulations.peers.casadi_bspline import casadi_bspline
        return casadi_bspline(problem, size)
    if variant == "refined":
        from idto_study.formulations.peers.casadi_mesh import JerkCollocation
        return JerkCollocation(problem, size)
    return cp.casadi_collocation(problem, size)


def _drake_solver(name: str, max_time: float):
    from pydrake.solvers import IpoptSolver, SnoptSolver, SolverOptions
    opts = SolverOptions()
    if name == "ipopt":
        solver = IpoptSolver()
        opts.SetOption(solver.solver_id(), "max_cpu_time", float(max_time))
        opts.SetOption(solver.solver_id(), "print_level", 0)
    else:  # Drake's SNOPT has no time limit we can trust to be read as one (an unknown
        # option name is silently misread): the engine's hard limit bounds its time
        solver = SnoptSolver()
        opts.SetOption(solver.solver_id(), "Major iterations limit", 500)
    return solver, opts


# ------------------------------------------------------------------------ one task
def _judged(problem: Problem, path: PathSamples) -> dict[str, Any]:
    out = judge_path(problem, path.t_f, path.r, path.v, path.a)
    out.pop("least_margin", None)
    return out


def _design_path(problem: Problem, x: np.ndarray, samples: int = DENSE_SAMPLES) -> PathSamples:
    """An IDTO design's Bezier path at ``samples`` points (a peer's start is fitted to it)."""
    tr = model_for(problem.with_model(n_nodes=samples, padding="none")).trajectory(np.asarray(x, float))
    col = lambda *names: np.stack([tr.nodes[n] for n in names], axis=1)  # noqa: E731
    return PathSamples(float(x[6]), col("x", "y", "z"), col("vx", "vy", "vz"), col("ax", "ay", "az"))


def _start_design(task: Task) -> tuple[np.ndarray | None, dict[str, Any]]:
    """The IDTO design a solve starts from, and what making it cost.

    Warm: the real-time planner's plan from the task's design (``x0``); for a peer's cold
    start on a replanning experiment, the source design itself; otherwise None (a peer's
    own start)."""
    if task["row"].start != "warm":
        return (None if task["x0"] is None else np.asarray(task["x0"], float)), {}
    res = solve_preset(task["problem"], task["warm_preset"], x0=np.asarray(task["x0"], float),
                       seed=task["seed"], max_time=float(task["max_time"]))
    return np.asarray(res.x, float), dict(warm_t_calc=float(res.t_calc),
                                          warm_success=bool(res.success),
                                          warm_objective=float(res.objective))


def _solve(task: Task) -> dict[str, Any]:
    row: Row = task["row"]
    problem: Problem = task["problem"]
    solving = problem.with_model(padding=row.padding)
    max_time = float(task["max_time"])
    design, rec = _start_design(task)
    if row.formulation == "idto":
        res = solve_preset(solving, task["preset"], x0=design, seed=task["seed"],
                           max_time=max_time)
        rec.update(status=str(res.status), converged=bool(res.success),
                   objective_solver=float(res.objective), t_calc=float(res.t_calc),
                   n_fval=int(res.nfval), z=list(map(float, res.x)),
                   t_f=float(res.x[6]))
        rec["dense"] = dense_judge(problem, res.x)
    elif row.formulation.startswith("casadi"):
        rec.update(_casadi_solve(task, solving, problem, design, max_time))
    else:
        rec.update(_drake_solve(task, solving, problem, design, max_time))
    # A converted start's cost (the real-time plan, the fit to the row's variables) is
    # planning time: the row's t_calc counts it.
    rec["t_calc"] = float(rec["t_calc"]) + rec.get("warm_t_calc", 0.0) + rec.get("convert_time", 0.0)
    return rec


def _converted(make: Callable[[], np.ndarray]) -> tuple[np.ndarray, float]:
    t0 = time.perf_counter()
    z0 = make()
    return z0, time.perf_counter() - t0


def _casadi_solve(task: Task, solving: Problem, problem: Problem, design: np.ndarray | None,
                  max_time: float) -> dict[str, Any]:
    row: Row = task["row"]
    prog = _casadi_program(solving, row.formulation, row.size, row.variant)
    t0 = time.thread_time()
    extra: dict[str, Any] = {}
    if row.formulation == "casadi-idto":
        out = prog.solve(design, max_time)
    elif row.variant == "refined":
        from idto_study.formulations.peers.casadi_mesh import refine
        timed: dict[str, float] = {}

        def z0_of(p: Any) -> np.ndarray:
            if design is None:
                return p.initial_guess(task["start_index"])
            z0, timed["convert_time"] = _converted(
                lambda: p.from_path(*_fields(_design_path(problem, design))))
            return z0

        done = refine(lambda k: _casadi_program(solving, row.formulation, k, row.variant), problem,
                      z0_of, row.size, MAX_KNOTS, max_time)
        out = dict(done.out, design=done.design)
        extra = dict(timed, steps=done.steps, knots=done.program.knots,
                     dense=_judged(problem, done.program.path(done.design, DENSE_SAMPLES)))
    else:
        if design is None:
            z0 = prog.initial_guess(task["start_index"])
        else:
            z0, extra["convert_time"] = _converted(
                lambda: prog.geometry.from_path(*_fields(_design_path(problem, design))))
        out = prog.solve(z0, max_time)
    rec = dict(status=str(out["status"]), converged=bool(out["converged"]),
               objective_solver=float(out["objective"]), t_calc=float(out["t_calc"]),
               cpu_time=time.thread_time() - t0, n_fval=int(out["n_fval"]),
               iterations=int(out["iterations"]), timings=out.get("timings", {}),
               z=list(map(float, out["design"])))
    if row.formulation == "casadi-idto":
        rec["t_f"] = float(out["design"][6])
        rec["dense"] = dense_judge(problem, out["design"])
    elif "dense" not in extra:
        path = prog.path(out["design"], DENSE_SAMPLES)
        rec["t_f"], rec["dense"] = float(path.t_f), _judged(problem, path)
    else:
        rec["t_f"] = float(out["design"][0])
    return {**rec, **extra}


def _fields(path: PathSamples) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    return path.t_f, path.r, path.v, path.a


def _drake_solve(task: Task, solving: Problem, problem: Problem, design: np.ndarray | None,
                 max_time: float) -> dict[str, Any]:
    row: Row = task["row"]
    peer = _drake_peer(solving, row.formulation, row.size, row.variant)
    solver, opts = _drake_solver(row.solver, max_time)
    rec: dict[str, Any] = {}
    if design is None:
        z0 = peer.initial_guess(task["start_index"])
    else:
        z0, rec["convert_time"] = _converted(lambda: peer.from_path(*_fields(_design_path(problem, design))))
    n0 = peer.evaluations
    t0, c0 = time.perf_counter(), time.thread_time()
    result = solver.Solve(peer.prog, z0, opts)
    t_calc, cpu = time.perf_counter() - t0, time.thread_time() - c0
    z = np.asarray(result.GetSolution(peer.variables), float)
    path = peer.path(z, DENSE_SAMPLES)
    rec.update(status=str(result.get_solution_result()).split(".")[-1],
               converged=bool(result.is_success()),
               objective_solver=float(result.get_optimal_cost()), t_calc=t_calc,
               cpu_time=cpu, n_fval=int(peer.evaluations - n0), z=list(map(float, z)),
               t_f=float(path.t_f), dense=_judged(problem, path))
    flown = peer.flown(z, DENSE_SAMPLES)
    if flown is not None:
        rec["dense_flown"] = _judged(problem, flown)
        rec["end_miss_m"] = float(np.linalg.norm(flown.r[-1] - path.r[-1]))
    return rec


def peer_task(task: Task, progress: Callable | None = None) -> dict[str, Any]:
    """One solve in a worker; always a record (a crash, NaN or fault is a failed one)."""
    t0 = time.perf_counter()
    row: Row = task["row"]
    base = dict(experiment=task["experiment"], formulation=row.formulation, size=row.size,
                solver=row.solver, variant=row.variant, padding=row.padding,
                row=row.label, start_index=task["start_index"])
    try:
        rec = _solve(task)
        if not math.isfinite(rec.get("objective_solver", math.nan)):
            rec["converged"] = False
    except Exception as exc:  # noqa: BLE001 -- a crashed solve is a failed record
        rec = dict(status="crashed", converged=False, message=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=3))
    rec.setdefault("dense", dense_judge(task["problem"], None))  # no path: not feasible
    # success: the solver converged and the dense judge passes its path (what the
    # engine counts and the report's success column is)
    rec["success"] = bool(rec.get("converged")) and bool(rec["dense"]["feasible"])
    rec["task_time"] = time.perf_counter() - t0  # the worker's whole time on it (overheads)
    return dict(key=peer_key(task), task=task, record={**base, **rec})


def _failed(status: str) -> Callable[..., dict[str, Any]]:
    """The record of a solve the engine killed (``timeout``) or whose worker died (``lost``)."""
    def make(task: Task, *args: Any) -> dict[str, Any]:
        row = task["row"]
        elapsed = args[1] if status == "timeout" and len(args) > 1 else float(task["max_time"])
        rec = dict(experiment=task["experiment"], formulation=row.formulation,
                   size=row.size, solver=row.solver, variant=row.variant,
                   padding=row.padding, row=row.label, start_index=task["start_index"],
                   status=status, converged=False, success=False, t_calc=float(elapsed),
                   message=str(args[0]) if status == "lost" and args else
                   "killed by the hard time limit (max_time plus grace)",
                   dense=dense_judge(task["problem"], None))
        return dict(key=peer_key(task), task=task, record=rec)
    return make


#: Peer solves as a task kind of the engine: the row's time limit, then the grace.
PEERS = TaskKind("solve", peer_task, peer_key, lambda t: float(t["max_time"]),
                 _failed("timeout"), _failed("lost"),
                 lambda t: dict(study=t["study"], experiment=t["experiment"],
                                configuration=t["row"].label,
                                start_index=t["start_index"]))


def _solver_version(row: Row, preset: Preset | None) -> str:
    if row.formulation.startswith("casadi"):
        from idto_study.formulations.peers.casadi_peers import casadi_version
        return f"casadi {casadi_version()}"
    if preset is not None:
        from idto_study.runners.backends.base import get_backend
        return get_backend(preset.backend).solver_version(preset.settings)
    from importlib.metadata import version
    return f"drake {version('drake')}"


def peer_identity(task: Task) -> tuple[str, str, dict[str, Any]]:
    """(input hash, config hash, config doc) of a task: what fixes its result."""
    row: Row = task["row"]
    preset: Preset | None = task.get("preset")
    # not the solve's input: the row's count of starts; a cold start is the default
    what = {k: v for k, v in asdict(row).items() if k != "starts" and (k, v) != ("start", "cold")}
    extra: dict[str, Any] = {}
    if row.start == "warm":
        extra["warm_preset"] = asdict(task["warm_preset"])
    if row.variant == "refined":
        from idto_study.formulations.peers.casadi_mesh import SMOOTHING
        extra["refine"] = dict(max_knots=MAX_KNOTS, smoothing=SMOOTHING)
    doc = to_jsonable(dict(problem=asdict(task["problem"]), row=what, **extra,
                           preset=None if preset is None else asdict(preset),
                           max_time=task["max_time"], peers_version=PEERS_VERSION,
                           dense_samples=DENSE_SAMPLES,
                           solver=_solver_version(row, preset)))
    config = digest(doc)
    per = dict(config=config, x0=to_jsonable(task.get("x0")), seed=task.get("seed"),
               start=task["start_index"])
    return digest(per), config, doc


# ------------------------------------------------------------------------ the study
@dataclass(frozen=True)
class PeersStudy:
    """A peers study file, read (:mod:`study.peers_file`)."""

    name: str
    path: Any
    problem_file: ProblemFile
    experiments: tuple[str, ...]
    objective: str
    starts: int
    lhs_seed: int
    max_time: float
    rows: tuple[Row, ...]
    presets: dict[str, Preset]
    description: str = ""
    #: The LHS is drawn at this size and its first ``starts`` designs are used: with 100
    #: and the paper study's seed, the IDTO rows start where that study's runs start.
    lhs_size: int = 100
    #: Starts of the no-sphere lower bound (each experiment without its spheres, solved by
    #: the IDTO and B-spline rows): the fuel no formulation can beat. 0: none.
    lower_bound_starts: int = 0
    #: The replanning experiment (Exp 4), or None.
    replan: Replan | None = None

    def problem(self, experiment: str) -> Problem:
        """The problem of an experiment; ``EXP-free`` is ``EXP`` without its spheres."""
        base, free = experiment.removesuffix(FREE), experiment.endswith(FREE)
        problem = self.problem_file.problem(base).with_model(objective=self.objective)
        if free:
            problem = replace(problem, scenario=replace(problem.scenario, spheres=()))
        return problem


def replan_sources(study: PeersStudy, root: Path) -> list[np.ndarray]:
    """The designs a replanning experiment starts from: the successful stored runs of its
    source (``root/<study>/runs.sqlite``), in start order, at most ``study.starts``.

    Raises
    ------
    SourcesMissing
        The store or its runs are missing: one line naming them and the command that
        makes them.
    """
    rp = study.replan
    if rp is None:
        return []
    path = Path(root) / rp.study / "runs.sqlite"
    fix = (f"-- fix: run 'idto-study run {rp.study} --experiments {rp.experiment} "
           f"--configurations {rp.configuration}' into {root} first")
    if not path.exists():
        raise SourcesMissing(f"{study.path}: replan: {path} does not exist {fix}")
    with ResultStore(path, readonly=True) as store:
        df = store.to_dataframe() if len(store) else None
    sel = [] if df is None else df[(df.experiment == rp.experiment) & (df.configuration == rp.configuration)
                                  & df.success.astype(bool)].sort_values("start_index")
    if len(sel) < study.starts:
        raise SourcesMissing(f"{study.path}: replan: {path} holds {len(sel)} successful "
                             f"{rp.experiment}/{rp.configuration} runs, {study.starts} needed {fix}")
    return [np.asarray(x, float) for x in sel.x.iloc[:study.starts]]


class SourcesMissing(ValueError):
    """A replanning experiment's source runs are not stored."""


def peer_tasks(study: PeersStudy, starts: int | None = None,
               sources: list[np.ndarray] | None = None) -> list[Task]:
    """Every (experiment, row, start) of the study, interleaved: start by start, each
    experiment and row in turn, so that the rows' times are taken side by side.

    The IDTO rows start from the Latin-hypercube designs, the peers from their own starts
    (cold) or the real-time plan from the same design (warm); a replanning experiment
    (``study.replan``) starts every row from the ``sources`` designs (none given: its tasks
    are left out)."""
    n = study.starts if starts is None else min(starts, study.starts)
    out: list[tuple[int, int, int, Task]] = []
    exps = [(e, n) for e in study.experiments]
    if study.lower_bound_starts:
        exps += [(f"{e}{FREE}", min(n, study.lower_bound_starts)) for e in study.experiments]
    if study.replan is not None and sources:
        exps.append((study.replan.name, min(n, len(sources))))
    warm_preset = study.presets.get(WARM_PRESET)
    for e_i, (exp, n_exp) in enumerate(exps):
        replan = study.replan is not None and exp == study.replan.name
        problem = study.problem(study.replan.scenario if replan else exp)
        model_lo = np.asarray(problem.bounds.lower, float)
        model_hi = np.asarray(problem.bounds.upper, float)
        unit = qmc.LatinHypercube(d=len(model_lo), seed=study.lhs_seed).random(
            max(study.lhs_size, study.starts))
        lhs = qmc.scale(unit, model_lo, model_hi)
        rows = [r for r in study.rows if not exp.endswith(FREE)
                or r.formulation in ("idto", "bspline", "casadi-bspline")
                and r.solver != "realtime" and r.start == "cold"]
        for r_i, row in enumerate(rows):
            for i in range(n_exp if row.starts is None else min(n_exp, row.starts)):
                t: Task = dict(study=study.name, experiment=exp, problem=problem, row=row,
                               start_index=i, max_time=study.max_time, seed=i, x0=None,
                               preset=None)
                if replan:
                    t["x0"] = sources[i]
                elif row.formulation in ("idto", "casadi-idto") or row.start == "warm":
                    t["x0"] = lhs[i]
                if row.formulation == "idto":
                    t["preset"] = study.presets[row.solver]
                if row.start == "warm":
                    t["warm_preset"] = warm_preset
                out.append((i, e_i, r_i, t))
    return [t for *_, t in sorted(out, key=lambda o: o[:3])]


def run_peers(study: PeersStudy, store: ResultStore, *, starts: int | None = None,
              workers: int = 1, executor: str = "process", progress: bool = True,
              rerun_changed: bool = False, grace: float = DEFAULT_GRACE) -> RunSummary:
    """Run (or resume) the study: stored tasks with the same inputs are skipped; one
    whose inputs changed raises :class:`InputsChanged` unless ``rerun_changed``."""
    t0 = time.perf_counter()
    tasks = peer_tasks(study, starts, replan_sources(study, Path(store.path).parent.parent))
    ids = {peer_key(t): peer_identity(t) for t in tasks}
    stored = store.identities()
    stale = {k for k, (ih, _, _) in ids.items() if k in stored and stored[k][0] != ih}
    if stale and not rerun_changed:
        raise InputsChanged(f"{store.path}: {len(stale)} stored peer solves were made with "
                            "other inputs -- fix: run with --rerun-changed")
    todo = sum(k not in stored or k in stale for k in ids)
    if not todo:
        return RunSummary(0, len(tasks), 0, time.perf_counter() - t0, workers=0)
    with session(PEERS, store, executor, todo, workers, study.problem(study.experiments[0]),
                 lambda w: dict(kind="peers", study=study.name, workers=w), total=len(tasks),
                 progress=progress, grace=grace) as run:
        run_tasks(PEERS, tasks, store, run.executor, identities=ids, rerun=stale,
                  summary=run.summary, claims=run.claims, bar=run.bar)
    run.summary.wall_time = time.perf_counter() - t0
    return run.summary


def peers_status(study: PeersStudy, store: ResultStore | None,
                 starts: int | None = None) -> list[str]:
    """One line per experiment and row: stored of planned (the first ``starts``), and how
    many are stale; a replanning experiment whose source runs are missing, one line."""
    sources: list[np.ndarray] = []
    lines = []
    if study.replan is not None:
        try:
            sources = replan_sources(study, Path(store.path).parent.parent) if store else []
        except SourcesMissing as exc:
            lines.append(f"{study.name} {study.replan.name}: waits for its source runs ({exc})")
    tasks = peer_tasks(study, starts, sources)
    stored = store.identities() if store is not None else {}
    groups: dict[tuple[str, str], list[Task]] = {}
    for t in tasks:
        groups.setdefault((t["experiment"], t["row"].label), []).append(t)
    for (exp, label), mine in groups.items():
        keys = {peer_key(t): t for t in mine}
        have = [k for k in keys if k in stored]
        stale = [k for k in have if stored[k][0] != peer_identity(keys[k])[0]]
        line = f"{study.name} {exp} {label}: {len(have)} of {len(mine)} solves stored"
        lines.append(line + (f", {len(stale)} with other inputs" if stale else ""))
    return lines
