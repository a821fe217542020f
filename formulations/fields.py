"""Field specs for parsing plain data into typed values, with uniform error messages.

Every table is described by a *field spec* (a mapping ``key -> Field``); one generic
routine (:func:`parse_table`) checks presence, unknown keys, types, finiteness and
per-field ranges. Every failure raises :class:`ConfigError` with the message::

    <file>: <dotted.field>: <reason> -- fix: <what to change>
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from idto_study.formulations.suggest import did_you_mean

Parser = Callable[[Any, str, str], Any]


class ConfigError(ValueError):
    """A configuration value is missing or invalid; the message names file and field."""


def fail(where: str, field: str, reason: str, fix: str) -> ConfigError:
    """Build the uniform error ``<file>: <field>: <reason> -- fix: <fix>``."""
    return ConfigError(f"{where}: {field}: {reason} -- fix: {fix}")


def refuse_unknown(table: Any, valid: Any, where: str, field: str) -> dict:
    """``table`` as a dict whose keys are all in ``valid``, else the one-line error."""
    if not isinstance(table, dict):
        raise fail(where, field, "must be a table", f"write it as [{field}]")
    bad = sorted(set(table) - set(valid))
    if bad:
        raise fail(where, field, f"unknown key(s) {bad}", f"use {sorted(valid)}")
    return table


def kind(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


# --------------------------------------------------------------------------- parsers
def number(value: Any, where: str, field: str) -> float:
    """A finite real number; ints are accepted, bools are not."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise fail(where, field, f"must be a number, got {kind(value)}",
                    "write a plain number such as 1.0 (no quotes, not true/false)")
    if not math.isfinite(value):
        raise fail(where, field, f"must be finite, got {value!r}",
                    "replace nan/inf by a finite number")
    return float(value)


def integer(value: Any, where: str, field: str) -> int:
    """An integer (not a bool, not a float such as ``400.0``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise fail(where, field, f"must be an integer, got {kind(value)}",
                    "write a whole number without a decimal point, e.g. 400")
    return int(value)


def text(value: Any, where: str, field: str) -> str:
    """A string."""
    if not isinstance(value, str):
        raise fail(where, field, f"must be a string, got {kind(value)}", "quote it")
    return value


def boolean(value: Any, where: str, field: str) -> bool:
    """true or false."""
    if not isinstance(value, bool):
        raise fail(where, field, f"must be true or false, got {kind(value)}",
                   "write true or false")
    return value


def choice(options: tuple[str, ...] | Callable[[], tuple[str, ...]]) -> Parser:
    """Parser for a string that must be one of ``options`` (or of what a registry's
    ``names()`` gives when the value is parsed, for names plugins may add)."""
    def parse(value: Any, where: str, field: str) -> str:
        valid = options() if callable(options) else options
        if not isinstance(value, str):
            raise fail(where, field, f"must be a string, got {kind(value)}",
                        f"use one of {list(valid)} (quoted)")
        if value not in valid:
            raise fail(where, field, f"unknown value {value!r}{did_you_mean(value, valid)}; "
                       f"valid: {list(valid)}",
                        f"use one of {list(valid)}")
        return value
    return parse


def vector(n: int) -> Parser:
    """Parser for a list of exactly ``n`` finite numbers, returned as a tuple."""
    def parse(value: Any, where: str, field: str) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)):
            raise fail(where, field, f"must be a list of {n} numbers, got {kind(value)}",
                        f"write a list such as [{', '.join(['0.0'] * n)}]")
        if len(value) != n:
            raise fail(where, field, f"must have length {n}, got length {len(value)}",
                        f"give exactly {n} components")
        return tuple(number(v, where, f"{field}[{i}]") for i, v in enumerate(value))
    return parse


@dataclass(frozen=True)
class Field:
    """How to parse one key, plus an optional range rule on the parsed value."""

    parse: Parser = number
    ok: Callable[[Any], bool] | None = None
    rule: str = ""
    fix: str = ""


NUMBER = Field()
POSITIVE = Field(number, lambda v: v > 0, "must be > 0", "use a positive value")
NONNEGATIVE = Field(number, lambda v: v >= 0, "must be >= 0", "use a value >= 0")
UNIT = Field(number, lambda v: 0 < v <= 1, "must lie in (0, 1]",
             "use a value with 0 < value <= 1")
VEC3 = Field(vector(3))


def parse_table(raw: Any, spec: Mapping[str, Field], where: str, prefix: str,
                defaults: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Check that ``raw`` is a table with exactly the keys of ``spec`` and parse it.

    Parameters
    ----------
    raw : Any
        The value found in the TOML data.
    spec : mapping of str to Field
        Expected keys and how to parse/check each.
    where : str
        File name used in error messages.
    prefix : str
        Dotted name of the table (``"aircraft"``, ``"scenarios.exp1.spheres[0]"``).
    defaults : mapping, optional
        Keys that may be left out, with their values.

    Returns
    -------
    dict
        Parsed values by key.
    """
    if not isinstance(raw, dict):
        raise fail(where, prefix, f"must be a table, got {kind(raw)}",
                    f"write it as a TOML table with keys {list(spec)}")
    unknown = sorted(set(raw) - set(spec))
    if unknown:
        raise fail(where, f"{prefix}.{unknown[0]}",
                    f"unknown key(s) {unknown}; valid keys: {list(spec)}",
                    "remove the key or correct its spelling")
    out: dict[str, Any] = {}
    for key, fld in spec.items():
        name = f"{prefix}.{key}"
        if key not in raw and defaults is not None and key in defaults:
            out[key] = defaults[key]
            continue
        if key not in raw:
            raise fail(where, name, "missing required field", f"add `{key} = ...` to {prefix}")
        out[key] = check_value(fld, raw[key], where, name)
    return out


def check_value(fld: Field, value: Any, where: str, name: str) -> Any:
    """One value parsed and checked by its field's rule (``where``/``name`` for the error)."""
    value = fld.parse(value, where, name)
    if fld.ok is not None and not fld.ok(value):
        raise fail(where, name, f"{fld.rule}, got {value!r}", fld.fix)
    return value


