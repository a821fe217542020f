"""Figures another package adds to every study report (docs/contributing.md, "A figure"):
:class:`ReportFigure`, the registry :data:`FIGURES` and the caption of an added figure."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from idto_study.formulations.registry import Registry

__all__ = ["ReportFigure", "FIGURES", "registered_caption"]


# --------------------------------------------------------------------------- added
class ReportFigure:
    """A figure another package adds to every study report: ``name`` (its file stem),
    ``caption``, and :meth:`draw`, which reads the logged runs only and returns the paths
    it wrote (use :func:`save` for the PNG and PDF). Register an instance in
    :data:`FIGURES` on import (a study's ``plugins``) or in the ``idto_study.figures``
    entry-point group (docs/contributing.md)."""
    name: str = ""
    caption: str = ""

    def draw(self, runs: pd.DataFrame, out_dir: Path, *, seed: int,
             problem_file: Any) -> list[Path]:
        raise NotImplementedError


#: The added figures, drawn after the built-in ones.
FIGURES: Registry[ReportFigure] = Registry("figure", ReportFigure, "idto_study.figures")


def registered_caption(stem: str, captions: dict[str, str]) -> str:
    """The caption of a figure file: a built-in's from ``captions``, an added one's own."""
    if stem in captions:
        return captions[stem]
    return FIGURES.get(stem).caption if stem in FIGURES.names() else stem
