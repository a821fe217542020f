"""The JSON codec of run records: strict JSON with non-finite floats as strings.

Records are stored as strict JSON (no ``NaN`` tokens).  :func:`to_jsonable`
converts numpy arrays to (nested) lists, numpy scalars to Python scalars,
dataclasses to dicts, paths to strings, and **non-finite floats to the
strings** ``"nan"``, ``"inf"`` and ``"-inf"``.  When reading, these three
exact strings are turned back into floats (:func:`from_jsonable`), so
non-finite floats round-trip.  The price is that a genuine string value
``"nan"``/``"inf"``/``"-inf"`` also comes back as a float.  Arrays come
back as lists (``np.asarray`` them if needed).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import enum
import json
import math
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any

import numpy as np

__all__ = ["dumps", "flatten", "from_jsonable", "loads", "to_jsonable"]

_NONFINITE_DECODE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def to_jsonable(obj: Any) -> Any:
    """Convert ``obj`` into plain, strictly JSON-serialisable Python data.

    Parameters
    ----------
    obj : Any
        ``None``, ``bool``, ``int``, ``float``, ``str``, mappings, lists,
        tuples, sets, :class:`numpy.ndarray`, numpy scalars
        (:class:`numpy.generic`), dataclass instances, :class:`enum.Enum`
        members, :class:`pathlib.PurePath` and ``datetime``/``date`` objects,
        arbitrarily nested.

    Returns
    -------
    Any
        Data made of ``dict`` (with ``str`` keys), ``list``, ``str``,
        ``int``, finite ``float``, ``bool`` and ``None`` only.  Non-finite
        floats become the strings ``"nan"``, ``"inf"``, ``"-inf"``; arrays
        and tuples become lists; sets become (sorted, if possible) lists;
        paths become strings; datetimes become ISO-8601 strings; enum
        members become their value.

    Raises
    ------
    TypeError
        If an object of an unsupported type is encountered.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, enum.Enum):
        return to_jsonable(obj.value)
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        if math.isnan(obj):
            return "nan"
        if math.isinf(obj):
            return "inf" if obj > 0 else "-inf"
        return float(obj)
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        item = obj.item()
        if isinstance(item, np.generic):  # e.g. np.longdouble
            item = float(item)
        return to_jsonable(item)
    if isinstance(obj, Mapping):
        return {_jsonable_key(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        items = [to_jsonable(v) for v in obj]
        try:
            return sorted(items)
        except TypeError:
            return items
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, PurePath):
        return str(obj)
    if isinstance(obj, (_dt.datetime, _dt.date, _dt.time)):
        return obj.isoformat()
    raise TypeError(f"to_jsonable: unsupported type {type(obj).__name__!r}: {obj!r}")


def _jsonable_key(key: Any) -> str:
    """Convert a mapping key into a JSON object key (``str``)."""
    if isinstance(key, str):
        return key
    converted = to_jsonable(key)
    if isinstance(converted, (dict, list)):
        raise TypeError(f"to_jsonable: unsupported mapping key {key!r}")
    return converted if isinstance(converted, str) else json.dumps(converted)


def from_jsonable(obj: Any) -> Any:
    """Undo the lossy part of :func:`to_jsonable` on decoded JSON data.

    Parameters
    ----------
    obj : Any
        Data as returned by :func:`json.loads`.

    Returns
    -------
    Any
        The same structure with the strings ``"nan"``, ``"inf"`` and
        ``"-inf"`` replaced by the corresponding floats.
    """
    if isinstance(obj, str):
        return _NONFINITE_DECODE.get(obj, obj)
    if isinstance(obj, dict):
        return {k: from_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_jsonable(v) for v in obj]
    return obj


def dumps(obj: Any, *, canonical: bool = False) -> str:
    """Serialise ``obj`` to strict JSON via :func:`to_jsonable`."""
    data = to_jsonable(obj)
    if canonical:
        return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return json.dumps(data, allow_nan=False)


def loads(text: str) -> Any:
    """Parse JSON written by :func:`dumps`, restoring non-finite floats."""
    return from_jsonable(json.loads(text))


def flatten(record: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested dicts with ``'.'``-joined keys; lists are kept as is."""
    flat: dict[str, Any] = {}
    for name, value in record.items():
        full = f"{prefix}{name}"
        if isinstance(value, Mapping) and value:
            flat.update(flatten(value, full + "."))
        else:
            flat[full] = value
    return flat


