"""One fixed, colour-blind-safe style per configuration, for every figure and report.

Colours are the Okabe-Ito set, extended with Paul Tol's muted set (and one of his
vibrant colours) for the longer lists of the backends studies. The known configurations
have fixed styles (the paper's three get the three most distinct colours); any other
name gets a style from a stable hash of the name (``zlib.crc32``, not ``hash()``, which
is salted per process), so a configuration looks the same in every figure and run.
Panels with more than :data:`MAX_CURVES` configurations colour a fixed few
(:func:`highlight`) and draw the rest in :data:`GREY`.
"""
from __future__ import annotations

import zlib
from collections.abc import Iterable
from dataclasses import dataclass

from matplotlib.colors import to_rgb

__all__ = ["Style", "style", "colour", "rgb", "PAPER_THREE", "GREY", "GREY_LABEL", "HIDDEN_SPHERE",
           "MAX_CURVES", "PRIORITY", "highlight", "COLOURS", "MARKERS", "LINESTYLES",
           "LEVEL_BASE", "LEVEL_COLOURS", "level_colour", "level_marker"]

#: Okabe-Ito, then Paul Tol's muted set and his vibrant magenta (no greys: grey means
#: "de-emphasised", no pale yellow/sand first: they vanish on white).
COLOURS: tuple[str, ...] = (
    "#0072B2", "#D55E00", "#009E73", "#000000", "#56B4E9", "#E69F00", "#CC79A7",
    "#332288", "#882255", "#44AA99", "#999933", "#CC6677", "#117733", "#AA4499",
    "#88CCEE", "#EE3377", "#DDCC77", "#F0E442",
)
#: Two marker sets: filled shapes first, then the rest (used for hashed names).
MARKERS: tuple[str, ...] = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "p", "h", "*",
                            "d", "H", "8")
LINESTYLES: tuple[str, ...] = ("-", "--", "-.", ":")

#: The paper's configurations (Hybrid, DE, IP).
PAPER_THREE: tuple[str, str, str] = ("paper-hybrid", "paper-de", "paper-ip")
#: De-emphasised curves (Paul Tol's pale grey is too light for thin lines).
GREY = "#BBBBBB"
#: The hidden sphere of a mission (Paul Tol's vibrant red: a warning, not a configuration).
HIDDEN_SPHERE = "#CC3311"
#: The one legend entry of the greyed curves.
GREY_LABEL = "others (grey)"
#: Coloured configurations per panel at most; the others are greyed.
MAX_CURVES = 6


@dataclass(frozen=True)
class Style:
    """How one configuration is drawn: a colour (hex), a marker and a line style."""

    colour: str
    marker: str
    linestyle: str


def _s(colour: str, marker: str, linestyle: str = "-") -> Style:
    return Style(colour, marker, linestyle)


# Every known name has its own colour (18 names, 18 colours, and the 3 baselines' greys),
# so no two ever share one.
_KNOWN: dict[str, Style] = {
    "paper-hybrid": _s("#0072B2", "o"),
    "paper-de": _s("#D55E00", "s"),
    "paper-ip": _s("#009E73", "^"),
    "realtime": _s("#000000", "D"),
    "fast-hybrid": _s("#56B4E9", "o", "--"),
    "fast-ip": _s("#E69F00", "^", "--"),
    "converged-hybrid": _s("#CC79A7", "o", "-."),
    "converged-ip": _s("#332288", "^", "-."),
    "ipopt": _s("#882255", "v"),
    "snopt": _s("#44AA99", "P"),
    "nlopt-slsqp": _s("#999933", "X"),
    "nlopt-mma": _s("#CC6677", "<"),
    "nlopt-ccsaq": _s("#117733", ">"),
    "nlopt-cobyla": _s("#AA4499", "p"),
    "nlopt-auglag": _s("#88CCEE", "h", "--"),
    "nlopt-isres": _s("#EE3377", "*"),
    "scipy-slsqp": _s("#DDCC77", "d", "--"),
    "scipy-trust-constr": _s("#F0E442", "H", "--"),
    # the mission study's baselines frame the configurations: three greys, all darker
    # than GREY (the de-emphasised curves), dotted
    "omniscient": _s("#333333", "*", ":"),
    "oracle": _s("#5E5E5E", "X", ":"),
    "no-replan": _s("#8A8A8A", "v", ":"),
}

#: Which configurations keep their colour first when a panel has too many.
PRIORITY: tuple[str, ...] = (
    *PAPER_THREE, "realtime", "converged-ip", "converged-hybrid", "fast-ip", "fast-hybrid",
    "ipopt", "snopt", "nlopt-slsqp", "scipy-slsqp", "nlopt-mma", "nlopt-ccsaq",
    "nlopt-auglag", "nlopt-cobyla", "nlopt-isres", "scipy-trust-constr",
)


def style(name: str) -> Style:
    """The style of configuration ``name``: fixed for the known names, else from the
    name's CRC-32 (the same in every process).

    Parameters
    ----------
    name : str
        A configuration (or backend) name.

    Returns
    -------
    Style
    """
    if name in _KNOWN:
        return _KNOWN[name]
    h = zlib.crc32(str(name).encode("utf-8"))
    return Style(COLOURS[h % len(COLOURS)], MARKERS[(h // len(COLOURS)) % len(MARKERS)],
                 LINESTYLES[(h // (len(COLOURS) * len(MARKERS))) % len(LINESTYLES)])


def colour(name: str) -> str:
    """The colour (hex string) of configuration ``name``; see :func:`style`."""
    return style(name).colour


def rgb(name: str) -> tuple[float, float, float]:
    """The colour of configuration ``name`` as RGB floats in [0, 1] (for Meshcat)."""
    r, g, b = to_rgb(colour(name))
    return (r, g, b)


def highlight(names: Iterable[str]) -> tuple[list[str], list[str]]:
    """Split the configurations of a panel into (coloured, greyed).

    With at most :data:`MAX_CURVES` names all are coloured. With more, the paper's three
    and ``realtime`` stay coloured, then the others in :data:`PRIORITY` order (unknown
    names last, by name) up to :data:`MAX_CURVES`; the rest are greyed.

    Parameters
    ----------
    names : iterable of str
        The configurations (duplicates are dropped).

    Returns
    -------
    (list of str, list of str)
        Coloured and greyed names, each in the order given.
    """
    unique = list(dict.fromkeys(str(n) for n in names))
    if len(unique) <= MAX_CURVES:
        return unique, []
    rank = {n: i for i, n in enumerate(PRIORITY)}
    keep = set(sorted(unique, key=lambda n: (rank.get(n, len(PRIORITY)), n))[:MAX_CURVES])
    return [n for n in unique if n in keep], [n for n in unique if n not in keep]


# --------------------------------------------------------------------------- factor levels
#: The base point of a factor (ablation screens): dark, so that it reads as the reference.
LEVEL_BASE = "#444444"
#: Factor levels in their order (Paul Tol's bright set, without its grey).
LEVEL_COLOURS: tuple[str, ...] = ("#4477AA", "#EE6677", "#228833", "#CCBB44", "#66CCEE",
                                  "#AA3377")


def level_colour(index: int) -> str:
    """Colour of the ``index``-th level of a factor (0 = the base point)."""
    return LEVEL_BASE if index == 0 else LEVEL_COLOURS[(index - 1) % len(LEVEL_COLOURS)]


def level_marker(index: int) -> str:
    """Marker of the ``index``-th level (changes once the level colours repeat)."""
    return MARKERS[0 if index == 0 else 1 + (index - 1) // len(LEVEL_COLOURS) % (len(MARKERS) - 1)]
