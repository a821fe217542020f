"""The one reader of a result store for every page kind: the runs of a study (with their
environments), the flights of a mission study (with their inputs), the solves of the peers
study and the machines a store's runs were made on. Nothing else in the report opens a
store."""
from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from idto_study.formulations.quality import ReferenceOptima
from idto_study.report.atomic import ReportError
from idto_study.report.stores.runs import STUDY_ORDER, prepare_runs, refresh_quality
from idto_study.runners.engine.store import ResultStore

__all__ = ["load_runs", "read_flights", "read_solves", "machines", "store_machines", "PairError",
           "StorePair", "check_pair"]


@contextlib.contextmanager
def _opened(path: str | Path, what: str = "results store", *, skip_damaged: bool = False,
            must_exist: bool = True) -> Iterator[ResultStore]:
    """The store at ``path``, read-only (the one place the report opens a store)."""
    if must_exist and not Path(path).exists():
        raise FileNotFoundError(f"{what} not found: {path}")
    with ResultStore(path, readonly=True, skip_damaged=skip_damaged) as store:
        yield store


def load_runs(store_path: str | Path, study_name: str | None = None,
              optima: ReferenceOptima | None = None, *, skip_damaged: bool = False,
              experiments: Sequence[str] | None = None) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Runs (prepared, see :func:`report.stores.runs.prepare_runs`) and environment of a store.

    Parameters
    ----------
    store_path : str or Path
        The SQLite store written by the batch runner.
    study_name : str, optional
        Keep only the runs of this study (when the store has a ``study`` column).
    optima : ReferenceOptima, optional
        Current reference optima: gaps logged against an older reference are
        re-derived from the logged objectives (see :func:`report.stores.runs.refresh_quality`).
    skip_damaged : bool
        Leave out rows whose JSON cannot be read (their keys in ``runs.attrs["damaged"]``)
        instead of raising :class:`runners.engine.store.DamagedRecord`.
    experiments : sequence of str, optional
        The study's experiment names in study order (``runs.attrs[STUDY_ORDER]``, see
        :func:`report.stores.runs.experiment_order`); without them the report orders the
        experiments it finds by name.

    Returns
    -------
    (pandas.DataFrame, dict)
    """
    with _opened(store_path, skip_damaged=skip_damaged) as store:
        runs = store.to_dataframe()
        env = store.environment()
        history = [e["info"] for e in store.environment_history()]
        damaged = list(store.damaged)
    runs = prepare_runs(runs)
    if study_name is not None and runs["study"].notna().any():
        runs = runs[runs["study"] == study_name].reset_index(drop=True)
    runs, n = refresh_quality(runs, optima)
    runs.attrs["quality_refreshed"] = n
    runs.attrs["damaged"] = damaged
    runs.attrs["environments"] = history or [env]
    runs.attrs[STUDY_ORDER] = list(experiments) if experiments is not None else None
    return runs, env


def store_machines(path: str | Path) -> set[str]:
    """:func:`machines` of the store at ``path``."""
    with _opened(path, must_exist=False) as store:
        return machines([e["info"] for e in store.environment_history()])


def read_flights(path: str | Path, skip_damaged: bool = False
                 ) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]], dict[str, Any], list[str]]:
    """A mission store's flight records, each record's inputs (by key), its environment
    and the keys of the damaged records left out (``skip_damaged``)."""
    with _opened(path, "mission store", skip_damaged=skip_damaged) as store:
        recs = store.records()
        damaged = list(store.damaged)
        docs = {r["key"]: (store.inputs(r["config_hash"]) if r.get("config_hash") else None) or {}
                for r in recs}
        env = store.environment()
    return recs, docs, env, damaged


def read_solves(path: str | Path, skip_damaged: bool = False
                ) -> tuple[pd.DataFrame, list[str], list[dict]]:
    """The peers store's solves (one row each), the keys of the damaged records left out
    and its environment history."""
    with _opened(path, "peers store", skip_damaged=skip_damaged, must_exist=False) as store:
        df = store.to_dataframe()
        envs = store.environment_history()
        damaged = list(getattr(store, "damaged", []))
    return df, damaged, envs


def machines(history: list[Mapping[str, Any]]) -> set[str]:
    """The (CPU, numba version and target, numpy's SIMD targets) a store's environment
    history names: what decided the last bits of its runs. A stamp without a target (made
    before they were recorded) names ``?``: never taken for the same bits as another."""
    return {f"{e.get('cpu') or '?'} (numba {e.get('numba') or '?'}, target "
            f"{e.get('numba_target') or '?'}, numpy {e.get('numpy_simd') or '?'})"
            for e in history}


class PairError(ReportError):
    """Two stores that cannot be compared; one line naming the file, the field and the fix."""


@dataclass(frozen=True)
class StorePair:
    """Two comparable stores (``new`` set against ``reference``) and what they share."""
    study: str
    new: Path
    reference: Path
    common: int
    only_new: int
    only_reference: int
    #: Runs both hold whose recorded inputs differ (other code or files made one of them).
    other_inputs: int


def _study_of(store: ResultStore) -> str:
    study = store.recorded_study()
    if study is None:
        raise PairError(f"{store.path}: records no study (an empty store, or one of an older "
                        "idto-study) -- fix: give a store a run has written runs into")
    return study


def check_pair(new: str | Path, reference: str | Path) -> StorePair:
    """Check that two stores can be compared, reading their keys and identities only.

    Raises
    ------
    PairError
        A store is missing, both are one file, their recorded studies differ, they share
        no run, or their runs are not optimisation runs (flights, peer solves).
    StoreError
        A file is not a results store.
    """
    new, reference = Path(new), Path(reference)
    for p in (new, reference):
        if not p.is_file():
            raise PairError(f"{p}: no such results store -- fix: give a runs.sqlite file or the "
                            "study folder holding it (RESULTS/STUDY)")
    if new.resolve() == reference.resolve():
        raise PairError(f"{new}: the same store twice -- fix: give two stores, e.g. your run "
                        "and the committed one under results/reference")
    with _opened(new, must_exist=False) as a, _opened(reference, must_exist=False) as b:
        study, other = _study_of(a), _study_of(b)
        if study != other:
            raise PairError(f"{new} holds runs of study {study!r}, {reference} of {other!r} -- "
                            "fix: compare two stores of one study")
        ids_a, ids_b = a.identities(), b.identities()
        common = sorted(ids_a.keys() & ids_b.keys())
        if not common:
            raise PairError(f"{new} and {reference} hold no run in common -- fix: run the same "
                            "slice (experiments, configurations, starts) into both")
        if "nfval" not in a.get(common[0]):
            raise PairError(f"{new}: study {study!r} holds no optimisation runs (flights or peer "
                            "solves) -- fix: compare the stores of a paper or backends "
                            "study")
        n_other = sum(ids_a[k][0] != ids_b[k][0] for k in common)
    return StorePair(study, new, reference, len(common), len(ids_a) - len(common),
                     len(ids_b) - len(common), n_other)
