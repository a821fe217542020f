"""The one way a page is published: built in a temporary folder beside its report folder,
moved in whole when complete (:func:`report.atomic.building`), its returned paths moved
with it, then the site's index and glossary rewritten (:func:`report.pages.site.write_site`).
A build that fails leaves no half-written folder and a previous report as it was.

A store with nothing in it gives the same one-line error for every page kind
(:func:`nothing_to_report`), which the command line prints and exits 2 on.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from idto_study.report.atomic import NothingToReport, building, relocate
from idto_study.report.pages.site import write_site

__all__ = ["publish", "nothing_to_report"]


def publish(out_dir: str | Path, write: Callable[[Path], dict[str, Any]], *,
            keep: Iterable[str | Path] = (), force: bool = False) -> dict[str, Any]:
    """Build a page with ``write(folder)`` and publish it as ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        The report folder (replaced whole; see :func:`report.atomic.building`).
    write : callable
        Writes every file of the page into the folder it is given and returns what it
        wrote (paths inside that folder, in dicts, lists or tuples).
    keep : iterable of path
        Paths that must not lie inside ``out_dir`` (the stores the page reads).
    force : bool
        Replace a folder that is not a report this tool built.

    Returns
    -------
    dict
        What ``write`` returned, its paths moved to ``out_dir``.
    """
    out = Path(out_dir)
    with building(out, keep=list(keep), force=force) as tmp:
        info = write(tmp)
    info = relocate(info, tmp, out)
    write_site(out.parent)
    return info


def nothing_to_report(store: str | Path, what: str, study: str) -> NothingToReport:
    """The error of a store that holds no ``what`` (runs, flights, solves) for ``study``."""
    return NothingToReport(f"{store} holds no {what}: nothing to report; run "
                           f"'idto-study run {study}' first")
