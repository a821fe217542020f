"""Run keys: the stable identity of one run in a store."""
from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

from idto_study.runners.engine.codec import dumps, to_jsonable

__all__ = ["ablation_hash", "run_key"]


def ablation_hash(settings: Mapping[str, Any]) -> str:
    """Short, stable hash of an ablation point (a dict of changed options).

    Parameters
    ----------
    settings : Mapping[str, Any]
        Settings (anything :func:`to_jsonable` accepts as values).

    Returns
    -------
    str
        The first 12 hex characters of the SHA-256 of the canonical JSON
        (sorted keys, no whitespace, ASCII) of ``settings``.  Insertion
        order of keys does not matter; value types do (``10`` and ``10.0``
        hash differently, as do ``1`` and ``True``).
    """
    canonical = dumps(dict(settings), canonical=True)
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()[:12]


def run_key(**parts: Any) -> str:
    """Build a stable run key from named parts.

    Parameters
    ----------
    **parts : Any
        Scalar parts (``str``, ``int``, ``float``, ``bool``, numpy scalars,
        paths, enums).  Nested settings should be passed through
        :func:`ablation_hash` first.

    Returns
    -------
    str
        ``"name=value"`` pairs sorted by name and joined by ``"|"``, e.g.
        ``"configuration=paper-ip|experiment=exp1|settings=ab12cd34ef56|start=3"``.

    Raises
    ------
    ValueError
        If no parts are given, a name contains ``"="``/``"|"`` or a value
        contains ``"|"``.
    TypeError
        If a value is not a scalar.
    """
    if not parts:
        raise ValueError("run_key needs at least one part")
    items = []
    for name in sorted(parts):
        if "=" in name or "|" in name:
            raise ValueError(f"run_key: invalid part name {name!r}")
        value = to_jsonable(parts[name])
        if isinstance(value, (dict, list)):
            raise TypeError(f"run_key: part {name!r} must be a scalar, got {type(parts[name]).__name__}")
        text = repr(value) if isinstance(value, float) else str(value)
        if "|" in text:
            raise ValueError(f"run_key: value of {name!r} must not contain '|': {text!r}")
        items.append(f"{name}={text}")
    return "|".join(items)
