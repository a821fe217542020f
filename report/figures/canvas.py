"""What every figure is drawn with: each configuration's colour as drawn (greyed beyond
:data:`report.figures.palette.MAX_CURVES`), the legend outside the panels, the "no data"
panel, spheres and equal 3D axes, and :func:`save` (PNG at :data:`DPI` and PDF). Figures
are :class:`matplotlib.figure.Figure` objects, never pyplot's global state."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.problem import ProblemFile
from idto_study.report.figures import palette
from idto_study.report.stores.runs import order_configurations

__all__ = ["DPI", "configuration_colours", "grey_handle", "legend_outside", "save", "no_data", "sphere_wire",
           "equal_3d", "DesignPaths"]


DPI = 150


# --------------------------------------------------------------------------- helpers
def configuration_colours(configurations: Sequence[str]) -> dict[str, str]:
    """Each configuration's colour, as drawn: :func:`report.figures.palette.colour`, or
    :data:`report.figures.palette.GREY` for those :func:`report.figures.palette.highlight` greys."""
    coloured, greyed = palette.highlight(order_configurations(configurations))
    return {**{c: palette.colour(c) for c in coloured}, **{c: palette.GREY for c in greyed}}


def grey_handle() -> Line2D:
    """The one legend entry of the greyed configurations."""
    return Line2D([], [], color=palette.GREY, linewidth=1.0, label=palette.GREY_LABEL)


def legend_outside(fig: Figure, handles: Sequence[Any], **kw: Any) -> None:
    """A figure legend right of the panels (constrained layout makes room for it)."""
    by_label = {h.get_label(): h for h in handles}  # one entry per label
    if by_label:
        fig.legend(list(by_label.values()), list(by_label), loc="outside right upper",
                   fontsize=kw.pop("fontsize", 8), frameon=False, **kw)


def save(fig: Figure, out_dir: str | Path, name: str) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    png, pdf = out_dir / f"{name}.png", out_dir / f"{name}.pdf"
    fig.savefig(png, dpi=DPI)
    fig.savefig(pdf)
    return [png, pdf]


def no_data(ax: Any, text: str = "no data") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes,
            fontsize=11, color="0.4")


# --------------------------------------------------------------------------- (a) Fig. 1
def sphere_wire(ax: Any, centre: Sequence[float], radius: float, colour: str = "0.45") -> None:
    u = np.linspace(0.0, 2.0 * np.pi, 25)
    v = np.linspace(0.0, np.pi, 13)
    n, e, d = centre
    xs = n + radius * np.outer(np.cos(u), np.sin(v))
    ys = e + radius * np.outer(np.sin(u), np.sin(v))
    zs = d + radius * np.outer(np.ones_like(u), np.cos(v))
    # plot axes: East (y), North (x), altitude (-z)
    ax.plot_surface(ys, xs, -zs, color=colour, alpha=0.18, linewidth=0, shade=False)
    ax.plot_wireframe(ys, xs, -zs, color=colour, linewidth=0.4, alpha=0.7)


def equal_3d(ax: Any, points: np.ndarray) -> None:
    """Equal scaling on all three axes: limits = data ranges, box aspect = their sizes."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = hi - lo
    pad = 0.04 * max(float(span.max()), 1.0)
    lo, hi = lo - pad, hi + pad
    span = np.maximum(hi - lo, 1e-6)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    # very flat boxes are unreadable: keep each side at least 15 % of the largest
    aspect = np.maximum(span, 0.15 * span.max())
    ax.set_box_aspect(tuple(aspect))


class DesignPaths:
    """TrajectoryModel per scenario of the study's problem file, built lazily.

    Drawing only: a stored design is turned back into its path; no figure re-computes a
    metric (those are read from the logged records).
    """

    def __init__(self, problem_file: ProblemFile) -> None:
        self.problem_file = problem_file
        self._models: dict[str, Any] = {}

    def problem(self, scenario: str) -> Any:
        return self.problem_file.problem(scenario)

    def model(self, scenario: str) -> Any:
        if scenario not in self._models:
            self._models[scenario] = TrajectoryModel(self.problem(scenario))
        return self._models[scenario]

    def trajectory(self, scenario: str, x: Any) -> Any | None:
        try:
            xa = np.asarray(x, float).ravel()
            if xa.size != 7 or not np.all(np.isfinite(xa)):
                return None
            return self.model(scenario).trajectory(xa)
        except Exception:  # noqa: BLE001 - a bad design is skipped, not fatal
            return None
