"""The optional extras of ``pyproject.toml`` and the one way every message names them.

idto-study is installed from its repository (README: ``pip install -e .`` in the clone;
it is not on a package index), so the hint a missing extra gives is the editable form
the docs use, ``pip install -e ".[dask]"``, run in the clone. ``tests/test_docs_figures.py``
checks that every extra a message or a doc names is one of pyproject's.
"""
from __future__ import annotations

__all__ = ["EXTRAS", "install_hint"]

#: The user-facing extras (pyproject's ``[project.optional-dependencies]`` but ``test``):
#: the Dask executor, the Parquet export, the CasADi rows of the peers study.
EXTRAS = ("dask", "parquet", "peers")


def install_hint(extra: str) -> str:
    """``pip install -e ".[EXTRA]"`` (in the clone), the fix a missing extra's error names."""
    if extra not in EXTRAS:
        raise ValueError(f"extra {extra!r}: not one of {EXTRAS}")
    return f'pip install -e ".[{extra}]" in the idto-study clone'
