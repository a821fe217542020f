"""Outputs are written whole or not at all, and never over a file the tool did not write.

**Report folders.** :func:`building` hands a report builder a fresh temporary folder next
to the report's folder (``<parent>/.<name>.tmp-XXXX``); when the builder finishes, the
folder replaces the report's folder whole (the old one is moved aside, the new one renamed
in, the old one deleted). When the builder raises, the temporary folder is deleted and a
previous report is left as it was. Because the old folder is deleted whole, an existing
non-empty folder is replaced only when it holds :data:`REPORT_MARK`, the file every
report this tool builds carries (``force`` replaces it anyway): a folder of a user's
``experiment.csv`` and ``notes.md`` is not a report, whatever its files' suffixes.

**Single files** (``export``, ``trajectory --out``, ``fly --html``): :func:`write_file`
writes into a temporary sibling and renames it into place. An existing target is
replaced only when the tool wrote it and nobody changed it since: each folder the tool
writes a file into keeps :data:`LEDGER`, the names and SHA-256 of the files it wrote
there. Anything else (a user's file, a study or preset file) needs ``force``; a result
store, or a file the command reads, is never replaced.

**Every write failure is one line** (:func:`write_failure`): the path and the cause
(permission denied, no space left, a folder where a file is expected, no such folder),
as :class:`OutputError`; nothing half-written is left behind.
"""
from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

__all__ = ["ReportError", "NothingToReport", "NotAReportFolder", "OutputError", "building",
           "check_report_folder",
           "relocate", "check_output", "write_file", "write_failure", "REPORT_MARK", "LEDGER"]

#: The file every report folder this tool builds holds: the mark that it may replace it.
REPORT_MARK = ".idto-study-report"
#: The ledger of the single files the tool wrote into a folder (name -> SHA-256).
LEDGER = ".idto-study-files.json"
#: Files an operating system or editor may drop into any folder.
_HARMLESS = frozenset({".DS_Store", "Thumbs.db", "desktop.ini"})
_SQLITE_HEADER = b"SQLite format 3\x00"


class ReportError(ValueError):
    """A report cannot be built; the message is one line, fit for the command line."""


class NothingToReport(ReportError):
    """The store holds no runs or flights (e.g. a run interrupted before its first one)."""


class NotAReportFolder(ReportError):
    """The output folder exists and is not a report this tool built."""


class OutputError(ReportError):
    """An output cannot be written: the target is not the tool's to replace, or the
    write failed (the message names the path and the cause)."""


def write_failure(path: str | Path, exc: OSError) -> str:
    """One line for a failed write of ``path``: the cause in words, and the fix."""
    cause = {errno.EACCES: "permission denied", errno.EPERM: "permission denied",
             errno.EROFS: "read-only file system", errno.ENOSPC: "no space left on device",
             errno.EDQUOT: "disk quota exceeded", errno.EISDIR: "is a folder, not a file",
             errno.ENOTDIR: "a part of the path is a file, not a folder",
             errno.ENOENT: "no such folder", errno.ENAMETOOLONG: "name too long"}.get(
                 exc.errno, exc.strerror or type(exc).__name__)
    return f"{path}: cannot write: {cause} -- fix: give a writable path with free space"


def _foreign(folder: Path) -> list[str]:
    """The entries of a folder without :data:`REPORT_MARK` (all but an OS's litter)."""
    return sorted(p.name for p in folder.iterdir() if p.name not in _HARMLESS)


def _check_target(out: Path, keep: Iterable[str | Path], force: bool = False) -> None:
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
    if real.is_dir() and not force and not (real / REPORT_MARK).is_file():
        foreign = _foreign(real)
        if foreign:
            shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
            raise NotAReportFolder(f"{out} is not a report this tool built (no {REPORT_MARK}; "
                                   f"it holds {shown}); not replacing it -- fix: choose "
                                   "another output folder, or --force to replace it whole")


def check_report_folder(out_dir: str | Path, force: bool = False) -> None:
    """Refuse ``out_dir`` as a report folder before any work (see :func:`building`)."""
    _check_target(Path(out_dir), (), force)


