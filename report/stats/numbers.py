"""The one home of the printed number formats: three significant figures (:func:`sig3`), the
paper's way (:func:`as_printed`) and an interval "[lo, hi]" (:func:`interval`). Below every
room that prints a number (the evidence columns of the verdict table, the tables, the
sentences, the figures' labels)."""
from __future__ import annotations

import math

__all__ = ["sig3", "as_printed", "interval", "percent", "fixed"]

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


def percent(v: float, lo: float | None = None, hi: float | None = None, signed: bool = False) -> str:
    """A percentage with one decimal (signed for a difference), and its "[lo, hi]" when
    given: the screen's tables."""
    if not math.isfinite(v):
        return "–"
    s = f"{v:+.1f}" if signed else f"{v:.1f}"
    if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi):
        s += f" [{lo:+.1f}, {hi:+.1f}]" if signed else f" [{lo:.1f}, {hi:.1f}]"
    return s


def fixed(v: float, fmt: str = ".3g") -> str:
    """``v`` in the format ``fmt`` ("–" when missing, "inf" for infinity): the screen's
    ratios and medians."""
    if v is None or not math.isfinite(v):
        return "–" if v is None or math.isnan(v) else ("inf" if v > 0 else "-inf")
    return format(v, fmt)
