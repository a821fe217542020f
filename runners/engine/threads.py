"""One thread per BLAS, OpenMP and numba pool: what every process that solves starts with.

scipy's SLSQP core calls OpenBLAS, and OpenBLAS with two threads gives other iterates
than with one (the real-time planner's designs differed between the two on Eq. 2 and in
the last digits on fuel), so a pool sized to the machine would make a plan depend on its
core count. Workers set these before Python starts (``executors.deaf_python``); the
``idto-study`` entry point before it imports numpy. A value the user set is kept.
This module imports nothing, so it can run first.
"""
from __future__ import annotations

import os
from collections.abc import MutableMapping

#: The variables, each set to 1 unless already set.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMBA_NUM_THREADS")


def pin_threads(environ: MutableMapping[str, str] = os.environ) -> None:
    """Set each of :data:`THREAD_VARIABLES` to 1 where unset (before numpy loads)."""
    for name in THREAD_VARIABLES:
        environ.setdefault(name, "1")
