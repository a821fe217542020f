"""Tests of the report: tables against hand computations, writers, figures and the build."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from idto_study.problem_file import load_problem
from idto_study.report.pages.study import build_report
from idto_study.report.stats.numbers import as_printed, sig3
from idto_study.report.stats.summaries import (
    QUALITY_METRICS,
    TABLE2_METRICS,
    TABLE3_METRICS,
    ablation_table,
    table2,
    table3,
)
from idto_study.report.stores.paper import paper_table2, paper_table3
from idto_study.report.stores.read import load_runs
from idto_study.report.stores.runs import baseline_runs, prepare_runs
from idto_study.report.text.paper_tables import themed_tables
from idto_study.report.text.tables import TextTable
from idto_study.report.text.writers import to_latex, to_markdown
from idto_study.runners.backends.solve import solve
from idto_study.runners.engine.keys import run_key
from idto_study.runners.engine.store import ResultStore

PAPER_COLUMNS = [m for m, _ in TABLE2_METRICS if m not in QUALITY_METRICS]

# Hand-made figures of the fixture: (success flags, t_calc [s], nFval) per (exp, cfg).
FIXTURE = {
    ("exp1", "paper-hybrid"): ([True, True, True, False, True], [10.0, 20.0, 5.0, 1.0, 40.0],
                               [100, 200, 300, 50, 400]),
    ("exp1", "paper-ip"): ([True, False, True, True, False], [0.5, 0.2, 1.5, 30.0, 0.1],
                           [20, 5, 60, 90, 3]),
    ("exp1", "ipopt"): ([False, False, False, False], [0.3, 0.4, 0.5, 0.6], [10, 11, 12, 13]),
    ("exp3", "paper-hybrid"): ([True, True, False, True, True], [8.0, 12.0, 3.0, 30.0, 2.0],
                               [800, 1200, 30, 3000, 200]),
    ("exp3", "paper-ip"): ([True, True, True, False, True], [0.25, 0.75, 1.0, 2.0, 16.0],
                           [25, 75, 100, 200, 1600]),
}
# Exp 4: (configuration, group, success, t_calc, nFval)
EXP4 = [
    ("paper-hybrid", "Crash", True, 6.0, 600), ("paper-hybrid", "Crash", True, 2.0, 200),
    ("paper-hybrid", "Improved", True, 1.0, 100), ("paper-hybrid", "Improved", False, 3.0, 300),
    ("paper-hybrid", "Same", True, 0.5, 50),
    ("paper-ip", "Crash", True, 0.4, 40), ("paper-ip", "Improved", True, 0.2, 20),
    ("paper-ip", "Improved", True, 0.6, 60), ("paper-ip", "Same", True, 0.1, 5),
    ("paper-ip", "Same", True, 0.3, 7),
]
ENV = {"python": "3.11.2", "drake": "1.51.0", "numpy": "2.4.6", "cpu": "Fixture CPU @ 2 GHz",
       "cpu_count": 2, "git_commit": "0123abcd"}


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def designs() -> dict[str, list[list[float]]]:
    """A few feasible designs per scenario (Ipopt on the fuel objective: fast)."""
    pf = load_problem()
    out: dict[str, list[list[float]]] = {}
    for scen in ("exp1", "exp3"):
        problem = pf.problem(scen).with_model(objective="fuel")
        found: list[list[float]] = []
        for s in range(40):
            r = solve(problem, "ipopt", seed=s, settings=dict(tol=1e-3))
            if r.success:
                found.append(list(r.x))
            if len(found) == 6:
                break
        assert len(found) >= 3, f"no feasible designs found for {scen}"
        out[scen] = found
    return out


def _record(x: list[float], x0: list[float], success: bool, t_calc: float, nfval: int,
            configuration: str, objective: float) -> dict:
    return {"backend": "ipopt" if "ip" in configuration else "hybrid",
            "preset": configuration, "settings": {"tol": 1e-3}, "x0": x0, "x": x,
            "success": success, "objective": objective,
            "max_violation": 0.0 if success else 0.5,
            "constraints": {"z_min": -1.0, "sphere_1": -0.5 if success else 0.5},
            "t_calc": t_calc, "nfval": nfval, "ngrad": nfval, "iterations": 10,
            "native_status": "Solve_Succeeded", "status": "solved" if success else "infeasible",
            "message": "", "seed": 0, "stages": [], "t_f": float(x[6])}


def _fixture_rows(designs: dict[str, list[list[float]]]) -> list[tuple[str, dict, dict]]:
    rows = []
    rng = np.random.default_rng(1)
    for (exp, cfg), (succ, tc, nf) in FIXTURE.items():
        pool = designs[exp]
        for i, (s, t, n) in enumerate(zip(succ, tc, nf)):
            x = pool[i % len(pool)] if s else list(rng.uniform(-5, 5, 6)) + [20.0 + i]
            meta = {"study": "fixture", "experiment": exp, "configuration": cfg,
                    "start_index": i, "settings_hash": "h-" + cfg, "scenario": exp}
            rec = _record(x, list(rng.uniform(-5, 5, 6)) + [30.0], s, t, n, cfg, 1.0 + i)
            rows.append((run_key(**meta), meta, rec))
    for i, (cfg, group, s, t, n) in enumerate(EXP4):
        x = designs["exp3"][i % len(designs["exp3"])]
        meta = {"study": "fixture", "experiment": "exp4", "configuration": cfg,
                "start_index": i, "settings_hash": "h-" + cfg, "scenario": "exp3",
                "group": group}
        rows.append((run_key(**meta), meta, _record(x, x, s, t, n, cfg, 2.0 + i)))
    # an ablation run that must stay out of Tables 2 and 3
    meta = {"study": "fixture", "experiment": "exp1", "configuration": "paper-ip",
            "start_index": 0, "settings_hash": "h-abl", "scenario": "exp1",
            "ablation": "n_nodes=100"}
    rows.append((run_key(**meta), meta,
                 _record(designs["exp1"][0], designs["exp1"][0], True, 999.0, 9999,
                         "paper-ip", 0.0)))
    # a run of another study that must stay out of the report
    meta = {"study": "other", "experiment": "exp1", "configuration": "paper-ip",
            "start_index": 0, "settings_hash": "h-other", "scenario": "exp1"}
    rows.append((run_key(**meta), meta,
                 _record(designs["exp1"][0], designs["exp1"][0], True, 777.0, 7777,
                         "paper-ip", 0.0)))
    return rows


@pytest.fixture(scope="session")
def store_path(tmp_path_factory, designs) -> Path:
    path = tmp_path_factory.mktemp("store") / "fixture.sqlite"
    with ResultStore(path) as store:
        store.record_environment(ENV)
        for key, meta, rec in _fixture_rows(designs):
            store.put(key, rec, meta=meta)
    return path


@pytest.fixture(scope="session")
def runs(store_path) -> pd.DataFrame:
    with ResultStore(store_path) as store:
        df = store.to_dataframe()
    return df[df["study"] == "fixture"].reset_index(drop=True)


@pytest.fixture(scope="session")
def built(store_path, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("report")
    return build_report(store_path, out, study_name="fixture")


# --------------------------------------------------------------------------- hand stats
def _hand(success, t_calc, nfval, t_f) -> dict[str, float]:
    s = np.asarray(success, bool)
    tc, nf, tf = (np.asarray(v, float)[s] for v in (t_calc, nfval, t_f))
    cv = (lambda v: np.std(v, ddof=1) / np.mean(v) if v.size > 1 else math.nan)
    return {
        "success_rate_pct": 100.0 * s.sum() / s.size,
        "t_calc_mean_s": tc.mean() if tc.size else math.nan,
        "t_calc_cv": cv(tc),
        "nfval_mean": nf.mean() if nf.size else math.nan,
        "nfval_cv": cv(nf),
        "t_f_mean_s": tf.mean() if tf.size else math.nan,
        "suitability_pct": 100.0 * np.sum(tc < tf) / s.sum() if s.sum() else math.nan,
    }


def _t_f(designs, exp, success) -> list[float]:
    rng_tf = []
    for i, s in enumerate(success):
        rng_tf.append(designs[exp][i % len(designs[exp])][6] if s else 20.0 + i)
    return rng_tf


def _value(long: pd.DataFrame, key: str, outer: str, cfg: str, metric: str,
           col: str = "ours") -> float:
    r = long[(long[key] == outer) & (long["configuration"] == cfg) & (long["metric"] == metric)]
    assert len(r) == 1, (outer, cfg, metric)
    return float(r[col].iloc[0])


# --------------------------------------------------------------------------- Table 2
def test_table2_matches_hand_computation(runs, designs) -> None:
    t2 = table2(runs)
    assert set(t2["experiment"]) == {"exp1", "exp3"}  # exp2 has no runs: omitted
    assert list(t2.columns[:3]) == ["experiment", "configuration", "paper_configuration"]
    for (exp, cfg), (succ, tc, nf) in FIXTURE.items():
        hand = _hand(succ, tc, nf, _t_f(designs, exp, succ))
        for metric, expected in hand.items():
            got = _value(t2, "experiment", exp, cfg, metric)
            if math.isnan(expected):
                assert math.isnan(got), (exp, cfg, metric)
            else:
                assert got == pytest.approx(expected, rel=1e-12), (exp, cfg, metric)
        n = _value(t2, "experiment", exp, cfg, "success_rate_pct", "n_runs")
        assert n == len(succ)
    # the ablation run (t_calc 999) and the other study's run (777) are excluded
    assert _value(t2, "experiment", "exp1", "paper-ip", "t_calc_mean_s") < 100


def test_table2_intervals_and_paper_columns(runs) -> None:
    t2 = table2(runs)
    paper = paper_table2()
    names = {"paper-hybrid": "Hybrid", "paper-ip": "IP"}
    for exp in ("exp1", "exp3"):
        for cfg, pname in names.items():
            prow = paper[(paper["experiment"] == int(exp[-1])) & (paper["configuration"] == pname)]
            for metric in PAPER_COLUMNS:
                assert _value(t2, "experiment", exp, cfg, metric, "paper") == pytest.approx(
                    float(prow[metric].iloc[0]), rel=0, abs=0)
            ours = _value(t2, "experiment", exp, cfg, "t_calc_mean_s")
            ratio = _value(t2, "experiment", exp, cfg, "t_calc_mean_s", "ratio")
            assert ratio == pytest.approx(float(prow["t_calc_mean_s"].iloc[0]) / ours)
            # Wilson bounds bracket the rate; bootstrap bounds bracket the mean
            rate = _value(t2, "experiment", exp, cfg, "success_rate_pct")
            lo = _value(t2, "experiment", exp, cfg, "success_rate_pct", "lo")
            hi = _value(t2, "experiment", exp, cfg, "success_rate_pct", "hi")
            assert 0 <= lo <= rate <= hi <= 100
            lo = _value(t2, "experiment", exp, cfg, "t_calc_mean_s", "lo")
            hi = _value(t2, "experiment", exp, cfg, "t_calc_mean_s", "hi")
            assert lo <= ours <= hi
            assert math.isnan(_value(t2, "experiment", exp, cfg, "t_calc_cv", "lo"))
    # a configuration unknown to the paper: no paper values, no ratio; no success -> NaN
    sub = t2[(t2["experiment"] == "exp1") & (t2["configuration"] == "ipopt")]
    assert sub["paper"].isna().all() and sub["ratio"].isna().all()
    assert sub.set_index("metric").loc["success_rate_pct", "ours"] == 0.0
    assert sub[sub["metric"] != "success_rate_pct"]["ours"].isna().all()
    # paper order first, then the others
    assert list(dict.fromkeys(t2[t2["experiment"] == "exp1"]["configuration"])) == [
        "paper-hybrid", "paper-ip", "ipopt"]


# --------------------------------------------------------------------------- Table 3
def test_table3_groups_and_relative_differences(runs) -> None:
    t3 = table3(runs)
    ref_s, ref_t, ref_n = FIXTURE[("exp3", "paper-hybrid")]
    ok = np.asarray(ref_s)
    mu_t = np.asarray(ref_t)[ok].mean()
    mu_n = np.asarray(ref_n, float)[ok].mean()
    groups = list(dict.fromkeys(t3["group"]))
    assert groups == ["Crash", "Improved", "Same", "Exp3"]
    paper = paper_table3()
    for group in ("Crash", "Improved", "Same"):
        for cfg, pname in (("paper-hybrid", "Hybrid"), ("paper-ip", "IP")):
            sel = [e for e in EXP4 if e[0] == cfg and e[1] == group]
            succ = np.array([e[2] for e in sel])
            tc = np.array([e[3] for e in sel])[succ]
            nf = np.array([e[4] for e in sel], float)[succ]
            assert _value(t3, "group", group, cfg, "n_trajectories") == len(sel)
            assert _value(t3, "group", group, cfg, "success_rate_pct") == pytest.approx(
                100.0 * succ.mean())
            assert _value(t3, "group", group, cfg, "t_calc_mean_s") == pytest.approx(tc.mean())
            assert _value(t3, "group", group, cfg, "t_calc_rel_diff_pct") == pytest.approx(
                100.0 * (tc.mean() - mu_t) / mu_t)
            assert _value(t3, "group", group, cfg, "nfval_rel_diff_pct") == pytest.approx(
                100.0 * (nf.mean() - mu_n) / mu_n)
            cv = _value(t3, "group", group, cfg, "t_calc_cv")
            if tc.size > 1:
                assert cv == pytest.approx(np.std(tc, ddof=1) / tc.mean())
            else:
                assert math.isnan(cv)
            prow = paper[(paper["group"] == group) & (paper["configuration"] == pname)].iloc[0]
            for metric, _ in TABLE3_METRICS:
                if metric in QUALITY_METRICS:  # beyond the paper: no paper figure
                    assert math.isnan(_value(t3, "group", group, cfg, metric, "paper"))
                    continue
                assert _value(t3, "group", group, cfg, metric, "paper") == float(prow[metric])
    # the Exp 3 Hybrid reference column
    assert _value(t3, "group", "Exp3", "paper-hybrid", "t_calc_mean_s") == pytest.approx(mu_t)
    assert _value(t3, "group", "Exp3", "paper-hybrid", "t_calc_rel_diff_pct") == 0.0
    assert _value(t3, "group", "Exp3", "paper-hybrid", "n_trajectories") == len(ref_s)
    assert _value(t3, "group", "Exp3", "paper-hybrid", "n_trajectories", "paper") == 100


def test_exp4_group_is_read_from_the_records_not_recomputed(designs) -> None:
    """Table 3 counts the group the runner logged; a run without one is not counted (the
    report reads logged data only, it does not re-evaluate designs)."""
    x = designs["exp3"][0]
    df = pd.DataFrame({"experiment": ["exp4"] * 3, "configuration": ["paper-ip"] * 3,
                       "group": ["Same", "Improved", None], "x0": [x, x, x], "x": [x, x, x],
                       "success": [True] * 3, "t_calc": [0.1, 0.2, 0.3], "nfval": [1, 2, 3],
                       "t_f": [x[6]] * 3})
    t3 = table3(df)
    assert _value(t3, "group", "Same", "paper-ip", "n_trajectories") == 1
    assert _value(t3, "group", "Improved", "paper-ip", "n_trajectories") == 1
    assert _value(t3, "group", "Crash", "paper-ip", "n_trajectories") == 0


def test_runner_ablation_label_separates_ablation_points() -> None:
    """Runs stored by the runner carry their ablation point as ``ablation_label``: those
    runs go to the ablation table, never pooled into Table 2."""
    df = pd.DataFrame({"experiment": ["exp3"] * 4, "configuration": ["paper-ip"] * 4,
                       "ablation_label": ["", "", "objective=fuel", "objective=fuel"],
                       "success": [True] * 4, "t_calc": [1.0, 3.0, 10.0, 30.0],
                       "nfval": [1, 3, 10, 30], "t_f": [50.0] * 4})
    t2 = table2(df)
    assert _value(t2, "experiment", "exp3", "paper-ip", "t_calc_mean_s") == 2.0
    abl = ablation_table(df)
    assert list(abl["ablation"]) == ["objective=fuel"]
    assert float(abl["t_calc_mean_s"].iloc[0]) == 20.0


def test_prepare_runs_is_idempotent_and_marks_its_result(store_path) -> None:
    """A prepared frame (and a selection of one) is returned as it is; load_runs's runs
    are prepared, so the tables and figures do not clean them again."""
    raw = pd.DataFrame({"experiment": ["exp1", None], "configuration": ["paper-ip", ""],
                        "success": [1, None], "t_calc": ["1.5", 2], "x": [list(range(7)), None]})
    once = prepare_runs(raw)
    assert once is not raw and once.attrs["prepared"] is True and "prepared" not in raw.attrs
    assert prepare_runs(once) is once
    assert list(once["success"]) == [True, False] and once["t_f"].iloc[0] == 6.0
    part = baseline_runs(once)
    assert prepare_runs(part) is part
    runs, _env = load_runs(store_path, "fixture")
    assert runs.attrs.get("prepared") is True
    assert prepare_runs(runs) is runs


def test_table_without_reference_or_successes() -> None:
    df = pd.DataFrame({"experiment": ["exp4"] * 2, "configuration": ["paper-ip"] * 2,
                       "group": ["Same", "Same"], "success": [False, False],
                       "t_calc": [1.0, 2.0], "nfval": [3, 4], "t_f": [10.0, 11.0]})
    t3 = table3(df)
    # Groups the paper has are shown even when empty (0 trajectories), to compare.
    assert set(t3["group"]) == {"Crash", "Improved", "Same"}
    assert _value(t3, "group", "Crash", "paper-ip", "n_trajectories") == 0
    assert math.isnan(_value(t3, "group", "Same", "paper-ip", "t_calc_rel_diff_pct"))
    assert math.isnan(_value(t3, "group", "Same", "paper-ip", "t_calc_mean_s"))
    md = to_markdown(themed_tables(t3, table="3"))
    assert "–" in md
    assert table2(pd.DataFrame()).empty and table3(pd.DataFrame()).empty


# --------------------------------------------------------------------------- writers
def test_as_printed() -> None:
    assert as_printed(math.nan) == "–"
    assert as_printed(None) == "–"
    assert as_printed(92.0) == "92"
    assert as_printed(3534.2) == "3534"
    assert as_printed(32.549) == "32.55"
    assert as_printed(0.1611) == "0.1611"
    assert as_printed(2.17391) == "2.174"
    assert as_printed(0.5) == "0.5"
    assert as_printed(0.01936) == "0.0194"


def test_markdown_and_latex_writers(runs) -> None:
    blocks = themed_tables(table2(runs), table="2")
    assert [b.title.split(": ", 1)[1] for b in blocks] == [
        "speed", "reliability and quality", "beside the paper: reliability",
        "beside the paper: speed"]
    assert all(len(b.header) <= 8 for b in blocks)  # themed tables stay narrow
    md = to_markdown(blocks)
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert lines and all(ln.endswith("|") for ln in lines)
    ncols = {ln.count("|") - ln.count("\\|") for ln in lines[:3]}
    assert len(ncols) == 1  # header, rule and rows agree
    assert "Success [%]" in md and "| Exp 1 | paper-hybrid |" in md
    tex = to_latex(blocks)
    for rule in (r"\toprule", r"\midrule", r"\bottomrule"):
        assert rule in tex
    assert r"Success [\%]" in tex and r"paper-hybrid" in tex
    body = [ln for ln in tex.splitlines() if ln.endswith(r"\\")]
    for ln in body:  # no unescaped % or _ outside math
        text = ln.replace(r"\%", "").replace(r"\_", "")
        outside = "".join(text.split("$")[::2])
        assert "%" not in outside and "_" not in outside, ln
    t = TextTable("x", ["a_b", "c%"], [["1|2", "–"]])
    assert r"a\_b" in to_latex(t) and r"c\%" in to_latex(t)
    assert r"1\|2" in to_markdown(t)


# --------------------------------------------------------------------------- build
def test_build_report_writes_every_file(built) -> None:
    for p in built["files"]:
        assert Path(p).is_file() and Path(p).stat().st_size > 0, p
    out = Path(built["out_dir"])
    for stem in ("table2", "table3", "ablation"):
        for ext in ("csv", "md", "tex"):
            assert (out / f"{stem}.{ext}").is_file()
    assert (out / "index.html").is_file() and (out / "report.md").is_file()
    assert built["n_runs"] == sum(len(v[0]) for v in FIXTURE.values()) + len(EXP4) + 1


def test_csv_cells_are_numbers(built) -> None:
    out = Path(built["out_dir"])
    for stem, text_cols in (("table2", {"experiment", "configuration", "paper_configuration",
                                        "metric", "label"}),
                            ("table3", {"group", "configuration", "paper_configuration",
                                        "metric", "label"})):
        df = pd.read_csv(out / f"{stem}.csv")
        assert len(df)
        for col in df.columns:
            if col in text_cols:
                continue
            values = pd.to_numeric(df[col], errors="raise")  # raises on any text cell
            assert values.dtype.kind in "fi", (stem, col)
        assert df["ours"].notna().any()
    # full precision: the CSV reproduces the in-memory table
    df = pd.read_csv(out / "table2.csv")
    np.testing.assert_array_equal(df["ours"].to_numpy(), built["table2"]["ours"].to_numpy())


def test_figures_are_non_trivial(built) -> None:
    figs = [Path(p) for p in built["figures"]]
    # 3 figures, PNG and PDF: a figure without data in any panel is not written, and the
    # fixture has no problem file (no paths, no time histories) and no reference optimum
    # (no quality figures); tests/test_palette.py draws all of them
    assert {p.stem for p in figs} == {"fig_tcalc_nfval", "fig_ecdf_tcalc_tf", "fig_success_rate"}
    assert len(figs) == 6
    assert {p.suffix for p in figs} == {".png", ".pdf"}
    for p in figs:
        assert p.stat().st_size > 5_000, p
        if p.suffix == ".png":
            img = imread(p)
            assert img.shape[0] > 300 and img.shape[1] > 300, p
            rgb = (img[..., :3] * 255).astype(np.uint32).reshape(-1, 3)
            colours = np.unique((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2])
            assert len(colours) > 50, (p, len(colours))
        else:
            assert p.read_bytes()[:5] == b"%PDF-"


def test_html_and_markdown_contents(built) -> None:
    html = Path(built["html"]).read_text(encoding="utf-8")
    assert html.count("<table class=\"results\">") >= 4 + 4  # Table 2 and 3 themes
    assert html.count("data:image/png;base64,") == len(
        [p for p in built["figures"] if Path(p).suffix == ".png"])
    for text in ("Table 2", "Table 3", "Beside the paper, figure by figure", "Provenance",
                 "Fixture CPU @ 2 GHz", "0123abcd", "Success [%]", "fmincon", "Ipopt",
                 "../index.html", "../glossary.html"):
        assert text in html, text
    assert "src='fig" not in html and 'src="fig' not in html  # self-contained
    assert "No runs" not in html
    md = Path(built["markdown"]).read_text(encoding="utf-8")
    assert md.index("## Verdict") < md.index("## Table 2") < md.index("## Figures") \
        < md.index("## Provenance")
    assert "](fig_success_rate.png)" in md and "| Success [%] |" in md
    notes = built["differences"]
    assert any(n.startswith("Exp 1, paper-hybrid") for n in notes)
    assert all("interval" in n for n in notes)  # each figure set against our interval
    assert built["kind"] == "paper" and 1 <= len(built["summary"]) <= 7
    out = Path(built["out_dir"]).parent
    assert (out / "index.html").is_file() and (out / "glossary.html").is_file()


def test_build_report_degenerate_stores(tmp_path) -> None:
    # only failures, one experiment, one configuration, no environment
    path = tmp_path / "fail.sqlite"
    with ResultStore(path) as store:
        for i in range(3):
            meta = {"study": "s", "experiment": "exp3", "configuration": "paper-ip",
                    "start_index": i}
            x = [0.0] * 6 + [10.0 + i]
            store.put(run_key(**meta), _record(x, x, False, 0.1 * (i + 1), 10, "paper-ip", 1.0),
                      meta=meta)
    res = build_report(path, tmp_path / "out", study_name="s")
    for p in res["files"]:
        assert Path(p).is_file()
    md = (tmp_path / "out" / "table2.md").read_text(encoding="utf-8")
    assert "–" in md and "| Exp 3 |" in md and "| Exp 1 |" not in md
    assert not (tmp_path / "out" / "table3.csv").exists()  # no Exp 4: no empty table
    # an empty store
    empty = tmp_path / "empty.sqlite"
    ResultStore(empty).close()
    res = build_report(empty, tmp_path / "out_empty", study_name=None)
    assert Path(res["html"]).is_file() and res["n_runs"] == 0


# --------------------------------------------------------------------------- quality rows
def test_quality_rows_match_hand_computation(runs) -> None:
    df = runs[(runs.experiment == "exp3") & (runs.configuration == "paper-ip")].copy()
    gaps = np.array([0.001, 0.02, 0.005, 0.5, 0.0])  # one per run, in start order
    df = df.sort_values("start_index")
    df["gap"] = gaps
    ok = df["success"].astype(bool).to_numpy()
    df["quality.tau_1e-02"] = ok & (gaps <= 1e-2)
    t2 = table2(df, n_resamples=200)
    assert _value(t2, "experiment", "exp3", "paper-ip", "gap_median_pct") == pytest.approx(
        100 * np.median(gaps[ok]))
    assert _value(t2, "experiment", "exp3", "paper-ip", "within_1pct_pct") == pytest.approx(
        100 * np.mean(ok & (gaps <= 1e-2)))
    # Without quality columns the rows are NaN, not zero.
    plain = table2(runs, n_resamples=50)
    assert math.isnan(_value(plain, "experiment", "exp3", "paper-ip", "within_1pct_pct"))


def test_intervals_of_fewer_than_ten_runs_are_not_printed(runs) -> None:
    blocks = themed_tables(table2(runs, n_resamples=50), table="2")
    cells = [c for b in blocks for row in b.rows for c in row[2:]]
    assert cells and not any("[" in c for c in cells)  # every group here has < 10 runs


def test_side_by_side_report(store_path, tmp_path) -> None:
    from idto_study.report.pages.comparison import build_comparison
    info = build_comparison({"A": store_path, "B": store_path}, {"A": tmp_path, "B": tmp_path},
                            tmp_path / "both", n_resamples=50)
    md = Path(info["markdown"]).read_text(encoding="utf-8")
    assert "Table 2 side by side" in md and "Table 3 side by side" in md
    t2 = info["table2"]["A"]
    mu = _value(t2, "experiment", "exp1", "paper-ip", "t_calc_mean_s")
    rows = [line for line in md.splitlines() if line.startswith("| paper-ip (IP) |")]
    a, b = (next(r for r in rows if r.startswith(f"| paper-ip (IP) | {k} |")) for k in "AB")
    assert sig3(mu) in a and a.replace("| A |", "| B |") == b  # the same store twice
    assert (tmp_path / "both" / "index.html").exists()


def test_the_report_opens_with_its_verdicts(built) -> None:
    """verdict.csv with the documented columns; the section comes before Table 2; claims
    on a configuration the fixture has no runs of (the DE) are not testable."""
    from idto_study.report.stats.verdicts import COLUMNS
    out = Path(built["out_dir"])
    v = pd.read_csv(out / "verdict.csv")
    assert list(v.columns) == list(COLUMNS) and len(v) == len(built["verdicts"]) > 30
    from idto_study.report.stats.equivalence import VERDICTS
    assert set(v["verdict"]) <= set(VERDICTS)
    assert (v.loc[v["claim_id"].str.contains("_de_"), "verdict"] == "not testable").all()
    ip = v.set_index("claim_id").loc["t3_replan_ip_nfval"]
    assert ip["paper_value"] == pytest.approx(-88.35, abs=0.01)
    md = (out / "report.md").read_text(encoding="utf-8")
    assert md.index("## Verdicts") < md.index("## Table 2")
    assert "Verdicts" in (out / "index.html").read_text(encoding="utf-8")


def test_side_by_side_report_has_both_studies_verdicts(store_path, tmp_path) -> None:
    from idto_study.report.pages.comparison import build_comparison
    info = build_comparison({"A": store_path, "B": store_path}, {"A": tmp_path, "B": tmp_path},
                            tmp_path / "both", objectives={"A": "paper"}, n_resamples=50)
    v = pd.read_csv(tmp_path / "both" / "verdict.csv", keep_default_na=False)
    assert list(v["study"].unique()) == ["A", "B"] and list(v.columns)[0] == "study"
    from idto_study.report.stats.verdicts import EQ2_NOTE, NODES_NOTE, NOTE_SEP
    # every row's note opens with the study's notes; a row may add its own (its rival)
    assert v.loc[v["study"] == "A", "note"].str.startswith(NODES_NOTE + NOTE_SEP + EQ2_NOTE).all()
    b_notes = v.loc[v["study"] == "B", "note"]
    assert b_notes.str.startswith(NODES_NOTE).all() and not b_notes.str.contains(EQ2_NOTE).any()
    a, b = (v[v["study"] == s].reset_index(drop=True) for s in ("A", "B"))
    assert a["verdict"].tolist() == b["verdict"].tolist()  # the same store twice
    assert "## Verdicts" in Path(info["markdown"]).read_text(encoding="utf-8")


def test_prepared_runs_do_not_depend_on_the_stores_order():
    """Two workers store runs in another order than one: the prepared frame, and so every
    seeded bootstrap interval over it, must be the same for the same runs."""
    from idto_study.report.stats.intervals import bootstrap_mean_ci
    rng = np.random.default_rng(3)
    runs = pd.DataFrame({"key": [f"k{i:03d}" for i in range(60)],
                         "experiment": rng.choice(["exp1", "exp2"], 60),
                         "configuration": rng.choice(["a", "b"], 60),
                         "start_index": rng.permutation(60),
                         "t_calc": rng.lognormal(size=60), "success": True})
    shuffled = runs.sample(frac=1.0, random_state=1)
    a, b = prepare_runs(runs), prepare_runs(shuffled)
    pd.testing.assert_frame_equal(a, b)
    assert bootstrap_mean_ci(a["t_calc"]) == bootstrap_mean_ci(b["t_calc"])
    assert not runs["t_calc"].equals(shuffled["t_calc"].reset_index(drop=True))  # it was shuffled
