"""The figure of each factor of an ablation screen: success (Wilson interval) at the base and
each level and the paired t_calc ratio, coloured by level
(:func:`report.figures.palette.level_colour`); on :class:`matplotlib.figure.Figure` objects."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from idto_study.report.figures import palette

__all__ = ["factor_figure"]


def factor_figure(t: pd.DataFrame, factor: str, out_dir: Path) -> list[Path]:
    """Success (Wilson interval) at the base and each level, and the paired t_calc
    ratio, per configuration and context (on the x axis). Colour and marker mark the
    level (:func:`report.figures.palette.level_colour`), not the configuration; [] when no cell
    has a number."""
    groups = list(t.groupby(["configuration", "context"], sort=True))
    levels = ["base"] + list(dict.fromkeys(t["level"]))
    cells = np.r_[t["success_base_pct"].to_numpy(float), t["success_pct"].to_numpy(float),
                  t["t_calc_ratio"].to_numpy(float)]
    if not groups or not np.isfinite(cells).any():
        return []  # no picture of empty panels
    fig = Figure(figsize=(max(10.0, 1.1 * len(groups) + 6.0), 4.0),
                 layout="constrained")  # no pyplot: no global state
    ax1, ax2 = fig.subplots(1, 2)
    width = 0.8 / len(levels)
    for li, lv in enumerate(levels):
        c, m = palette.level_colour(li), palette.level_marker(li)
        dx = -0.4 + width * (li + 0.5)
        xs, ys, los, his, xr, ratio, rlo, rhi = [], [], [], [], [], [], [], []
        for gi, (_, g) in enumerate(groups):
            if li == 0:  # the base point: its rate, once per group
                xs.append(gi + dx)
                ys.append(g.iloc[0]["success_base_pct"])
                los.append(np.nan)
                his.append(np.nan)
                continue
            for r in g[g["level"] == lv].itertuples(index=False):
                xs.append(gi + dx)
                ys.append(r.success_pct)
                los.append(r.success_pct - r.success_lo)
                his.append(r.success_hi - r.success_pct)
                xr.append(gi + dx)
                ratio.append(r.t_calc_ratio)
                rlo.append(r.t_calc_ratio - r.t_calc_ratio_lo)
                rhi.append(r.t_calc_ratio_hi - r.t_calc_ratio)
        label = "base point" if li == 0 else f"{factor} = {lv}"
        ax1.errorbar(xs, ys, yerr=[np.nan_to_num(los), np.nan_to_num(his)], fmt=m,
                     color=c, label=label, capsize=3, linestyle="none")
        if xr:
            ax2.errorbar(xr, ratio, yerr=[np.nan_to_num(rlo), np.nan_to_num(rhi)], fmt=m,
                         color=c, capsize=3, linestyle="none")
    names = [f"{conf}{' ' + ctx if ctx else ''}" for (conf, ctx), _ in groups]
    for ax in (ax1, ax2):
        ax.set_xticks(range(len(groups)), names, rotation=20, ha="right", fontsize=8)
        ax.grid(alpha=0.3)
    ax1.set_ylabel("success [%] (Wilson 95 % CI)")
    ax1.set_ylim(-3, 103)
    ax2.axhline(1.0, color="0.5", lw=1)
    ax2.set_yscale("log")
    ax2.set_ylabel("t_calc / base t_calc [-] (paired, 95 % CI)")
    fig.legend(loc="outside right upper", fontsize=8, frameon=False, title="level")
    fig.suptitle(f"factor {factor}")
    stem = "factor_" + "".join(ch if ch.isalnum() else "_" for ch in factor)
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=110)
    return paths
