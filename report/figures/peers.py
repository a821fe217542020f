"""The figure of the peers page: per experiment, each row's median fuel gap against its
median planning time, with the Pareto front; drawn on :class:`matplotlib.figure.Figure`
objects (no pyplot)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from idto_study.report.figures.palette import style

__all__ = ["fig_pareto"]


def fig_pareto(t: pd.DataFrame, out: Path) -> list[Path]:
    """One figure per experiment of :func:`report.stats.peers.peers_table` (PNG and PDF):
    median gap against median t_calc per row, marker size the success rate."""
    files = []
    for exp, g in t.groupby("experiment", sort=False):
        fig = Figure(figsize=(8, 5))
        ax = fig.subplots()
        g = g[np.isfinite(g["median_gap_pct"]) & (g["success"] > 0)]
        forms = sorted(g["formulation"].unique())
        for f in forms:
            s, look = g[g["formulation"] == f], style(f)  # the palette's, as in every figure
            ax.scatter(s["t_calc_median_s"], np.maximum(s["median_gap_pct"], 1e-5),
                       s=20 + 80 * s["success_pct"] / 100, color=look.colour, marker=look.marker,
                       label=f, alpha=.85)
            for k, (_, r) in enumerate(s.iterrows()):
                ax.annotate(r["row"], (r["t_calc_median_s"], max(r["median_gap_pct"], 1e-5)),
                            fontsize=7, xytext=(4, 4 + 9 * (k % 3)), textcoords="offset points")
        front = g.sort_values("t_calc_median_s")
        best, pts = math.inf, []
        for _, r in front.iterrows():
            if r["median_gap_pct"] < best:
                best = r["median_gap_pct"]
                pts.append((r["t_calc_median_s"], max(best, 1e-5)))
        if pts:
            ax.step(*zip(*pts), where="post", color="#555", lw=1, ls="--", label="Pareto front")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("median t_calc [s]")
        ax.set_ylabel("median fuel gap to the any-formulation best [%] (floored at 1e-5)")
        ax.set_title(f"{exp}: fuel gap against planning time (marker size: success rate)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        png = out / f"fig_pareto_{exp}.png"
        fig.savefig(png, dpi=130)
        fig.savefig(png.with_suffix(".pdf"))
        files += [png, png.with_suffix(".pdf")]
    return files
