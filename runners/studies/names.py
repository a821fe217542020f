"""The names and sizes a user may give a study: one rule for every name, one bound on
every study's task count (checked when a file is loaded, before anything is built).

Pure Python on purpose: the study files' readers import it, and a reader must load in
milliseconds (no numpy, scipy or pydrake behind a name check).
"""
from __future__ import annotations

import re
from typing import Any

from idto_study.formulations.fields import fail

__all__ = ["MAX_STARTS", "MAX_TASKS", "MAX_NAME", "NAME_FIX", "check_name", "check_task_count"]

#: Largest LHS size (the design of 100,000 starts is already 5.6 MB of starts).
MAX_STARTS = 100_000
#: Most tasks (runs, flights or solves) one study file may plan. The largest packaged
#: study plans a few thousand; a planned task holds about 1 KB in memory (measured:
#: 100,000 runs take 110 MB), so a million is about a gigabyte, the most a shared
#: machine should give a task list. A product of fields past it (10,000 configurations
#: x 100,000 starts) is refused when the file is loaded, before any list is built.
MAX_TASKS = 1_000_000

#: Longest name a user may give (a results folder, a run-key part, a report label).
MAX_NAME = 100
#: The one rule for every name a user gives (study, experiment, configuration, preset and
#: scenario names): it names a results folder, is a part of a run key
#: (``field=value|field=value``) or a mission/peer key (``entry/mission``), a Markdown
#: table cell and an HTML label, so only characters safe in all of them.
_NAME = re.compile(rf"[A-Za-z0-9][A-Za-z0-9._-]{{0,{MAX_NAME - 1}}}")
NAME_FIX = (f"use letters, digits, '.', '_' or '-', starting with a letter or digit, at most "
            f"{MAX_NAME} characters (e.g. 'paper-ip', 'exp1')")
#: What each refused character would break, in the order they are reported.
_BREAKS = (
    ("|", "'|' would split its run key and a Markdown table row"),
    ("=", "'=' would split its run key (field=value)"),
    ("/", "'/' would make it a path"),
    ("\\", "'\\' would make it a path"),
    ("..", "'..' reads as the parent folder in a path"),
    ("<", "'<' would break the HTML report"),
    (">", "'>' would break the HTML report"),
    ("&", "'&' would break the HTML report"),
    ('"', "'\"' would break the HTML report"),
    ("'", "\"'\" would break the HTML report"),
)


def _name_fault(value: str) -> str:
    """Why ``value`` breaks :data:`_NAME` (it does not match it)."""
    if not value:
        return "it is empty"
    if len(value) > MAX_NAME:
        return f"it has {len(value)} characters, more than {MAX_NAME}"
    for chars, why in _BREAKS:
        if chars in value:
            return why
    if not re.fullmatch(r"[A-Za-z0-9]", value[0]):
        return f"it starts with {value[0]!r}"
    bad = next(c for c in value if not re.fullmatch(r"[A-Za-z0-9._-]", c))
    return f"{bad!r} is not allowed"


def check_name(value: Any, where: str, field: str) -> str:
    """A name a user gives, checked by the one rule of the project's names.

    Parameters
    ----------
    value : Any
        The name as found in the file.
    where : str
        The file (named in the error).
    field : str
        The dotted field the name is given in (named in the error).

    Returns
    -------
    str
        ``value``: letters, digits, '.', '_' or '-', a letter or digit first, no
        '..', 1 to :data:`MAX_NAME` characters.

    Raises
    ------
    ConfigError
        One line naming the file, the field, the name, what it would break and the fix.
    """
    if not isinstance(value, str):
        raise fail(where, field, f"a name must be a string, got {type(value).__name__} "
                   f"{value!r}", NAME_FIX)
    if _NAME.fullmatch(value) and ".." not in value:
        return value
    shown = value if len(value) <= 60 else value[:40] + "..."  # one readable line
    raise fail(where, field, f"{shown!r} is not a folder name or run-key part "
               f"({_name_fault(value)})", NAME_FIX)


def check_task_count(count: int, product: str, where: str, field: str, fix: str) -> int:
    """A study's planned task count, refused above :data:`MAX_TASKS`.

    Parameters
    ----------
    count : int
        The count, computed from the file's fields (no task list is built for it).
    product : str
        How it is made, naming the fields, e.g. ``"20 configuration(s) over 4
        experiment(s) (experiments[*].configurations) x 1 design point(s) ([ablation]) x
        100 starts (study.starts)"``.
    where, field : str
        The file and the field named in the error.
    fix : str
        What to change.

    Returns
    -------
    int
        ``count``.

    Raises
    ------
    ConfigError
        One line with the file, the field, the count, the bound and the fix.
    """
    if count > MAX_TASKS:
        raise fail(where, field, f"{product} = {count:,} tasks, more than the bound of "
                   f"{MAX_TASKS:,} tasks", fix)
    return count


