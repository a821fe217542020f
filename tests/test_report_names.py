"""Reports of experiments under any name, and reports that escape what they print.

The stores are runs of the committed paper-fuel reference store (``results/reference``)
copied through the :class:`runners.engine.store.ResultStore` API under other experiment
and configuration names: nothing is solved here. A study's experiments need not be
called ``exp1``-``exp4``: the report names them as the study does, and keeps the paper's
Exp 1-4 for the paper's figures. Names and descriptions come from the store, so every
format escapes them: Markdown (HTML and table pipes), HTML and LaTeX.
"""
from __future__ import annotations

import html
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from idto_study.report.figures.quality import fig_convergence, fig_performance_profiles
from idto_study.report.pages.study import build_report
from idto_study.report.stores.read import load_runs
from idto_study.report.stores.runs import STUDY_ORDER, experiment_label, experiment_order, experiments_title
from idto_study.report.text.page import Page, Section
from idto_study.report.text.tables import TextTable, latex_escape
from idto_study.report.text.writers import md_cell, md_text, to_latex, to_markdown
from idto_study.runners.engine.store import ResultStore

ROOT = Path(__file__).resolve().parents[1]
PAPER_STORE = ROOT / "results" / "reference" / "paper-fuel" / "runs.sqlite"
#: A name a store may hold (a study file refuses it, stored data need not have come
#: through one).
EVIL = "a|b <script>alert(1)</script> & x"
EVIL_STUDY = "s <img src=x onerror=alert(1)>"

pytestmark = pytest.mark.skipif(not PAPER_STORE.exists(),
                                reason="the reference stores are not checked out")


# --------------------------------------------------------------------------- helpers
def _parts(key: str) -> dict[str, str]:
    return dict(p.split("=", 1) for p in key.split("|"))


def relabelled_store(dst: Path, study: str,
                     picks: list[tuple[str, str, str, str, int]]) -> Path:
    """A store at ``dst`` of paper-fuel runs under new names: each pick is (experiment,
    configuration, new experiment, new configuration, number of starts)."""
    with ResultStore(PAPER_STORE, readonly=True) as s:
        keys = sorted(s.keys())
        with ResultStore(dst) as d:
            d.record_environment(s.environment())
            for exp, cfg, new_exp, new_cfg, n in picks:
                chosen = [k for k in keys if _parts(k)["experiment"] == exp
                          and _parts(k)["configuration"] == cfg and int(_parts(k)["start"]) < n]
                assert len(chosen) == n, (exp, cfg)
                for key in chosen:
                    record = s.get(key)
                    merged = s.get(key, with_meta=True)
                    meta = {k: v for k, v in merged.items() if k != "key" and k not in record}
                    meta.update(study=study, experiment=new_exp, configuration=new_cfg)
                    doc = s.inputs(meta["config_hash"]) if meta.get("config_hash") else None
                    # a plain key: a run key may not hold "|", a stored name may
                    d.put(f"{new_exp}/{new_cfg}/{_parts(key)['start']}", record, meta=meta,
                          inputs=doc)
    return dst


def pipe_cells(line: str) -> int:
    """Unescaped ``|`` of a Markdown table line (a backslash escapes the next character)."""
    n, i = 0, 0
    while i < len(line):
        if line[i] == "\\":
            i += 2
            continue
        n += line[i] == "|"
        i += 1
    return n


def tables_keep_their_columns(md: str) -> int:
    """Assert every pipe table of ``md`` has as many cells in each row as in its header;
    returns how many tables there are."""
    blocks: list[list[str]] = []
    previous = False
    for line in md.splitlines():
        is_row = line.startswith("|")
        if is_row and not previous:
            blocks.append([])
        if is_row:
            blocks[-1].append(line)
        previous = is_row
    for block in blocks:
        counts = {pipe_cells(line) for line in block}
        assert len(counts) == 1, block
    return len(blocks)


#: Three experiments none of which is the paper's: "exp3-hidden" only looks like Exp 3.
NAMES = [("exp3", "paper-hybrid", "hidden-sphere", "paper-hybrid", 4),
         ("exp3", "paper-ip", "hidden-sphere", "paper-ip", 4),
         ("exp1", "paper-hybrid", "open-field", "paper-hybrid", 3),
         ("exp3", "paper-hybrid", "exp3-hidden", "paper-hybrid", 3)]


@pytest.fixture(scope="module")
def names_store(tmp_path_factory) -> Path:
    return relabelled_store(tmp_path_factory.mktemp("names") / "runs.sqlite", "names", NAMES)


