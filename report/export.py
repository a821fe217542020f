"""Data out: one flat row per run (inputs, outcome, quality, design) as CSV or Parquet.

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
from idto_study.report.formats import FORMATS
from idto_study.runners.engine.store import ResultStore

#: Columns in order (those a store lacks, e.g. gaps before quality was logged, are NaN).
COLUMNS = ("key", "study", "experiment", "scenario", "configuration", "ablation_label",
           "start_index", "input_hash", "config_hash", "backend", "preset", "seed", "status",
           "success", "objective", "gap", "reference_objective", "within_1pct", "t_calc",
           "nfval", "ngrad", "t_f", "max_violation", "native_status", "message")


def _vector(values: pd.Series, names: list[str]) -> pd.DataFrame:
    def row(v) -> list[float]:
        a = np.asarray(v, float).ravel() if isinstance(v, list) else np.array([])
        return a.tolist() if a.size == len(names) else [np.nan] * len(names)
    return pd.DataFrame([row(v) for v in values], columns=names, index=values.index)


def runs_table(store: ResultStore, study_name: str | None = None) -> pd.DataFrame:
    """The flat table: :data:`COLUMNS`, then ``x0_<name>`` and ``x_<name>`` per design
    variable (start and returned design)."""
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
    return pd.concat([out, x0, x], axis=1).reset_index(drop=True)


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
