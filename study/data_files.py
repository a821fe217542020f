"""The one locator of the packaged data: the problem, presets, studies, missions, optima and
latency model shipped in ``study/data/`` (package data of ``idto_study``), apart from the
code that reads them. Every reader finds a packaged file through :func:`packaged`; a file a
study names is looked for beside the study first (:func:`beside_or_packaged`), and a study
named on the command line in the current folder first (:func:`idto_study.study_file.resolve_study_path`)."""
from __future__ import annotations

from pathlib import Path

__all__ = ["DATA_DIR", "packaged", "packaged_tomls", "beside_or_packaged"]

#: The folder of the packaged data files.
DATA_DIR = Path(__file__).with_name("data")


def packaged(name: str) -> Path:
    """The packaged data file ``name`` (``"problem.toml"``, ``"optima.json"``, ...)."""
    return DATA_DIR / name


def packaged_tomls() -> list[Path]:
    """Every packaged TOML file (studies and the data they read), sorted by name."""
    return sorted(DATA_DIR.glob("*.toml"))


def beside_or_packaged(base: Path, name: str) -> Path:
    """A file a study names (a preset, problem or latency file): beside the study file in
    ``base`` if it is there (or an absolute path), else the packaged one of that name."""
    local = base / name
    return local if local.exists() or Path(name).is_absolute() else packaged(name)
