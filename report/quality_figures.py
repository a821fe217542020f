"""Solution-quality figures: data profiles, performance profiles, convergence.

All read logged data only (:mod:`report.quality`); each writes PNG and PDF and returns
the paths, with a "no data" note where no run has a reference optimum.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from report.figures import configuration_colours, experiment_order, no_data, prepared_runs, save
from report.quality import (
    HEADLINE_TAU,
    N_DESIGN,
    TAUS,
    add_targets,
    data_profile,
    gap_curve,
    has_quality,
    performance_profile,
)
from report.runs import experiment_label, order_configurations

__all__ = ["QUALITY_FIGURES", "fig_data_profiles", "fig_performance_profiles",
           "fig_convergence", "make_quality_figures"]

QUALITY_FIGURES = ("fig_data_profiles", "fig_performance_profile", "fig_convergence")
_STYLES = {1e-1: ":", 1e-2: "-", 1e-3: "--"}


def _runs(runs: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    df = prepared_runs(runs)
    df = df[df["experiment"].isin(["exp1", "exp2", "exp3", "exp4"])]
    return df, experiment_order(df)


def _row_of_panels(runs: pd.DataFrame, height: float):
    """Runs, experiments and a figure with one panel per experiment ("no data" notes
    already drawn when the runs have no reference optimum)."""
    df, exps = _runs(runs)
    ncols = max(len(exps), 1)
    fig = Figure(figsize=(max(7.0, 3.8 * ncols + 1.0), height), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False, sharey=True)[0]
    if not has_quality(df):
        for ax in axes:
            no_data(ax, "no reference optimum for these runs")
    return df, exps, fig, axes


def _log_grid(values: np.ndarray, n: int = 200) -> np.ndarray:
    v = values[np.isfinite(values) & (values > 0)]
    if not v.size:
        return np.logspace(-3, 0, n)
    lo, hi = v.min(), v.max()
    return np.logspace(np.log10(lo) - 0.1, np.log10(hi) + 0.1, n)


def fig_data_profiles(runs: pd.DataFrame, out_dir: str | Path, *,
                      name: str = "fig_data_profiles") -> list[Path]:
    """Moré-Wild data profiles: share of runs solved to tau (1e-1 dotted, 1e-2 solid,
    1e-3 dashed) against simplex gradients (top) and t_calc (bottom), per experiment."""
    df, exps = _runs(runs)
    ncols = max(len(exps), 1)
    fig = Figure(figsize=(max(7.5, 3.8 * ncols + 1.5), 7.0), layout="constrained")
    axes = fig.subplots(2, ncols, squeeze=False)
    if not has_quality(df):
        for ax in axes.ravel():
            no_data(ax, "no reference optimum for these runs")
        return save(fig, out_dir, name)
    df = add_targets(df, TAUS)
    colours = configuration_colours(df["configuration"].dropna())
    for j, exp in enumerate(exps):
        sub = df[df["experiment"] == exp]
        configs = order_configurations(sub["configuration"])
        for i, by in enumerate(("nfval", "time")):
            ax = axes[i, j]
            vals = np.concatenate([sub[f"{'ett' if by == 'nfval' else 'ttt'}_{t:.0e}"]
                                   .to_numpy(float) for t in TAUS])
            if by == "nfval":
                vals = vals / (N_DESIGN + 1)
            grid = _log_grid(vals)
            for c in configs:
                g = sub[sub["configuration"] == c]
                for tau in TAUS:
                    ax.step(grid, data_profile(g, tau, by, grid), where="post",
                            color=colours[c], linestyle=_STYLES[tau], linewidth=1.4,
                            label=c if tau == HEADLINE_TAU else None)
            ax.set_xscale("log")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(True, which="both", alpha=0.3)
            ax.set_xlabel("budget [simplex gradients = nFval / 8]" if by == "nfval"
                          else "budget [s of t_calc]", fontsize=8)
            if i == 0:
                ax.set_title(experiment_label(exp))
            if j == 0:
                ax.set_ylabel("share of runs solved to tau")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 5),
               fontsize=8, frameon=False)
    fig.suptitle("Data profiles: gap to F* <= tau (dotted 10 %, solid 1 %, dashed 0.1 %)\n"
                 "every run counts: a curve tops out at the success-at-tau rate",
                 fontsize=10)
    return save(fig, out_dir, name)


def fig_performance_profiles(runs: pd.DataFrame, out_dir: str | Path, *,
                             tau: float = HEADLINE_TAU,
                             name: str = "fig_performance_profile") -> list[Path]:
    """Dolan-Moré performance profiles of time-to-1 %, one panel per experiment."""
    df, exps, fig, axes = _row_of_panels(runs, 4.2)
    if not has_quality(df):
        return save(fig, out_dir, name)
    df = add_targets(df, (tau,))
    colours = configuration_colours(df["configuration"].dropna())
    alphas = np.logspace(0, 3, 300)
    for ax, exp in zip(axes, exps):
        sub = df[df["experiment"] == exp]
        configs = order_configurations(sub["configuration"])
        prof = performance_profile(sub, tau, configs, alphas)
        for c in configs:
            if c in prof:
                ax.step(alphas, prof[c], where="post", color=colours[c], linewidth=1.5,
                        label=f"{c} ({100 * prof[c][-1]:.0f} % by 1000x)")
        ax.set_xscale("log")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(experiment_label(exp))
        ax.set_xlabel("alpha: time-to-1 % within alpha x the fastest", fontsize=8)
        ax.legend(fontsize=7, loc="lower right")
    axes[0].set_ylabel("share of starts")
    fig.suptitle("Performance profiles (Dolan-Moré) of time to within 1 % of F*\n"
                 "height at alpha = 1: share of starts on which a configuration is fastest",
                 fontsize=10)
    return save(fig, out_dir, name)


def fig_convergence(runs: pd.DataFrame, out_dir: str | Path, *,
                    name: str = "fig_convergence") -> list[Path]:
    """Best feasible gap against elapsed time: median (line) and quartile band per
    configuration, one panel per experiment (a run counts as +inf before its first
    feasible point, so the median appears once half of the runs are feasible)."""
    df, exps, fig, axes = _row_of_panels(runs, 4.4)
    if not has_quality(df):
        return save(fig, out_dir, name)
    colours = configuration_colours(df["configuration"].dropna())
    floor = 1e-7
    for ax, exp in zip(axes, exps):
        sub = df[df["experiment"] == exp]
        times = np.concatenate([np.asarray(t, float) for t in sub.get("trace.time", [])
                                if isinstance(t, (list, np.ndarray)) and len(t)] or [[1e-3]])
        grid = _log_grid(np.r_[times, sub["t_calc"].to_numpy(float)])
        drawn = False
        for c in order_configurations(sub["configuration"]):
            g = sub[sub["configuration"] == c]
            curves = np.maximum(gap_curve(g, grid), floor)
            drawn |= bool(np.isfinite(curves).any())
            q25, q50, q75 = np.quantile(curves, [0.25, 0.5, 0.75], axis=0,
                                        method="inverted_cdf")
            ax.plot(grid, np.where(np.isfinite(q50), q50, np.nan), color=colours[c],
                    linewidth=1.5, label=c)
            ax.fill_between(grid, np.where(np.isfinite(q25), q25, np.nan),
                            np.where(np.isfinite(q75), q75, np.nan), color=colours[c],
                            alpha=0.15, linewidth=0)
        ax.axhline(HEADLINE_TAU, color="k", linestyle="--", linewidth=0.9)
        ax.text(grid[0], HEADLINE_TAU * 1.15, "1 %", fontsize=7)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(grid[0], grid[-1])
        if not drawn:  # no run reached a feasible point: an empty panel, not a crash
            ax.set_ylim(floor, 10.0)
            ax.text(0.5, 0.5, "no feasible run", transform=ax.transAxes, ha="center")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(experiment_label(exp))
        ax.set_xlabel("elapsed time [s]", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_ylabel(f"best feasible gap (F - F*) / |F*| (floor {floor:g})")
    fig.suptitle("Convergence: median best feasible gap\nand interquartile band", fontsize=10)
    return save(fig, out_dir, name)


def make_quality_figures(runs: pd.DataFrame, out_dir: str | Path) -> list[Path]:
    """The three quality figures (:data:`QUALITY_FIGURES`)."""
    return (fig_data_profiles(runs, out_dir) + fig_performance_profiles(runs, out_dir)
            + fig_convergence(runs, out_dir))
