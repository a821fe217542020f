"""Each kind of generated sentence against the numbers it summarises, with the case where
the claim would be false (report.text.sentences)."""
from __future__ import annotations

import math

import pytest

from idto_study.report.stats.hypotheses import holm, tied_ranks
from idto_study.report.stats.numbers import sig3
from idto_study.report.text.sentences import (
    beside_paper,
    change_claim,
    difference_claim,
    order_claim,
    rate_claim,
)

NAN = math.nan


def test_three_significant_figures() -> None:
    assert [sig3(v) for v in (3534.2, 32.549, 0.16109, 2.17391, 100.0, 0.0, 7.2e-4)] == [
        "3530", "32.5", "0.161", "2.17", "100", "0", "7.20e-04"]
    assert [sig3(v) for v in (0.9996, 99.96, -0.9996)] == ["1.00", "100", "-1.00"]
    assert sig3(NAN) == "–" and sig3(math.inf) == "∞" and sig3(12.0, integer=True) == "12"


def test_ranks_tie_where_intervals_overlap() -> None:
    v = {"a": (1.0, 0.9, 1.1), "b": (1.05, 1.0, 1.2), "c": (3.0, 2.5, 3.5)}
    assert tied_ranks(v, lower_is_better=True) == {"a": 1, "b": 1, "c": 3}
    apart = {"a": (1.0, 0.9, 0.95), "b": (1.05, 1.0, 1.2)}
    assert tied_ranks(apart, lower_is_better=True) == {"a": 1, "b": 2}
    assert tied_ranks(v, lower_is_better=False) == {"c": 1, "b": 2, "a": 2}
    # a wide interval far down the order still overlaps the leader: it shares rank 1
    wide = {"a": (1.0, 0.9, 1.1), "b": (2.0, 1.9, 2.1), "c": (3.0, 0.5, 5.5)}
    assert tied_ranks(wide, lower_is_better=True) == {"a": 1, "b": 2, "c": 1}
    # no value: ranked last, tying no one
    assert tied_ranks({"a": (1.0, 0.9, 1.1), "b": (NAN, NAN, NAN)},
                      lower_is_better=True) == {"a": 1, "b": 2}


def test_order_claim_names_one_winner_only_when_intervals_separate() -> None:
    clear = {"realtime": (0.02, 0.018, 0.022), "paper-de": (0.3, 0.28, 0.32)}
    text = order_claim(clear, "median t_calc", " s", lower_is_better=True, best_word="fastest")
    assert text.startswith("realtime is the fastest") and "0.0200 s [0.0180, 0.0220]" in text
    # False case: the same medians with overlapping intervals must not name a winner.
    close = {"realtime": (0.02, 0.01, 0.4), "paper-de": (0.3, 0.28, 0.32)}
    text = order_claim(close, "median t_calc", " s", lower_is_better=True, best_word="fastest")
    assert text.startswith("2 configurations tie") and "is the fastest" not in text
    wide = {"a": (1.0, 0.9, 1.1), "b": (2.0, 1.9, 2.1), "c": (3.0, 0.5, 5.5)}
    text = order_claim(wide, "t", " s", lower_is_better=True, best_word="fastest")
    assert text.startswith("2 configurations tie") and "c 3.00 s" in text
    assert order_claim({"a": (1.0, 0.9, 1.1), "b": (NAN, NAN, NAN)}, "t", " s",
                       lower_is_better=True, best_word="fastest") == ""  # one figure: no order


def test_beside_paper_inside_or_outside_our_interval() -> None:
    assert beside_paper("success", (70.0, 60.0, 78.0), 68.0, " %").endswith("inside our interval.")
    assert beside_paper("success", (90.0, 85.0, 94.0), 68.0, " %").endswith("below our interval.")
    assert beside_paper("t_f", (8.5, 8.0, 9.0), 22.4, " s").endswith("above our interval.")
    assert "too few runs" in beside_paper("t_f", (8.5, NAN, NAN), 22.4, " s")


def test_change_claim_direction_and_no_change() -> None:
    assert change_claim("IP nFval", (-70.0, -79.0, -57.0)) == "IP nFval fell: -70.0 % [-79.0, -57.0]."
    assert change_claim("IP nFval", (447.0, 273.0, 627.0)) == "IP nFval rose: 447 % [273, 627]."
    # False case for a direction: an interval holding 0 says neither fell nor rose.
    text = change_claim("hybrid nFval", (-3.4, -12.0, 6.0))
    assert "not distinguishable" in text and "fell" not in text and "rose" not in text


def test_rate_claim_counts_and_interval() -> None:
    assert rate_claim("within 1 %", 76, 100, 0.667, 0.834) == \
        "within 1 % on 76 of 100 runs (76.0 % [66.7, 83.4])."
    assert rate_claim("within 1 %", 0, 0, NAN, NAN) == "within 1 %: no runs."


def test_verdict_counts_in_words_and_the_headline_leads_with_independent_stable_claims() -> None:
    import pandas as pd

    from idto_study.report.text.verdict_text import counts_text, verdict_headline
    assert counts_text({"reproduced": 6, "inconclusive": 0, "not reproduced": 27}) == \
        "6 reproduced, 27 not reproduced"
    assert counts_text({}) == "none"
    t = pd.DataFrame(dict(
        claim_id=["a", "b", "c", "d"], verdict=["reproduced", "reproduced", "reversed", "inconclusive"],
        verdict_heldout=["reproduced", "inconclusive", "reversed", "inconclusive"],
        stable=[True, False, True, True], fitted=[False, False, False, True],
        preliminary=[False] * 4, cause_result=["", "", "unexplained", ""]))
    lines = verdict_headline(t)
    assert lines[0] == ("Of 3 independent claims (neither fitted nor preliminary), 2 keep their "
                        "verdict on the held-out starts: 1 reproduced, 1 reversed.")
    assert lines[1] == "Unstable (1, the verdict here / held out): b reproduced / inconclusive."
    assert lines[2].startswith("Fitted (the paper presets were chosen by them")
    assert "0 have a cause whose test explains them and 1 remain unexplained" in lines[3]


def test_holm_adjustment_by_hand() -> None:
    # sorted 0.01, 0.03, 0.04 times 3, 2, 1 -> 0.03, 0.06, 0.04 -> step-down max 0.06
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.9]) == [1.0, 1.0] and holm([]) == []


def test_difference_claim_only_below_the_adjusted_level() -> None:
    assert difference_claim("realtime", "paper-hybrid", 0.0195).startswith(
        "realtime differs from paper-hybrid")
    # False case: an unadjusted p of 0.0347 in a family of five is Holm 0.139: no difference.
    text = difference_claim("realtime", "paper-hybrid", holm([0.0347, 0.0039, 0.096, 0.18,
                                                               0.36])[0])
    assert "is not distinguishable from" in text and "differs" not in text
