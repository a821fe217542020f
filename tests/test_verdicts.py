"""The verdicts: the rule, its intervals against known answers, and claims that must come
out reproduced or reversed on runs built to hold or to break them."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from report.metrics import bootstrap_ratio_ci, rate_difference_ci
from report.verdicts import COLUMNS, EQ2_NOTE, NODES_NOTE, NOTE_SEP, paper_replanning, verdict, verdict_table


def test_the_papers_replanning_changes_come_from_its_own_tables():
    """Table 3's groups weighted by their sizes against Table 2's (IP) or Table 3's (hybrid)
    Exp 3 row: -88, -88, -92 and -90 % (computed by hand from the published tables)."""
    got = {k: round(v) for k, v in paper_replanning().items()}
    assert got == {("paper-ip", "nfval"): -88, ("paper-ip", "t_calc"): -88,
                   ("paper-hybrid", "nfval"): -92, ("paper-hybrid", "t_calc"): -90}


@pytest.mark.parametrize("kind, paper, ours, lo, hi, tie, expected", [
    ("value", 92.0, 100.0, 96.3, 100.0, 0.0, "not reproduced"),
    ("value", 100.0, 100.0, 96.3, 100.0, 0.0, "reproduced"),
    ("value", 14.2, 14.5, 14.1, 14.6, 0.0, "reproduced"),
    ("order", 9.0, 0.5, 0.4, 0.7, 1.0, "reversed"),
    ("order", 9.0, 1.4, 0.99, 1.8, 1.0, "not reproduced"),
    ("order", 9.0, 3.0, 1.2, 4.0, 1.0, "reproduced"),
    ("order", 8.0, 0.0, -3.7, 3.7, 0.0, "not reproduced"),  # a tie (100 % against 100 %)
    ("direction", -88.0, 447.0, 272.0, 627.0, 0.0, "reversed"),
    ("direction", -88.0, 0.7, -2.9, 4.4, 0.0, "not reproduced"),
    ("direction", -92.0, -17.6, -21.7, -12.4, 0.0, "reproduced"),
    ("direction", -92.0, -5.0, -7.0, -3.0, 0.0, "not reproduced"),  # right sign, 18x smaller
    ("direction", -92.0, np.nan, np.nan, np.nan, 0.0, "not testable"),
])
def test_the_verdict_rule(kind, paper, ours, lo, hi, tie, expected):
    assert verdict(kind, paper, ours, lo, hi, tie) == expected


def test_newcombe_interval_against_the_published_example():
    """Newcombe (1998), Stat. Med. 17:873, example (a): 56/70 - 48/80, method 10."""
    d, lo, hi = rate_difference_ci(56, 70, 48, 80)
    assert d == pytest.approx(0.2)
    assert lo == pytest.approx(0.0524, abs=5e-4) and hi == pytest.approx(0.3339, abs=5e-4)


def test_ratio_interval_covers_the_true_ratio_about_95_percent_of_the_time():
    """Two exponential samples (means 1 and 2, ratio 0.5), 200 repetitions: the BCa
    interval's coverage must be near its level (a binomial 99 % band around 0.95 at n =
    200 is about [0.91, 0.99]; a broken interval, e.g. one sample not resampled, is far
    outside it)."""
    rng = np.random.default_rng(3)
    hits = 0
    for i in range(200):
        a, b = rng.exponential(1.0, 60), rng.exponential(2.0, 60)
        r, lo, hi = bootstrap_ratio_ci(a, b, n_resamples=400, seed=i)
        assert r == pytest.approx(a.mean() / b.mean()) and lo < r < hi
        hits += lo <= 0.5 <= hi
    assert 0.88 <= hits / 200 <= 0.995, hits


def _runs(rng, exp4_factor: float) -> pd.DataFrame:
    """The paper's shape: IP fastest, DE slowest and always successful, IP flying longest;
    Exp 4 costs ``exp4_factor`` times Exp 3's."""
    rows = []
    spec = {"paper-ip": (1.0, 300, 0.6, 22.0), "paper-hybrid": (10.0, 2400, 0.9, 12.0),
            "paper-de": (100.0, 7000, 1.0, 16.0)}
    for exp in ("exp1", "exp2", "exp3"):
        for cfg, (tc, nf, p, tf) in spec.items():
            for _ in range(100):
                rows.append(dict(experiment=exp, configuration=cfg, success=rng.random() < p,
                                 t_calc=tc * rng.uniform(0.5, 1.5),
                                 nfval=nf * rng.uniform(0.5, 1.5), t_f=tf * rng.uniform(0.9, 1.1)))
    for cfg, (tc, nf, _, tf) in spec.items():
        if cfg == "paper-de":
            continue
        for _ in range(90):
            rows.append(dict(experiment="exp4", configuration=cfg, success=True, group="Same",
                             t_calc=exp4_factor * tc * rng.uniform(0.5, 1.5),
                             nfval=exp4_factor * nf * rng.uniform(0.5, 1.5), t_f=tf))
    return pd.DataFrame(rows)


