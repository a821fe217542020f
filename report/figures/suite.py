"""The suite page's figures (matplotlib ``Figure`` objects, no pyplot): runtime
distributions and data profiles over every (scenario, start) pair, claims against the
scenarios' features, and the scenarios as small multiples with their best paths."""
from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from idto_study.report.figures.palette import style

__all__ = ["fig_ecdf", "fig_features", "fig_scenarios"]


def _save(fig: Figure, out: Path, name: str) -> list[Path]:
    fig.tight_layout()
    png = out / f"{name}.png"
    fig.savefig(png, dpi=120)
    fig.savefig(png.with_suffix(".pdf"))
    return [png, png.with_suffix(".pdf")]


def fig_ecdf(pairs: pd.DataFrame, out: Path) -> list[Path]:
    """Two panels from ``pairs`` (one row per run: ``label``, ``hit``, ``t_calc``,
    ``nfval``): the share of (scenario, start) pairs each configuration solved to 1 % of
    the best known within a time (left: the runtime distribution) and within a number of
    evaluations (right: the data profile); a pair it did not solve counts as never."""
    fig = Figure(figsize=(11, 4.5))
    axes = fig.subplots(1, 2)
    for label, g in pairs.groupby("label", sort=False):
        # a peer row ("bspline-10/snopt+pad") takes its formulation's look
        look = style(label.split("-")[0] if "/" in label else label)
        for ax, col in zip(axes, ("t_calc", "nfval")):
            v = np.sort(pd.to_numeric(g.loc[g["hit"], col], errors="coerce").dropna().to_numpy())
            if not len(v):
                continue
            y = np.arange(1, len(v) + 1) / len(g)
            ax.step(np.r_[v[0], v], np.r_[0.0, y], where="post", color=look.colour,
                    ls=look.linestyle, label=f"{label} ({100 * y[-1]:.0f} %)")
    for ax, what in zip(axes, ("t_calc [s]", "function evaluations (nFval)")):
        ax.set_xscale("log")
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(what)
        ax.grid(alpha=.3)
    axes[0].set_ylabel("share of (scenario, start) pairs within 1 % of the best known")
    axes[0].set_title("runtime distribution (ECDF)")
    axes[1].set_title("data profile")
    axes[0].legend(fontsize=7, loc="upper left")
    return _save(fig, out, "fig_ecdf")


_BINS = {"spheres": ("number of spheres", None),
         "blocked": ("straight route blocked", None),
         "turn_bin": ("turn angle [deg]", None),
         "dist_bin": ("route length [m]", None)}


def fig_features(table: pd.DataFrame, features: pd.DataFrame, claims: Sequence[str],
                 out: Path) -> list[Path]:
    """For each claim in ``claims`` (those failing somewhere), the share of generated
    scenarios where it holds by feature: number of spheres, route blocked or not, turn
    angle, route length; bar labels give the scenarios judged."""
    if not claims:
        return []
    d = table.merge(features, on="scenario")
    d = d[~d["paper"]]
    d["turn_bin"] = pd.cut(d["turn_deg"], [0, 15, 30, 45, 90], right=False).astype(str)
    d["dist_bin"] = pd.cut(d["distance"], [100, 150, 250, 350], right=False).astype(str)
    fig = Figure(figsize=(13, 2.3 * len(claims) + 0.6))
    axes = np.atleast_2d(fig.subplots(len(claims), len(_BINS), squeeze=False))
    for i, claim in enumerate(claims):
        for j, (col, (label, _)) in enumerate(_BINS.items()):
            ax = axes[i, j]
            g = d[d[claim].notna()].groupby(col)[claim]
            share = g.apply(lambda s: float(np.mean([bool(v) for v in s])))
            n = g.size()
            xs = [str(k) for k in share.index]
            ax.bar(xs, share.to_numpy(), color="#4c72b0")
            for x, s, k in zip(xs, share.to_numpy(), n.to_numpy()):
                ax.annotate(f"n={k}", (x, s), ha="center", fontsize=7, xytext=(0, 2),
                            textcoords="offset points")
            ax.set_ylim(0, 1.15)
            if j == 0:
                ax.set_ylabel(f"{claim}\nshare holding", fontsize=8)
            if i == len(claims) - 1:
                ax.set_xlabel(label)
            ax.tick_params(labelsize=7)
    fig.suptitle("Where a claim fails: the share of generated scenarios where it holds, "
                 "by feature", fontsize=10)
    return _save(fig, out, "fig_features")


def fig_scenarios(scenarios: Sequence[tuple[str, object, np.ndarray | None, str]],
                  out: Path) -> list[Path]:
    """Each scenario from above (east right, north up): its spheres (grey, the twin's
    sphere red), start and goal, and its best-known path; ``scenarios`` holds
    (name, Scenario, path (N, 3) or None, caption)."""
    n = len(scenarios)
    cols = 6
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(2.2 * cols, 2.3 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, (name, scen, path, caption) in zip(axes.flat, scenarios):
        for k, sph in enumerate(scen.spheres):
            twin = name.endswith("(twin)") and k == len(scen.spheres) - 1
            ax.add_patch(Circle((sph.centre[1], sph.centre[0]), sph.radius,
                                color="#d62728" if twin else "#999", alpha=.5 if twin else .6))
        if path is not None:
            ax.plot(path[:, 1], path[:, 0], color="#1f77b4", lw=1.2)
        ax.plot(*scen.start[1::-1], "k^", ms=4)
        ax.plot(*scen.end[1::-1], "ks", ms=4)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{name}\n{caption}", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.suptitle("The suite's scenarios from above (east right, north up) with each one's "
                 "best-known path", fontsize=10)
    return _save(fig, out, "fig_scenarios")
