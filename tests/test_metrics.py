"""Hand-computed checks of ``report.stats.intervals`` and the packaged paper tables."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from idto_study.formulations.quality import exp4_group
from idto_study.report.stats.intervals import (
    bootstrap_mean_ci,
    coefficient_of_variation,
    mean,
    relative_difference_pct,
    success_rate_pct,
    suitability_pct,
    wilson_interval,
)
from idto_study.report.stats.measures import SUMMARY_COLUMNS, summarise, summarise_group
from idto_study.report.stores.paper import paper_table2, paper_table3

PAPER_SHARED_COLUMNS = [
    "success_rate_pct",
    "t_calc_mean_s",
    "t_calc_cv",
    "nfval_mean",
    "nfval_cv",
    "t_f_mean_s",
    "suitability_pct",
]


# --------------------------------------------------------------------------- CV / mean
def test_cv_uses_ddof_1() -> None:
    # mu = 2.5, sigma (ddof=1) = sqrt(5/3) = 1.2910, CV = 0.5164
    assert mean([1, 2, 3, 4]) == pytest.approx(2.5)
    assert coefficient_of_variation([1, 2, 3, 4]) == pytest.approx(1.2909944 / 2.5, abs=1e-6)
    assert coefficient_of_variation([1, 2, 3, 4]) == pytest.approx(0.5164, abs=1e-4)
    # ddof=0 would give 1.1180 / 2.5 = 0.4472 -- must not be that
    assert coefficient_of_variation([1, 2, 3, 4]) != pytest.approx(0.4472, abs=1e-3)


def test_cv_and_mean_degenerate() -> None:
    assert math.isnan(coefficient_of_variation([]))
    assert math.isnan(coefficient_of_variation([3.0]))
    assert coefficient_of_variation([2.0, 2.0]) == 0.0
    assert math.isnan(mean([]))


# --------------------------------------------------------------------- rates
def test_success_rate() -> None:
    assert success_rate_pct([True, False, True, True]) == pytest.approx(75.0)
    assert success_rate_pct([False, False]) == 0.0
    assert math.isnan(success_rate_pct([]))


def test_suitability_counts_successful_runs_only() -> None:
    t_calc = [1.0, 3.0, 0.5, 2.0]
    t_f = [2.0, 2.0, 10.0, 5.0]
    success = [True, True, False, True]  # run 3 fails with t_calc < t_f: ignored
    assert suitability_pct(t_calc, t_f, success) == pytest.approx(200.0 / 3.0)
    # counting all runs would give 75 %, must not be that
    assert suitability_pct(t_calc, t_f, success) != pytest.approx(75.0)
    # strict inequality: t_calc == t_f is not suitable
    assert suitability_pct([2.0], [2.0], [True]) == 0.0


def test_suitability_no_success_is_nan() -> None:
    assert math.isnan(suitability_pct([0.1, 0.2], [5.0, 5.0], [False, False]))
    assert math.isnan(suitability_pct([], [], []))


def test_suitability_length_mismatch() -> None:
    with pytest.raises(ValueError):
        suitability_pct([1.0, 2.0], [3.0], [True, True])


# ---------------------------------------------------------------- relative diff
def test_relative_difference() -> None:
    assert relative_difference_pct(75.0, 100.0) == pytest.approx(-25.0)
    assert relative_difference_pct(3.0, 2.0) == pytest.approx(50.0)
    assert relative_difference_pct(2.0, 2.0) == 0.0
    np.testing.assert_allclose(relative_difference_pct(np.array([1.0, 4.0]), 2.0), [-50.0, 100.0])
    s = relative_difference_pct(pd.Series([1.0, 4.0], index=["a", "b"]), 2.0)
    assert list(s.index) == ["a", "b"]
    # the paper's Crash/Hybrid t_calc: 100 (12.6467 - 22.2099) / 22.2099 = -43.0583, the
    # published -43.0585 having been computed from unrounded means (hence 1e-3)
    assert relative_difference_pct(12.6467, 22.2099) == pytest.approx(-43.0583, abs=1e-4)
    assert relative_difference_pct(12.6467, 22.2099) == pytest.approx(-43.0585, abs=1e-3)
    # zero reference: no exception
    assert math.isinf(relative_difference_pct(1.0, 0.0))


# ------------------------------------------------------------------- Wilson
def test_wilson_known_value() -> None:
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4)
    assert hi == pytest.approx(0.9433, abs=1e-4)


def test_wilson_extremes() -> None:
    # k = 0: lo = 0, hi = (z^2/n) / (1 + z^2/n) = 0.38415 / 1.38415 = 0.2775
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0
    assert hi == pytest.approx(0.2775, abs=1e-4)
    # k = n: mirror image
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0
    assert lo == pytest.approx(1.0 - 0.2775, abs=1e-4)


def test_wilson_empty_and_invalid() -> None:
    lo, hi = wilson_interval(0, 0)
    assert math.isnan(lo) and math.isnan(hi)
    with pytest.raises(ValueError):
        wilson_interval(5, 4)
    with pytest.raises(ValueError):
        wilson_interval(1, 4, confidence=1.0)


def test_wilson_wider_at_higher_confidence() -> None:
    lo95, hi95 = wilson_interval(8, 10, 0.95)
    lo99, hi99 = wilson_interval(8, 10, 0.99)
    assert lo99 < lo95 < 0.8 < hi95 < hi99


# ---------------------------------------------------------------- bootstrap
def test_bootstrap_contains_mean_and_is_deterministic() -> None:
    values = np.array([3.1, 2.4, 5.9, 4.4, 1.8, 3.3, 2.7, 6.2, 4.0, 3.6])
    lo, hi = bootstrap_mean_ci(values)
    assert lo < values.mean() < hi
    assert min(values) <= lo and hi <= max(values)
    assert bootstrap_mean_ci(values) == (lo, hi)
    assert bootstrap_mean_ci(values, seed=0) == bootstrap_mean_ci(values, seed=0)
    assert bootstrap_mean_ci(values, seed=1) != (lo, hi)
    lo99, hi99 = bootstrap_mean_ci(values, confidence=0.99)
    assert lo99 <= lo and hi <= hi99


def test_bootstrap_degenerate() -> None:
    for vals in ([], [1.0]):
        lo, hi = bootstrap_mean_ci(vals)
        assert math.isnan(lo) and math.isnan(hi)
    assert bootstrap_mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)


# -------------------------------------------------------------- exp4_group
def test_exp4_group_cases() -> None:
    start = np.array([1.0, 2.0, 3.0])
    # start design violates the new sphere -> Crash, whatever the final design
    assert exp4_group(0.5, start, start) == "Crash"
    assert exp4_group(0.5, start, start + 1.0) == "Crash"
    # feasible start, moved -> Improved
    assert exp4_group(-0.2, start, start + np.array([0.0, 0.01, 0.0])) == "Improved"
    # feasible start, not moved -> Same
    assert exp4_group(-0.2, start, start + 1e-5) == "Same"
    assert exp4_group(0.0, start, start) == "Same"


def test_exp4_group_boundary_at_tol() -> None:
    start = np.zeros(2)
    # C exactly at tol is not a crash (strict C > tol)
    assert exp4_group(1e-3, start, start) == "Same"
    assert exp4_group(np.nextafter(1e-3, 1.0), start, start) == "Crash"
    # a step of exactly tol is not a move (strict ||.|| > tol)
    assert exp4_group(0.0, start, np.array([1e-3, 0.0])) == "Same"
    assert exp4_group(0.0, start, np.array([np.nextafter(1e-3, 1.0), 0.0])) == "Improved"
    # 3-4-5 triangle: ||(0.0006, 0.0008)|| = 0.001 -> Same; slightly more -> Improved
    assert exp4_group(0.0, start, np.array([0.0006, 0.0008]), tol=1e-3 + 1e-12) == "Same"
    assert exp4_group(0.0, start, np.array([0.0006, 0.0008]), tol=0.99e-3) == "Improved"
    # custom tolerance
    assert exp4_group(0.05, start, start, tol=0.1) == "Same"


def test_exp4_group_invalid() -> None:
    with pytest.raises(ValueError):
        exp4_group(0.0, [0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        exp4_group(float("nan"), [0.0], [0.0])


# ---------------------------------------------------------------- summarise
def _hand_runs() -> pd.DataFrame:
    # group order of first appearance: (1, B), (1, A), (2, C)
    rows = [
        # exp, config, success, t_calc, nfval, t_f
        (1, "B", False, 1.0, 7, 5.0),
        (1, "A", True, 1.0, 10, 2.0),
        (1, "A", True, 3.0, 30, 2.0),
        (1, "B", False, 1.0, 9, 5.0),
        (1, "A", False, 0.5, 5, 10.0),  # failed, t_calc < t_f: must not count
        (2, "C", True, 4.0, 40, 3.0),
        (1, "A", True, 2.0, 20, 5.0),
    ]
    return pd.DataFrame(
        rows, columns=["experiment", "configuration", "success", "t_calc", "nfval", "t_f"]
    )


def test_summarise_hand_computed() -> None:
    out = summarise(_hand_runs(), by=["experiment", "configuration"])
    assert list(out.columns) == ["experiment", "configuration", *SUMMARY_COLUMNS]
    assert list(zip(out["experiment"], out["configuration"])) == [(1, "B"), (1, "A"), (2, "C")]
    b, a, c = (out.iloc[i] for i in range(3))

    # group A: 3 of 4 succeed; successful t_calc [1, 3, 2], nfval [10, 30, 20], t_f [2, 2, 5]
    assert a["n_runs"] == 4 and a["n_success"] == 3
    assert a["success_rate_pct"] == pytest.approx(75.0)
    lo, hi = wilson_interval(3, 4)
    assert a["success_lo_pct"] == pytest.approx(100 * lo)
    assert a["success_hi_pct"] == pytest.approx(100 * hi)
    assert a["t_calc_mean_s"] == pytest.approx(2.0)
    assert a["t_calc_cv"] == pytest.approx(0.5)  # sigma = 1 (ddof=1), mu = 2
    assert a["nfval_mean"] == pytest.approx(20.0)
    assert a["nfval_cv"] == pytest.approx(0.5)  # sigma = 10, mu = 20
    assert a["t_f_mean_s"] == pytest.approx(3.0)
    assert a["suitability_pct"] == pytest.approx(200.0 / 3.0)  # runs 1 and 3 of 3
    assert a["t_calc_mean_lo"] < 2.0 < a["t_calc_mean_hi"]
    assert a["nfval_mean_lo"] < 20.0 < a["nfval_mean_hi"]
    assert (a["t_calc_mean_lo"], a["t_calc_mean_hi"]) == bootstrap_mean_ci([1.0, 3.0, 2.0])

    # group B: all failed -> rate 0, everything else NaN
    assert b["n_runs"] == 2 and b["n_success"] == 0
    assert b["success_rate_pct"] == 0.0
    assert b["success_lo_pct"] == 0.0
    assert b["success_hi_pct"] == pytest.approx(100 * wilson_interval(0, 2)[1])
    for col in SUMMARY_COLUMNS[5:]:
        assert math.isnan(b[col]), col

    # group C: one success -> means defined, CV and CIs NaN
    assert c["n_runs"] == 1 and c["n_success"] == 1
    assert c["success_rate_pct"] == 100.0
    assert c["t_calc_mean_s"] == 4.0 and c["nfval_mean"] == 40.0 and c["t_f_mean_s"] == 3.0
    assert c["suitability_pct"] == 0.0  # 4 s > 3 s
    for col in ("t_calc_cv", "nfval_cv", "t_calc_mean_lo", "t_calc_mean_hi",
                "nfval_mean_lo", "nfval_mean_hi"):
        assert math.isnan(c[col]), col


def test_summarise_single_key_and_no_key() -> None:
    runs = _hand_runs()
    out = summarise(runs, by=["configuration"])
    assert list(out["configuration"]) == ["B", "A", "C"]
    whole = summarise(runs, by=[])
    assert len(whole) == 1
    assert whole.loc[0, "n_runs"] == 7 and whole.loc[0, "n_success"] == 4
    # successful t_calc [1, 3, 4, 2]: mean 2.5, CV = 1.2910 / 2.5
    assert whole.loc[0, "t_calc_mean_s"] == pytest.approx(2.5)
    assert whole.loc[0, "t_calc_cv"] == pytest.approx(1.2909944 / 2.5, abs=1e-6)


def test_summarise_empty_inputs_do_not_raise() -> None:
    empty = _hand_runs().iloc[0:0]
    out = summarise(empty, by=["experiment", "configuration"])
    assert len(out) == 0
    assert list(out.columns) == ["experiment", "configuration", *SUMMARY_COLUMNS]
    stats = summarise_group(empty)
    assert stats["n_runs"] == 0 and stats["n_success"] == 0
    for col in SUMMARY_COLUMNS[2:]:
        assert math.isnan(stats[col]), col


def test_summarise_missing_column() -> None:
    with pytest.raises(KeyError):
        summarise(_hand_runs().drop(columns="t_f"), by=["configuration"])
    with pytest.raises(KeyError):
        summarise(_hand_runs(), by=["no_such_column"])


def test_summarise_columns_match_paper() -> None:
    cols = set(summarise(_hand_runs(), by=["configuration"]).columns)
    for table in (paper_table2(), paper_table3()):
        for name in PAPER_SHARED_COLUMNS:
            assert name in cols and name in table.columns, name


# -------------------------------------------------------------- paper tables
def test_paper_table2() -> None:
    t2 = paper_table2()
    assert t2.shape == (9, 9)
    assert list(t2.columns) == ["experiment", "configuration", *PAPER_SHARED_COLUMNS]
    assert sorted(t2["experiment"].unique()) == [1, 2, 3]
    row = t2[(t2["experiment"] == 3) & (t2["configuration"] == "Hybrid")].iloc[0]
    assert row["t_calc_mean_s"] == pytest.approx(22.2099)
    assert row["success_rate_pct"] == 94
    assert row["suitability_pct"] == pytest.approx(31.9149)
    de1 = t2[(t2["experiment"] == 1) & (t2["configuration"] == "DE")].iloc[0]
    assert de1["t_calc_mean_s"] == pytest.approx(103.8115)


def test_paper_table3() -> None:
    t3 = paper_table3()
    assert t3.shape == (7, 12)
    assert list(t3["group"]) == ["Crash", "Crash", "Improved", "Improved", "Same", "Same", "Exp3"]
    ref = t3[t3["group"] == "Exp3"].iloc[0]
    assert ref["configuration"] == "Hybrid"
    assert ref["t_calc_mean_s"] == pytest.approx(22.2099)
    t2_ref = paper_table2().query("experiment == 3 and configuration == 'Hybrid'").iloc[0]
    for name in PAPER_SHARED_COLUMNS:
        assert ref[name] == pytest.approx(t2_ref[name]), name
    # the published t_calc relative differences follow 100 (x - x_ref) / x_ref
    rel = relative_difference_pct(t3["t_calc_mean_s"], ref["t_calc_mean_s"])
    np.testing.assert_allclose(rel, t3["t_calc_rel_diff_pct"], atol=1e-3)
