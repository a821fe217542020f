"""Why a claim is not reproduced: a registry of named causes, each with a test.

A claim judged ``not reproduced``, ``direction only`` or ``reversed`` is given the causes
that apply to it (by claim id). Each cause's test judges the claim again with its
correction applied (a twin read off the table, or the claim's spec on corrected
:class:`report.stats.verdicts.Evidence`); the cause is ``explained`` when the corrected verdict
is ``reproduced`` or ``inconclusive``, else ``unexplained`` (docs/results.md#verdicts).
A cause is added with :func:`register`; the report names the ones that explain a claim,
else every one it tried, else ``none registered``.
"""
from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from idto_study.report.stats.equivalence import INDECISIVE, log_term
from idto_study.report.stats.intervals import LogTerm
from idto_study.report.stats.numbers import sig3
from idto_study.report.stats.verdicts import Evidence, rejudge

__all__ = ["Cause", "CAUSES", "register", "attach_causes", "EXPLAINING", "DE_STAGE_SECONDS"]

#: Corrected verdicts that explain a claim.
EXPLAINING = ("reproduced", "inconclusive")
#: The paper's DE-stage time allocation (Sec. 2.4).
DE_STAGE_SECONDS = 30.0
_HYBRID = "paper-hybrid"


@dataclass(frozen=True)
class Cause:
    """A named cause: the claims it may explain (a regular expression on the claim id)
    and its test, ``test(claim_id, table, evidence) -> (what was computed, verdict with
    the correction)``."""

    name: str
    claims: str
    test: Callable[[str, pd.DataFrame, Evidence], tuple[str, str]]

    def applies(self, claim_id: str) -> bool:
        return re.search(self.claims, claim_id) is not None


CAUSES: dict[str, Cause] = {}


def register(cause: Cause) -> Cause:
    """Add a cause to the registry (a later one of the same name replaces it)."""
    CAUSES[cause.name] = cause
    return cause


def _row_words(r: pd.Series) -> str:
    return f"{sig3(r['our_value'])} against {sig3(r['paper_value'])}"


def _twin(suffix_of: Callable[[str], str], words: str) -> Callable[..., tuple[str, str]]:
    """Judged as its machine-independent twin; where the twin itself is not reproduced,
    with the correction of a cause that explains the twin (both corrections applied)."""
    def test(cid: str, table: pd.DataFrame, ev: Evidence) -> tuple[str, str]:
        twin = suffix_of(cid)
        if twin not in table.index:
            return (f"{words}: no twin {twin}", "not testable")
        r = table.loc[twin]
        said = f"{words} ({twin}): {_row_words(r)}, {r['verdict']}"
        if r["verdict"] in EXPLAINING:
            return (said, str(r["verdict"]))
        for c in CAUSES.values():
            if c.applies(twin) and c.test is not test and not getattr(c.test, "twin", False):
                w, v = c.test(twin, table, ev)
                if v in EXPLAINING:
                    return (f"{said}; with {c.name} too: {w}", v)
        return (said, str(r["verdict"]))
    test.twin = True  # type: ignore[attr-defined]
    return test


def _exp(cid: str) -> str:
    m = re.match(r"t2_(exp\d)_", cid)
    return m.group(1) if m else "exp3"


class _AssumedSpread(Evidence):
    """The paper's t_f with a spread: its CV taken equal to ours, over its count."""

    def paper_mean(self, exp: str, conf: str, col: str) -> LogTerm:
        p = super().paper_mean(exp, conf, col)
        if col != "t_f":
            return p
        ours = log_term(self.values(exp, conf, "t_f"))
        cv2 = ours.var * ours.n
        return LogTerm(p.value, cv2 / p.n if p.n else math.nan, p.n)


def _spread(cid: str, table: pd.DataFrame, ev: Evidence) -> tuple[str, str]:
    j = rejudge(cid, _AssumedSpread.like(ev))
    return (f"two-sample, the paper's t_f CV taken as ours: difference "
            f"[{sig3(j.diff[1])}, {sig3(j.diff[2])}] on the log scale, {j.verdict}", j.verdict)


def paper_de_stage(ev: Evidence, exp: str) -> tuple[float, float]:
    """The paper's hybrid DE stage on an experiment, from its own Table 2: its mean
    evaluations (the hybrid's nFval less its IP's) and their rate (per second of the
    hybrid's t_calc less its IP's)."""
    h, ip = ev.paper_row(exp, _HYBRID), ev.paper_row(exp, "paper-ip")
    n = float(h["nfval_mean"] - ip["nfval_mean"])
    return n, n / float(h["t_calc_mean_s"] - ip["t_calc_mean_s"])