def test_claims_built_to_hold_are_reproduced_and_broken_ones_reversed():
    rng = np.random.default_rng(0)
    held = verdict_table(_runs(rng, 0.1), n_resamples=300).set_index("claim_id")
    assert list(held.reset_index().columns) == list(COLUMNS)
    for k in (1, 2, 3):
        for claim in ("ip_fastest", "de_slowest", "de_most_reliable", "ip_longest_tf"):
            assert held.loc[f"t2_exp{k}_{claim}", "verdict"] == "reproduced", claim
    for c in ("ip", "hybrid"):
        for what in ("nfval", "tcalc"):
            row = held.loc[f"t3_replan_{c}_{what}"]
            assert row["verdict"] == "reproduced"
            assert row["our_value"] == pytest.approx(-90, abs=5)
            assert row["our_ci_low"] < row["our_value"] < row["our_ci_high"]
    assert (held["note"] == NODES_NOTE).all()  # the paper presets: judged at the nodes
    broken = verdict_table(_runs(rng, 5.0), objective="paper", n_resamples=300)
    broken = broken.set_index("claim_id")
    assert {broken.loc[f"t3_replan_{c}_{w}", "verdict"] for c in ("ip", "hybrid")
            for w in ("nfval", "tcalc")} == {"reversed"}
    assert (broken["note"] == NODES_NOTE + NOTE_SEP + EQ2_NOTE).all()


def test_a_configuration_without_runs_makes_its_claims_not_testable():
    rng = np.random.default_rng(1)
    df = _runs(rng, 0.1)
    v = verdict_table(df[df["configuration"] != "paper-de"], n_resamples=200)
    v = v.set_index("claim_id")
    assert v.loc["t2_exp1_de_slowest", "verdict"] == "not testable"
    assert v.loc["t2_exp1_de_success", "verdict"] == "not testable"
    assert v.loc["t2_exp1_ip_tf", "verdict"] != "not testable"
    assert verdict_table(df[df["configuration"] == "other"]).empty


def test_a_single_replan_states_its_change_but_is_not_tested():
    """One Exp 4 trajectory (Eq. 2 under the fingerprint's reading: one successful Exp 2
    hybrid design) gives the change of its mean, with no interval and no verdict."""
    rng = np.random.default_rng(2)
    df = _runs(rng, 0.1)
    e4 = df[df["experiment"] == "exp4"]
    one = pd.concat([df[df["experiment"] != "exp4"],
                     e4[e4["configuration"] == "paper-ip"].iloc[:1]])
    row = verdict_table(one, n_resamples=200).set_index("claim_id").loc["t3_replan_ip_nfval"]
    e3 = df[(df["experiment"] == "exp3") & (df["configuration"] == "paper-ip")]
    expected = 100 * (one[(one["experiment"] == "exp4")]["nfval"].iloc[0] / e3["nfval"].mean() - 1)
    assert row["our_value"] == pytest.approx(expected)
    assert np.isnan(row["our_ci_low"]) and row["verdict"] == "not testable"
