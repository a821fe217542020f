"""The figures of the mission page, drawn on :class:`matplotlib.figure.Figure` objects (no
pyplot, no change of the backend): success per entry with the floor and the ceiling as
bands, success against sensing range, the threat split, and the hidden-sphere mission's
flown paths and time histories. Colours from :mod:`report.figures.palette`."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from idto_study.formulations.problem import Problem
from idto_study.report.figures import palette
from idto_study.report.figures.canvas import (
    configuration_colours,
    equal_3d,
    legend_outside,
    save,
    sphere_wire,
)
from idto_study.report.stats.mission import Analysis, Rate
from idto_study.report.stats.numbers import sig3
from idto_study.report.stores.flights import (
    BASELINES,
    CEILING,
    FLOOR,
    HIDDEN,
    hidden_flights,
    mission_spheres,
)

__all__ = ["fig_mission_success", "fig_mission_sweep", "fig_mission_threat", "fig_hidden_paths",
           "fig_hidden_histories"]


_FLOOR_BAND, _CEILING_BAND = palette.LEVEL_COLOURS[1], palette.LEVEL_COLOURS[2]


_ON_ROUTE, _OFF_ROUTE = palette.HIDDEN_SPHERE, palette.LEVEL_COLOURS[0]


# --------------------------------------------------------------------------- figures
def _style(entry: str, colours: Mapping[str, str]) -> tuple[str, str]:
    """(colour, marker): a configuration's colour as drawn, a baseline's palette grey."""
    return colours.get(entry, palette.colour(entry)), palette.style(entry).marker


def _yerr(rates: Sequence[Rate]) -> np.ndarray:
    """Asymmetric error bars (0 where an interval is missing)."""
    lo = [r.value - r.lo if not math.isnan(r.lo) else 0.0 for r in rates]
    hi = [r.hi - r.value if not math.isnan(r.hi) else 0.0 for r in rates]
    return np.array([lo, hi])


def _legend_below(fig: Any, ax: Any) -> None:
    """One legend under the panel (a title and a legend on the right would collide)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(3, len(handles)),
                   fontsize=8, frameon=False)


def _band(ax: Any, r: Rate, colour: str, label: str) -> None:
    if math.isnan(r.value):
        return
    if not math.isnan(r.lo):
        ax.axhspan(r.lo, r.hi, color=colour, alpha=0.15, lw=0)
    ax.axhline(r.value, color=colour, ls="--", lw=1.2, label=f"{label} {r.text()}")


