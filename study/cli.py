"""idto-study: optimiser comparison for IDTO trajectory planning (Theron et al., ICAS 2018).

Each command parses its arguments, calls one function of :mod:`study.api` and prints
what it returns. User errors (bad flags, files, designs) exit with code 2 and a one-line
message; a plan whose design is infeasible exits with 1.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import sys
from collections.abc import Sequence
from typing import Any

from formulations.objectives import objective_names
from formulations.problem import ConfigError
from report.atomic import ReportError
from report.export import FORMATS
from runners.engine.codec import to_jsonable
from runners.engine.executors import (
    DEFAULT_GRACE,
    INTERRUPTED,
    Terminated,
    note_interrupt,
    note_terminate,
)
from runners.engine.loop import EXECUTORS, ExecutorError
from runners.engine.store import StoreError
from runners.flight.closed_loop import flight_line
from study import api
from study.api import RunOptions, Slice, UsageError


def _say(message: str) -> None:
    print(message, flush=True)


def _warn(message: str) -> None:
    print(message, file=sys.stderr)


def cmd_evaluate(args) -> int:
    prob = api.problem(args.experiment, args.problem, args.objective)
    ev = api.evaluate(prob, api.design_from_text(args.design, "--design"))
    if args.json:
        print(json.dumps(ev))
        return 0
    tol = prob.model.feasibility_tol
    print(f"experiment {prob.scenario.name}, objective {ev['objective_name']}: "
          f"F = {ev['objective']:.6g}")
    for name, val in ev["constraints"].items():
        print(f"  C {name:<10s} {val:12.5g}  {'ok' if val <= tol else 'VIOLATED'}")
    print(f"max violation {ev['max_violation']:.4g} -> "
          f"{'feasible' if ev['feasible'] else 'infeasible'} (tolerance {tol:g})")
    print(f"roll at start {ev['roll_start_deg']:.3f} deg, at end {ev['roll_end_deg']:.3f} deg "
          f"(Table 1 states {ev['roll_table1_deg']:g} deg; the formulation does not impose it)")
    return 0


def cmd_plan(args) -> int:
    prob = api.problem(args.experiment, args.problem, args.objective)
    preset = api.plan_preset(args.backend, args.preset, api.settings_from_text(args.set))
    x0 = api.design_from_text(args.x0, "--x0") if args.x0 is not None else None
    res, q, ref = api.plan(prob, preset, x0=x0, seed=args.seed, max_time=args.max_time)
    if args.json:
        print(json.dumps(api.plan_document(res, q)))
    else:
        print(res.summary())
        if ref is not None:
            print(f"  gap to the reference optimum F* = {ref.objective:.6g} "
                  f"(t_f {ref.t_f:.4g} s): {100 * q['gap']:+.3g} %")
    return 0 if res.success else 1


def _slice(args) -> Slice:
    return Slice(api.name_list(getattr(args, "experiments", None), "--experiments", "exp"),
                 api.name_list(getattr(args, "configurations", None), "--configurations"),
                 args.starts)


def _options(args) -> RunOptions:
    return RunOptions(args.workers, args.executor, args.grace, args.scheduler,
                      args.rerun_changed, getattr(args, "stamp_inputs", False))


def _print_run(r: api.RunDone) -> None:
    print("\n" + r.summary.line(r.study.name, r.noun))
    print(r.table.to_string(index=False) if not r.table.empty else "(no runs stored)")
    print(f"results: {r.store}")


def cmd_run(args) -> int:
    _print_run(api.run(args.study, _slice(args), _options(args), results=args.results,
                       fresh=args.fresh, progress=not args.quiet, say=_say, warn=_warn))
    return 0


def cmd_fly(args) -> int:
    mission, r = api.fly_one(args.study, args.preset, args.mission, args.html)
    if args.json:
        print(json.dumps(to_jsonable({k: v for k, v in r.items()
                                      if k not in ("history", "plans", "path")}), indent=1))
    else:
        print(flight_line(mission.name, args.preset, r) + (f"\nreplay: {args.html}" if args.html else ""))
    return 0 if r["success"] else 1


def cmd_status(args) -> int:
    print(api.status(args.study, _slice(args), results=args.results).text())
    return 0


def _say_damaged(path, keys: list[str]) -> None:
    if line := api.damaged_line(path, keys):
        _warn(line)


def _print_report(info: dict[str, Any]) -> None:
    _say_damaged(info["store"], info["damaged"])
    if "n_flights" in info:
        print(f"report of {info['n_flights']} flights written to {info['out']}: "
              f"{len(info['files'])} files; open {info['html']} or read {info['markdown']}")
    else:
        print(f"report of {info['n_runs']} runs written to {info['out']}: {len(info['files'])} "
              f"files; open {info['html']} or read {info['markdown']}")


def cmd_report(args) -> int:
    _print_report(api.report(args.study, results=args.results, out=args.out,
                             skip_damaged=args.skip_damaged))
    return 0


def cmd_export(args) -> int:
    info = api.export(args.study, args.format, results=args.results, out=args.out,
                      skip_damaged=args.skip_damaged)
    _say_damaged(info["store"], info["damaged"])
    print(f"{info['n']} runs of {info['study']} written to {info['out']}")
    return 0


def cmd_reproduce(args) -> int:
    info = api.reproduce(args.starts, _options(args), results=args.results, out=args.out,
                         progress=not args.quiet, say=_say, warn=_warn,
                         done=lambda r, rep: (_print_run(r), _print_report(rep)))
    print(f"side-by-side report written to {info['html'].parent}: open {info['html']} or "
          f"read {info['markdown']}")
    return 0


def cmd_backends(args) -> int:
    print("\n".join(api.backend_table(args.verbose)))
    return 0


def cmd_presets(args) -> int:
    print("\n".join(api.preset_table(args.study, args.verbose)))
    return 0


def cmd_optima(args) -> int:
    problems = api.optima_problems(args.problem, args.experiments, args.objectives, args.nodes)
    ok = api.optima(problems, check=args.check, adopt=args.adopt, starts=args.starts,
                    results=args.results, out=args.out, options=RunOptions(args.workers, "process"),
                    say=_say, warn=_warn)
    return 0 if ok else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="idto-study", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    def problem_args(sp):
        sp.add_argument("--experiment", "-e", required=True, help="scenario: 1, 2, 3 or exp1..exp3")
        sp.add_argument("--problem", help="problem TOML (default: the packaged problem.toml)")
        sp.add_argument("--objective", choices=objective_names(),
                        help="override the problem file's objective")

    def study_arg(sp):
        sp.add_argument("study", help="study name (a NAME.toml here, else a packaged "
                                      "study: paper, paper-fuel, backends, ...) or a path")
        sp.add_argument("--results", help="results root (default: ./results)")

    def slice_args(sp):
        study_arg(sp)
        sp.add_argument("--experiments", "-e", help="comma list, e.g. 1,3 or exp1,exp3")
        sp.add_argument("--configurations", "-c", help="comma list of preset names")
        sp.add_argument("--starts", type=int, help="use the first N of the study's LHS starts")

    def run_args(sp):
        sp.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
        sp.add_argument("--quiet", action="store_true", help="no progress bar")
        sp.add_argument("--executor", choices=EXECUTORS, default="process",
                        help="process: worker processes under a watchdog (default); inline: "
                             "this process, no hard time limit; dask: a Dask cluster")
        sp.add_argument("--scheduler", help="with --executor dask: a running scheduler, tcp://HOST:PORT "
                                            "(default: a local cluster of --workers processes)")
        sp.add_argument("--grace", type=float, default=DEFAULT_GRACE,
                        help="seconds a run may overrun its preset's max_time before its "
                             f"worker is killed (default {DEFAULT_GRACE:g})")
        sp.add_argument("--rerun-changed", action="store_true",
                        help="re-run stored runs whose inputs changed (the rest are kept)")

    def damaged_arg(sp):
        sp.add_argument("--skip-damaged", action="store_true",
                        help="leave out stored records that cannot be read (named on stderr)")

    sp = sub.add_parser("evaluate", help="objective, constraints and feasibility of one design")
    problem_args(sp)
    sp.add_argument("--design", required=True, help="a_x0,a_xf,a_y0,a_yf,a_z0,a_zf,t_f")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_evaluate)

    sp = sub.add_parser("plan", help="one solve with one backend or preset (exit 1: infeasible)")
    problem_args(sp)
    sp.add_argument("--backend", "-b", help="backend name (see 'idto-study backends')")
    sp.add_argument("--preset", "-p", help="preset name (see 'idto-study presets')")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--x0", help="initial guess: 7 comma-separated values")
    g.add_argument("--seed", type=int, help="seed of the initial guess and of DE (default 0)")
    sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a setting (repeatable; nested: local_settings.tol=1e-6)")
    sp.add_argument("--max-time", type=float, help="wall-clock budget [s]")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_plan)

    sp = sub.add_parser("fly", help="one mission flown in closed loop (exit 1 if it fails)")
    sp.add_argument("study", nargs="?", default="mission", help="mission study (default: mission)")
    sp.add_argument("--preset", "-p", default="realtime", help="configuration (default: realtime)")
    sp.add_argument("--mission", "-m", default="0", help="mission index or name (default 0: exp3-hidden)")
    sp.add_argument("--html", help="also write the interactive 3D replay (Meshcat) to this file")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_fly)

    sp = sub.add_parser("run", help="run (or resume) a study, or fly a mission study")
    slice_args(sp)
    run_args(sp)
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--resume", dest="fresh", action="store_false", default=False,
                   help="skip runs already stored (default)")
    g.add_argument("--fresh", dest="fresh", action="store_true",
                   help="delete the stored runs of the selected slice first")
    sp.add_argument("--stamp-inputs", action="store_true",
                    help="record today's inputs on runs stored without any (an older store)")
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("reproduce", help="the main job: the paper studies, their reports and verdicts")
    sp.add_argument("--starts", type=int, help="use the first N of the studies' LHS starts")
    sp.add_argument("--results", help="results root (default: ./results)")
    sp.add_argument("--out", help="report root (default: ./report); the reports go to "
                                  "OUT/paper, OUT/paper-fuel and OUT/reproduce")
    run_args(sp)
    sp.set_defaults(func=cmd_reproduce)

    sp = sub.add_parser("status", help="what is done and missing of a study (or a slice)")
    slice_args(sp)
    sp.set_defaults(func=cmd_status)

    sp = sub.add_parser("report", help="tables and figures of a study's results")
    study_arg(sp)
    sp.add_argument("--out", help="output folder (default: ./report/STUDY)")
    damaged_arg(sp)
    sp.set_defaults(func=cmd_report)

    sp = sub.add_parser("export", help="one flat row per run, as CSV or Parquet")
    study_arg(sp)
    sp.add_argument("--format", choices=FORMATS, default="csv")
    sp.add_argument("--out", help="output file (default: RESULTS/STUDY/runs.FORMAT)")
    damaged_arg(sp)
    sp.set_defaults(func=cmd_export)

    sp = sub.add_parser("optima", help="find, check or adopt the reference optima")
    sp.add_argument("--problem", help="problem TOML (default: the packaged problem.toml)")
    sp.add_argument("--experiments", "-e", help="comma list of scenarios (default 1,2,3)")
    sp.add_argument("--objectives", help="comma list: paper,fuel (default both)")
    sp.add_argument("--nodes", type=int, help="N (default: the problem file's)")
    sp.add_argument("--starts", type=int, help="multistart size (default 100; 0: only polish)")
    sp.add_argument("--out", help="optima file (default: the packaged optima.json)")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--check", action="store_true", help="re-certify the stored optima (exit 1 if any fails)")
    g.add_argument("--adopt", metavar="STUDY", help="adopt better designs found by a study's runs")
    sp.add_argument("--results", help="results root: the search's solves, --adopt's study")
    sp.add_argument("--workers", type=int, default=1, help="worker processes of the search")
    sp.set_defaults(func=cmd_optima)

    sp = sub.add_parser("backends", help="list the solver backends")
    sp.add_argument("--verbose", "-v", action="store_true", help="with their settings")
    sp.set_defaults(func=cmd_backends)

    sp = sub.add_parser("presets", help="list the presets (named solver configurations)")
    sp.add_argument("--study", help="the presets a study sees (default: the packaged presets.toml)")
    sp.add_argument("--verbose", "-v", action="store_true", help="with every setting")
    sp.set_defaults(func=cmd_presets)
    return p


#: Options whose value is a comma list that may start with a minus sign.
_VECTOR_OPTIONS = ("--design", "--x0")


def join_vector_options(argv: list[str]) -> list[str]:
    """``--design -6.7,3`` -> ``--design=-6.7,3`` (argparse would take -6.7,3 for a flag)."""
    out: list[str] = []
    it = iter(range(len(argv)))
    for i in it:
        if argv[i] in _VECTOR_OPTIONS and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            next(it, None)
        else:
            out.append(argv[i])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(join_vector_options(argv))
    logging.getLogger("drake").setLevel(logging.ERROR)
    with contextlib.suppress(ValueError):  # `kill PID` cleans up as Ctrl-C does
        signal.signal(signal.SIGTERM, note_terminate)
        signal.signal(signal.SIGINT, note_interrupt)  # a swallowed Ctrl-C is remembered
    INTERRUPTED.clear()  # each command starts uninterrupted (main may be called again)
    try:
        status = args.func(args)
        sys.stdout.flush()  # inside the try: a closed pipe shows up at this flush
        return status
    except (UsageError, ConfigError, StoreError, ReportError, ExecutorError) as exc:
        print(f"idto-study {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `idto-study status paper | head`: not an error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes
        return 0
    except KeyboardInterrupt:
        print(f"idto-study {args.command}: interrupted; stored runs are kept, run the "
              "command again to resume", file=sys.stderr)
        return 130
    except Terminated:
        print(f"idto-study {args.command}: terminated; stored runs are kept, run the "
              "command again to resume", file=sys.stderr)
        return 143


if __name__ == "__main__":
    sys.exit(main())
