"""Reports are built whole or not at all.

:func:`building` hands a report builder a fresh temporary folder next to the report's
folder (``<parent>/.<name>.tmp-XXXX``); when the builder finishes, the folder replaces the
report's folder whole (the old one is moved aside, the new one renamed in, the old one
deleted). When the builder raises, the temporary folder is deleted and a previous report
is left as it was, so an interrupted or failing build never leaves a half-written
report behind.

Because the old folder is deleted whole, :func:`building` refuses to replace a folder that
holds anything other than report files (a subfolder, a results store, ...): a mistyped
``--out`` must not delete a user's files.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

__all__ = ["ReportError", "NothingToReport", "NotAReportFolder", "building", "relocate",
           "REPORT_SUFFIXES"]

#: The kinds of file a report folder holds (an existing folder with anything else in it is
#: not replaced).
REPORT_SUFFIXES = frozenset({".csv", ".md", ".tex", ".png", ".pdf", ".html", ".svg", ".json",
                             ".txt"})
#: Files an operating system or editor may drop into any folder.
_HARMLESS = frozenset({".DS_Store", "Thumbs.db", "desktop.ini"})


class ReportError(ValueError):
    """A report cannot be built; the message is one line, fit for the command line."""


class NothingToReport(ReportError):
    """The store holds no runs or flights (e.g. a run interrupted before its first one)."""


class NotAReportFolder(ReportError):
    """The output folder exists and holds files that are not a report's."""


def _foreign(folder: Path) -> list[str]:
    """The entries of ``folder`` that a report does not write."""
    return sorted(p.name for p in folder.iterdir()
                  if p.name not in _HARMLESS
                  and not (p.is_file() and not p.is_symlink()
                           and p.suffix.lower() in REPORT_SUFFIXES))


def _check_target(out: Path, keep: Iterable[str | Path]) -> None:
    if out.exists() and not out.is_dir():
        raise NotAReportFolder(f"{out} exists and is not a folder; not replacing it -- fix: "
                               "choose another output folder")
    real = Path(os.path.realpath(out))
    for k in keep:
        kr = Path(os.path.realpath(k))
        if kr == real or real in kr.parents:
            raise NotAReportFolder(f"{k} lies inside the report folder {out}, which is "
                                   "replaced whole; not writing there -- fix: choose another "
                                   "output folder")
    if real.is_dir():
        foreign = _foreign(real)
        if foreign:
            shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
            raise NotAReportFolder(f"{out} holds files that are not a report's ({shown}); "
                                   "not replacing it -- fix: choose another output folder, "
                                   "or empty it")


@contextlib.contextmanager
def building(out_dir: str | Path, *, keep: Iterable[str | Path] = ()) -> Iterator[Path]:
    """Yield a temporary folder to build a report in; on success it becomes ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        The report's folder. Its parent is created. If it exists, it must hold report
        files only (see :data:`REPORT_SUFFIXES`); it is replaced whole. A symbolic link
        is kept and the folder it points to is replaced.
    keep : iterable of path
        Paths that must not lie inside ``out_dir`` (the store the report reads).

    Raises
    ------
    NotAReportFolder
        Before anything is built, when ``out_dir`` is a file, holds other files, or
        holds a path of ``keep``.
    """
    out = Path(out_dir)
    _check_target(out, keep)
    target = Path(os.path.realpath(out)) if out.is_symlink() else out
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        yield tmp
        _check_target(out, keep)  # the folder may have changed during the build
        os.chmod(tmp, 0o755)  # mkdtemp makes it 0700; a report is for reading
        _swap(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _swap(new: Path, target: Path) -> None:
    """Put folder ``new`` in place of ``target`` (which may not exist)."""
    if not target.exists():
        os.rename(new, target)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
    os.rmdir(old)  # only its unique name is wanted
    os.rename(target, old)
    try:
        os.rename(new, target)
    except BaseException:
        os.rename(old, target)  # put the previous report back
        raise
    shutil.rmtree(old, ignore_errors=True)


def relocate(value: Any, tmp: Path, out: str | Path) -> Any:
    """``value`` with every path inside ``tmp`` moved to the same place inside ``out``
    (through dicts, lists and tuples): the paths a builder returns, once its folder is
    in place."""
    out = Path(out)
    if isinstance(value, Path):
        try:
            return out / value.relative_to(tmp)
        except ValueError:
            return value
    if isinstance(value, dict):
        return {k: relocate(v, tmp, out) for k, v in value.items()}
    if isinstance(value, list):
        return [relocate(v, tmp, out) for v in value]
    if isinstance(value, tuple):
        return tuple(relocate(v, tmp, out) for v in value)
    return value
