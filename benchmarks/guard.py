"""A hard wall-clock limit for every benchmark script, so that a regression cannot hang it.

``run(main)`` calls ``main()`` under :func:`runners.engine.executors.in_process_limit`: past
``IDTO_BENCH_LIMIT`` seconds (default 7200, two hours: the longest benchmark here takes
under one) the script prints one line and exits 1, whatever the solver is doing.

A script's result file (``--json PATH``, ``--out PATH``) is checked before the benchmark
starts and written by :func:`write_result`, as every output of the tool is
(:func:`report.atomic.write_file`): whole, and never over a file the tool did not write
(the committed result files are in this folder's ledger). A refusal or a failed write
is one line and exit 2.
"""
from __future__ import annotations

import argparse
import datetime
import math
import os
import sys
from collections.abc import Callable

from idto_study.report.atomic import OutputError, check_output, write_file
from idto_study.runners.engine.executors import in_process_limit
from idto_study.runners.studies.runs import machine as _machine

DEFAULT_LIMIT = 7200.0


def _targets(argv: list[str]) -> list[str]:
    """The result files a command line names (``--json X``, ``--out=X``, ...)."""
    out = []
    for i, a in enumerate(argv):
        for flag in ("--json", "--out"):
            if a == flag and i + 1 < len(argv):
                out.append(argv[i + 1])
            elif a.startswith(flag + "="):
                out.append(a.split("=", 1)[1])
    return out


def write_result(path: str | os.PathLike, text: str) -> None:
    """Write a benchmark's result file (see the module doc)."""
    write_file(path, lambda tmp: tmp.write_text(text if text.endswith("\n") else text + "\n"),
               hint=HINT)


HINT = "delete it first if it is yours to replace"


def run(main: Callable[[], object]) -> None:
    name = os.path.basename(sys.argv[0])
    try:
        for target in _targets(sys.argv[1:]):
            check_output(target, hint=HINT)
        _limited(main, name)
    except OutputError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        sys.exit(2)


def _limited(main: Callable[[], object], name: str) -> None:
    try:
        limit = float(os.environ.get("IDTO_BENCH_LIMIT", DEFAULT_LIMIT))
    except ValueError:
        limit = DEFAULT_LIMIT
    if not (math.isfinite(limit) and limit > 0):  # a bad value never disables the limit
        limit = DEFAULT_LIMIT
    with in_process_limit(limit, f"{name}: error: over its hard limit of {limit:g} s "
                                 "(IDTO_BENCH_LIMIT) and stopped"):
        main()


def starts_args(doc: str, default: int, json_help: str) -> argparse.Namespace:
    """``--starts N`` (>= 1) and ``--json PATH``, the arguments of the study benchmarks."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--starts", type=int, default=default)
    ap.add_argument("--json", help=json_help)
    args = ap.parse_args()
    if args.starts < 1:
        ap.error("--starts must be >= 1")
    return args


def machine() -> dict:
    """The machine, versions and commit of a benchmark's result file, with the date."""
    return dict(_machine(), date=datetime.datetime.now(datetime.UTC).isoformat(
        timespec="seconds"))
