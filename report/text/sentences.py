"""The sentences a report generates, each decided by the numbers it summarises.

A report says in words only what one of these functions can decide from its inputs; each
kind of claim has a unit test with a case where the claim would be false
(tests/test_statements.py). A claim about an order is made only when the 95 % intervals
separate; otherwise the sentence says the figures tie. Numbers are printed with
:func:`sig3`, as in the tables, so every figure of a sentence can be found on its page.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

__all__ = ["sig3", "as_printed", "interval", "Estimate", "tied_ranks", "order_claim", "beside_paper",
           "change_claim", "rate_claim", "holm", "difference_claim"]

_DASH = "–"


def sig3(x: float | None, integer: bool = False) -> str:
    """``x`` with 3 significant figures ("–" for a missing value, "∞" for infinity)."""
    if x is None:
        return _DASH
    v = float(x)
    if math.isnan(v):
        return _DASH
    if math.isinf(v):
        return "∞" if v > 0 else "−∞"
    if integer:
        return f"{v:.0f}"
    if v == 0:
        return "0"
    a = abs(v)
    if a < 1e-3:
        return f"{v:.2e}"
    digits = math.floor(math.log10(a)) + 1
    rounded = round(v, 3 - digits)
    if rounded != 0 and math.floor(math.log10(abs(rounded))) + 1 > digits:  # 0.9996 -> 1.00
        digits += 1
        rounded = round(v, 3 - digits)
    if digits >= 3:
        return f"{rounded:.0f}"
    return f"{rounded:.{3 - digits}f}"


def interval(lo: float | None, hi: float | None) -> str:
    """"[lo, hi]" in :func:`sig3`, or "" when the interval is missing."""
    if lo is None or hi is None or math.isnan(float(lo)) or math.isnan(float(hi)):
        return ""
    return f"[{sig3(lo)}, {sig3(hi)}]"


def as_printed(x: object, integer: bool = False) -> str:
    """A figure as the paper printed it (up to 4 significant digits, trailing zeros
    dropped; NaN/None -> "–"); very small magnitudes in scientific notation."""
    if x is None:
        return _DASH
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return _DASH
    if math.isinf(v):
        return "∞" if v > 0 else "−∞"
    if integer or (v.is_integer() and abs(v) < 1e15):
        return f"{v:.0f}"
    a = abs(v)
    if a >= 1000:
        return f"{v:.0f}"
    if a < 1e-4:
        return f"{v:.2e}"
    digits = int(math.floor(math.log10(a))) + 1
    decimals = min(4, max(1, 4 - digits))
    text = f"{v:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


#: (value, low, high) of one estimate with its interval.
Estimate = tuple[float, float, float]


def _cell(e: Estimate, unit: str) -> str:
    ci = interval(e[1], e[2])
    return f"{sig3(e[0])}{unit}" + (f" {ci}" if ci else "")


def _beats(a: Estimate, b: Estimate, lower_is_better: bool) -> bool:
    """Whether ``a``'s 95 % interval lies wholly on the better side of ``b``'s (a missing
    interval beats nothing and is beaten by nothing)."""
    if any(math.isnan(float(v)) for v in (a[1], a[2], b[1], b[2])):
        return False
    return a[2] < b[1] if lower_is_better else a[1] > b[2]


def tied_ranks(values: Mapping[str, Estimate], *, lower_is_better: bool) -> dict[str, int]:
    """Ranks that claim only what the intervals show: a name's rank is one more than the
    number of names whose 95 % interval lies wholly on the better side of its own.

    Names that no one beats share rank 1, and any two of them overlap (else one would
    beat the other). There is no chaining: a tie needs an overlap, not a path of them. A
    name without a value (NaN) is ranked after all others."""
    known = {k: v for k, v in values.items() if not math.isnan(float(v[0]))}
    ranks = {k: 1 + sum(_beats(known[o], v, lower_is_better) for o in known if o != k)
             for k, v in known.items()}
    for name in values:
        ranks.setdefault(name, len(known) + 1)
    return ranks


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


def rate_claim(what: str, k: int, n: int, lo: float, hi: float) -> str:
    """"what on k of n runs (p % [lo, hi])"; lo, hi as fractions (Wilson)."""
    if n <= 0:
        return f"{what}: no runs."
    return f"{what} on {k} of {n} runs ({sig3(100.0 * k / n)} % {interval(100 * lo, 100 * hi)})."


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (family-wise error rate)."""
    order = sorted(range(len(pvalues)), key=lambda i: pvalues[i])
    adjusted = [1.0] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(pvalues) - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted


def difference_claim(a: str, b: str, p_adjusted: float, alpha: float = 0.05) -> str:
    """Whether ``a`` differs from ``b`` by a test whose p-value is already adjusted for
    the family it belongs to."""
    verdict = "differs from" if p_adjusted < alpha else "is not distinguishable from"
    return f"{a} {verdict} {b} (Holm-adjusted p = {sig3(p_adjusted)})"