@pytest.fixture(scope="module")
def names_report(names_store) -> dict:
    return build_report(names_store, names_store.parent / "report", study_name="names",
                        n_resamples=50, make_figures=False)


# --------------------------------------------------------------------------- names
def test_labels_and_order_are_the_experiments_own():
    assert experiment_label("exp3") == "Exp 3"
    assert experiment_label("hidden-sphere") == "hidden-sphere"
    assert experiment_label("exp3-hidden") == "exp3-hidden"  # not the paper's Exp 3
    runs = pd.DataFrame({"experiment": ["open-field", "exp3", "hidden-sphere", "exp1", None]})
    assert experiment_order(runs) == ["exp1", "exp3", "hidden-sphere", "open-field"]
    runs.attrs[STUDY_ORDER] = ["open-field", "missing", "exp3"]
    assert experiment_order(runs) == ["open-field", "exp3", "exp1", "hidden-sphere"]
    assert experiment_order(runs, include=["exp1", "hidden-sphere"]) == ["exp1", "hidden-sphere"]
    assert experiments_title(["exp1", "exp3"]) == "Exp 1–3"
    assert experiments_title(["exp1", "hidden-sphere"]) == "Exp 1, hidden-sphere"


def test_experiments_of_any_name_are_reported(names_report):
    out = names_report["out_dir"]
    t2 = pd.read_csv(out / "table2.csv")
    exps = ["exp3-hidden", "hidden-sphere", "open-field"]  # no study order given: by name
    assert list(dict.fromkeys(t2["experiment"])) == exps
    runs = t2[t2["metric"] == "success_rate_pct"].set_index(["experiment", "configuration"])
    assert runs["n_runs"].to_dict() == {("exp3-hidden", "paper-hybrid"): 3,
                                        ("hidden-sphere", "paper-hybrid"): 4,
                                        ("hidden-sphere", "paper-ip"): 4,
                                        ("open-field", "paper-hybrid"): 3}
    # the paper's configurations, but not on its experiments: no paper figure, no verdict
    assert t2["paper"].isna().all()
    assert names_report["verdicts"].empty and not (out / "verdict.csv").exists()
    md = Path(names_report["markdown"]).read_text(encoding="utf-8")
    table2 = (out / "table2.md").read_text(encoding="utf-8")
    title = "Table 2 (exp3-hidden, hidden-sphere, open-field)"
    assert f"## {title}\n" in md and f"### {title}: speed" in table2
    for text in (md, table2):
        for e in exps:
            assert f"| {e} | paper-hybrid |" in text, e
        assert "| hidden-sphere | paper-ip |" in text
        assert "Exp " not in text  # no paper experiment is named, none is missing
    assert "beside the paper" not in md  # the paper has no figure for these experiments
    assert "has no runs" not in md
    assert not [n for n in names_report["data_notes"] if "has no runs" in n]
    # the ranking pools every Table 2 experiment, under their names
    rank = pd.read_csv(out / "quality_ranking.csv")
    assert rank["n_runs"].sum() == 14
    assert "## Ranked by time to quality (exp3-hidden, hidden-sphere, open-field)" in md
    html_page = Path(names_report["html"]).read_text(encoding="utf-8")
    assert "<td class=\"metric\">hidden-sphere</td>" in html_page


def test_the_study_order_is_kept_and_its_missing_experiments_named(names_store, tmp_path):
    info = build_report(names_store, tmp_path / "report", study_name="names", n_resamples=50,
                        make_figures=False,
                        experiments=["open-field", "hidden-sphere", "dark-corridor",
                                     "exp3-hidden"])
    t2 = pd.read_csv(tmp_path / "report" / "table2.csv")
    assert list(dict.fromkeys(t2["experiment"])) == ["open-field", "hidden-sphere",
                                                     "exp3-hidden"]
    missing = [n for n in info["data_notes"] if "has no runs" in n]
    assert missing == ["dark-corridor has no runs in the store; its columns are omitted."]


def test_quality_figures_draw_every_experiment(names_store, tmp_path):
    """One panel per experiment (the data profiles, slower to draw, share the selection)."""
    runs, _ = load_runs(names_store, "names")
    paths = fig_performance_profiles(runs, tmp_path) + fig_convergence(runs, tmp_path)
    assert [p.name for p in paths if p.suffix == ".png"] == ["fig_performance_profile.png",
                                                             "fig_convergence.png"]
    # three panels side by side: the width _row_of_panels gives three experiments
    for p in paths[::2]:
        assert imread(p).shape[1] == round(150 * max(7.0, 3.8 * 3 + 2.6)), p.name


