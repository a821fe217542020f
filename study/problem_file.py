"""Reading problem files (``study/data/problem.toml``) into :mod:`formulations.problem` data.

The TOML file is the single source of the aircraft, limits, design bounds, model
options and scenarios. :func:`load_problem` reads it and hands the data to
:func:`study.validation.validate_problem_dict`; every malformed value raises
:class:`ConfigError` naming the file, the field and the reason.
"""
from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from idto_study.data_files import beside_or_packaged, packaged
from idto_study.formulations.problem import ConfigError, ProblemFile
from idto_study.validation import validate_problem_dict

DEFAULT_PROBLEM_FILE = packaged("problem.toml")


def data_file(base: Path, name: str) -> Path:
    """A preset (or latency) file named by a study: next to the study file, else packaged
    (:func:`study_problem` is the stricter rule of its problem file)."""
    return beside_or_packaged(base, name)


def study_problem(base: Path, name: str | None, where: str) -> Path:
    """The problem file of a study file in ``base`` (its ``study.problem``).

    Not given: ``problem.toml`` beside the study file, else the packaged one (the
    default). Given: that file, relative to the study file's folder (or absolute); one
    that does not exist is refused, not replaced by the packaged file (a study that
    names its problem must get that problem). A packaged study naming
    ``"problem.toml"`` finds the packaged file beside it.

    Raises
    ------
    ConfigError
        The named file does not exist: the study file, the field and the fix.
    """
    if name is None:
        return data_file(base, DEFAULT_PROBLEM_FILE.name)
    path = base / name
    if not path.is_file():
        raise ConfigError(f"{where}: study.problem: {name!r} names {path}, which does not exist "
                          f"-- fix: copy or write the problem file there (the packaged one is "
                          f"{DEFAULT_PROBLEM_FILE}), give its path relative to the study file, or "
                          "leave study.problem out for the packaged problem")
    return path


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file is a :class:`ConfigError`."""
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found -- fix: check the path") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc} -- fix: correct the syntax") from None


def load_problem(path: str | Path = DEFAULT_PROBLEM_FILE) -> ProblemFile:
    """Load and validate a problem file.

    Parameters
    ----------
    path : str or Path
        TOML file; defaults to the packaged ``study/data/problem.toml``.

    Returns
    -------
    ProblemFile

    Raises
    ------
    ConfigError
        On any missing, unknown or invalid field, naming file, field and reason.
    """
    path = Path(path)
    data = read_toml(path)
    return validate_problem_dict(data, path)  # the rules live in study.validation
