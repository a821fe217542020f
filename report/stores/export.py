"""Data out: one flat row per run (inputs, outcome, quality, design, provenance) as CSV
or Parquet.

For pandas, R or a spreadsheet. Parquet goes through pyarrow, an optional extra
(``pip install -e ".[parquet]"`` in the clone); without it :func:`export_runs` raises an
ImportError that says so.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd

from idto_study.formulations.extras import install_hint
from idto_study.formulations.problem import DESIGN_NAMES
from idto_study.report.atomic import check_output, write_file
from idto_study.report.stores.formats import FORMATS
from idto_study.runners.engine.store import ResultStore

#: Columns in order (those a store lacks, e.g. gaps before quality was logged, are NaN).
COLUMNS = ("key", "study", "experiment", "scenario", "configuration", "ablation_label",
           "start_index", "input_hash", "config_hash", "backend", "preset", "seed", "status",
           "success", "objective", "gap", "reference_objective", "within_1pct", "t_calc",
           "nfval", "ngrad", "t_f", "max_violation", "native_status", "message")


#: Columns after the design variables (those above keep their places): the objective the
#: run was made with (from its inputs document), the machine (the CPU of the environment
#: recorded when its batch started; the host of its batch, empty for runs stored before
#: batches were recorded), when it was stored (UTC) and its dense judgement as stored
#: (``dense``: its design on 2000 points of its path, strict and engineering).
RUN_COLUMNS = ("objective_name", "cpu", "host", "created", "dense_feasible",
               "dense_feasible_engineering", "dense_max_violation", "dense_objective",
               "dense_samples")
#: The record fields of the dense judgement, by export column.
_DENSE = {f"dense_{n}": f"dense.{n}" for n in ("feasible", "feasible_engineering",
                                                "max_violation", "objective", "samples")}


def run_objectives(store: ResultStore) -> dict[str, str]:
    """``config_hash -> objective name`` of the runs' inputs documents (a run stored
    without inputs has none)."""
    out = {}
    for h in {c for _, c in store.identities().values() if c}:
        model = ((store.inputs(h) or {}).get("problem") or {}).get("model") or {}
        if model.get("objective"):
            out[h] = str(model["objective"])
    return out


def _cpus(store: ResultStore, created: pd.Series) -> pd.Series:
    """The CPU of each run: that of the last environment recorded before it was stored
    (a batch records its environment as it starts; a run older than every record, e.g. a
    stamped one, gets the first)."""
    history = store.environment_history()
    if not history:
        return pd.Series([None] * len(created), index=created.index, dtype=object)
    times = np.array([e["recorded"] for e in history], float)
    cpus = np.array([e["info"].get("cpu") or None for e in history], object)
    at = np.searchsorted(times, created.to_numpy(float, na_value=np.inf), side="right") - 1
    return pd.Series(cpus[np.clip(at, 0, len(history) - 1)], index=created.index)


def _run_context(store: ResultStore, df: pd.DataFrame) -> pd.DataFrame:
    """:data:`RUN_COLUMNS` of each run of ``df`` (a :meth:`ResultStore.to_dataframe`)."""
    none = pd.Series([None] * len(df), index=df.index, dtype=object)
    created = pd.to_numeric(df["key"].map(store.created()), errors="coerce")
    host = df.get("batch", none).map(lambda b: b.split(":")[0] if isinstance(b, str) and b
                                     else None)
    out = pd.DataFrame({"objective_name": df.get("config_hash", none).map(run_objectives(store)),
                        "cpu": _cpus(store, created), "host": host,
                        # to the microsecond: a float's last bits are no time stamp
                        "created": pd.to_datetime((created * 1e6).round(), unit="us", utc=True)},
                       index=df.index)
    for column, field in _DENSE.items():
        out[column] = df[field] if field in df.columns else np.nan
    return out


def _vector(values: pd.Series, names: list[str]) -> pd.DataFrame:
    def row(v) -> list[float]:
        a = np.asarray(v, float).ravel() if isinstance(v, list) else np.array([])
        return a.tolist() if a.size == len(names) else [np.nan] * len(names)
    return pd.DataFrame([row(v) for v in values], columns=names, index=values.index)


def runs_table(store: ResultStore, study_name: str | None = None) -> pd.DataFrame:
    """The flat table: :data:`COLUMNS`, then ``x0_<name>`` and ``x_<name>`` per design
    variable (start and returned design), then :data:`RUN_COLUMNS`."""
    df = store.to_dataframe()
    if study_name is not None and "study" in df.columns:
        df = df[df["study"] == study_name]
    if "quality.tau_1e-02" in df.columns:
        df = df.assign(within_1pct=df["quality.tau_1e-02"])
    out = df.reindex(columns=list(COLUMNS))
    x0 = _vector(df.get("x0", pd.Series([None] * len(df), index=df.index)),
                 [f"x0_{n}" for n in DESIGN_NAMES])
    x = _vector(df.get("x", pd.Series([None] * len(df), index=df.index)),
                [f"x_{n}" for n in DESIGN_NAMES])
    return pd.concat([out, x0, x, _run_context(store, df)], axis=1).reset_index(drop=True)


def export_runs(store: ResultStore, out: str | Path, fmt: str = "csv",
                study_name: str | None = None, force: bool = False) -> int:
    """Write :func:`runs_table` to ``out`` as an output file
    (:func:`report.atomic.write_file`: whole or not at all, never over the store or a file
    the tool did not write unless ``force``); returns the number of rows.

    Raises
    ------
    ImportError
        ``fmt="parquet"`` without pyarrow (the message names the extra to install).
    ValueError
        An unknown format.
    OutputError
        ``out`` may not be replaced, or cannot be written (one line).
    """
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}: use one of {list(FORMATS)}")
    if fmt == "parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ImportError(f"--format parquet needs pyarrow -- fix: {install_hint('parquet')} "
                          "(or use --format csv)")
    reading = [store.path, Path(f"{store.path}-wal"), Path(f"{store.path}-shm")]
    check_output(out, force=force, reading=reading)  # before the table is built
    table = runs_table(store, study_name)
    if fmt == "csv":
        write_file(out, lambda tmp: table.to_csv(tmp, index=False), force=force, reading=reading)
    else:
        write_file(out, lambda tmp: table.to_parquet(tmp, index=False, engine="pyarrow"),
                   force=force, reading=reading)
    return len(table)
