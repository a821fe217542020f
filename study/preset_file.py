"""Named solver configurations (presets) loaded from TOML, overridable per run."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from idto_study.data_files import packaged
from idto_study.formulations.fields import parse_table
from idto_study.formulations.problem import ConfigError
from idto_study.formulations.suggest import did_you_mean
from idto_study.problem_file import data_file, read_toml
from idto_study.runners.backends.preset import PRESET_FIELDS, Preset
from idto_study.runners.studies.names import check_name

DEFAULT_PRESET_FILE = packaged("presets.toml")
_KEYS = {"backend", "settings", "max_evaluations", "max_time", "returned", "gradient", "padding"}


def parse_presets(tables: dict[str, Any], where: str) -> dict[str, Preset]:
    """Presets from a ``presets`` TOML table; errors name the file and field."""
    out: dict[str, Preset] = {}
    if not isinstance(tables, dict):
        raise ConfigError(f"{where}: presets: must be a table of tables")
    for name, t in tables.items():
        # A preset's name is the configuration of its runs: part of their run keys.
        check_name(name, where, "presets")
        f = f"{where}: presets.{name}"
        if not isinstance(t, dict):
            raise ConfigError(f"{f}: must be a table")
        unknown = sorted(set(t) - _KEYS)
        if unknown:
            raise ConfigError(f"{f}: unknown key(s) {unknown}; valid: {sorted(_KEYS)}")
        if not isinstance(t.get("backend"), str):
            raise ConfigError(f"{f}.backend: missing or not a string -- fix: name a backend")
        if not isinstance(t.get("settings", {}), dict):
            raise ConfigError(f"{f}.settings: must be a table")
        given = {k: t[k] for k in PRESET_FIELDS if k in t}
        v = parse_table(given, {k: PRESET_FIELDS[k] for k in given}, where, f"presets.{name}")
        out[name] = Preset(name, t["backend"], dict(t.get("settings", {})),
                           v.get("max_evaluations"), v.get("max_time"),
                           v.get("returned", "best"), v.get("gradient"), v.get("padding"))
    return out


def load_presets(path: str | Path = DEFAULT_PRESET_FILE) -> dict[str, Preset]:
    """The presets of a TOML file (its ``[presets.*]`` tables)."""
    path = Path(path)
    data = read_toml(path)
    return parse_presets(data.get("presets", {}), str(path))


def study_presets(value: Any, base: Path, where: str) -> dict[str, Preset]:
    """The presets of a study's ``presets`` key: one file or a list of them, relative to
    the study's folder; later files override earlier ones."""
    files = [value] if isinstance(value, str) else value
    if not (isinstance(files, list) and files and all(isinstance(f, str) for f in files)):
        raise ConfigError(f"{where}: study.presets: give a preset file or a list of them -- "
                          "fix: e.g. \"presets.toml\"")
    presets: dict[str, Preset] = {}
    for f in files:
        presets.update(load_presets(data_file(base, f)))
    return presets


def get_preset(name: str, presets: dict[str, Preset] | None = None) -> Preset:
    """A preset by name; unknown names list the valid ones."""
    presets = presets if presets is not None else load_presets()
    try:
        return presets[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}{did_you_mean(name, presets)}; "
                          f"valid: {sorted(presets)}") from None
