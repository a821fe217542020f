"""A hard wall-clock limit for every benchmark script, so that a regression cannot hang it.

``run(main)`` calls ``main()`` under :func:`runners.engine.executors.in_process_limit`: past
``IDTO_BENCH_LIMIT`` seconds (default 7200, two hours: the longest benchmark here takes
under one) the script prints one line and exits 1, whatever the solver is doing.
"""
from __future__ import annotations

import argparse
import datetime
import math
import os
import sys
from collections.abc import Callable

from runners.engine.executors import in_process_limit
from runners.studies.runs import machine as _machine

DEFAULT_LIMIT = 7200.0


def run(main: Callable[[], object]) -> None:
    try:
        limit = float(os.environ.get("IDTO_BENCH_LIMIT", DEFAULT_LIMIT))
    except ValueError:
        limit = DEFAULT_LIMIT
    if not (math.isfinite(limit) and limit > 0):  # a bad value never disables the limit
        limit = DEFAULT_LIMIT
    name = os.path.basename(sys.argv[0])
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
