"""The sentences that open a fingerprint page: the closest combinations of paper-ip's settings
to the paper's IP, the term that keeps the best away, and the earlier reading's distance
(from the ranking of :mod:`report.stats.fingerprint`)."""
from __future__ import annotations

import numpy as np
import pandas as pd

from idto_study.report.stats.numbers import sig3

__all__ = ["fingerprint_findings"]

#: The presets' earlier mapping of fmincon (kept as a named preset): its combination.
EARLIER = {"gradient": "exact", "settings.tolerance_scaling": "x0-gradient",
           "settings.step_tolerance": "0.0", "settings.mu_strategy": "monotone"}


def fingerprint_findings(rank: pd.DataFrame) -> list[str]:
    """The findings that open a fingerprint page: the closest combinations and their
    distances, ties named, and where the earlier mapping stands (each on the page's
    ranking table)."""
    if rank.empty:
        return []
    ranked = rank.dropna(subset=["distance"])
    if ranked.empty:
        return ["No combination has runs on a term of the paper's IP figures."]
    best = ranked.iloc[0]
    ties = ranked[ranked["distance"] == best["distance"]]
    out = [f"Of {len(rank)} combinations, the closest to the paper's IP is at distance "
           f"{sig3(best['distance'])} over {int(best['n_terms'])} terms: {best['combination']}"
           + (f", tied at that distance with {len(ties) - 1} other(s)" if len(ties) > 1 else "") + "."]
    for _, r in ranked.iloc[len(ties):len(ties) + 2].iterrows():
        out.append(f"Next at distance {sig3(r['distance'])}: {r['combination']}.")
    terms = {c: best[c] for c in rank.columns if c.startswith("z_") and np.isfinite(best[c])}
    if terms:
        worst = max(terms, key=lambda c: abs(terms[c]))
        out.append(f"The closest combination's largest term is {worst[2:]}, z = "
                   f"{sig3(terms[worst])} (0 is the paper's figure).")
    earlier = ranked
    for k, v in EARLIER.items():
        if k in earlier.columns:
            earlier = earlier[earlier[k].astype(str) == v]
    if len(earlier) and len(earlier) < len(ranked):
        e = earlier.iloc[0]
        out.append(f"The earlier mapping (exact gradients, the test scaled by the start's "
                   f"gradient, no step test) is at best at distance {sig3(e['distance'])}, "
                   f"rank {int(e['rank'])} of {len(rank)}.")
    return out
