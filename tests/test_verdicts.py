"""The verdicts: the rule and its margins, the intervals of the difference against known
answers, and claims judged on runs drawn from the paper's own figures (which must come out
reproduced), from two runs (which never may), and from runs built to break a claim."""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import idto_study.report.stats.equivalence as eq
from idto_study.report.stats.causes import CAUSES
from idto_study.report.stats.equivalence import gap_difference, independent, judge_claim, margin
from idto_study.report.stats.fingerprint import TERM_CLAIMS
from idto_study.report.stats.intervals import LogTerm, bootstrap_ratio_ci, log_difference, rate_difference_ci
from idto_study.report.stats.verdicts import (
    COLUMNS,
    EQ2_NOTE,
    NODES_NOTE,
    NOTE_SEP,
    claim_specs,
    verdict_table,
)
from idto_study.report.stores.paper import paper_replanning, paper_table2, paper_table3

MARGINS = Path(eq.__file__).parents[1] / "data" / "margins.toml"
_CONF = {"Hybrid": "paper-hybrid", "DE": "paper-de", "IP": "paper-ip"}


def test_the_papers_replanning_changes_come_from_its_own_tables():
    """Table 3's groups weighted by their sizes against Table 2's (IP) or Table 3's (hybrid)
    Exp 3 row: -88, -88, -92 and -90 % (computed by hand from the published tables)."""
    got = {k: round(v) for k, v in paper_replanning().items()}
    assert got == {("paper-ip", "nfval"): -88, ("paper-ip", "t_calc"): -88,
                   ("paper-hybrid", "nfval"): -92, ("paper-hybrid", "t_calc"): -90}


def test_the_margins_are_the_files():
    """Every margin the rule uses is read from report/data/margins.toml (parsed here on its
    own): points as written, log scales as ln(factor)."""
    doc = tomllib.loads(MARGINS.read_text(encoding="utf-8"))
    for q, d in doc["quantity"].items():
        m = margin(q)
        assert m.scale == d["scale"]
        assert m.margin == pytest.approx(np.log(d["factor"]) if d["scale"] == "log" else d["margin"])
    assert eq.rule().min_runs == doc["rule"]["min_runs"] == 10


@pytest.mark.parametrize("kind, ours, paper, diff, n, expected", [
    # inside the margin (0.405 on the log scale), enough runs
    ("value", (0.0, -0.1, 0.1), 0.05, (-0.05, -0.3, 0.3), 100, "reproduced"),
    # the same from 9 runs: never reproduced; nor is anything else decided from 9 runs
    ("value", (0.0, -0.1, 0.1), 0.05, (-0.05, -0.3, 0.3), 9, "inconclusive"),
    ("value", (2.0, 1.9, 2.1), 0.3, (1.7, 1.5, 1.9), 9, "inconclusive"),
    ("order", (-0.5, -0.7, -0.3), 2.2, (-2.7, -3.0, -2.4), 9, "inconclusive"),
    # straddles the margin: cannot tell
    ("value", (0.0, -0.5, 0.5), 0.3, (-0.3, -0.7, 0.1), 100, "inconclusive"),
    # wholly outside
    ("value", (2.0, 1.9, 2.1), 0.3, (1.7, 1.5, 1.9), 100, "not reproduced"),
    # an order: direction shown, size inside -> reproduced; size outside -> direction only
    ("order", (1.0, 0.8, 1.2), 1.1, (-0.1, -0.3, 0.1), 100, "reproduced"),
    ("order", (1.0, 0.8, 1.2), 2.2, (-1.2, -1.4, -1.0), 100, "direction only"),
    # direction not shown and the size outside -> not reproduced; the other side -> reversed
    ("order", (0.1, -0.1, 0.3), 2.2, (-2.1, -2.4, -1.8), 100, "not reproduced"),
    ("order", (-0.5, -0.7, -0.3), 2.2, (-2.7, -3.0, -2.4), 100, "reversed"),
    # a claim that holds below the tie (replanning cuts cost): the sign is the paper's
    ("order", (-0.4, -0.6, -0.2), -2.1, (1.7, 1.4, 2.0), 100, "direction only"),
    ("order", (0.4, 0.2, 0.6), -2.1, (2.5, 2.2, 2.8), 100, "reversed"),
    ("order", (np.nan,) * 3, 1.0, (np.nan,) * 3, 100, "not testable"),
    ("value", (0.0, -0.1, 0.1), 0.05, (-0.05, -0.3, 0.3), 1, "not testable"),
])
def test_the_verdict_rule(kind, ours, paper, diff, n, expected):
    assert judge_claim(kind, ours=ours, paper=paper, diff=diff, m=np.log(1.5), n_min=n) == expected


