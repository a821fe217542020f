"""The verdict rule's numbers: margins, the interval of ours - paper, and the verdict.

The rule is written in ``docs/results.md#verdicts`` and its margins in
``report/data/margins.toml`` (read here, and nowhere else): a claim is ``reproduced`` when
the interval of the difference between ours and the paper's lies inside its margin (an
equivalence test: two one-sided tests at 5 %, so a 90 % interval), ``not reproduced`` when
it lies wholly outside, ``inconclusive`` in between; an order claim is also judged on its
direction (:func:`verdict`).

Differences are two-sample where the paper prints a spread and a count:

* means, ratios of means and replanning changes on the log scale, each mean a
  :class:`LogTerm` with the delta method's variance CV^2 / n, Welch-Satterthwaite degrees
  of freedom (:func:`log_difference`);
* a rate against the paper's count: Newcombe's interval
  (:func:`report.stats.intervals.rate_difference_ci`); a difference of two rates against the
  paper's: the MOVER combination of two Newcombe intervals (:func:`gap_difference`).
"""
from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources

import numpy as np
import pandas as pd

from idto_study.report.stats.intervals import LogTerm, rate_difference_ci

__all__ = ["VERDICTS", "INDECISIVE", "Rule", "Margin", "rule", "margin",
           "log_term", "paper_log_term", "rate_vs_paper", "gap_difference",
           "judge_claim",
           "is_true", "flag", "independent", "verdict_counts", "decided"]

#: Every verdict, in the order the tables count them.
VERDICTS = ("reproduced", "inconclusive", "direction only", "not reproduced", "reversed",
            "not testable", "not comparable")
#: Verdicts that say the data cannot decide (a cause is not sought for them).
INDECISIVE = ("inconclusive", "not testable", "not comparable")
_FILE = "margins.toml"


@dataclass(frozen=True)
class Rule:
    """The rule's levels (``[rule]`` of the margins file)."""

    difference_confidence: float
    direction_confidence: float
    min_runs: int


@dataclass(frozen=True)
class Margin:
    """One quantity's scale (``points`` or ``log``) and margin on it."""

    quantity: str
    scale: str
    margin: float


@cache
def _document() -> dict:
    res = resources.files("idto_study.report").joinpath("data", _FILE)
    return tomllib.loads(res.read_text(encoding="utf-8"))


def rule() -> Rule:
    """The rule's confidence levels and the fewest runs a side (from the margins file)."""
    r = _document()["rule"]
    return Rule(float(r["difference_confidence"]), float(r["direction_confidence"]),
                int(r["min_runs"]))


def margin(quantity: str) -> Margin:
    """The margin of a quantity (``rate``, ``rate_gap``, ``mean``, ``ratio``, ``change``)."""
    q = _document()["quantity"]
    if quantity not in q:
        raise KeyError(f"{_FILE}: no quantity {quantity!r}; valid: {sorted(q)}")
    d = q[quantity]
    if d["scale"] == "log":
        return Margin(quantity, "log", math.log(float(d["factor"])))
    return Margin(quantity, "points", float(d["margin"]))


def log_term(values: Sequence[float] | np.ndarray) -> LogTerm:
    """The :class:`LogTerm` of a sample's mean (NaN below two values or a mean <= 0)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size < 2 or v.mean() <= 0:
        return LogTerm(math.nan, math.nan, int(v.size))
    cv = float(v.std(ddof=1) / v.mean())
    return LogTerm(math.log(float(v.mean())), cv * cv / v.size, int(v.size))


def paper_log_term(mean: float, cv: float | None, n: int) -> LogTerm:
    """The paper's mean as a :class:`LogTerm`: its printed CV over its count, or no spread
    (``cv`` None: a one-sample comparison)."""
    if not (mean > 0 and n > 0):
        return LogTerm(math.nan, math.nan, n)
    return LogTerm(math.log(mean), 0.0 if cv is None else float(cv) ** 2 / n, n)


def rate_vs_paper(k: int, n: int, paper_pct: float, paper_n: int,
                  confidence: float) -> tuple[float, float, float]:
    """Our rate k / n minus the paper's (its % of ``paper_n``), in points (Newcombe)."""
    kp = int(round(paper_pct * paper_n / 100.0))
    d, lo, hi = rate_difference_ci(k, n, kp, paper_n, confidence)
    return (100 * d, 100 * lo, 100 * hi)


