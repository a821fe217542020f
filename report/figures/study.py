"""Figures of the study report (matplotlib, Agg; PNG at 150 dpi and PDF).

Every function takes the runs DataFrame (see :func:`report.stores.runs.prepare_runs`)
and an output directory, writes ``<name>.png`` and ``<name>.pdf`` and returns the
list of written paths. Missing experiments or configurations are left out; a
figure without any data in any panel is not written (the function returns []); a
panel without data in a figure that has some says "no data". Colours and markers come
from :mod:`report.figures.palette` (one per configuration in every figure); a panel with more
than :data:`report.figures.palette.MAX_CURVES` configurations greys the ones
:func:`report.figures.palette.highlight` leaves out.

Figures are drawn on :class:`matplotlib.figure.Figure` objects directly (no
``pyplot`` state, no change of the global backend), which renders with Agg.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from idto_study.report.figures import palette
from idto_study.report.figures.added import FIGURES
from idto_study.report.figures.canvas import (
    DesignPaths,
    configuration_colours,
    equal_3d,
    legend_outside,
    no_data,
    save,
    sphere_wire,
)
from idto_study.report.stats.intervals import wilson_interval
from idto_study.report.stats.quality import HEADLINE_TAU, tau_column
from idto_study.report.stores.paper import paper_table2
from idto_study.report.stores.runs import (
    PAPER_CONFIGURATIONS,
    baseline_runs,
    experiment_label,
    experiment_number,
    experiment_order,
    order_configurations,
    prepare_runs,
)

__all__ = [
    "FIGURE_NAMES",
    "fig_trajectories",
    "fig_distributions",
    "fig_ecdf",
    "fig_success",
    "fig_time_histories",
    "make_figures",
]


#: File stems of :func:`make_figures`, in order.
FIGURE_NAMES = ("fig1_trajectories", "fig_tcalc_nfval", "fig_ecdf_tcalc_tf",
                "fig_success_rate", "fig_time_histories")


def prepared_runs(runs: pd.DataFrame, baseline: bool = True) -> pd.DataFrame:
    df = prepare_runs(runs)
    return baseline_runs(df) if baseline else df


def _per_experiment_panels(runs: pd.DataFrame):
    """Baseline runs, their experiments, a colour per configuration, one column each."""
    df = prepared_runs(runs)
    exps = experiment_order(df)
    return df, exps, configuration_colours(df["configuration"].dropna()), max(len(exps), 1)


def _pool(sub: pd.DataFrame, configuration: str | None) -> tuple[pd.DataFrame, str]:
    """Successful runs of ``configuration`` (or of every configuration if it has none)."""
    ok = sub[sub["success"]]
    valid = np.array([isinstance(x, (list, tuple, np.ndarray)) and len(x) == 7
                      for x in ok["x"]], dtype=bool)
    ok = ok.loc[valid] if len(ok) else ok
    if configuration is not None:
        mine = ok[ok["configuration"] == configuration]
        if len(mine):
            return mine, configuration
    return ok, "all configurations"


def fig_trajectories(runs: pd.DataFrame, out_dir: str | Path, *, n: int = 10, seed: int = 0,
                     configuration: str | None = "paper-hybrid",
                     experiments: Sequence[str] | None = None, problem_file: Any = None,
                     name: str = "fig1_trajectories") -> list[Path]:
    """Fig. 1 analogue: ``n`` randomly chosen (seeded) successful trajectories per experiment.

    3-D, spheres to scale, equal axis scaling, altitude (-z) up, start (circle)
    and end (square) marked. The pool is the successful runs of ``configuration``
    (the paper used the Hybrid's), or of every configuration when that one has no
    success in an experiment (or ``configuration`` is None). Each design is turned
    into a trajectory with ``TrajectoryModel(problem).trajectory(x)`` in the run's
    scenario; it is drawn in its configuration's colour (greyed beyond
    :data:`report.figures.palette.MAX_CURVES` configurations).

    Returns
    -------
    list of pathlib.Path
        The PNG and PDF written; [] without a problem file or any trajectory to draw.
    """
    df = prepared_runs(runs)
    exps = experiment_order(df, experiments)
    ncols = min(max(len(exps), 1), 2)
    nrows = max(1, int(np.ceil(len(exps) / 2)))
    fig = Figure(figsize=(max(7.5, 6.4 * ncols) + 2.0, 5.6 * nrows), layout="constrained")
    if not exps or problem_file is None:
        return []  # nothing to draw: no picture of an empty panel
    models = DesignPaths(problem_file)
    rng = np.random.default_rng(seed)
    colours = configuration_colours(df["configuration"].dropna())
    total = 0
    for i, exp in enumerate(exps):
        ax = fig.add_subplot(nrows, ncols, i + 1, projection="3d")
        sub = df[df["experiment"] == exp]
        pool, pool_name = _pool(sub, configuration)
        scen = str(sub["scenario"].dropna().iloc[0]) if sub["scenario"].notna().any() else exp
        try:
            scenario = models.problem(scen).scenario
        except Exception:  # noqa: BLE001 - unknown scenario: draw no spheres
            scenario = None
        points = []
        if scenario is not None:
            for s in scenario.spheres:
                sphere_wire(ax, s.centre, s.radius)
                c = np.asarray(s.centre, float)
                for sign in (-1.0, 1.0):
                    points.append([c[1] + sign * s.radius, c[0] + sign * s.radius,
                                   -c[2] + sign * s.radius])
        pick = pool
        if len(pool) > n:
            pick = pool.iloc[np.sort(rng.choice(len(pool), size=n, replace=False))]
        drawn = 0
        for _, run in pick.iterrows():
            tr = models.trajectory(run["scenario"] or scen, run["x"])
            if tr is None:
                continue
            r = tr.r
            e, nn, up = r[:, 1], r[:, 0], -r[:, 2]
            c = str(run["configuration"])
            grey = colours.get(c, palette.GREY) == palette.GREY
            ax.plot(e, nn, up, color=colours.get(c, palette.GREY), linewidth=0.8 if grey else 1.3,
                    alpha=0.85, label=palette.GREY_LABEL if grey else c)
            points.extend(np.column_stack([e, nn, up]).tolist())
            drawn += 1
        if scenario is not None:
            s0, s1 = np.asarray(scenario.start, float), np.asarray(scenario.end, float)
            ax.scatter([s0[1]], [s0[0]], [-s0[2]], color="k", marker="o", s=40,
                       depthshade=False, label="start")
            ax.scatter([s1[1]], [s1[0]], [-s1[2]], color="k", marker="s", s=40,
                       depthshade=False, label="end")
            points += [[s0[1], s0[0], -s0[2]], [s1[1], s1[0], -s1[2]]]
        if points:
            equal_3d(ax, np.asarray(points, float))
        if not drawn:
            ax.text2D(0.5, 0.5, "no successful run", transform=ax.transAxes, ha="center",
                      color="0.4")
        ax.set_xlabel("East y [m]")
        ax.set_ylabel("North x [m]")
        ax.set_zlabel("Altitude −z [m]")
        ax.set_title(f"{experiment_label(exp)} (scenario {scen}): {drawn} of {len(pool)} "
                     f"successful\n({pool_name})", fontsize=10)
        ax.view_init(elev=22, azim=-60)
        total += drawn
    if not total:
        return []
    legend_outside(fig, [h for ax in fig.axes for h in ax.get_legend_handles_labels()[0]])
    fig.suptitle("Randomly chosen successful trajectories (spheres to scale, equal axes)")
    return save(fig, out_dir, name)


# --------------------------------------------------------------------------- (b) distributions
def fig_distributions(runs: pd.DataFrame, out_dir: str | Path, *, seed: int = 0,
                      name: str = "fig_tcalc_nfval") -> list[Path]:
    """t_calc and nFval per configuration and experiment: box plots of the successful
    runs with every run as a jittered point (failed runs hollow grey), log scale. Beyond
    :data:`report.figures.palette.MAX_CURVES` configurations the greyed ones are drawn in grey
    (their tick labels still name them).

    Returns
    -------
    list of pathlib.Path
        [] when no panel has a run to show.
    """
    df, exps, colours, ncols = _per_experiment_panels(runs)
    fig = Figure(figsize=(max(7.5, 3.6 * ncols + 1.0), 7.2), layout="constrained")
    axes = fig.subplots(2, ncols, squeeze=False)
    rng = np.random.default_rng(seed)
    total = False
    for j, exp in enumerate(exps):
        sub = df[df["experiment"] == exp]
        configs = order_configurations(sub["configuration"])
        for i, (col, label) in enumerate((("t_calc", "t_calc [s]"),
                                          ("nfval", "nFval [evaluations]"))):
            ax = axes[i, j]
            any_data = False
            box_data, positions = [], []
            for k, c in enumerate(configs):
                g = sub[sub["configuration"] == c]
                vals = g[col].to_numpy(float)
                okm = g["success"].to_numpy(bool) & np.isfinite(vals) & (vals > 0)
                failm = ~g["success"].to_numpy(bool) & np.isfinite(vals) & (vals > 0)
                if okm.sum():
                    box_data.append(vals[okm])
                    positions.append(k)
                jit = rng.uniform(-0.18, 0.18, size=vals.size)
                if okm.any():
                    ax.scatter(k + jit[okm], vals[okm], s=10, color=colours[c], alpha=0.7,
                               zorder=3, linewidths=0)
                    any_data = True
                if failm.any():
                    ax.scatter(k + jit[failm], vals[failm], s=12, facecolors="none",
                               edgecolors="0.55", zorder=2, linewidths=0.8)
                    any_data = True
            if box_data:
                bp = ax.boxplot(box_data, positions=positions, widths=0.55, showfliers=False,
                                patch_artist=True, zorder=1)
                for patch, k in zip(bp["boxes"], positions):
                    patch.set_facecolor(colours[configs[k]])
                    patch.set_alpha(0.25)
                for med in bp["medians"]:
                    med.set_color("k")
            if any_data:
                ax.set_yscale("log")
            else:
                no_data(ax)
            total |= any_data
            ax.set_xticks(range(len(configs)))
            ax.set_xticklabels(configs, rotation=30, ha="right", fontsize=8)
            ax.set_xlim(-0.6, max(len(configs), 1) - 0.4)
            ax.grid(True, axis="y", which="both", alpha=0.3)
            if j == 0:
                ax.set_ylabel(label + " (log scale)")
            if i == 0:
                ax.set_title(experiment_label(exp))
    if not total:
        return []
    handles = [Line2D([], [], marker="o", linestyle="", color="0.2", label="successful run"),
               Line2D([], [], marker="o", linestyle="", markerfacecolor="none",
                      markeredgecolor="0.55", label="failed run")]
    fig.legend(handles=handles, loc="outside lower center", ncol=2, frameon=False)
    fig.suptitle("Planning time and model evaluations per configuration "
                 "(boxes: successful runs)")
    return save(fig, out_dir, name)


# --------------------------------------------------------------------------- (c) ECDF
def fig_ecdf(runs: pd.DataFrame, out_dir: str | Path, *,
             name: str = "fig_ecdf_tcalc_tf") -> list[Path]:
    """Runtime ECDF of t_calc / t_f per configuration, one panel per experiment,
    COCO-style: every run counts and a failed run never arrives, so a curve tops out at
    the success rate and its height at t_calc = t_f is the share of all runs that are
    successful *and* suitable. The x axis fits the data; where t_calc = t_f lies outside
    it, an arrow points towards it. Beyond :data:`report.figures.palette.MAX_CURVES`
    configurations the greyed ones are thin grey lines with one legend entry; each
    panel's legend (with its suitability shares) sits below it.

    Returns
    -------
    list of pathlib.Path
        [] when no experiment has a successful run.
    """
    df, exps, colours, ncols = _per_experiment_panels(runs)
    fig = Figure(figsize=(max(7.0, 3.9 * ncols + 0.8), 5.6), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False, sharey=True)[0]
    total = False
    for ax, exp in zip(axes, exps):
        sub = df[df["experiment"] == exp]
        drawn, lo, hi = False, np.inf, 0.0
        for c in order_configurations(sub["configuration"]):
            g = sub[sub["configuration"] == c]
            n = len(g)
            ok = g[g["success"]]
            ratio = (ok["t_calc"] / ok["t_f"]).to_numpy(float)
            ratio = np.sort(ratio[np.isfinite(ratio) & (ratio > 0)])
            if not ratio.size:
                continue
            y = np.arange(1, ratio.size + 1) / n
            suit = 100.0 * np.count_nonzero(ratio < 1.0) / n
            grey = colours[c] == palette.GREY
            ax.step(np.r_[ratio[0], ratio], np.r_[0.0, y], where="post", color=colours[c],
                    linewidth=0.8 if grey else 1.6, zorder=1 if grey else 2,
                    label=palette.GREY_LABEL if grey
                    else f"{c} ({suit:.0f} % of {n} runs suitable)")
            lo, hi, drawn = min(lo, ratio[0]), max(hi, ratio[-1]), True
        if drawn:
            ax.set_xscale("log")
            ax.set_xlim(lo / 1.5, hi * 1.5)
            if lo / 1.5 <= 1.0 <= hi * 1.5:
                ax.axvline(1.0, color="k", linestyle="--", linewidth=1.0)
            else:
                x_edge = hi * 1.5 if hi < 1.0 else lo / 1.5
                ax.annotate(f"t_calc = t_f at 1 ({'→' if hi < 1.0 else '←'})",
                            xy=(x_edge, 0.5), xycoords="data", fontsize=7,
                            ha="right" if hi < 1.0 else "left", color="0.25")
            handles = {h.get_label(): h for h in ax.get_legend_handles_labels()[0]}
            ax.legend(list(handles.values()), list(handles), fontsize=6.5, frameon=False,
                      loc="upper center", bbox_to_anchor=(0.5, -0.2))  # below the data
        else:
            no_data(ax, "no successful run")
        total |= drawn
        ax.set_ylim(0.0, 1.02)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(experiment_label(exp))
        ax.set_xlabel("t_calc / t_f [-] (log scale)", fontsize=8)
    if not total:
        return []
    axes[0].set_ylabel("share of all runs done and successful [-]")
    fig.suptitle("Runtime ECDF of planning time over flight time (every run counts)")
    return save(fig, out_dir, name)


# --------------------------------------------------------------------------- (d) success rate
def fig_success(runs: pd.DataFrame, out_dir: str | Path, *, confidence: float = 0.95,
                name: str = "fig_success_rate") -> list[Path]:
    """Dot plot per experiment: feasibility success (circles) and, where the runs have a
    reference optimum, the within-1 % rate (squares), each with its Wilson interval; the
    paper's success rate (Table 2) as black diamonds where it exists. Beyond
    :data:`report.figures.palette.MAX_CURVES` configurations the greyed ones are grey (their
    row labels still name them).

    Returns
    -------
    list of pathlib.Path
        [] without runs.
    """
    df, exps, colours, ncols = _per_experiment_panels(runs)
    configs = order_configurations(df["configuration"].dropna())
    paper = paper_table2()
    fig = Figure(figsize=(max(6.5, 3.6 * ncols + 1.8), 1.4 + 0.36 * max(len(configs), 2)),
                 layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False, sharey=True)[0]
    if not exps:
        return []
    col = tau_column(HEADLINE_TAU)
    for ax, exp in zip(axes, exps):
        sub = df[df["experiment"] == exp]
        for k, c in enumerate(configs):
            g = sub[sub["configuration"] == c]
            if not len(g):
                continue
            n = len(g)
            marks = [("o", int(g["success"].sum()), 0.12)]
            if col in g.columns and g[col].notna().all():
                marks.append(("s", int(g[col].astype(bool).sum()), -0.12))
            for marker, hits, dy in marks:
                lo, hi = wilson_interval(hits, n, confidence)
                rate = 100.0 * hits / n
                ax.errorbar(rate, k + dy, xerr=[[rate - 100 * lo], [100 * hi - rate]],
                            fmt=marker, color=colours[c], capsize=2, markersize=5,
                            linewidth=1, markerfacecolor=colours[c] if marker == "o" else "white")
            pname = PAPER_CONFIGURATIONS.get(c)
            hit = paper[(paper["experiment"] == experiment_number(exp))
                        & (paper["configuration"] == pname)] if pname else paper.iloc[0:0]
            if len(hit):
                ax.scatter([float(hit["success_rate_pct"].iloc[0])], [k + 0.12], marker="D",
                           color="k", s=18, zorder=4)
        ax.set_xlim(-3, 103)
        ax.set_title(experiment_label(exp))
        ax.grid(True, axis="x", alpha=0.3)
        ax.set_xlabel(f"rate [%], {confidence:.0%} Wilson interval", fontsize=8)
    axes[0].set_yticks(range(len(configs)))
    axes[0].set_yticklabels(configs, fontsize=8)
    axes[0].set_ylim(max(len(configs), 1) - 0.5, -0.5)
    handles = [Line2D([], [], marker="o", linestyle="", color="0.3", label="feasible (success)"),
               Line2D([], [], marker="s", linestyle="", color="0.3", markerfacecolor="white",
                      label="within 1 % of F*"),
               Line2D([], [], marker="D", linestyle="", color="k", label="paper (Table 2)")]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Success and within-1 % rates per configuration")
    return save(fig, out_dir, name)


# --------------------------------------------------------------------------- (e) histories
def _representative(sub: pd.DataFrame, configuration: str | None) -> pd.Series | None:
    pool, _ = _pool(sub, configuration)
    if not len(pool):
        return None
    obj = pool["objective"].to_numpy(float)
    if np.isfinite(obj).any():
        order = np.argsort(np.where(np.isfinite(obj), obj, np.inf), kind="stable")
        finite = order[: int(np.isfinite(obj).sum())]
        return pool.iloc[int(finite[len(finite) // 2])]
    return pool.iloc[0]


def fig_time_histories(runs: pd.DataFrame, out_dir: str | Path, *,
                       configuration: str | None = "paper-hybrid", problem_file: Any = None,
                       name: str = "fig_time_histories") -> list[Path]:
    """Thrust T, speed V, load factor M and pitch term s against time for one successful
    trajectory per experiment (the run of median objective in the pool of
    :func:`fig_trajectories`), with the limits as horizontal lines: T in [0, 400] N,
    V in [V_stall, 70] m/s, M in [-1, 2.5], |s| <= 0.8601 (values from the problem file).
    A curve has its configuration's colour; the experiments differ by line style.

    Returns
    -------
    list of pathlib.Path
        [] without a problem file or a successful run to draw.
    """
    df = prepared_runs(runs)
    exps = experiment_order(df)
    fig = Figure(figsize=(11.0, 7.2), layout="constrained")
    if problem_file is None:
        return []
    models = DesignPaths(problem_file)
    axes = fig.subplots(2, 2, sharex=False).ravel()
    try:
        pf = models.problem_file
        lim, vs = pf.limits, pf.aircraft.v_stall
        bounds = {"T": (lim.thrust_min, lim.thrust_max), "V": (vs, lim.speed_max),
                  "M": (lim.load_min, lim.load_max),
                  "s": (-lim.pitch_sin_max, lim.pitch_sin_max)}
    except Exception:  # noqa: BLE001 - fall back to the paper's limits
        bounds = {"T": (0.0, 400.0), "V": (11.547, 70.0), "M": (-1.0, 2.5),
                  "s": (-0.8601, 0.8601)}
    panels = (("T", "Thrust T [N]"), ("V", "Speed V [m/s]"), ("M", "Load factor M [g]"),
              ("s", "Pitch term s = 2(q1 q3 − q2 q4) [-]"))
    drawn = 0
    for k, exp in enumerate(exps):
        run = _representative(df[df["experiment"] == exp], configuration)
        if run is None:
            continue
        tr = models.trajectory(run["scenario"] or exp, run["x"])
        if tr is None:
            continue
        # one colour per configuration everywhere: the experiments differ by line style
        c = str(run["configuration"])
        ls = ("-", "-.", ":", (0, (6, 2)))[k % 4]  # not the dashed "--" of the limits
        label = (f"{c}, {experiment_label(exp)}: "
                 f"t_f = {float(np.asarray(run['x'], float)[6]):.3g} s")
        for ax, (key, _) in zip(axes, panels):
            ax.plot(tr.t, tr.nodes[key], color=palette.colour(c), linestyle=ls, linewidth=1.5,
                    label=label)
        drawn += 1
    for ax, (key, ylabel) in zip(axes, panels):
        lo, hi = bounds[key]
        for b in (lo, hi):
            ax.axhline(b, color="k", linestyle="--", linewidth=1.0)
        ax.axhspan(lo, hi, color="0.85", alpha=0.35, zorder=0)
        ax.set_ylabel(ylabel)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        span = hi - lo
        ax.set_ylim(lo - 0.08 * span, hi + 0.08 * span)
    if not drawn:
        return []
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(drawn, 4),
               fontsize=8, frameon=False)
    fig.suptitle("Time histories of one successful trajectory per experiment "
                 "(dashed: limits, shaded: allowed band)")
    return save(fig, out_dir, name)


# --------------------------------------------------------------------------- all
def make_figures(runs: pd.DataFrame, out_dir: str | Path, *, seed: int = 0,
                 problem_file: Any = None) -> list[Path]:
    """The five built-in figures (:data:`FIGURE_NAMES`), then every added one
    (:data:`FIGURES`); returns every path written."""
    paths: list[Path] = []
    paths += fig_trajectories(runs, out_dir, seed=seed, problem_file=problem_file)
    paths += fig_distributions(runs, out_dir, seed=seed)
    paths += fig_ecdf(runs, out_dir)
    paths += fig_success(runs, out_dir)
    paths += fig_time_histories(runs, out_dir, problem_file=problem_file)
    for name in FIGURES.names():
        paths += FIGURES.get(name).draw(runs, Path(out_dir), seed=seed, problem_file=problem_file)
    return paths


