"""Two stores of one study judged by the agreement rule (``idto-study compare``).

The rule is :mod:`report.stats.agreement`'s, applied exactly as ``reproduce`` applies it to a
new run and the committed reference (:func:`report.pages.comparison.agreement_with_references`):
bit for bit when both stores were made on one machine kind, by paired tests otherwise,
over the runs both stores hold (the same keys). This module adds what a standalone
command needs around it: the checks that make a pair comparable, made before any run is
read (both stores exist, are of one study, hold optimisation runs and share runs), and
the verdict as lines and an exit status.

Reads the two stores only (read-only: neither file is changed).
"""
from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from idto_study.report.pages.comparison import (
    agreement_lines,
    agreement_text_table,
    agreement_with_references,
)
from idto_study.report.stores.read import PairError, StorePair, load_runs

__all__ = ["AGREE", "Comparison", "compare_stores"]

#: The verdicts of a cell that agrees (:func:`report.stats.agreement.agreement`).
AGREE = ("bit-identical", "agrees")


@dataclass
class Comparison:
    """The agreement of a :class:`StorePair`: one row a cell
    (:data:`report.stats.agreement.AGREEMENT_COLUMNS`, with a leading ``study``)."""
    pair: StorePair
    table: pd.DataFrame

    @property
    def agrees(self) -> bool:
        """Every cell both stores hold agrees (bit-identical, or no test rejects)."""
        return bool(self.table["verdict"].isin(AGREE).all())

    def lines(self) -> list[str]:
        """The verdict as ``compare`` prints it: the two stores, the table, the account
        of the cells and of the runs left out, and the verdict."""
        p = self.pair
        block = agreement_text_table(self.table)
        shown = pd.DataFrame([r[1:] for r in block.rows], columns=block.header[1:])
        out = [f"compare {p.study}: {p.new} (new) against {p.reference} (reference)",
               shown.to_string(index=False),
               *agreement_lines(self.table, against=str(p.reference))]
        left = [f"{n} only in {what}" for n, what in ((p.only_new, "the new store"),
                                                        (p.only_reference, "the reference"))
                if n]
        out.append(f"{p.common} run{'s' if p.common != 1 else ''} in common"
                   + (f"; {', '.join(left)} (not compared)" if left else ""))
        if p.other_inputs:
            out.append(f"{p.other_inputs} of the common runs were made with other inputs (their "
                       "recorded input hashes differ): compared all the same")
        out.append("verdict: the stores agree" if self.agrees
                   else "verdict: the stores differ (the cells marked 'differs')")
        return out

    def text(self) -> str:
        return "\n".join(self.lines())


def compare_stores(pair: StorePair) -> Comparison:
    """The agreement rule over a checked pair (:func:`check_pair`).

    Raises
    ------
    PairError
        The stores share no (experiment, configuration) cell of runs without an
        ablation point (the rule judges a study's own configurations, not its points).
    """
    runs = load_runs(pair.new, None)[0]
    table = agreement_with_references({pair.study: pair.new}, {pair.study: runs},
                                      {pair.study: pair.reference})
    if table.empty:
        raise PairError(f"{pair.new} and {pair.reference} share no run without an ablation "
                        "point -- fix: compare the stores of a paper or backends study "
                        "(the rule does not judge an ablation's points)")
    return Comparison(pair, table)
