"""The fingerprint page's own parts (a screen of paper-ip's settings, each combination
measured against the paper's IP figures): its ranking, the best three beside the paper and
the leave-one-term-out table, written as ``ranking.{csv,md,tex}``. The page around them is
the study page's (:mod:`report.pages.study`), as the ablation's is (:mod:`report.pages.ablation`)."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from idto_study.report.stats.fingerprint import fingerprint_ranking, leave_one_term_out, paper_ip_figures
from idto_study.report.text.tables import (
    TextTable,
    fingerprint_beside_paper,
    fingerprint_text_table,
    leave_one_out_text_table,
)
from idto_study.report.text.writers import write_table

__all__ = ["FINGERPRINT_INTRO", "write_fingerprint"]

#: What a fingerprint page is about (its intro's first words).
FINGERPRINT_INTRO = ("a screen of paper-ip's settings (readings of fmincon's), each "
                     "combination measured against the paper's IP figures")


def write_fingerprint(runs: pd.DataFrame, out: Path
                      ) -> tuple[pd.DataFrame, list[TextTable], list[Path]]:
    """The ranking of a store's fingerprint runs (empty when it has none), the page's
    tables for its section "The fingerprint", and the files written into ``out``."""
    fp = fingerprint_ranking(runs)
    if fp.empty:
        return fp, [], []
    blocks = fingerprint_text_table(fp)
    beside = fingerprint_beside_paper(fp, paper_ip_figures())
    beside.title = "The best three beside the paper (Tables 2 and 3, IP)"
    loo = leave_one_term_out(fp)
    if not loo.empty:
        blocks.append(leave_one_out_text_table(loo))
    files = write_table(fp, blocks, out, "ranking",
                        title="Combinations ranked by distance to the paper's IP")
    return fp, [beside] + blocks, files
