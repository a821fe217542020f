"""The arguments of every ``idto-study`` command (:mod:`idto_study.cli` runs them).

Kept apart from the commands so that each stays small: this module only declares flags,
their defaults and help texts. It imports nothing heavy (a test checks): ``--help``,
``--version`` and a bad flag answer before numpy, Drake or the report load.
"""
from __future__ import annotations

import argparse
from typing import NoReturn

from idto_study.report.stores.formats import FORMATS
from idto_study.runners.engine.names import DEFAULT_GRACE, EXECUTORS

__all__ = ["OneLineParser", "build_parser", "join_vector_options", "package_version"]

#: The objective flag's help (the names are checked when the problem is built, against the
#: registry, which plugins extend: the parser does not load it).
OBJECTIVE_HELP = "override the problem file's objective: paper (Eq. 2), fuel, or a registered one"


class OneLineParser(argparse.ArgumentParser):
    """A parser whose errors are the CLI's one line (exit 2); the usage block is for ``--help``."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} -- fix: see '{self.prog} --help'\n")


def package_version() -> str:
    """The installed distribution's version (its metadata: no package import)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("idto-study")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


#: The line ``idto-study --help`` opens with.
DESCRIPTION = "optimiser comparison for IDTO trajectory planning (Theron et al., ICAS 2018)"


