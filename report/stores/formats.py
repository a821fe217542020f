"""The export formats, in a module that imports nothing (the command line's parser offers
them without loading pandas; :mod:`idto_study.report.stores.export` writes them)."""
from __future__ import annotations

__all__ = ["FORMATS"]

FORMATS = ("csv", "parquet")