def gap_difference(ours: tuple[int, int, int, int], paper: tuple[int, int, int, int],
                   confidence: float) -> tuple[float, float, float]:
    """(a - b) of ours minus (c - d) of the paper, each ``(k1, n1, k2, n2)``, in points:
    the MOVER combination of the two Newcombe intervals (Zou and Donner 2008)."""
    d1, l1, u1 = rate_difference_ci(*ours, confidence)
    d2, l2, u2 = rate_difference_ci(*paper, confidence)
    if not np.isfinite([d1, d2]).all():
        return (math.nan, math.nan, math.nan)
    d = d1 - d2
    return (100 * d, 100 * (d - math.hypot(d1 - l1, u2 - d2)),
            100 * (d + math.hypot(u1 - d1, d2 - l2)))


def judge_claim(kind: str, *, ours: tuple[float, float, float], paper: float,
            diff: tuple[float, float, float], m: float, n_min: int, tie: float = 0.0) -> str:
    """The verdict of one claim, every figure on its margin's scale.

    Parameters
    ----------
    kind : {"value", "order"}
        An order claim holds on the paper's side of ``tie``.
    ours : (value, low, high)
        Our figure and its 95 % interval.
    paper : float
        The paper's figure.
    diff : (value, low, high)
        ours - paper, with the rule's interval.
    m : float
        The margin.
    n_min : int
        The fewest runs on any side (ours, or the paper's count).
    """
    v, lo, hi = ours
    if not np.isfinite([v, lo, hi, paper, *diff]).all() or n_min < 2:
        return "not testable"
    _, dlo, dhi = diff
    if n_min < rule().min_runs:  # a handful of runs decides nothing, either way
        return "inconclusive"
    inside = -m <= dlo and dhi <= m and lo - m <= paper <= hi + m
    outside = dlo > m or dhi < -m
    if kind == "value":
        return "reproduced" if inside else "not reproduced" if outside else "inconclusive"
    if kind != "order":
        raise ValueError(f"unknown claim kind {kind!r}: use value or order")
    side = 1.0 if paper >= tie else -1.0
    if (hi < tie) if side > 0 else (lo > tie):
        return "reversed"
    shown = lo > tie if side > 0 else hi < tie
    if shown:
        return "reproduced" if inside else "direction only" if outside else "inconclusive"
    return "not reproduced" if outside else "inconclusive"


def is_true(value: object) -> bool:
    """A flag as stored: True, or the text "True" of a CSV read back."""
    return value is True or str(value).strip().lower() == "true"


def flag(values: pd.Series) -> pd.Series:
    """A boolean column as stored (:func:`is_true` of each cell)."""
    return values.map(is_true).astype(bool)


def independent(table: pd.DataFrame) -> pd.DataFrame:
    """The claims that are evidence: neither fitted nor preliminary."""
    if table.empty:
        return table
    return table[~flag(table["fitted"]) & ~flag(table["preliminary"])]


def verdict_counts(table: pd.DataFrame) -> dict[str, int]:
    """How many claims got each verdict (every verdict named, 0 where none)."""
    counts = table["verdict"].value_counts() if len(table) else pd.Series(dtype=int)
    return {v: int(counts.get(v, 0)) for v in VERDICTS}


def decided(v: str) -> bool:
    """A verdict the data decide (not inconclusive, not testable, not comparable)."""
    return v not in INDECISIVE