def fig_mission_success(a: Analysis, out: Path) -> list[Path]:
    """Success over all and over winnable cases per entry with their intervals, the floor
    and the ceiling as horizontal bands; [] without flights."""
    entries = [e for e in a.entries if e in a.success]
    if not entries:
        return []
    panels = [("all", "all cases")] + ([("winnable", "winnable cases")]
                                       if a.winnable is not None else [])
    fig = Figure(figsize=(1.0 + 4.2 * len(panels) + 0.45 * len(entries), 4.4),
                    layout="constrained")
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)
    colours = configuration_colours(a.configurations)
    x = np.arange(len(entries))
    for ax, (which, title) in zip(axes[0], panels):
        for name, colour, label in ((FLOOR, _FLOOR_BAND, "floor"),
                                    (CEILING, _CEILING_BAND, "ceiling")):
            if name in a.success:
                _band(ax, a.success[name][which], colour, f"{label} ({name})")
        for i, e in enumerate(entries):
            r = a.success[e][which]
            c, m = _style(e, colours)
            ax.errorbar([x[i]], [r.value], yerr=_yerr([r]), color=c, marker=m, ms=7,
                        capsize=4, lw=1.5, ls="none")
        n_conf = sum(e not in BASELINES for e in entries)
        if 0 < n_conf < len(entries):  # configurations left, baselines right
            ax.axvline(n_conf - 0.5, color="0.7", lw=0.8)
        ax.set_xticks(x, entries, rotation=35, ha="right")
        ax.set_title(f"Success over {title}", fontsize=10)
        ax.set_ylim(-3, 103)
        ax.grid(axis="y", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower left", frameon=False)
    axes[0, 0].set_ylabel("Mission success [%]")
    fig.suptitle("Base flights, 95 % bootstrap intervals over missions; floor and ceiling "
                 "as bands", fontsize=10)
    files = save(fig, out, "mission_success")
    return files


def fig_mission_sweep(a: Analysis, out: Path) -> list[Path]:
    """Success against sensing range per sweep entry, the base range marked; [] without
    sweep flights."""
    if not a.sweep_rates:
        return []
    fig = Figure(figsize=(7.5, 4.4), layout="constrained")
    ax = fig.subplots()
    colours = configuration_colours([e for e in a.sweep_rates if e not in BASELINES])
    n = len(a.sweep_rates)
    for k, (e, by) in enumerate(a.sweep_rates.items()):
        ranges = np.array(list(by), float)
        rates = [rt for rt, _ in by.values()]
        c, m = _style(e, colours)
        dx = (k - (n - 1) / 2) * 1.5  # a small offset: overlapping error bars stay readable
        ax.errorbar(ranges + dx, [r.value for r in rates], yerr=_yerr(rates), color=c,
                    marker=m, capsize=4, lw=1.5, label=e)
    if not math.isnan(a.base_range):
        ax.axvline(a.base_range, color="0.3", ls=":", lw=1.0,
                   label=f"base range {sig3(a.base_range)} m")
    ax.set_xlabel("Sensing range [m]")
    ax.set_ylabel("Mission success, all cases [%]")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    _legend_below(fig, ax)
    fig.suptitle("Success against sensing range (95 % bootstrap intervals over missions)",
                 fontsize=10)
    files = save(fig, out, "mission_sweep")
    return files


def fig_mission_threat(a: Analysis, out: Path) -> list[Path]:
    """Grouped bars: on-route and off-route success per entry with their intervals; []
    without a threat split."""
    entries = [e for e in a.entries if e in a.threat]
    if not entries:
        return []
    fig = Figure(figsize=(2.5 + 0.9 * len(entries), 4.4), layout="constrained")
    ax = fig.subplots()
    x, w = np.arange(len(entries)), 0.38
    for side, dx, colour, label in (("on", -w / 2, _ON_ROUTE, "on the pre-flight route"),
                                    ("off", w / 2, _OFF_ROUTE, "off the route")):
        rates = [a.threat[e][side] for e in entries]
        heights = [0.0 if math.isnan(r.value) else r.value for r in rates]
        ax.bar(x + dx, heights, w, color=colour, alpha=0.85, label=f"hidden sphere {label}")
        ax.errorbar(x + dx, heights, yerr=_yerr(rates), color="k", capsize=3, lw=1, ls="none")
        for xi, r in zip(x + dx, rates):
            ax.text(xi, 1.5, f"n={r.n}", ha="center", va="bottom", fontsize=7, color="w"
                    if r.value > 8 else "k")
    ax.set_xticks(x, entries, rotation=35, ha="right")
    ax.set_ylabel("Mission success [%]")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    _legend_below(fig, ax)
    src = "no-replan flights" if a.route_source == FLOOR else "generator's labels"
    fig.suptitle(f"Threat split (routes from the {src}; 95 % bootstrap intervals)",
                 fontsize=10)
    files = save(fig, out, "mission_threat")
    return files


def fig_hidden_paths(recs: Sequence[dict[str, Any]], docs: dict[str, dict[str, Any]],
                     configurations: Sequence[str], out: Path) -> list[Path]:
    """3D: the flown path of each entry on the hidden-sphere mission (wind 0), against the
    plans it flew (each from its takeover to the next), one panel per entry in its
    :mod:`report.figures.palette` colour; [] when no flight logged a path."""
    flights = hidden_flights(recs, "path")
    if not flights:
        return []
    names = [c for c in configurations if c in flights] + [c for c in flights
                                                          if c not in configurations]
    cols = min(3, max(1, len(names)))
    rows = int(np.ceil(len(names) / cols)) or 1
    fig = Figure(figsize=(5.2 * cols + 1.8, 4.6 * rows), layout="constrained")
    for i, c in enumerate(names):
        r = flights[c]
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        known, hidden = mission_spheres(docs.get(r["key"], {}))
        for s in known:
            sphere_wire(ax, s["centre"], s["radius"])
        for s in hidden:
            sphere_wire(ax, s["centre"], s["radius"], colour=palette.HIDDEN_SPHERE)
        plans = r.get("plans", [])
        for k, p in enumerate(plans):
            t_next = plans[k + 1]["takeover"] if k + 1 < len(plans) else np.inf
            t, pr = np.array(p["nodes"]["t"]), np.array(p["nodes"]["r"])
            sel = t <= t_next + 1e-9
            ax.plot(pr[sel, 1], pr[sel, 0], -pr[sel, 2], color="0.55", lw=0.8, ls="--",
                    label="planned (in force)" if k == 0 else None)
        path = np.array(r["path"]["r"])
        ax.plot(path[:, 1], path[:, 0], -path[:, 2], color=palette.colour(c), lw=1.8,
                label=f"{c} (flown)")
        ax.set_title(f"{c}: {'success' if r.get('success') else 'failed'}, "
                     f"{r.get('on_time', 0)}/{r.get('n_replans', 0)} on time", fontsize=9)
        ax.set_xlabel("East [m]")
        ax.set_ylabel("North [m]")
        ax.set_zlabel("Altitude [m]")
        pts = np.vstack([path[:, [1, 0, 2]] * [1, 1, -1]] + [
            np.array([[s["centre"][1], s["centre"][0], -s["centre"][2]]]) for s in known + hidden])
        equal_3d(ax, pts)
    legend_outside(fig, [h for ax in fig.axes for h in ax.get_legend_handles_labels()[0]])
    fig.suptitle(f"{HIDDEN} (wind 0): flown (solid), plans in force (dashed), hidden sphere red")
    files = save(fig, out, "mission_paths")
    return files


def fig_hidden_histories(recs: Sequence[dict[str, Any]], configurations: Sequence[str],
                         problem: Problem, out: Path) -> list[Path]:
    """T, V (airspeed), M and the pitch term flown on the hidden-sphere mission (wind 0),
    with limits; entries beyond :data:`report.figures.palette.MAX_CURVES` are greyed. [] when no
    flight logged its history."""
    lim, ac = problem.limits, problem.aircraft
    panels = [("T", "Thrust T [N]", (lim.thrust_min, lim.thrust_max)),
              ("V", "Airspeed V [m/s]", (ac.v_stall, lim.speed_max)),
              ("M", "Load factor M [g]", (lim.load_min, lim.load_max)),
              ("s", "Pitch term s = sin(pitch) [-]", (-lim.pitch_sin_max, lim.pitch_sin_max))]
    flights = hidden_flights(recs, "history")
    if not flights:
        return []
    names = [c for c in configurations if c in flights] + [c for c in flights
                                                          if c not in configurations]
    fig = Figure(figsize=(12.5, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    colours = configuration_colours(names)
    for ax, (name, label, (lo, hi)) in zip(axes.ravel(), panels):
        for c in names:
            h = flights[c]["history"]
            grey = colours[c] == palette.GREY
            ax.plot(h["t"], h[name], color=colours[c], lw=0.7 if grey else 1.0,
                    zorder=1 if grey else 2, label=palette.GREY_LABEL if grey else c)
        for v in (lo, hi):
            ax.axhline(v, color="k", ls=":", lw=0.9)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("Mission time [s]")
    legend_outside(fig, axes[0, 0].get_legend_handles_labels()[0])
    fig.suptitle(f"{HIDDEN} (wind 0): flown time histories against their limits (dotted)")
    files = save(fig, out, "mission_histories")
    return files