# --------------------------------------------------------------------------- escaping
def test_markdown_escaping_keeps_text_and_columns():
    assert md_text(EVIL) == "a|b &lt;script>alert(1)&lt;/script> & x"
    assert md_cell(EVIL) == "a\\|b &lt;script>alert(1)&lt;/script> & x"
    assert md_text("t_calc < t_f & p >= 0.05") == "t_calc < t_f & p >= 0.05"  # text stays
    assert md_text("&amp; <!-- c --> <a href=x>") == "&amp;amp; &lt;!-- c --> &lt;a href=x>"
    assert md_cell("a\\|b\nc") == "a\\\\\\|b c"  # the backslash cannot swallow the escape
    t = TextTable(EVIL, ["Configuration", "Runs"], [[EVIL, "3"], ["x\\|y", "4"]],
                  caption=f"caption {EVIL}")
    md = to_markdown(t)
    assert "<script" not in md and tables_keep_their_columns(md) == 1
    assert [pipe_cells(line) for line in md.splitlines() if "x\\" in line] == [3]  # 2 cells
    page = Page("paper", EVIL, EVIL, [EVIL], [Section(EVIL, paragraphs=[EVIL], bullets=[EVIL],
                                                      tables=[t])],
                provenance=[("Study", EVIL)])
    md = page.markdown()
    assert "<script" not in md and tables_keep_their_columns(md) == 2
    assert md.count(md_text(EVIL)) >= 6
    assert "<script" not in page.html() and html.escape(EVIL) in page.html()


def test_latex_escapes_specials_and_misprinted_characters():
    assert latex_escape(EVIL) == (r"a\textbar{}b \textless{}script\textgreater{}alert(1)"
                                  r"\textless{}/script\textgreater{} \& x")
    assert latex_escape("50% of x_1 {#$~^\\}") == (
        r"50\% of x\_1 \{\#\$\textasciitilde{}\textasciicircum{}\textbackslash{}\}")
    tex = to_latex(TextTable(EVIL, ["Configuration", "Runs"], [[EVIL, "3"]]))
    assert "<script" not in tex and "|" not in tex.split(r"\begin{tabular}")[1]


@pytest.fixture(scope="module")
def evil_report(tmp_path_factory) -> dict:
    """The paper's Exp 3 with paper-hybrid and a configuration of a hostile name, in a
    study of a hostile name."""
    store = relabelled_store(tmp_path_factory.mktemp("evil") / "runs.sqlite", EVIL_STUDY,
                             [("exp3", "paper-hybrid", "exp3", "paper-hybrid", 4),
                              ("exp3", "paper-ip", "exp3", EVIL, 4)])
    return build_report(store, store.parent / "report", study_name=EVIL_STUDY, n_resamples=50,
                        make_figures=False)


def test_every_format_escapes_stored_names(evil_report):
    out = evil_report["out_dir"]
    md = Path(evil_report["markdown"]).read_text(encoding="utf-8")
    assert "<script" not in md.lower() and "<img" not in md.lower()
    assert tables_keep_their_columns(md) >= 3
    assert f"| Exp 3 | {md_cell(EVIL)} |" in md  # the row, escaped, in its own cell
    assert "| Exp 3 | paper-hybrid (Hybrid) |" in md  # beside the paper's Exp 3 figures
    assert f"# IDTO study report: {md_text(EVIL_STUDY)}" in md
    assert any(md_text(EVIL) in line for line in md.splitlines() if line.startswith("- "))
    for path in out.glob("*.md"):
        text = path.read_text(encoding="utf-8")
        assert "<script" not in text, path.name
        tables_keep_their_columns(text)
    for page in (Path(evil_report["html"]), out.parent / "index.html"):
        text = page.read_text(encoding="utf-8")
        assert "<script" not in text and "<img" not in text, page
    assert html.escape(EVIL) in Path(evil_report["html"]).read_text(encoding="utf-8")
    tex = (out / "table2.tex").read_text(encoding="utf-8")
    assert latex_escape(EVIL) in tex and "<script" not in tex
    # the data keep the name as stored
    t2 = pd.read_csv(out / "table2.csv")
    assert EVIL in set(t2["configuration"])
    assert np.isnan(t2.loc[t2["configuration"] == EVIL, "paper"]).all()
