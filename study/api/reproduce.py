"""The main job (reproduce) and the agreement of two stores (compare), by the rule reproduce applies."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from idto_study.api.inputs import (
    REFERENCE_RESULTS,
    RunOptions,
    Say,
    UsageError,
    open_store,
    quiet,
    store_path,
)
from idto_study.api.studies import RunDone, Slice, dry_run, kind_of, load, report, run

if TYPE_CHECKING:  # types only: importing them costs seconds (pandas, the report, the engine)

    from idto_study.dry_run import DryRuns
    from idto_study.report.pages.compare_stores import Comparison


REPRODUCE_STUDIES = {"Eq. 2": "paper", "fuel": "paper-fuel"}


def reproduce_dry_run(starts: int | None = None, options: RunOptions = RunOptions(), *,
                      results: str | Path | None = None, out: str | Path | None = None,
                      force: bool = False, warn: Say = quiet) -> DryRuns:
    """:func:`dry_run` of each study :func:`reproduce` runs, in its order (each study's
    held-out starts first; ``.plans``, ``.text()``); the report folders are checked as
    :func:`reproduce` checks them, so a dry run refuses what the run would refuse."""
    from idto_study.dry_run import DryRuns
    from idto_study.study_file import load_study
    _check_reproduce_folders(out, force)
    opts = options.checked(warn)  # warned once, not once a study
    names = [n for name in REPRODUCE_STUDIES.values()
             for n in (load_study(name).heldout, name) if n]
    return DryRuns([dry_run(n, Slice(starts=starts), opts, results=results) for n in names])


def _check_reproduce_folders(out: str | Path | None, force: bool) -> Path:
    """The report root of :func:`reproduce`; its folders refused before any run."""
    from idto_study.report.atomic import check_report_folder
    out_root = Path(out) if out else Path.cwd() / "report"
    for name in (*REPRODUCE_STUDIES.values(), "reproduce"):
        check_report_folder(out_root / name, force)
    return out_root


def reproduce(starts: int | None = None, options: RunOptions = RunOptions(), *,
              results: str | Path | None = None, out: str | Path | None = None,
              progress: bool = False, say: Say = quiet, warn: Say = quiet,
              done: Callable[[RunDone, dict[str, Any]], None] | None = None,
              force: bool = False) -> dict[str, Any]:
    """The main job: the paper study with both objectives, each reported, then side by
    side. ``done(run, report)`` is called after each study; ``force`` replaces report
    folders this tool did not build."""
    from idto_study.report.pages.comparison import build_comparison
    from idto_study.study_file import load_study
    out_root = _check_reproduce_folders(out, force)  # refused before any run
    stores, reports, objectives, heldouts, ref_heldouts = {}, {}, {}, {}, {}
    for label, name in REPRODUCE_STUDIES.items():
        st = load_study(name)
        if st.heldout:  # its held-out starts first: the study's verdicts are judged there too
            say(f"== {st.heldout} (held-out starts of {name}) ==")
            run(st.heldout, Slice(starts=starts), options, results=results, progress=progress,
                say=say, warn=warn)
            heldouts[label] = store_path(st.heldout, results)
            if (REFERENCE_RESULTS / st.heldout / "runs.sqlite").is_file():
                ref_heldouts[label] = REFERENCE_RESULTS / st.heldout / "runs.sqlite"
        say(f"== {name} ({label}) ==")
        r = run(name, Slice(starts=starts), options, results=results, progress=progress,
                say=say, warn=warn)
        info = report(name, results=results, out=out_root / name, force=force)
        if done is not None:
            done(r, info)
        stores[label], reports[label] = r.store, out_root / name
        objectives[label] = st.problem_file.model.objective
    references = {label: REFERENCE_RESULTS / name / "runs.sqlite"
                  for label, name in REPRODUCE_STUDIES.items()
                  if (REFERENCE_RESULTS / name / "runs.sqlite").is_file()}
    return build_comparison(stores, reports, out_root / "reproduce", objectives=objectives,
                            references=references, force=force, heldouts=heldouts,
                            reference_heldouts=ref_heldouts)


# ------------------------------------------------------------------ two stores
def compare(first: str, second: str | None = None, *, results: str | Path | None = None,
            against: str | Path | None = None, out: str | Path | None = None,
            force: bool = False) -> Comparison:
    """Two stores of one study judged by the agreement rule ``reproduce`` applies to its
    runs and the committed reference (:mod:`idto_study.report.pages.compare_stores`);
    ``.agrees`` says whether every cell agrees, ``.text()`` the table and the verdict.

    Two forms: ``compare(STUDY, results=, against=)`` sets ``RESULTS/STUDY`` (default
    ``./results``) against ``AGAINST/STUDY`` (default the committed ``results/reference``;
    ``against`` may also be a store or its study folder); ``compare(STORE, STORE)`` sets
    two stores by path (a ``runs.sqlite`` or the folder holding it). The first is the new
    one, the second the reference. ``out`` also writes the comparison page (the
    ``reproduce`` page's builder, :func:`report.pages.comparison.build_comparison`).
    Everything is checked before a run is read: a bad pair raises :class:`UsageError`.
    """
    from idto_study.report.atomic import check_report_folder
    from idto_study.report.pages.compare_stores import compare_stores
    from idto_study.report.pages.comparison import build_comparison
    from idto_study.report.stores.read import PairError, check_pair
    if out is not None:
        check_report_folder(Path(out), force)
    if second is None:
        new, reference = _study_pair(first, results, against)
    elif results is not None or against is not None:
        raise UsageError("--results / --against: only with one STUDY argument -- fix: give "
                         "'compare STUDY --results ROOT --against ROOT', or two stores")
    else:
        new, reference = _store_arg(first), _store_arg(second)
    try:
        pair = check_pair(new, reference)
        result = compare_stores(pair)
    except PairError as exc:
        raise UsageError(str(exc)) from None
    if out is not None:
        build_comparison({pair.study: new}, {}, Path(out), force=force,
                         objectives={pair.study: _objective_of(new)},
                         references={pair.study: reference})
    return result


def _store_arg(text: str | Path, study: str | None = None) -> Path:
    """A store given by path: a ``runs.sqlite`` file, the study folder holding one, or
    (with ``study``: ``--against``) a results root holding ``STUDY/runs.sqlite``."""
    path = Path(text)
    for candidate in (path, path / "runs.sqlite",
                      *((path / study / "runs.sqlite",) if study else ())):
        if candidate.is_file():
            return candidate
    if study:
        raise UsageError(f"--against {text}: no store of study {study} there (a runs.sqlite, "
                         f"its study folder, or a results root holding {study}/runs.sqlite) "
                         "-- fix: e.g. --against results/reference")
    raise UsageError(f"{text}: no such store (a runs.sqlite, or the study folder holding one) "
                     "-- fix: give two stores, e.g. results/paper results/reference/paper, or "
                     "a study alone: 'compare STUDY [--results ROOT] [--against ROOT]'")


def _study_pair(name: str, results: str | Path | None,
                against: str | Path | None) -> tuple[Path, Path]:
    """``RESULTS/STUDY`` and ``AGAINST/STUDY`` (default: the committed reference)."""
    st = load(name)
    if (noun := kind_of(st).noun) != "run":
        raise UsageError(f"{name}: a {'mission' if noun == 'flight' else 'peers'} "
                         "study -- fix: compare judges optimisation runs (a paper or backends "
                         "study)")
    new = store_path(st.name, results)
    if not new.is_file():
        raise UsageError(f"no results for study {st.name} at {new} -- fix: run 'idto-study run "
                         f"{name}' first, or give --results ROOT")
    if against is None and not (REFERENCE_RESULTS / st.name / "runs.sqlite").is_file():
        raise UsageError(f"study {st.name}: no committed reference store at "
                         f"{REFERENCE_RESULTS / st.name} -- fix: give --against ROOT")
    return new, _store_arg(against or REFERENCE_RESULTS, st.name)


def _objective_of(path: Path) -> str | None:
    """The objective a store's runs were made with (one of them, should they differ:
    it only decides whether the page adds the note of Eq. 2 as printed)."""
    from idto_study.report.stores.export import run_objectives
    with open_store(path, readonly=True) as store:
        names = run_objectives(store)
    return next(iter(names.values()), None)


