"""Where the packaged reference optima live (``study/data/optima.json``).

The data types and the gap are in :mod:`formulations.quality`; this module only names
the file shipped with the study files and reads it.
"""
from __future__ import annotations

from pathlib import Path

from idto_study.data_files import packaged
from idto_study.formulations.quality import ReferenceOptima, load_optima

DEFAULT_OPTIMA_FILE = packaged("optima.json")


def packaged_optima(path: str | Path | None = None) -> ReferenceOptima:
    """The reference optima of ``path`` (default: the packaged file)."""
    return load_optima(DEFAULT_OPTIMA_FILE if path is None else path)


def study_optima(study: object) -> ReferenceOptima:
    """The packaged optima, with the entries of a study's own optima file (its
    ``study.optima``: the suite's best known) added; the packaged file stays untouched."""
    ref = packaged_optima()
    extra = getattr(study, "optima", None)
    if extra is not None:
        for opt in load_optima(extra).entries.values():
            ref.entries.setdefault(opt.key, opt)
    return ref
