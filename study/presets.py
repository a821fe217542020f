"""Named solver configurations (presets) loaded from TOML, overridable per run."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from formulations.problem import ConfigError
from runners.preset import RETURNED, Preset
from study.config import read_toml

DEFAULT_PRESET_FILE = Path(__file__).with_name("presets.toml")
_KEYS = {"backend", "settings", "max_evaluations", "max_time", "returned"}


def parse_presets(tables: dict[str, Any], where: str) -> dict[str, Preset]:
    """Presets from a ``presets`` TOML table; errors name the file and field."""
    out: dict[str, Preset] = {}
    if not isinstance(tables, dict):
        raise ConfigError(f"{where}: presets: must be a table of tables")
    for name, t in tables.items():
        f = f"{where}: presets.{name}"
        if not isinstance(t, dict):
            raise ConfigError(f"{f}: must be a table")
        unknown = sorted(set(t) - _KEYS)
        if "gradient" in unknown:  # one home: the model options
            raise ConfigError(f"{f}.gradient: the gradient mode is a model option -- fix: set "
                              "gradient in the study's [model] table (or the problem file)")
        if unknown:
            raise ConfigError(f"{f}: unknown key(s) {unknown}; valid: {sorted(_KEYS)}")
        if not isinstance(t.get("backend"), str):
            raise ConfigError(f"{f}.backend: missing or not a string -- fix: name a backend")
        if not isinstance(t.get("settings", {}), dict):
            raise ConfigError(f"{f}.settings: must be a table")
        me = t.get("max_evaluations")
        if me is not None and (not isinstance(me, int) or isinstance(me, bool) or me < 1):
            raise ConfigError(f"{f}.max_evaluations: must be a positive integer")
        mt = t.get("max_time")
        if mt is not None and (not isinstance(mt, (int, float)) or isinstance(mt, bool) or mt <= 0):
            raise ConfigError(f"{f}.max_time: must be a positive number of seconds")
        returned = t.get("returned", "best")
        if returned not in RETURNED:
            raise ConfigError(f"{f}.returned: {returned!r} -- fix: use one of {list(RETURNED)}")
        out[name] = Preset(name, t["backend"], dict(t.get("settings", {})), me,
                           None if mt is None else float(mt), returned)
    return out


def load_presets(path: str | Path = DEFAULT_PRESET_FILE) -> dict[str, Preset]:
    """The presets of a TOML file (its ``[presets.*]`` tables)."""
    path = Path(path)
    data = read_toml(path)
    return parse_presets(data.get("presets", {}), str(path))


def get_preset(name: str, presets: dict[str, Preset] | None = None) -> Preset:
    """A preset by name; unknown names list the valid ones."""
    presets = presets if presets is not None else load_presets()
    try:
        return presets[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; valid: {sorted(presets)}") from None