def build_parser(description: str = DESCRIPTION) -> argparse.ArgumentParser:
    """The parser of every command (the command's name is ``args.command``)."""
    p = OneLineParser(prog="idto-study", description=description)
    p.add_argument("--version", action="version", version=f"idto-study {package_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    def problem_args(sp):
        sp.add_argument("--experiment", "-e", required=True, help="scenario: 1, 2, 3 or exp1..exp3")
        sp.add_argument("--problem", help="problem TOML (default: the packaged problem.toml)")
        sp.add_argument("--objective", metavar="NAME", help=OBJECTIVE_HELP)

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
        sp.add_argument("--workers", type=int, default=None,
                        help="worker processes (default: one per core; the inline executor "
                             "runs in this process)")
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

    def plugins_arg(sp):
        sp.add_argument("--plugins", metavar="MODULE_OR_FILE[,...]",
                        help="modules or .py files of yours that register backends (a module "
                             "importable from the current folder, or a path); also read from "
                             "the IDTO_STUDY_PLUGINS environment variable")

    def dry_run_arg(sp):
        sp.add_argument("--dry-run", action="store_true",
                        help="print the runs to do and already stored, and the time they "
                             "should take; run nothing, write nothing")

    def damaged_arg(sp):
        sp.add_argument("--skip-damaged", action="store_true",
                        help="leave out stored records that cannot be read (named on stderr)")

    sp = sub.add_parser("evaluate", help="objective, constraints and feasibility of one design")
    problem_args(sp)
    sp.add_argument("--design", required=True, help="a_x0,a_xf,a_y0,a_yf,a_z0,a_zf,t_f")
    sp.add_argument("--json", action="store_true")

    sp = sub.add_parser("trajectory", help="a design or a stored run sampled at N points: state, "
                        "controls and every constraint's margin (an audit table)")
    sp.add_argument("--experiment", "-e", help="scenario of --design: 1, 2, 3 or exp1..exp3")
    sp.add_argument("--problem", help="problem TOML (default: the packaged problem.toml)")
    sp.add_argument("--objective", metavar="NAME", help=OBJECTIVE_HELP)
    sp.add_argument("--design", help="a_x0,a_xf,a_y0,a_yf,a_z0,a_zf,t_f")
    sp.add_argument("--study", help="with --key: the study whose store holds the run")
    sp.add_argument("--results", help="with --key: results root (default: ./results)")
    sp.add_argument("--key", help="a stored run, by name EXPERIMENT/CONFIGURATION/START (e.g. "
                    "exp3/paper-ip/17, as export's columns give it; /POINT added in a study with "
                    "design points) or by its key; its problem is the one stored with it")
    sp.add_argument("--samples", type=int, default=2000, help="points along the path (default 2000)")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--csv", action="store_true", help="the table as CSV (one row per sample)")
    g.add_argument("--json", action="store_true", help="the table and its summary as JSON")
    sp.add_argument("--out", help="write to this file instead of the terminal")
    sp.add_argument("--force", action="store_true",
                    help="replace --out even if idto-study did not write it")

    sp = sub.add_parser("plan", help="one solve with one backend or preset (exit 1: infeasible)",
                        description="One solve with one backend or preset (exit 1: "
                        "infeasible). Its t_calc is a warm solve's: loading the compiled "
                        "kernel and the backend's models and first calls happen before the "
                        "clock; building the program is inside it.")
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
    plugins_arg(sp)

    sp = sub.add_parser("fly", help="one mission flown in closed loop (exit 1 if it fails)")
    sp.add_argument("study", nargs="?", default="mission", help="mission study (default: mission)")
    sp.add_argument("--preset", "-p", default="realtime", help="configuration or baseline (oracle, "
                    "omniscient, no-replan) (default: realtime; 'idto-study list presets')")
    sp.add_argument("--mission", "-m", default="0", help="mission index or name, e.g. 5 or "
                    "random-001/w2 (default 0: exp3-hidden; 'idto-study list missions' pairs them)")
    sp.add_argument("--html", help="also write the interactive 3D replay (Meshcat) to this file")
    sp.add_argument("--force", action="store_true",
                    help="replace --html even if idto-study did not write it")
    sp.add_argument("--no-replan", action="store_true",
                    help="fly the pre-flight plan only (the autopilot still tracks it)")
    sp.add_argument("--wind", metavar="WX,WY,WZ", help="steady wind [m/s, NED] (default: the mission's)")
    sp.add_argument("--gust-sigma", type=float, metavar="S",
                    help="gust intensity [m/s] (default: the mission's)")
    sp.add_argument("--simulator", choices=("fast", "drake"), help="compiled (fast) or the Drake "
                    "diagram (the reference) (default: the study's)")
    sp.add_argument("--latency", help='"measured", "model" or "fixed:SECONDS" (default: the study\'s)')
    sp.add_argument("--json", action="store_true", help="one JSON object on stdout")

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
    plugins_arg(sp)
    dry_run_arg(sp)

    sp = sub.add_parser("reproduce", help="the main job: the paper studies, their reports and verdicts")
    sp.add_argument("--starts", type=int, help="use the first N of the studies' LHS starts")
    sp.add_argument("--results", help="results root (default: ./results)")
    sp.add_argument("--out", help="report root (default: ./report); the reports go to "
                                  "OUT/paper, OUT/paper-fuel and OUT/reproduce")
    sp.add_argument("--force", action="store_true",
                    help="replace report folders even if idto-study did not build them")
    run_args(sp)
    dry_run_arg(sp)

    sp = sub.add_parser("status", help="what is done and missing of a study (or a slice)")
    slice_args(sp)
    plugins_arg(sp)

    sp = sub.add_parser("report", help="tables and figures of a study's results")
    study_arg(sp)
    sp.add_argument("--out", help="output folder (default: ./report/STUDY)")
    sp.add_argument("--force", action="store_true",
                    help="replace --out whole even if it is not a report idto-study built")
    damaged_arg(sp)

    sp = sub.add_parser("export", help="one flat row per run, as CSV or Parquet")
    study_arg(sp)
    sp.add_argument("--format", choices=FORMATS, default="csv")
    sp.add_argument("--out", help="output file (default: RESULTS/STUDY/runs.FORMAT)")
    sp.add_argument("--force", action="store_true",
                    help="replace --out even if idto-study did not write it")
    damaged_arg(sp)

    sp = sub.add_parser("compare", help="two stores of one study: do they agree? (the rule "
                        "reproduce applies to the committed reference; exit 1: they differ)",
                        description="compare STUDY sets RESULTS/STUDY against AGAINST/STUDY "
                        "(default: ./results against the committed results/reference); "
                        "compare STORE STORE sets two stores by path (a runs.sqlite or its "
                        "study folder). The first is the new store, the second the reference.")
    sp.add_argument("first", metavar="STUDY|STORE", help="a study name (or file), or the new "
                                                         "store's path")
    sp.add_argument("second", metavar="STORE", nargs="?",
                    help="the reference store's path (then the first is a store too)")
    sp.add_argument("--results", help="with a STUDY: the new store's results root (default: "
                                      "./results)")
    sp.add_argument("--against", help="with a STUDY: the reference's results root or store "
                                      "(default: the committed results/reference)")
    sp.add_argument("--out", help="also write the comparison page (agreement.csv, verdicts, "
                                  "index.html) to this folder")
    sp.add_argument("--force", action="store_true",
                    help="replace --out even if idto-study did not build it")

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

    sp = sub.add_parser("backends", help="list the solver backends")
    sp.add_argument("--verbose", "-v", action="store_true",
                    help="with their settings (default, type and range, meaning)")
    plugins_arg(sp)

    sp = sub.add_parser("presets", help="list the presets (named solver configurations) and the "
                        "flight baselines")
    sp.add_argument("--study", help="the presets a study sees (default: the packaged presets.toml)")
    sp.add_argument("--verbose", "-v", action="store_true", help="with every setting")
    plugins_arg(sp)

    sp = sub.add_parser("check-backend", help="the extension checks of one backend (a plugin's): "
                        "settings, a tiny solve, budgets, seeds, the dense judge, faults "
                        "(exit 1 if one fails)")
    sp.add_argument("name", help="backend name (see 'idto-study backends')")
    sp.add_argument("--experiment", "-e", default="1",
                    help="scenario of the solves: 1, 2, 3 or exp1..exp3 (default 1)")
    plugins_arg(sp)
    plugins_arg(list_args(sub))  # a plugin's backends and presets are listed too
    return p


#: ``list``'s help: its grammar, what each word lists, and the names it shows.
LIST_HELP = """\
what exists, by the names the commands take:
  idto-study list                    the studies, one line each (also: list studies)
  idto-study list STUDY              a study's experiments, configurations and starts
  idto-study list presets            the presets and the flight baselines (oracle,
                                     omniscient, no-replan); --study S: those S sees
  idto-study list missions           a mission study's missions by index and name
                                     (fly --mission takes either); --study S: S's
  idto-study list backends           the solver backends (-v: their settings)
  idto-study list objectives         the objectives (--objective, [model] objective)
A stored run is named EXPERIMENT/CONFIGURATION/START, e.g. exp3/paper-ip/17 (the
experiment, configuration and start_index columns of export), wherever a run key is
taken (trajectory --key); a study with design points adds /POINT. A study named like
one of the words above is listed by its path (list ./presets.toml)."""


def list_args(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """The ``list`` command: ``list [studies|presets|missions|backends|objectives|STUDY]``."""
    sp = sub.add_parser("list", help="list studies, a study's experiments, presets and "
                        "baselines, missions, backends or objectives",
                        description=LIST_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("what", nargs="?", metavar="studies|STUDY|presets|missions|backends|objectives",
                    help="what to list (default: studies)")
    sp.add_argument("--study", help="with presets or missions: the study whose presets or "
                                    "missions (default: the packaged presets; the mission study)")
    sp.add_argument("--verbose", "-v", action="store_true",
                    help="with presets or backends: every setting")
    return sp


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
