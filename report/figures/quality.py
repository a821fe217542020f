"""Solution-quality figures: data profiles, performance profiles, convergence.

All read logged data only (:mod:`report.stats.quality`); each writes PNG and PDF and returns
the paths, or [] (nothing written) where no run has a reference optimum. Colours come
from :mod:`report.figures.palette`; configurations beyond its ``MAX_CURVES`` are greyed.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from idto_study.report.figures.canvas import configuration_colours, legend_outside, no_data, save
from idto_study.report.figures.palette import GREY, GREY_LABEL
from idto_study.report.figures.study import prepared_runs
from idto_study.report.stats.quality import (
    HEADLINE_TAU,
    N_DESIGN,
    TAUS,
    add_targets,
    data_profile,
    gap_curve,
    has_quality,
    performance_profile,
)
from idto_study.report.stores.runs import experiment_label, experiment_order, order_configurations

__all__ = ["QUALITY_FIGURES", "fig_data_profiles", "fig_performance_profiles",
           "fig_convergence", "make_quality_figures"]

QUALITY_FIGURES = ("fig_data_profiles", "fig_performance_profile", "fig_convergence")


def _runs(runs: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    df = prepared_runs(runs)
    return df, experiment_order(df)


def _row_of_panels(runs: pd.DataFrame, height: float):
    """Runs, experiments and a figure with one panel per experiment."""
    df, exps = _runs(runs)
    ncols = max(len(exps), 1)
    fig = Figure(figsize=(max(7.0, 3.8 * ncols + 2.6), height), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False, sharey=True)[0]
    return df, exps, fig, axes


def _log_grid(values: np.ndarray, n: int = 200) -> np.ndarray:
    v = values[np.isfinite(values) & (values > 0)]
    if not v.size:
        return np.logspace(-3, 0, n)
    lo, hi = v.min(), v.max()
    return np.logspace(np.log10(lo) - 0.1, np.log10(hi) + 0.1, n)


def fig_data_profiles(runs: pd.DataFrame, out_dir: str | Path, *,
                      name: str = "fig_data_profiles") -> list[Path]:
    """Moré-Wild data profiles: share of runs solved to tau against simplex gradients
    (top three rows) and t_calc (bottom three), one row per tau (10 %, 1 %, 0.1 %), one
    column per experiment; one curve per configuration (greyed beyond
    :data:`report.figures.palette.MAX_CURVES`). [] without a reference optimum."""
    df, exps = _runs(runs)
    if not has_quality(df) or not exps:
        return []
    df = add_targets(df, TAUS)
    colours = configuration_colours(df["configuration"].dropna())
    rows = [(by, tau) for by in ("nfval", "time") for tau in TAUS]  # a row per tau: <= 6 curves
    ncols = len(exps)
    fig = Figure(figsize=(max(7.5, 3.4 * ncols + 2.6), 2.1 * len(rows) + 1.0),
                 layout="constrained")
    axes = fig.subplots(len(rows), ncols, squeeze=False, sharex="col")
    for j, exp in enumerate(exps):
        sub = df[df["experiment"] == exp]
        configs = order_configurations(sub["configuration"])
        for i, (by, tau) in enumerate(rows):
            ax = axes[i, j]
            if i % len(TAUS) == 0:  # the budget grid of a block: every tau's targets
                vals = np.concatenate([sub[f"{'ett' if by == 'nfval' else 'ttt'}_{t:.0e}"]
                                       .to_numpy(float) for t in TAUS])
                grid = _log_grid(vals / (N_DESIGN + 1) if by == "nfval" else vals)
            for c in configs:
                grey = colours[c] == GREY
                ax.step(grid, data_profile(sub[sub["configuration"] == c], tau, by, grid),
                        where="post", color=colours[c], linewidth=0.8 if grey else 1.4,
                        zorder=1 if grey else 2, label=GREY_LABEL if grey else c)
            ax.set_xscale("log")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(True, which="both", alpha=0.3)
            if i in (len(TAUS) - 1, len(rows) - 1):
                ax.set_xlabel("budget [simplex gradients = nFval / 8]" if by == "nfval"
                              else "budget [s of t_calc]", fontsize=8)
            if i == 0:
                ax.set_title(experiment_label(exp))
            if j == 0:
                ax.set_ylabel(f"solved to {100 * tau:g} %\n[share of runs]", fontsize=8)
    legend_outside(fig, [h for ax in axes.ravel() for h in ax.get_legend_handles_labels()[0]])
    fig.suptitle("Data profiles: gap to F* <= tau, one row per tau\nbudget in simplex "
                 "gradients (top three rows), in seconds (bottom three)\nevery run "
                 "counts: a curve tops out at the success-at-tau rate", fontsize=10)
    return save(fig, out_dir, name)


def fig_performance_profiles(runs: pd.DataFrame, out_dir: str | Path, *,
                             tau: float = HEADLINE_TAU,
                             name: str = "fig_performance_profile") -> list[Path]:
    """Dolan-Moré performance profiles of time-to-1 %, one panel per experiment (greyed
    beyond :data:`report.figures.palette.MAX_CURVES` configurations; each panel's legend below
    it). [] without a reference optimum."""
    df, exps, fig, axes = _row_of_panels(runs, 5.4)
    if not has_quality(df) or not exps:
        return []
    df = add_targets(df, (tau,))
    colours = configuration_colours(df["configuration"].dropna())
    alphas = np.logspace(0, 3, 300)
    for ax, exp in zip(axes, exps):
        sub = df[df["experiment"] == exp]
        configs = order_configurations(sub["configuration"])
        prof = performance_profile(sub, tau, configs, alphas)
        for c in configs:
            if c in prof:
                grey = colours[c] == GREY
                ax.step(alphas, prof[c], where="post", color=colours[c],
                        linewidth=0.8 if grey else 1.5, zorder=1 if grey else 2,
                        label=GREY_LABEL if grey else f"{c} ({100 * prof[c][-1]:.0f} % by 1000x)")
        ax.set_xscale("log")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(experiment_label(exp))
        ax.set_xlabel("alpha [x the fastest time-to-1 % of the start]", fontsize=8)
        handles = {h.get_label(): h for h in ax.get_legend_handles_labels()[0]}
        ax.legend(list(handles.values()), list(handles), fontsize=7, frameon=False,
                  loc="upper center", bbox_to_anchor=(0.5, -0.2))  # below the data
    axes[0].set_ylabel("share of starts [-]")
    fig.suptitle("Performance profiles (Dolan-Moré) of time to within 1 % of F*\n"
                 "height at alpha = 1: share of starts on which a configuration is fastest",
                 fontsize=10)
    return save(fig, out_dir, name)


def fig_convergence(runs: pd.DataFrame, out_dir: str | Path, *,
                    name: str = "fig_convergence") -> list[Path]:
    """Best feasible gap [%] against elapsed time: median (line) and quartile band per
    configuration, one panel per experiment (a run counts as +inf before its first
    feasible point, so the median appears once half of the runs are feasible). Greyed
    configurations (beyond :data:`report.figures.palette.MAX_CURVES`) get a thin grey median and
    no band. [] when no run has a reference optimum or reaches a feasible point."""
    df, exps, fig, axes = _row_of_panels(runs, 4.4)
    if not has_quality(df) or not exps:
        return []
    colours = configuration_colours(df["configuration"].dropna())
    floor = 1e-5  # [%]
    total = False
    for ax, exp in zip(axes, exps):
        sub = df[df["experiment"] == exp]
        times = np.concatenate([np.asarray(t, float) for t in sub.get("trace.time", [])
                                if isinstance(t, (list, np.ndarray)) and len(t)] or [[1e-3]])
        grid = _log_grid(np.r_[times, sub["t_calc"].to_numpy(float)])
        drawn = False
        for c in order_configurations(sub["configuration"]):
            g = sub[sub["configuration"] == c]
            curves = np.maximum(100.0 * gap_curve(g, grid), floor)
            drawn |= bool(np.isfinite(curves).any())
            q25, q50, q75 = np.quantile(curves, [0.25, 0.5, 0.75], axis=0,
                                        method="inverted_cdf")
            grey = colours[c] == GREY
            ax.plot(grid, np.where(np.isfinite(q50), q50, np.nan), color=colours[c],
                    linewidth=0.8 if grey else 1.5, zorder=1 if grey else 2,
                    label=GREY_LABEL if grey else c)
            if not grey:
                ax.fill_between(grid, np.where(np.isfinite(q25), q25, np.nan),
                                np.where(np.isfinite(q75), q75, np.nan), color=colours[c],
                                alpha=0.15, linewidth=0)
        total |= drawn
        ax.axhline(100 * HEADLINE_TAU, color="k", linestyle="--", linewidth=0.9)
        ax.text(grid[0], 100 * HEADLINE_TAU * 1.15, "1 %", fontsize=7)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(grid[0], grid[-1])
        if not drawn:  # no run reached a feasible point: an empty panel, not a crash
            ax.set_ylim(floor, 1e3)
            no_data(ax, "no feasible run")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(experiment_label(exp))
        ax.set_xlabel("elapsed time [s]", fontsize=8)
    if not total:
        return []
    legend_outside(fig, [h for ax in axes for h in ax.get_legend_handles_labels()[0]])
    axes[0].set_ylabel(f"best feasible gap to F* [%] (floor {floor:g} %)")
    fig.suptitle("Convergence: median best feasible gap\nand interquartile band", fontsize=10)
    return save(fig, out_dir, name)


def make_quality_figures(runs: pd.DataFrame, out_dir: str | Path) -> list[Path]:
    """The three quality figures (:data:`QUALITY_FIGURES`)."""
    return (fig_data_profiles(runs, out_dir) + fig_performance_profiles(runs, out_dir)
            + fig_convergence(runs, out_dir))