def test_no_reproduced_when_the_paper_lies_outside_our_interval_by_more_than_the_margin():
    """Even with a difference interval inside the margin (a bug elsewhere), the paper's
    figure beyond our interval widened by the margin is not reproduced."""
    v = judge_claim("value", ours=(0.0, -0.05, 0.05), paper=0.6, diff=(0.0, -0.1, 0.1),
                m=np.log(1.5), n_min=100)
    assert v != "reproduced"


def test_newcombe_interval_against_the_published_example():
    """Newcombe (1998), Stat. Med. 17:873, example (a): 56/70 - 48/80, method 10."""
    d, lo, hi = rate_difference_ci(56, 70, 48, 80)
    assert d == pytest.approx(0.2)
    assert lo == pytest.approx(0.0524, abs=5e-4) and hi == pytest.approx(0.3339, abs=5e-4)


def test_mover_gap_reduces_to_newcombe_against_a_huge_paper_sample():
    """With the paper's two rates known almost exactly (n = 10^8), the interval of
    (a - b) - (c - d) is Newcombe's interval of a - b shifted by c - d."""
    ours = (90, 100, 70, 100)
    d1, l1, u1 = rate_difference_ci(*ours, confidence=0.9)
    d, lo, hi = gap_difference(ours, (80_000_000, 10**8, 70_000_000, 10**8), 0.9)
    assert d == pytest.approx(100 * (d1 - 0.1))
    assert lo == pytest.approx(100 * (l1 - 0.1), abs=0.05)
    assert hi == pytest.approx(100 * (u1 - 0.1), abs=0.05)


def test_log_difference_covers_a_true_zero_about_90_percent_of_the_time():
    """Two gamma samples of the same mean (CV 0.6, n 60 and 80) as ours and as a paper
    that prints mean, CV and count: the 90 % interval of ln(ours / paper) must cover 0 at
    near its level over 300 repetitions (a binomial 99 % band is about [0.85, 0.95])."""
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(300):
        a = rng.gamma(1 / 0.36, 0.36 * 4.0, 60)
        b = rng.gamma(1 / 0.36, 0.36 * 4.0, 80)
        paper = LogTerm(np.log(b.mean()), (b.std(ddof=1) / b.mean()) ** 2 / b.size, b.size)
        _, lo, hi = log_difference([(1, eq.log_term(a))], [(1, paper)], 0.9)
        hits += lo <= 0 <= hi
    assert 0.84 <= hits / 300 <= 0.96, hits


def test_ratio_interval_covers_the_true_ratio_about_95_percent_of_the_time():
    """Two exponential samples (means 1 and 2, ratio 0.5), 200 repetitions: the BCa
    interval's coverage must be near its level."""
    rng = np.random.default_rng(3)
    hits = 0
    for i in range(200):
        a, b = rng.exponential(1.0, 60), rng.exponential(2.0, 60)
        r, lo, hi = bootstrap_ratio_ci(a, b, n_resamples=400, seed=i)
        assert r == pytest.approx(a.mean() / b.mean()) and lo < r < hi
        hits += lo <= 0.5 <= hi
    assert 0.88 <= hits / 200 <= 0.995, hits


def _gamma(rng, mean: float, cv: float, n: int) -> np.ndarray:
    cv = max(cv, 1e-3)
    return rng.gamma(1 / cv ** 2, mean * cv ** 2, n)


def _paper_runs(rng, *, n: int = 100, exp4: float = 1.0, batch: str = "b1") -> pd.DataFrame:
    """Runs drawn from the paper's own Tables 2 and 3: its success counts, t_calc and nFval
    from gamma laws with its means and CVs, t_f near its means; Exp 4 from Table 3's
    groups, their costs times ``exp4``."""
    rows = []
    for _, p in paper_table2().iterrows():
        k = int(round(p["success_rate_pct"] * n / 100))
        conf = _CONF[p["configuration"]]
        tc = _gamma(rng, p["t_calc_mean_s"], p["t_calc_cv"], n)
        nf = _gamma(rng, p["nfval_mean"], p["nfval_cv"], n)
        tf = rng.normal(p["t_f_mean_s"], 0.05 * p["t_f_mean_s"], n)
        for i in range(n):
            rows.append(dict(experiment=f"exp{int(p['experiment'])}", configuration=conf,
                             start_index=i, success=i < k, t_calc=tc[i], nfval=nf[i],
                             t_f=tf[i], batch=batch))
    t3 = paper_table3()
    for _, g in t3[t3["group"] != "Exp3"].iterrows():
        m = int(g["n_trajectories"])
        tc = _gamma(rng, exp4 * g["t_calc_mean_s"], g["t_calc_cv"], m)
        nf = _gamma(rng, exp4 * g["nfval_mean"], g["nfval_cv"], m)
        for i in range(m):
            rows.append(dict(experiment="exp4", configuration=_CONF[g["configuration"]],
                             start_index=i, success=True, group=g["group"], t_calc=tc[i],
                             nfval=nf[i], t_f=g["t_f_mean_s"], batch=batch))
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def paper_like():
    """Verdicts of runs drawn from the paper's own figures (one seed)."""
    return verdict_table(_paper_runs(np.random.default_rng(0)), n_resamples=400)


