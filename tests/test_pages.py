"""The page template (report.text.page), the site's index and glossary (report.pages.site), the
provenance's clean/dirty test (runners.studies.runs.git_state), and the committed pages:
each opens with its verdict or findings, has no empty section and was made from a clean
source tree."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from idto_study.report.pages.site import GLOSSARY, write_site
from idto_study.report.text.page import Page, Section
from idto_study.report.text.tables import TextTable, short_labels
from idto_study.runners.studies.runs import git_state

REFERENCE = Path(__file__).resolve().parents[1] / "report" / "reference"
PAGES = sorted(REFERENCE.glob("*/index.html"))


def _page() -> Page:
    t = TextTable("speed", ["Configuration", "t_calc [s]"], [["realtime", "0.0164"]])
    return Page("paper", "T", "intro", ["One claim."], [
        Section("Notes", role="notes", bullets=["a note"]),
        Section("Empty"),
        Section("Tables", tables=[t])], provenance=[("Report code", "commit x, clean")])


def test_page_orders_sections_and_leaves_out_empty_ones() -> None:
    md = _page().markdown()
    assert md.index("## Verdict") < md.index("## Tables") < md.index("## Notes") \
        < md.index("## Provenance")
    assert "## Empty" not in md
    html = _page().html()
    assert "id='empty'" not in html and html.index("Verdict") < html.index("speed")
    assert "href='../index.html'" in html and "href='../glossary.html'" in html
    with pytest.raises(ValueError, match="unknown page kind"):
        Page("nonsense", "T", "", [])


def test_site_lists_reports_and_leaves_a_foreign_index_alone(tmp_path: Path) -> None:
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        page = _page()
        page.summary = [f"Summary of {name}."]
        page.write(tmp_path / name)
    files = write_site(tmp_path)
    index = (tmp_path / "index.html").read_text(encoding="utf-8")
    assert len(files) == 4 and "Summary of a." in index and "href='b/index.html'" in index
    glossary = (tmp_path / "glossary.md").read_text(encoding="utf-8")
    assert all(f"**{term}**" in glossary for term in GLOSSARY)
    foreign = tmp_path / "other"
    foreign.mkdir()
    (foreign / "index.html").write_text("<html>someone else's</html>")
    assert write_site(foreign) == []
    assert (foreign / "index.html").read_text() == "<html>someone else's</html>"


def test_git_state_ignores_generated_outputs(tmp_path: Path) -> None:
    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True,
                       timeout=30)
    git("init", "-q")
    for path in ("src.py", "results/r.txt", "report/reference/p.md"):
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text("1")
    git("add", ".")
    git("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "x")
    commit, dirty = git_state(tmp_path)
    assert len(commit) == 40 and not dirty
    (tmp_path / "results" / "r.txt").write_text("2")
    (tmp_path / "report" / "reference" / "p.md").write_text("2")
    assert git_state(tmp_path) == (commit, False)  # outputs rewritten: still clean
    (tmp_path / "src.py").write_text("2")
    assert git_state(tmp_path) == (commit, True)


def test_committed_pages_are_found() -> None:
    assert len(PAGES) >= 10


@pytest.mark.parametrize("page", PAGES, ids=[p.parent.name for p in PAGES])
def test_committed_page_opens_with_its_verdict_and_has_no_empty_section(page: Path) -> None:
    html = page.read_text(encoding="utf-8")
    heads = re.findall(r"<h2[^>]*>(.*?)</h2>", html)
    assert heads and heads[0] in ("Verdict", "Findings"), heads[:2]
    assert "No runs" not in html and "no data" not in html.lower().replace("no-data", "")
    # a section is its h2 and what follows up to the next: none is empty
    for body in re.split(r"<h2[^>]*>.*?</h2>", html)[1:]:
        assert re.sub(r"\s", "", body), "an empty section"
    assert "source tree clean" in html, "the committed reports are made from a clean tree"


def test_ablation_labels_keep_what_differs_from_the_common_setting() -> None:
    labels = ["gradient=fd|objective=fuel", "objective=fuel", "max_evaluations=1000|objective=fuel"]
    assert short_labels(labels) == {"gradient=fd|objective=fuel": "gradient=fd",
                                    "objective=fuel": "base",
                                    "max_evaluations=1000|objective=fuel": "max_evaluations=1000"}
    # a key set alike on most points is the common setting; its odd one out is named
    assert short_labels(["a=1|b=2", "a=1|b=3", "a=1|b=2"])["a=1|b=3"] == "b=3"


def test_the_committed_site_index_is_ours_and_lists_every_committed_report() -> None:
    """The committed index carries the marker (without it write_site never refreshes it,
    which once left a retired study listed) and lists exactly the report folders."""
    from idto_study.report.pages.site import MARK_MD
    index = (REFERENCE / "index.md").read_text(encoding="utf-8")
    assert index.startswith(MARK_MD)
    listed = set(re.findall(r"\| \[([\w-]+)\]\(\1/report\.md\)", index))
    folders = {p.parent.name for p in REFERENCE.glob("*/index.html")}
    assert listed == folders and "paper" in listed
