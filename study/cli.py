"""idto-study: optimiser comparison for IDTO trajectory planning (Theron et al., ICAS 2018).

Each command parses its arguments, calls one function of :mod:`study.api` and prints
what it returns. User errors (bad flags, files, designs) exit with code 2 and a one-line
message; a plan whose design is infeasible exits with 1, and so does a compare of two
stores that differ.
"""
from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import sys
from collections.abc import Sequence
from typing import Any

from idto_study import api
from idto_study.api import RunOptions, Slice, UsageError
from idto_study.cli_args import build_parser, join_vector_options
from idto_study.formulations.problem import ConfigError
from idto_study.report.atomic import ReportError
from idto_study.runners.engine.executors import INTERRUPTED, Terminated, note_interrupt, note_terminate
from idto_study.runners.engine.loop import ExecutorError
from idto_study.runners.engine.store import StoreError
from idto_study.runners.flight.closed_loop import flight_line

__all__ = ["COMMANDS", "build_parser", "join_vector_options", "main"]


def _say(message: str) -> None:
    print(message, flush=True)


def _warn(message: str) -> None:
    print(message, file=sys.stderr)


def cmd_evaluate(args) -> int:
    prob = api.problem(args.experiment, args.problem, args.objective)
    ev = api.evaluate(prob, api.design_from_text(args.design, "--design"))
    if args.json:
        print(json.dumps(ev))
    else:
        print(api.evaluate_text(prob, ev), end="")
    return 0


def cmd_trajectory(args) -> int:
    if args.key:
        if not args.study:
            raise UsageError("--key: name the run's study with --study -- fix: e.g. "
                             "--study paper-fuel --results results/reference --key KEY")
        prob, x = api.stored_design(args.study, args.key, args.results)
    elif args.experiment and args.design:
        prob = api.problem(args.experiment, args.problem, args.objective)
        x = api.design_from_text(args.design, "--design")
    else:
        raise UsageError("give a design (-e N --design a,b,...) or a stored run (--study S --key K)")
    info = api.trajectory(prob, x, args.samples)
    text = api.trajectory_text(info, "json" if args.json else "csv" if args.csv else "summary")
    if args.out:
        api.write_text_file(args.out, text, force=args.force)
        print(f"{info['samples']} samples of {prob.scenario.name} written to {args.out}")
    else:
        print(text, end="" if text.endswith("\n") else "\n")
    return 0


def cmd_plan(args) -> int:
    api.use_plugins(args.plugins)
    prob = api.problem(args.experiment, args.problem, args.objective)
    preset = api.plan_preset(args.backend, args.preset, api.settings_from_text(args.set))
    x0 = api.design_from_text(args.x0, "--x0") if args.x0 is not None else None
    res, q, ref = api.plan(prob, preset, x0=x0, seed=args.seed, max_time=args.max_time)
    if args.json:
        print(json.dumps(api.plan_document(prob, res, q)))
    else:
        print(api.plan_text(prob, res, q, ref), end="")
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
    if args.dry_run:
        print(api.dry_run(args.study, _slice(args), _options(args), results=args.results,
                          fresh=args.fresh, warn=_warn, plugins=args.plugins).text())
        return 0
    _print_run(api.run(args.study, _slice(args), _options(args), results=args.results,
                       fresh=args.fresh, progress=not args.quiet, say=_say, warn=_warn,
                       plugins=args.plugins))
    return 0


def cmd_fly(args) -> int:
    opts = api.FlyOptions(replan=False if args.no_replan else None,
                          wind=None if args.wind is None else api.parse_wind(args.wind),
                          gust_sigma=args.gust_sigma, simulator=args.simulator, latency=args.latency)
    mission, r = api.fly_one(args.study, args.preset, args.mission, args.html, opts,
                             force=args.force)
    if args.json:
        print(json.dumps(api.fly_document(r, args.study)), flush=True)
    else:
        print(flight_line(mission.name, args.preset, r), flush=True)
    if args.html:  # after the result: a replay that cannot be written loses nothing
        api.write_fly_replay(mission, args.preset, r, args.html, args.study, force=args.force)
        if not args.json:
            print(f"replay: {args.html}")
    return 0 if r["success"] else 1


def cmd_status(args) -> int:
    print(api.status(args.study, _slice(args), results=args.results,
                     plugins=args.plugins).text())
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
                             skip_damaged=args.skip_damaged, force=args.force))
    return 0


def cmd_export(args) -> int:
    info = api.export(args.study, args.format, results=args.results, out=args.out,
                      skip_damaged=args.skip_damaged, force=args.force)
    _say_damaged(info["store"], info["damaged"])
    print(f"{info['n']} runs of {info['study']} written to {info['out']}")
    return 0


def cmd_reproduce(args) -> int:
    if args.dry_run:
        print(api.reproduce_dry_run(args.starts, _options(args), results=args.results,
                                    out=args.out, force=args.force, warn=_warn).text())
        return 0
    info = api.reproduce(args.starts, _options(args), results=args.results, out=args.out,
                         progress=not args.quiet, say=_say, warn=_warn,
                         done=lambda r, rep: (_print_run(r), _print_report(rep)),
                         force=args.force)
    print(f"side-by-side report written to {info['html'].parent}: open {info['html']} or "
          f"read {info['markdown']}")
    return 0


def cmd_compare(args) -> int:
    result = api.compare(args.first, args.second, results=args.results, against=args.against,
                         out=args.out, force=args.force)
    print(result.text())
    if args.out:
        print(f"comparison page written to {args.out}")
    return 0 if result.agrees else 1


def cmd_backends(args) -> int:
    api.use_plugins(args.plugins)
    print("\n".join(api.backend_table(args.verbose)))
    return 0


def cmd_presets(args) -> int:
    api.use_plugins(args.plugins)
    print("\n".join(api.preset_table(args.study, args.verbose)))
    return 0


def cmd_check_backend(args) -> int:
    checks = api.check_backend(args.name, args.plugins, args.experiment,
                               say=lambda c: _say(c.line()))
    failed = [c.name for c in checks if c.failed]
    print(f"{args.name}: {len(checks) - len(failed)} of {len(checks)} checks passed or skipped"
          + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


def cmd_list(args) -> int:
    api.use_plugins(args.plugins)
    print("\n".join(api.list_lines(args.what, args.study, args.verbose)))
    return 0


def cmd_optima(args) -> int:
    problems = api.optima_problems(args.problem, args.experiments, args.objectives, args.nodes)
    ok = api.optima(problems, check=args.check, adopt=args.adopt, starts=args.starts,
                    results=args.results, out=args.out, options=RunOptions(args.workers, "process"),
                    say=_say, warn=_warn)
    return 0 if ok else 1


#: Each command's function, by the name ``build_parser`` gives it.
COMMANDS = {"evaluate": cmd_evaluate, "trajectory": cmd_trajectory, "plan": cmd_plan,
            "fly": cmd_fly, "run": cmd_run, "reproduce": cmd_reproduce, "status": cmd_status,
            "report": cmd_report, "compare": cmd_compare,
            "export": cmd_export, "optima": cmd_optima, "backends": cmd_backends,
            "presets": cmd_presets, "check-backend": cmd_check_backend,
            "list": cmd_list}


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
        status = COMMANDS[args.command](args)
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