@contextlib.contextmanager
def building(out_dir: str | Path, *, keep: Iterable[str | Path] = (),
             force: bool = False) -> Iterator[Path]:
    """Yield a temporary folder to build a report in; on success it becomes ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        The report's folder. Its parent is created. If it exists and is not empty, it
        must hold :data:`REPORT_MARK` (or ``force``); it is replaced whole. A symbolic
        link is kept and the folder it points to is replaced.
    keep : iterable of path
        Paths that must not lie inside ``out_dir`` (the store the report reads).
    force : bool
        Replace an existing folder without the mark (never one holding ``keep``).

    Raises
    ------
    NotAReportFolder
        Before anything is built, when ``out_dir`` is a file, is not a report this tool
        built, or holds a path of ``keep``.
    OutputError
        The folder cannot be written (one line: the path and the cause).
    """
    out = Path(out_dir)
    _check_target(out, keep, force)
    target = Path(os.path.realpath(out)) if out.is_symlink() else out
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    except OSError as exc:
        raise OutputError(write_failure(out, exc)) from None
    try:
        try:
            yield tmp
            (tmp / REPORT_MARK).write_text("written by idto-study: a report folder it may "
                                           "replace whole\n")
            _check_target(out, keep, force)  # the folder may have changed during the build
            os.chmod(tmp, 0o755)  # mkdtemp makes it 0700; a report is for reading
            _swap(tmp, target)
        except OSError as exc:  # a full disk or a folder made read-only on the way
            raise OutputError(write_failure(out, exc)) from None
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


# ------------------------------------------------------------------ single files
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _ledger(folder: Path) -> dict[str, str]:
    try:
        data = json.loads((folder / LEDGER).read_text())
        return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _is_store(path: Path) -> bool:
    if path.name.endswith((".sqlite-wal", ".sqlite-shm")):
        return True
    try:
        with open(path, "rb") as fh:
            return fh.read(len(_SQLITE_HEADER)) == _SQLITE_HEADER
    except OSError:
        return False


def check_output(path: str | Path, *, force: bool = False,
                 reading: Iterable[str | Path] = (), hint: str = "--force to replace it") -> Path:
    """Refuse ``path`` as an output before any work (see the module doc); returns it.

    Raises
    ------
    OutputError
        ``path`` is a file this command reads, a result store, a folder, or an existing
        file the tool did not write (or that changed since) and ``force`` is false
        (``hint`` says how to override).
    """
    out = Path(path)
    real = Path(os.path.realpath(out))
    if any(real == Path(os.path.realpath(r)) for r in reading):
        raise OutputError(f"{out}: is a file this command reads; not overwriting it -- fix: "
                          "give another --out")
    if real.is_dir():
        raise OutputError(f"{out}: is a folder, not a file -- fix: give a file name, "
                          f"e.g. {out / 'out.csv'}")
    if real.exists() and not real.is_file():  # a device or a pipe: no temporary sibling
        raise OutputError(f"{out}: is not a regular file (a device, a pipe or a socket) -- "
                          "fix: give a file name in a writable folder")
    if real.exists():
        if _is_store(real):
            raise OutputError(f"{out}: is a result store; an output never replaces one -- "
                              "fix: give another --out")
        ours = _ledger(real.parent).get(real.name)
        if not force and ours != _sha256(real):
            raise OutputError(f"{out}: exists and was not written by idto-study (or was "
                              f"changed since); not overwriting it -- fix: give another path, "
                              f"or {hint}")
    return out


def _record(real: Path) -> None:
    """Add ``real`` to its folder's ledger (written whole, as any output)."""
    ledger = {**_ledger(real.parent), real.name: _sha256(real)}
    fd, name = tempfile.mkstemp(prefix=f".{LEDGER}.tmp-", dir=real.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(ledger, fh, indent=1, sort_keys=True)
        os.replace(name, real.parent / LEDGER)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(name)
        raise


def write_file(path: str | Path, write: Callable[[Path], None], *, force: bool = False,
               reading: Iterable[str | Path] = (), hint: str = "--force to replace it") -> Path:
    """Write one output file whole: ``write(tmp)`` fills a temporary sibling, which then
    replaces ``path`` (after :func:`check_output`); the folder's :data:`LEDGER` records
    it. Any failure is an :class:`OutputError` of one line, and no partial file stays."""
    out = check_output(path, force=force, reading=reading, hint=hint)
    real = Path(os.path.realpath(out))
    tmp: Path | None = None
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{real.name}.tmp-", dir=real.parent)
        os.close(fd)
        tmp = Path(name)
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes it 0600; an output is for reading
        check_output(out, force=force, reading=reading, hint=hint)  # changed while we wrote?
        os.replace(tmp, real)
        tmp = None
        _record(real)
    except OSError as exc:
        raise OutputError(write_failure(out, exc)) from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()
    return out
