"""The sentences a report generates, each decided by the numbers it summarises.

A report says in words only what one of these functions can decide from its inputs; each
kind of claim has a unit test with a case where the claim would be false
(tests/test_statements.py). A claim about an order is made only when the 95 % intervals
separate; otherwise the sentence says the figures tie. Numbers are printed with
:func:`sig3`, as in the tables, so every figure of a sentence can be found on its page.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from idto_study.report.stats.hypotheses import Estimate, tied_ranks
from idto_study.report.stats.numbers import as_printed, interval, sig3

__all__ = ["order_claim", "beside_paper", "change_claim", "rate_claim", "difference_claim",
           "replanning_claim"]


def _cell(e: Estimate, unit: str) -> str:
    ci = interval(e[1], e[2])
    return f"{sig3(e[0])}{unit}" + (f" {ci}" if ci else "")


def order_claim(values: Mapping[str, Estimate], what: str, unit: str, *,
                lower_is_better: bool, best_word: str) -> str:
    """Who is best by ``what``: one name when its interval separates from every other's,
    else the names that tie for first place."""
    values = {k: v for k, v in values.items() if not math.isnan(float(v[0]))}
    if len(values) < 2:  # an order needs two figures
        return ""
    ranks = tied_ranks(values, lower_is_better=lower_is_better)
    first = [k for k, r in ranks.items() if r == 1]
    cells = "; ".join(f"{k} {_cell(values[k], unit)}" for k in first)
    if len(first) == 1:
        rest = [k for k in values if k not in first]
        tail = f", its 95 % interval clear of the other {len(rest)}'s" if rest else ""
        return f"{first[0]} is the {best_word} by {what} ({cells}){tail}."
    return (f"{len(first)} configurations tie for the {best_word} by {what}, their 95 % "
            f"intervals overlapping: {cells}.")


def beside_paper(what: str, ours: Estimate, paper: float, unit: str = "") -> str:
    """Our estimate set beside the paper's figure: inside our interval, or above/below it."""
    text = f"{what}: ours {_cell(ours, unit)}, the paper's {as_printed(paper)}{unit}"
    lo, hi = ours[1], ours[2]
    if math.isnan(float(paper)) or math.isnan(float(ours[0])):
        return text + "."
    if math.isnan(float(lo)) or math.isnan(float(hi)):
        return text + " (too few runs for an interval)."
    if lo <= paper <= hi:
        return text + ", inside our interval."
    return text + (", below our interval." if paper < lo else ", above our interval.")


def change_claim(what: str, change: Estimate, unit: str = " %") -> str:
    """A relative change with its interval: fell, rose, or not distinguishable from 0."""
    v, lo, hi = change
    if math.isnan(float(v)):
        return f"{what}: no data."
    ci = interval(lo, hi)
    if ci and lo <= 0 <= hi:
        return f"{what} changed by {sig3(v)}{unit} {ci}: not distinguishable from no change."
    word = "fell" if v < 0 else "rose"
    return f"{what} {word}: {sig3(v)}{unit}" + (f" {ci}" if ci else "") + "."


def replanning_claim(what: str, verdict: Mapping[str, Any]) -> str:
    """A replanning claim's change with its interval beside the paper's figure and the
    verdict: the sentence both the study page and the comparison page open with."""
    text = change_claim(what, (verdict["our_value"], verdict["our_ci_low"], verdict["our_ci_high"]))
    return f"{text[:-1]}; the paper: {sig3(verdict['paper_value'])} %, {verdict['verdict']}."


def rate_claim(what: str, k: int, n: int, lo: float, hi: float) -> str:
    """"what on k of n runs (p % [lo, hi])"; lo, hi as fractions (Wilson)."""
    if n <= 0:
        return f"{what}: no runs."
    return f"{what} on {k} of {n} runs ({sig3(100.0 * k / n)} % {interval(100 * lo, 100 * hi)})."


def difference_claim(a: str, b: str, p_adjusted: float, alpha: float = 0.05) -> str:
    """Whether ``a`` differs from ``b`` by a test whose p-value is already adjusted for
    the family it belongs to."""
    verdict = "differs from" if p_adjusted < alpha else "is not distinguishable from"
    return f"{a} {verdict} {b} (Holm-adjusted p = {sig3(p_adjusted)})"
