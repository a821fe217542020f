"""Tests and rankings over a family: Holm's adjustment of p-values, ranks that claim only
what 95 % intervals show, and the sign-flip permutation test of a zero mean."""
from __future__ import annotations

__all__ = ["Estimate", "tied_ranks", "holm", "sign_flip_p"]

import math
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.stats import permutation_test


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


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (family-wise error rate)."""
    order = sorted(range(len(pvalues)), key=lambda i: pvalues[i])
    adjusted = [1.0] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(pvalues) - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted


#: (value, low, high) of one estimate with its interval.
Estimate = tuple[float, float, float]


def sign_flip_p(d: np.ndarray, n_permutations: int, seed: int) -> float:
    """Two-sided p of a zero mean of paired differences ``d`` (one per cluster): the sign
    of each is flipped at random (exact over all 2**n flips when that is at most
    ``n_permutations``); NaN with fewer than two."""
    if len(d) < 2:
        return math.nan
    return float(permutation_test((d,), np.mean, permutation_type="samples", vectorized=True,
                                  n_resamples=n_permutations, alternative="two-sided",
                                  random_state=seed).pvalue)
