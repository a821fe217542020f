"""Provenance of a report: what made the page (commit, clean or dirty source tree, machine,
versions, build time) and what made its runs (as their store recorded it, and their
total compute time)."""
from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Iterable, Mapping
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import pandas as pd

from idto_study.runners.studies.runs import machine

__all__ = ["report_provenance"]


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "absent"


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h" if seconds >= 3600 else f"{seconds / 60:.1f} min"


def _runs_made(envs: Iterable[Mapping[str, Any]]) -> list[tuple[str, str]]:
    """One line per distinct (commit, CPU, workers) the store's environments record."""
    seen: dict[tuple[str, str, str], bool] = {}
    for env in envs:
        key = (str(env.get("git_commit") or "unknown")[:10], str(env.get("cpu") or "unknown"),
               str(env.get("workers", "?")))
        seen[key] = seen.get(key, False) or bool(env.get("git_dirty"))
    return [("Runs made by", f"commit {c}{' (tree dirty as stamped)' if d else ''}, on {cpu}, "
             f"{w} worker(s)") for (c, cpu, w), d in seen.items()]


def report_provenance(envs: Iterable[Mapping[str, Any]], runs: pd.DataFrame | None,
                      started: float, time_column: str = "task_time") -> list[tuple[str, str]]:
    """(item, value) rows of the provenance section.

    ``envs`` are the store's recorded environments (oldest first), ``runs`` its records
    (their ``time_column`` summed as the runs' compute time), ``started`` the
    ``time.perf_counter()`` at the start of the build. A stamp from before the generated
    outputs were excluded from "dirty" counted the store itself, hence "as stamped"."""
    here = machine()
    rows = [("Report made", _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")),
            ("Report code", f"commit {here['git_commit'][:10] or 'unknown'}, source tree "
                            f"{'dirty' if here['git_dirty'] else 'clean'}"),
            ("Report machine", f"{here['cpu']}, {here['cores']} cores"),
            ("Versions", f"Python {here['python']}, Drake {here['drake']}, NumPy "
                         f"{here['numpy']}, SciPy {here['scipy']}, pandas "
                         f"{_version('pandas')}, matplotlib {_version('matplotlib')}")]
    rows += _runs_made(envs)
    if runs is not None and len(runs) and time_column in runs.columns:
        total = float(pd.to_numeric(runs[time_column], errors="coerce").fillna(0).sum())
        rows.append(("Runs' compute time", f"{_hours(total)} over {len(runs)} records "
                                           f"(sum of {time_column})"))
    rows.append(("Report build time", f"{time.perf_counter() - started:.0f} s"))
    return rows
