"""The fingerprint distance: zero for runs made to look like the paper's IP, growing with
each figure moved away, and the ranking that follows from it."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from idto_study.report.stats.fingerprint import TERMS, fingerprint_ranking, paper_ip_figures


def _combination(label: str, rng, *, tf_factor=1.0, nfval_factor=1.0, success=None,
                 replan=None, n=200) -> list[dict]:
    """paper-ip runs at ``label`` whose means hit the paper's IP figures (times factors)."""
    p = paper_ip_figures()
    rows = []
    for k in (1, 2, 3):
        rate = p[f"exp{k}_success"] if success is None else success
        n_ok = round(rate * n)
        for i in range(n):
            ok = i < n_ok
            # exact means: symmetric pairs around the target
            d = (1 if i % 2 else -1) * 0.1
            rows.append(dict(experiment=f"exp{k}", configuration="paper-ip", ablation=label,
                             success=ok, t_f=tf_factor * p[f"exp{k}_t_f"] * (1 + d * ok),
                             nfval=nfval_factor * p[f"exp{k}_nfval"] * (1 + d * ok),
                             t_calc=1.0))
    if replan is not None:
        e3 = [r for r in rows if r["experiment"] == "exp3"]
        m3n, m3t = np.mean([r["nfval"] for r in e3]), np.mean([r["t_calc"] for r in e3])
        for _ in range(50):
            rows.append(dict(experiment="exp4", configuration="paper-ip", ablation=label,
                             success=True, t_f=15.0, nfval=replan * m3n, t_calc=replan * m3t))
    return rows


def test_runs_shaped_like_the_paper_are_at_distance_zero_and_others_rank_after():
    rng = np.random.default_rng(0)
    p = paper_ip_figures()
    rows = (_combination("a=paper-like", rng, replan=p["replan_nfval_ratio"])
            + _combination("b=twice-the-nfval", rng, nfval_factor=2.0)
            + _combination("c=always-succeeds", rng, success=1.0)
            + [dict(experiment="exp3", configuration="paper-hybrid", ablation="a=paper-like",
                    success=True, t_f=1.0, nfval=1.0, t_calc=1.0)])  # not IP: ignored
    rank = fingerprint_ranking(pd.DataFrame(rows))
    assert list(rank["combination"]) == ["a=paper-like", "b=twice-the-nfval", "c=always-succeeds"]
    a = rank.iloc[0]
    assert a["n_terms"] == len(TERMS)
    assert a["z_replan_nfval_ratio"] == pytest.approx(0.0, abs=1e-9)
    assert a["distance"] < 0.02 and a["a"] == "paper-like"
    b = rank.set_index("combination").loc["b=twice-the-nfval"]
    for k in (1, 2, 3):
        assert b[f"z_exp{k}_nfval"] == pytest.approx(math.log(2.0), abs=1e-9)
        assert b[f"z_exp{k}_t_f"] == pytest.approx(0.0, abs=1e-9)
    assert b["distance"] == pytest.approx(math.sqrt(3 * math.log(2.0) ** 2 / 9), rel=1e-6)
    c = rank.set_index("combination").loc["c=always-succeeds"]
    h1 = 2 * math.asin(1.0) - 2 * math.asin(math.sqrt(0.57))  # Cohen's h, Exp 1
    assert c["z_exp1_success"] == pytest.approx(h1, rel=1e-9)


def test_no_paper_ip_ablation_runs_no_ranking():
    df = pd.DataFrame([dict(experiment="exp1", configuration="paper-ip", ablation="",
                            success=True, t_f=1.0, nfval=1.0, t_calc=1.0)])
    assert fingerprint_ranking(df).empty