def test_runs_drawn_from_the_papers_figures_reproduce_its_claims(paper_like):
    """Drawn from the paper's distributions, no claim may be judged against it; most are
    reproduced (seeds 0-2: 64-67 of 76), the rest inconclusive where the paper's spread is
    wide (DE's t_calc CV 1.07 on Exp 1, IP's Exp 4 groups about 1.1); the claims a study of
    its size can always decide are reproduced."""
    v = paper_like.set_index("claim_id")
    assert list(paper_like.columns) == list(COLUMNS)
    against = v[v["verdict"].isin(["not reproduced", "reversed", "direction only"])]
    assert against.empty, against[["verdict", "diff_low", "diff_high"]]
    assert (v["verdict"] == "reproduced").sum() >= 60
    for k in (1, 2, 3):
        for claim in ("ip_fastest", "ip_fastest_nfval", "ip_longest_tf", "hybrid_success",
                      "de_success", "ip_success", "ip_nfval"):
            assert v.loc[f"t2_exp{k}_{claim}", "verdict"] == "reproduced", (k, claim)
    assert v.loc["t3_replan_hybrid_tcalc", "verdict"] == "reproduced"
    assert (v["note"].str.startswith(NODES_NOTE)).all()
    # the groups the paper calls too small are preliminary and cannot be reproduced
    assert v.loc["t3_hybrid_crash_nfval", "preliminary"]
    assert v.loc["t3_hybrid_crash_nfval", "verdict"] in ("inconclusive", "not testable")
    assert not v.loc["t3_hybrid_improved_nfval", "preliminary"]


def test_two_runs_a_side_reproduce_nothing():
    """The paper's own distributions, two runs a configuration: every claim is at best
    inconclusive (the rule's 10 runs a side)."""
    df = _paper_runs(np.random.default_rng(1))
    two = df.groupby(["experiment", "configuration"], group_keys=False).head(2)
    v = verdict_table(two, n_resamples=200)
    assert "reproduced" not in set(v["verdict"]), v[v["verdict"] == "reproduced"]["claim_id"]


def test_claims_built_to_break_are_reversed_and_eq2_rows_say_so():
    broken = verdict_table(_paper_runs(np.random.default_rng(2), exp4=50.0), objective="paper",
                           n_resamples=300).set_index("claim_id")
    assert {broken.loc[f"t3_replan_{c}_{w}", "verdict"] for c in ("ip", "hybrid")
            for w in ("nfval", "tcalc")} == {"reversed"}
    assert broken["note"].str.startswith(NODES_NOTE + NOTE_SEP + EQ2_NOTE).all()


def test_fitted_claims_are_the_fingerprints_terms(paper_like):
    fitted = set(paper_like.loc[paper_like["fitted"], "claim_id"])
    assert fitted == set(TERM_CLAIMS.values()) and len(fitted) == 11
    ind = independent(paper_like)
    assert not set(ind["claim_id"]) & fitted and not ind["preliminary"].any()


def test_time_claims_of_runs_timed_apart_are_not_comparable():
    """paper-ip's Exp 1 runs timed in another batch: the Exp 1 t_calc orderings are not
    comparable; their nFval twins, and other experiments, are judged as before."""
    df = _paper_runs(np.random.default_rng(0))
    df.loc[(df["experiment"] == "exp1") & (df["configuration"] == "paper-ip"), "batch"] = "b2"
    v = verdict_table(df, n_resamples=400).set_index("claim_id")
    assert v.loc["t2_exp1_ip_fastest", "verdict"] == "not comparable"
    assert v.loc["t2_exp1_de_slowest", "verdict"] == "not comparable"
    assert v.loc["t2_exp1_ip_fastest_nfval", "verdict"] == "reproduced"
    assert v.loc["t2_exp2_ip_fastest", "verdict"] == "reproduced"
    assert v["time_claim"].sum() == 3 * 5 + 2  # orderings, suitabilities, replanning t_calc


def test_held_out_verdicts_make_stable():
    rng = np.random.default_rng(0)
    a, b = _paper_runs(rng), _paper_runs(rng)
    v = verdict_table(a, heldout=b, n_resamples=200)
    assert (v["verdict_heldout"] != "").all()
    assert (v["stable"] == (v["verdict"] == v["verdict_heldout"])).all()
    same = verdict_table(a, heldout=a, n_resamples=200)
    assert same["stable"].all()


