"""The palette and the figures that use it: one colour per configuration in every figure,
at most a few coloured curves per panel, no picture of a figure without data."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_hex
from matplotlib.figure import Figure

from idto_study.problem_file import load_problem
from idto_study.report.figures import captions, palette
from idto_study.report.figures.mission import fig_hidden_histories, fig_hidden_paths
from idto_study.report.figures.quality import QUALITY_FIGURES, make_quality_figures
from idto_study.report.figures.screen import factor_figure
from idto_study.report.figures.study import FIGURE_NAMES, make_figures
from idto_study.report.stores.flights import HIDDEN

KNOWN = ("paper-hybrid", "paper-de", "paper-ip", "realtime", "fast-hybrid", "fast-ip",
         "converged-hybrid", "converged-ip", "ipopt", "snopt", "nlopt-auglag", "nlopt-ccsaq",
         "nlopt-cobyla", "nlopt-isres", "nlopt-mma", "nlopt-slsqp", "scipy-slsqp",
         "scipy-trust-constr")
# nine configurations: more than MAX_CURVES, so every panel has to grey some
CONFIGS = ("paper-hybrid", "paper-de", "paper-ip", "realtime", "ipopt", "snopt", "nlopt-mma",
           "scipy-slsqp", "my-own-preset")


# --------------------------------------------------------------------------- palette
def test_style_is_deterministic_and_the_known_names_are_distinct() -> None:
    assert palette.style("paper-ip") == palette.style("paper-ip")
    pairs = {(palette.style(n).colour, palette.style(n).marker) for n in KNOWN}
    assert len(pairs) == len(KNOWN)
    assert len({palette.colour(n) for n in palette.PAPER_THREE}) == 3
    assert palette.GREY not in {palette.colour(n) for n in KNOWN}
    # a hashed name: the same style in another process (crc32, not the salted hash())
    code = ("from idto_study.report.figures.palette import style; s = style('zz-unknown'); "
            "print(s.colour, s.marker)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[1]).stdout.split()
    assert out == [palette.style("zz-unknown").colour, palette.style("zz-unknown").marker]
    assert palette.style("zz-unknown").colour in palette.COLOURS


def test_highlight_keeps_the_paper_three_and_greys_beyond_max_curves() -> None:
    few = ["ipopt", "paper-de", "snopt"]
    assert palette.highlight(few) == (few, [])
    many = ["nlopt-isres", "scipy-trust-constr", "nlopt-cobyla", "zz-other", "ipopt",
            "paper-ip", "nlopt-auglag", "realtime", "paper-hybrid", "paper-de", "snopt"]
    coloured, greyed = palette.highlight(many)
    assert len(coloured) == palette.MAX_CURVES
    assert set(palette.PAPER_THREE) | {"realtime"} <= set(coloured)
    assert set(coloured) | set(greyed) == set(many) and not set(coloured) & set(greyed)
    assert set(coloured) - set(palette.PAPER_THREE) - {"realtime"} == {"ipopt", "snopt"}
    assert "zz-other" in greyed
    assert coloured == [n for n in many if n in coloured]  # the order given


def test_captions_cover_every_figure() -> None:
    for stem in FIGURE_NAMES + QUALITY_FIGURES + ("mission_paths", "mission_histories"):
        assert "Look for" in captions.caption(stem), stem
    assert "n_nodes" in captions.caption("factor_n_nodes")
    assert captions.caption("fig_added_by_a_plugin") == ""


# --------------------------------------------------------------------------- synthetic data
def _runs() -> pd.DataFrame:
    """Nine configurations on Exp 1 and 3, successes with designs, traces and gaps."""
    rng = np.random.default_rng(3)
    rows = []
    for exp in ("exp1", "exp3"):
        for k, c in enumerate(CONFIGS):
            for i in range(4):
                ok = i != 3
                t = np.cumsum(rng.uniform(0.05, 0.5, 4)) * (1 + k)
                ref = 10.0
                f = ref * (1 + np.array([0.5, 0.05, 0.005, 0.0005]) * (1 + 0.3 * i))
                rows.append({
                    "study": "s", "experiment": exp, "scenario": exp, "configuration": c,
                    "start_index": i, "success": ok, "t_calc": float(t[-1]),
                    "nfval": float(50 * (1 + k + i)), "objective": float(f[-1]),
                    "x": list(rng.uniform(-5, 5, 6)) + [20.0 + i], "ablation": "",
                    "gap": float((f[-1] - ref) / ref), "reference_objective": ref,
                    "trace.time": list(t), "trace.nfval": list(50.0 * np.arange(1, 5)),
                    "trace.objective": list(f), "quality.tau_1e-02": ok})
    return pd.DataFrame(rows)


def _mission() -> tuple[list[dict], dict[str, dict]]:
    recs, docs = [], {}
    t = np.linspace(0.0, 10.0, 50)
    for k, c in enumerate(CONFIGS[:7]):
        r = np.column_stack([10 * t, 10 * t + k, -50 - t])
        key = f"m-{c}"
        recs.append({"mission": HIDDEN, "configuration": c, "key": key, "success": k % 2 == 0,
                     "on_time": 2, "n_replans": 3, "path": {"r": r.tolist()},
                     "plans": [{"takeover": 0.0, "nodes": {"t": t.tolist(), "r": r.tolist()}}],
                     "history": {"t": t.tolist(), "T": (100 + k + t).tolist(),
                                 "V": (20 + 0 * t).tolist(), "M": (1 + 0 * t).tolist(),
                                 "s": (0.1 * np.sin(t)).tolist()}})
        docs[key] = {"mission": {"scenario": {"spheres": [{"centre": [50, 50, -55],
                                                           "radius": 8.0}]},
                                 "hidden": [{"centre": [80, 80, -58], "radius": 6.0}]}}
    return recs, docs


def _factor_table() -> pd.DataFrame:
    rows = []
    for c in ("paper-hybrid", "paper-ip"):
        for lv in ("50", "100", "200"):
            rows.append({"configuration": c, "context": "", "level": lv,
                         "success_base_pct": 60.0, "success_pct": 70.0, "success_lo": 50.0,
                         "success_hi": 85.0, "t_calc_ratio": 1.5, "t_calc_ratio_lo": 1.2,
                         "t_calc_ratio_hi": 1.9})
    return pd.DataFrame(rows)


@pytest.fixture()
def captured(monkeypatch) -> list[tuple[str, Figure]]:
    """Every Figure saved while the test runs, by file stem (still written, so that a
    drawing error is not hidden)."""
    seen: list[tuple[str, Figure]] = []
    real = Figure.savefig

    def keep(self, fname, *args, **kwargs):
        seen.append((Path(str(fname)).stem, self))
        return real(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return seen


def _colours(artist) -> list[str]:
    """The colours an artist is drawn in (a line's colour; a collection's or patch's face
    and edge colours, "none" left out)."""
    if hasattr(artist, "get_color") and isinstance(artist.get_color(), str):
        return [to_hex(artist.get_color())]
    out = []
    for get in ("get_facecolor", "get_edgecolor"):
        if hasattr(artist, get):
            rgba = np.atleast_2d(getattr(artist, get)())
            out += [to_hex(c) for c in rgba if len(c) == 4 and c[3] > 0]
    return out


def _colour(handle) -> str | None:
    """The colour of a legend handle (a line, or the first face/edge colour)."""
    found = _colours(handle)
    return found[0] if found else None


_NAME = re.compile(r"^([^\s,()]+)")


def _legend_entries(fig: Figure):
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    for lg in legends:
        for handle, text in zip(lg.legend_handles, lg.get_texts()):
            yield handle, text.get_text()


def test_every_figure_draws_a_configuration_in_its_palette_colour(tmp_path, captured) -> None:
    pf = load_problem()
    runs = _runs()
    recs, docs = _mission()
    paths = make_figures(runs, tmp_path, problem_file=pf) + make_quality_figures(runs, tmp_path)
    paths += fig_hidden_paths(recs, docs, CONFIGS[:7], tmp_path)
    paths += fig_hidden_histories(recs, CONFIGS[:7], pf.problem("exp3"), tmp_path)
    paths += factor_figure(_factor_table(), "n_nodes", tmp_path)
    stems = {p.stem for p in paths}
    assert stems == set(FIGURE_NAMES) | set(QUALITY_FIGURES) | {
        "mission_paths", "mission_histories", "factor_n_nodes"}
    figures = {stem: fig for stem, fig in captured}
    assert set(figures) == stems

    checked: dict[str, int] = {}
    config_colours = {to_hex(palette.colour(c)) for c in CONFIGS}
    most = 0
    for stem, fig in figures.items():
        for handle, text in _legend_entries(fig):
            m = _NAME.match(text)
            if text == palette.GREY_LABEL:
                assert _colour(handle) == to_hex(palette.GREY), (stem, text)
            elif m and m.group(1) in CONFIGS:
                assert _colour(handle) == to_hex(palette.colour(m.group(1))), (stem, text)
                checked[stem] = checked.get(stem, 0) + 1
        for ax in fig.axes:  # no panel with more than MAX_CURVES configuration colours
            drawn = {c for a in [*ax.lines, *ax.collections, *ax.patches] for c in _colours(a)}
            assert len(drawn & config_colours) <= palette.MAX_CURVES, (stem, drawn)
            most = max(most, len(drawn & config_colours))
    assert sum(checked.values()) > 0 and most == palette.MAX_CURVES  # the check has bite
    # the figures that draw curves per configuration all have coloured legend entries
    assert {"fig1_trajectories", "fig_ecdf_tcalc_tf", "fig_time_histories",
            "fig_data_profiles", "fig_performance_profile", "fig_convergence",
            "mission_paths", "mission_histories"} <= set(checked), checked
    # greyed configurations (beyond MAX_CURVES) have the one grey legend entry
    texts = {t for _, t in _legend_entries(figures["fig_convergence"])}
    assert palette.GREY_LABEL in texts and not any(t.startswith("my-own-preset") for t in texts)
    # factor figures colour by level, not by configuration
    levels = {t: _colour(h) for h, t in _legend_entries(figures["factor_n_nodes"])}
    assert levels == {"base point": to_hex(palette.level_colour(0)),
                      **{f"n_nodes = {lv}": to_hex(palette.level_colour(i + 1))
                         for i, lv in enumerate(("50", "100", "200"))}}


def test_a_figure_without_data_is_not_written(tmp_path) -> None:
    pf = load_problem()
    runs = _runs()
    no_quality = runs.drop(columns=["gap", "reference_objective"])
    failures = runs.assign(success=False)
    assert make_figures(pd.DataFrame(), tmp_path, problem_file=pf) == []
    assert make_quality_figures(pd.DataFrame(), tmp_path) == []
    assert make_quality_figures(no_quality, tmp_path) == []
    # no problem file: no paths and no time histories, but the other figures
    stems = {p.stem for p in make_figures(runs, tmp_path / "np") if p.suffix == ".png"}
    assert stems == set(FIGURE_NAMES) - {"fig1_trajectories", "fig_time_histories"}
    # only failures: nothing to show in the time-based figures
    stems = {p.stem for p in make_figures(failures, tmp_path / "f", problem_file=pf)}
    assert "fig_ecdf_tcalc_tf" not in stems and "fig1_trajectories" not in stems
    assert "fig_success_rate" in stems  # 0 % is data
    empty = _factor_table().assign(success_base_pct=np.nan, success_pct=np.nan,
                                   t_calc_ratio=np.nan)
    assert factor_figure(empty, "n_nodes", tmp_path) == []
    assert fig_hidden_paths([], {}, CONFIGS, tmp_path) == []
    assert fig_hidden_histories([], CONFIGS, pf.problem("exp3"), tmp_path) == []
    assert not list(tmp_path.glob("*.png"))
