"""Every command the README shows runs as printed.

The commands are read from the README's ``bash`` blocks. Those that take seconds run, in
order, as subprocesses in an empty folder (so they also show that results and reports
land in the current folder); those marked ``(long)`` in their comment are parsed by the
CLI's own parser (or, for a benchmark script, answer ``--help``), so a renamed flag
still fails here. The two set-up commands of the quick start are CI itself.
"""
from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from idto_study.cli import build_parser, join_vector_options

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def readme_commands() -> list[tuple[str, bool]]:
    """(command, long) for each ``idto-study`` / ``python benchmarks/`` line."""
    text = (REPO / "README.md").read_text()
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            command, _, comment = line.partition("  #")
            command = command.strip()
            if command.startswith(("idto-study ", "python benchmarks/")):
                out.append((command, "(long)" in comment))
    return out


def _argv(command: str) -> list[str]:
    words = shlex.split(command)
    if words[0] == "idto-study":
        return [str(BIN / "idto-study"), *words[1:]]
    return [sys.executable, str(REPO / words[1]), *words[2:]]


def test_the_readme_shows_commands_of_both_kinds():
    cmds = readme_commands()
    assert sum(not long for _, long in cmds) >= 8 and sum(long for _, long in cmds) >= 5


@pytest.mark.slow
def test_every_short_readme_command_runs_as_printed(tmp_path):
    for command, long in readme_commands():
        if long:
            continue
        r = subprocess.run(_argv(command), cwd=tmp_path, capture_output=True, text=True,
                           timeout=900)
        assert r.returncode == 0, f"{command}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    # what they wrote is under the folder they ran in
    assert (tmp_path / "results" / "paper" / "runs.sqlite").exists()
    assert (tmp_path / "report" / "paper" / "index.html").exists()


def test_every_long_readme_command_parses():
    parser = build_parser()
    for command, long in readme_commands():
        if not long:
            continue
        words = shlex.split(command)
        if words[0] == "idto-study":
            parser.parse_args(join_vector_options(words[1:]))  # SystemExit on a bad flag
        else:
            assert (REPO / words[1]).is_file(), command
            r = subprocess.run([sys.executable, str(REPO / words[1]), "--help"],
                               capture_output=True, text=True, timeout=120, cwd=REPO)
            assert r.returncode == 0, f"{command}: {r.stderr[-1000:]}"


def test_the_readme_verdicts_are_the_committed_verdict_tables():
    """The README's verdict block is generated from the committed verdict.csv files (the
    command is in report/text/verdict_text.py): a re-run reference or a changed rule that is
    not carried into the README fails here."""
    from idto_study.report.text.verdict_text import README_END, README_START, readme_text
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert readme_text(str(REPO / "report" / "reference")) in text
    docs = (REPO / "docs" / "results.md").read_text(encoding="utf-8")
    assert readme_text(str(REPO / "report" / "reference"), letters=True) in docs
    # no verdict count or share of the paper's effect typed by hand elsewhere
    outside = text[:text.index(README_START)] + text[text.index(README_END):]
    typed = re.findall(r"\b\d+ (?:reproduced|not reproduced|reversed|inconclusive)\b|"
                       r"(?:fifths|half|third) of (?:its|the) size", outside)
    assert not typed, typed


def test_every_claim_the_docs_quote_has_its_committed_verdict():
    """A sentence of README.md or docs/ that quotes a claim as "`claim_id`: verdict" (and
    "explained" or "unexplained") says what the committed paper-fuel verdict.csv says."""
    from idto_study.report.text.verdict_text import read_verdicts
    v = read_verdicts(str(REPO / "report" / "reference" / "paper-fuel" / "verdict.csv"))
    v = v.set_index("claim_id")
    pattern = re.compile(r"`(t[23]_\w+)`: (reproduced|inconclusive|direction only|not "
                         r"reproduced|reversed|not testable|not comparable)(?:, (explained|"
                         r"unexplained))?")
    quoted = []
    for path in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        for cid, verdict, cause in pattern.findall(" ".join(path.read_text(encoding="utf-8").split())):
            quoted.append(cid)
            assert cid in v.index, (path.name, cid)
            assert v.loc[cid, "verdict"] == verdict, (path.name, cid, v.loc[cid, "verdict"])
            if cause:
                assert v.loc[cid, "cause_result"] == cause, (path.name, cid)
    assert len(quoted) >= 8