def test_a_cause_explains_only_when_its_correction_reproduces_the_claim():
    """The hybrid ten times cheaper per evaluation than the paper's: "IP is the fastest"
    fails in t_calc, holds in nFval, so "cost per evaluation" explains it. DE's nFval three
    times the paper's: no registered cause applies, and it stays unexplained."""
    df = _paper_runs(np.random.default_rng(0))
    hyb = df["configuration"] == "paper-hybrid"
    df.loc[hyb, "t_calc"] *= 0.1
    de3 = (df["configuration"] == "paper-de") & (df["experiment"] == "exp3")
    df.loc[de3, "nfval"] *= 3.0
    v = verdict_table(df, n_resamples=400).set_index("claim_id")
    r = v.loc["t2_exp1_ip_fastest"]
    assert r["verdict"] in ("not reproduced", "reversed")
    assert r["cause"] == "cost per evaluation" and r["cause_result"] == "explained"
    assert "t2_exp1_ip_fastest_nfval" in r["cause_test"]
    d = v.loc["t2_exp3_de_nfval"]
    assert d["verdict"] == "not reproduced"
    assert (d["cause"], d["cause_result"]) == ("none registered", "unexplained")
    assert (v.loc[v["verdict"] == "reproduced", "cause"] == "").all()


def test_every_registered_cause_applies_to_some_claim():
    ids = list(claim_specs())
    for c in CAUSES.values():
        assert any(c.applies(i) for i in ids), c.name


def test_a_configuration_without_runs_makes_its_claims_not_testable():
    df = _paper_runs(np.random.default_rng(1))
    v = verdict_table(df[df["configuration"] != "paper-de"], n_resamples=200)
    v = v.set_index("claim_id")
    assert v.loc["t2_exp1_de_slowest", "verdict"] == "not testable"
    assert v.loc["t2_exp1_de_success", "verdict"] == "not testable"
    assert v.loc["t2_exp1_ip_tf", "verdict"] != "not testable"
    assert verdict_table(df[df["configuration"] == "other"]).empty


def test_a_single_replan_states_its_change_but_is_not_tested():
    """One Exp 4 trajectory gives the change of its mean, with no interval and no verdict."""
    df = _paper_runs(np.random.default_rng(2))
    e4 = df[df["experiment"] == "exp4"]
    one = pd.concat([df[df["experiment"] != "exp4"],
                     e4[e4["configuration"] == "paper-ip"].iloc[:1]])
    row = verdict_table(one, n_resamples=200).set_index("claim_id").loc["t3_replan_ip_nfval"]
    e3 = df[(df["experiment"] == "exp3") & (df["configuration"] == "paper-ip")]
    expected = 100 * (one[(one["experiment"] == "exp4")]["nfval"].iloc[0] / e3["nfval"].mean() - 1)
    assert row["our_value"] == pytest.approx(expected)
    assert np.isnan(row["our_ci_low"]) and row["verdict"] == "not testable"


def test_a_changed_margin_changes_the_verdicts(monkeypatch):
    """The rule reads its margins from the file: at a margin of half a point, the success
    rates drawn from the paper can no longer be shown equal."""
    doc = tomllib.loads(MARGINS.read_text(encoding="utf-8"))
    doc["quantity"]["rate"]["margin"] = 0.5
    monkeypatch.setattr(eq, "_document", lambda: doc)
    v = verdict_table(_paper_runs(np.random.default_rng(0)), n_resamples=200)
    v = v.set_index("claim_id")
    assert v.loc["t2_exp1_ip_success", "verdict"] == "inconclusive"


def test_the_contributing_recipe_for_a_cause_runs_as_printed(monkeypatch):
    """docs/contributing.md's cause, executed from the page: it registers, applies to the
    nFval claims, and its test judges a claim again."""
    import re as _re

    import idto_study.report.stats.causes as causes
    text = (Path(__file__).resolve().parents[1] / "docs" / "contributing.md").read_text(encoding="utf-8")
    block = text.split("## A cause", 1)[1]
    code = _re.search(r"```python\n(.*?)```", block, _re.S).group(1)
    monkeypatch.setattr(causes, "CAUSES", dict(causes.CAUSES))
    exec(compile(code, "contributing.md", "exec"), {})
    c = causes.CAUSES["double counting"]
    assert c.applies("t2_exp1_hybrid_nfval") and not c.applies("t2_exp1_ip_success")
    df = _paper_runs(np.random.default_rng(0))
    df.loc[df["configuration"] == "paper-de", "nfval"] *= 0.5  # halved: doubling restores it
    v = verdict_table(df, n_resamples=200).set_index("claim_id")
    r = v.loc["t2_exp2_de_nfval"]
    assert r["verdict"] == "not reproduced"
    assert "double counting" in r["cause"] and r["cause_result"] == "explained"
