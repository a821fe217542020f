"""Stored runs by name: ``EXPERIMENT/CONFIGURATION/START`` (as ``status`` and ``export`` show
them) instead of the store's key.

A run's key (:func:`runners.studies.study.task_key`) is exact but long
(``ablation=44136fa355b3|configuration=paper-ip|experiment=exp3|start=17|study=paper``);
its name, ``exp3/paper-ip/17``, is what a user reads in an export's ``experiment``,
``configuration`` and ``start_index`` columns. In a study with design points (an
ablation grid or a screen) one name covers one run per point: a fourth part picks one,
the point's label as ``status`` prints it (``exp1/paper-ip/3/n_nodes=100``) or its index
in the study's list of points (``exp1/paper-ip/3/1``, as ``idto-study list STUDY`` numbers
them).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable

from idto_study.formulations.suggest import did_you_mean

__all__ = ["RUN_NAME", "RunNameError", "key_parts", "resolve_run", "run_name"]

#: The grammar of a run name, for messages and help texts.
RUN_NAME = "EXPERIMENT/CONFIGURATION/START[/POINT]"


class RunNameError(ValueError):
    """A run name (or key) that names no stored run, or more than one: the message says
    which part is wrong and what would be right."""


def run_name(experiment: str, configuration: str, start: int, point: str = "") -> str:
    """``exp3/paper-ip/17`` (``/POINT`` added for a run at a design point)."""
    return f"{experiment}/{configuration}/{int(start)}" + (f"/{point}" if point else "")


def key_parts(key: str) -> dict[str, str]:
    """The named parts of a run key (``{"experiment": "exp3", ...}``); empty for a key of
    another form (a flight's ``entry/mission``)."""
    parts = {}
    for item in key.split("|"):
        name, sep, value = item.partition("=")
        if not sep:
            return {}
        parts[name] = value
    return parts


def _parse(text: str, keys: list[str]) -> tuple[str, str, int, str | None]:
    """(experiment, configuration, start, point or None) of a run name."""
    parts = text.split("/", 3)
    if len(parts) < 3 or not parts[2].strip().isdigit():
        # a flight's key (entry/mission) is its name: a typo there gets the closest keys
        raise RunNameError(f"{text!r}{did_you_mean(text, keys)}: not a stored key, nor a run "
                           f"name {RUN_NAME} -- fix: e.g. "
                           "exp3/paper-ip/17 (the experiment, configuration and start_index "
                           "columns of 'idto-study export'), or a key copied from its key column")
    exp = parts[0].strip()
    exp = f"exp{exp}" if exp.isdigit() else exp  # "3/paper-ip/17" as -e 3 reads
    return exp, parts[1].strip(), int(parts[2]), parts[3] if len(parts) == 4 else None


def resolve_run(text: str, keys: Iterable[str], point_of: Callable[[str], str],
                label_of: Callable[[str, int], str | None] | None = None) -> str:
    """The stored key that ``text`` names: a stored key itself, or a run name.

    Parameters
    ----------
    text : str
        A key, or ``EXPERIMENT/CONFIGURATION/START[/POINT]`` (the experiment may be given
        by its number).
    keys : iterable of str
        The store's keys.
    point_of : callable
        The design-point label of a stored key (read only for the runs the name matches).
    label_of : callable, optional
        ``(configuration, index) -> label`` of the study's design point of that index
        (None past the last one): a numeric ``POINT`` is an index.

    Returns
    -------
    str
        The key of the one run named.

    Raises
    ------
    RunNameError
        No stored run has that name, or several do (one per design point): the message
        names the part that matches nothing, with the closest stored names.
    """
    keys = list(keys)
    if text in keys:
        return text
    exp, conf, start, point = _parse(text, keys)
    runs = {k: p for k in keys if {"experiment", "configuration", "start"} <= (p := key_parts(k)).keys()}
    _check_part("", "experiment", exp, {p["experiment"] for p in runs.values()}, text)
    of_exp = {k: p for k, p in runs.items() if p["experiment"] == exp}
    _check_part(f" of {exp}", "configuration", conf, {p["configuration"] for p in of_exp.values()},
                text)
    of_conf = {k: p for k, p in of_exp.items() if p["configuration"] == conf}
    found = [k for k, p in of_conf.items() if p["start"] == str(start)]
    if not found:
        starts = sorted(int(p["start"]) for p in of_conf.values())
        raise RunNameError(f"{text!r}: start {start} of {exp}/{conf} is not stored (stored: "
                           f"{len(set(starts))} starts, {starts[0]}..{starts[-1]}) -- fix: give a "
                           "stored start, or run it first")
    labels = {k: point_of(k) for k in found} if len(found) > 1 or point else {}
    if point is not None and point.isdigit() and label_of is not None:
        label = label_of(conf, int(point))
        if label is None:
            raise RunNameError(f"{text!r}: the study has no design point {point} -- fix: give an "
                               "index as 'idto-study list STUDY' numbers the points, or the label")
        point = label
    if point is not None:
        _check_part(f" {exp}/{conf}/{start}", "design point", point, set(labels.values()), text)
        found = [k for k in found if labels[k] == point]
    if len(found) > 1:
        shown = sorted(labels[k] for k in found)
        raise RunNameError(f"{text!r}: names {len(found)} runs, one per design point -- fix: add "
                           f"the point, e.g. {run_name(exp, conf, start, shown[0])} (points: "
                           f"{shown[:4]}{' ...' if len(shown) > 4 else ''})")
    return found[0]


def _check_part(of: str, what: str, value: str, stored: set[str], text: str) -> None:
    """A name's part must be one the store holds; else the closest stored one."""
    if value in stored:
        return
    if not stored:
        raise RunNameError(f"{text!r}: the store holds no run of this study's kind -- fix: give "
                           "a key copied from 'idto-study export'")
    raise RunNameError(f"{text!r}: no stored run{of} has the {what} {value!r}"
                       f"{did_you_mean(value, stored)} -- fix: use one of {sorted(stored)}")
