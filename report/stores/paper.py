"""The published reference figures of Theron et al. (ICAS 2018), Tables 2 and 3.

The CSV files live in ``report/data/`` (see ``report/data/SOURCE.md``) and are
transcribed as published; these loaders only parse them into DataFrames so that
the report can print them beside the study's own results.
"""
from __future__ import annotations

from importlib import resources

import pandas as pd

__all__ = ["PAPER_CITATION", "PAPER_CONFIGURATION_NAMES", "paper_table2", "paper_table3",
           "paper_replanning"]

PAPER_CITATION = (
    "Theron J-P, Dala L, Wilke D N and Barrier P. Practical implementation of a "
    "trajectory planning algorithm for an autonomous UAV. ICAS 2018, Belo Horizonte, "
    "Brazil. (MATLAB fmincon and Buehren's DE on an Intel Core i7-5600U laptop.)"
)

#: Our configuration name -> the paper's column name (as report.stores.runs.PAPER_CONFIGURATIONS).
PAPER_CONFIGURATION_NAMES = {"paper-hybrid": "Hybrid", "paper-de": "DE", "paper-ip": "IP"}

_TABLE2_FILE = "paper_table2.csv"
_TABLE3_FILE = "paper_table3.csv"


def _read_csv(name: str, dtype: dict[str, type]) -> pd.DataFrame:
    """Read one packaged CSV file from ``report/data``.

    Parameters
    ----------
    name : str
        File name inside ``report/data``.
    dtype : dict of str to type
        Column dtypes forced on read (identifier columns).

    Returns
    -------
    pandas.DataFrame
        The table, one row per CSV line.
    """
    resource = resources.files("idto_study.report").joinpath("data", name)
    with resources.as_file(resource) as path:
        return pd.read_csv(path, dtype=dtype)


def paper_table2() -> pd.DataFrame:
    """Table 2 of the paper ("Exp 1-3 results").

    Returns
    -------
    pandas.DataFrame
        Nine rows (experiments 1-3 x configurations Hybrid, DE, IP) with columns
        ``experiment`` (int), ``configuration`` (str), ``success_rate_pct``,
        ``t_calc_mean_s``, ``t_calc_cv``, ``nfval_mean``, ``nfval_cv``,
        ``t_f_mean_s`` and ``suitability_pct``, as published.
    """
    return _read_csv(_TABLE2_FILE, {"experiment": int, "configuration": str})


def paper_table3() -> pd.DataFrame:
    """Table 3 of the paper ("Exp 4 results", replanning).

    Returns
    -------
    pandas.DataFrame
        Seven rows: groups Crash / Improved / Same x configurations Hybrid, IP,
        plus the Exp 3 Hybrid reference row (``group == "Exp3"``). Columns are
        ``group``, ``configuration``, ``n_trajectories``, ``success_rate_pct``,
        ``t_calc_mean_s``, ``t_calc_cv``, ``t_calc_rel_diff_pct``, ``nfval_mean``,
        ``nfval_cv``, ``nfval_rel_diff_pct``, ``t_f_mean_s`` and
        ``suitability_pct``, as published.
    """
    return _read_csv(_TABLE3_FILE, {"group": str, "configuration": str})


def paper_replanning() -> dict[tuple[str, str], float]:
    """The paper's replanning changes in % (Exp 4, all groups weighted by size, against
    Exp 3 of the same configuration): ``{(configuration, "nfval" | "t_calc"): %}``."""
    t2, t3 = paper_table2(), paper_table3()
    out = {}
    for c in ("paper-ip", "paper-hybrid"):
        p = PAPER_CONFIGURATION_NAMES[c]
        g = t3[(t3["configuration"] == p) & (t3["group"] != "Exp3")]
        ref = t2[(t2["experiment"] == 3) & (t2["configuration"] == p)].iloc[0]
        w = g["n_trajectories"].to_numpy(float)
        for what, col in (("nfval", "nfval_mean"), ("t_calc", "t_calc_mean_s")):
            mean4 = float((g[col].to_numpy(float) * w).sum() / w.sum())
            out[(c, what)] = 100.0 * (mean4 / float(ref[col]) - 1.0)
    return out
