"""The verdicts as a user meets them: a two-start slice of paper-fuel, run and reported
with the CLI, reproduces no claim (the rule's 10 runs a side), and says why."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

BIN = Path(sys.executable).parent


@pytest.mark.slow
def test_a_two_start_slice_reproduces_nothing(tmp_path):
    """``run paper-fuel --starts 2`` then ``report paper-fuel`` (the paper's three
    configurations only, to keep CI short: the verdicts read no other): every claim is
    at best inconclusive, and the page says the held-out starts are missing."""
    exe = str(BIN / "idto-study")
    run = subprocess.run([exe, "run", "paper-fuel", "--starts", "2", "--quiet", "--configurations",
                          "paper-hybrid,paper-de,paper-ip"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    rep = subprocess.run([exe, "report", "paper-fuel"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=600)
    assert rep.returncode == 0, rep.stderr
    v = pd.read_csv(tmp_path / "report" / "paper-fuel" / "verdict.csv", keep_default_na=False)
    assert len(v) == 76 and "reproduced" not in set(v["verdict"])
    assert (v["n_min"] <= 2).all()
    md = (tmp_path / "report" / "paper-fuel" / "report.md").read_text(encoding="utf-8")
    assert "stability not judged (no held-out runs)" in md