def _de_evaluations(g: pd.DataFrame) -> np.ndarray:
    out = []
    for st in g.get("stages", pd.Series([None] * len(g))):
        de = next((s for s in st if isinstance(s, dict) and s.get("name") == "de"), None) \
            if isinstance(st, list) else None
        out.append(float(de["nfval"]) if de and de.get("nfval") is not None else math.nan)
    return np.asarray(out, float)


def _cap(cid: str, table: pd.DataFrame, ev: Evidence) -> tuple[str, str]:
    exps = ["exp3", "exp4"] if cid.startswith("t3_") else [_exp(cid)]
    _, rate = paper_de_stage(ev, "exp3" if cid.startswith("t3_") else exps[0])
    cap = DE_STAGE_SECONDS * rate
    de = np.concatenate([_de_evaluations(ev.group(e, _HYBRID)) for e in exps])
    de = de[np.isfinite(de)]
    binds = int((de > cap).sum())
    words = (f"the paper's DE-stage cap, {DE_STAGE_SECONDS:g} s at its {rate:.0f} evaluations/s "
             f"= {cap:,.0f} evaluations, binds on {binds} of {de.size} of our hybrid runs"
             + (f" (ours stop by {de.max():,.0f})" if de.size else ""))
    if binds == 0:  # capped, the hybrid is this one: the verdict stands
        return (words + ": the capped hybrid is this hybrid", str(table.loc[cid, "verdict"]))
    return (words + ": needs paper-hybrid-capped runs, which this store does not hold",
            "not testable")


class _PaperStage(Evidence):
    """Our hybrid's DE stage replaced by the paper's mean DE stage (Exp 1-3)."""

    def nfval(self, g: pd.DataFrame, exp: str, conf: str) -> np.ndarray:
        v = super().nfval(g, exp, conf)
        if conf != _HYBRID or exp not in ("exp1", "exp2", "exp3"):
            return v
        return v - np.nan_to_num(_de_evaluations(g)) + paper_de_stage(self, exp)[0]


def _length(cid: str, table: pd.DataFrame, ev: Evidence) -> tuple[str, str]:
    j = rejudge(cid, _PaperStage.like(ev))
    return (f"our hybrid's DE-stage evaluations replaced by the paper's mean (its hybrid's "
            f"nFval less its IP's): {sig3(j.ours[0])} against {sig3(j.paper)}, {j.verdict}",
            j.verdict)


register(Cause("cost per evaluation", r"^t2_exp\d_(ip_fastest|de_slowest)$|^t3_replan_\w+_tcalc$",
               _twin(lambda c: c.replace("_tcalc", "_nfval") if c.startswith("t3_")
                     else c + "_nfval", "in nFval")))
register(Cause("machine speed", r"^t2_exp\d_\w+_suitability$",
               _twin(lambda c: c + "_papercost", "at the paper's cost per evaluation")))
register(Cause("a spread the paper does not print", r"^t2_exp\d_\w+_tf$", _spread))
register(Cause("the DE stage's cap", r"hybrid|de_most_reliable", _cap))
register(Cause("the DE stage's length",
               r"^t2_exp\d_(hybrid_nfval|ip_fastest_(nfval|papercost)|de_slowest_(nfval|papercost)"
               r"|hybrid_suitability_papercost)$|^t3_replan_hybrid_nfval$", _length))


def attach_causes(table: pd.DataFrame, ev: Evidence) -> pd.DataFrame:
    """Fill ``cause``, ``cause_test`` and ``cause_result`` of every claim that is neither
    reproduced nor indecisive (:data:`report.stats.equivalence.INDECISIVE`)."""
    table = table.copy()
    by_id = table.set_index("claim_id")
    for i, r in table.iterrows():
        if r["verdict"] == "reproduced" or r["verdict"] in INDECISIVE:
            continue
        tried = []
        for c in CAUSES.values():
            if c.applies(r["claim_id"]):
                words, corrected = c.test(r["claim_id"], by_id, ev)
                tried.append((c.name, words, corrected in EXPLAINING))
        if not tried:
            table.loc[i, ["cause", "cause_test", "cause_result"]] = ["none registered", "",
                                                                     "unexplained"]
            continue
        shown = [t for t in tried if t[2]] or tried
        table.loc[i, "cause"] = "; ".join(t[0] for t in shown)
        table.loc[i, "cause_test"] = "; ".join(t[1] for t in shown)
        table.loc[i, "cause_result"] = "explained" if shown[0][2] else "unexplained"
    return table
