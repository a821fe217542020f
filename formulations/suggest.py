"""Suggestions for a mistyped name: the closest valid names ("did you mean").

Every message about an unknown name (a study, experiment, configuration, backend,
mission, objective) adds the result of :func:`did_you_mean`, so a typo is answered
with the name that was probably meant. It sits on the lowest floor so that the
formulations, the runners and the study readers can all use it.
"""
from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = ["close_names", "did_you_mean"]

#: How alike two names must be (difflib's ratio) to be suggested: 0.6 is difflib's
#: default, which catches a dropped, doubled or swapped letter in names of 4+ letters.
CUTOFF = 0.6


def close_names(name: object, valid: Iterable[object], n: int = 1) -> list[str]:
    """The valid names closest to ``name``, best first (empty when none is close).

    Parameters
    ----------
    name : object
        The unknown name (converted with ``str``).
    valid : iterable
        The names it may have meant.
    n : int
        At most this many suggestions (one by default: the likeliest, not a list to read).

    Returns
    -------
    list of str
        A name that differs only in case comes first; then difflib's close matches.
    """
    text = str(name)
    options = [str(v) for v in valid]
    same_case = [v for v in options if v.lower() == text.lower() and v != text]
    # lower-cased matching: "Paper-IP" is as close to "paper-ip" as "paper-ip" itself
    lowered = {v.lower(): v for v in options}
    matches = difflib.get_close_matches(text.lower(), list(lowered), n=n, cutoff=CUTOFF)
    out = same_case + [lowered[m] for m in matches if lowered[m] not in same_case]
    return out[:n]


def did_you_mean(name: object, valid: Iterable[object]) -> str:
    """``" (did you mean 'paper-ip'?)"``, or ``""`` when no valid name is close.

    Parameters
    ----------
    name : object
        The unknown name.
    valid : iterable
        The names it may have meant.

    Returns
    -------
    str
        Text to append right after the unknown name in a one-line error.
    """
    close = close_names(name, valid)
    if not close:
        return ""
    return " (did you mean " + " or ".join(repr(c) for c in close) + "?)"
