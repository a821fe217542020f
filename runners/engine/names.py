"""The engine's option names and defaults, in a module that imports nothing.

The command line's parser offers them (``--executor``, ``--grace``) without loading the
engine, so that ``idto-study --help`` answers in milliseconds; the engine imports them
from here, their one home.
"""
from __future__ import annotations

__all__ = ["DEFAULT_GRACE", "EXECUTORS"]

#: The executors of :func:`idto_study.runners.engine.loop.make_executor`.
EXECUTORS = ("process", "inline", "dask")
#: Time a run may take beyond its preset's ``max_time`` before its worker is killed [s].
DEFAULT_GRACE = 10.0
