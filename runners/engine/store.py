"""Crash-safe, resumable results store for batch runs.

One row per run, written as soon as the run ends, in its own transaction.
A batch that is killed (even with ``SIGKILL``) loses at most the runs that
were still in flight; re-running the batch skips every key already present.

Why SQLite
----------
* **Atomic single-row commits.**  Each :meth:`ResultStore.put` is one
  ``BEGIN IMMEDIATE ... COMMIT`` transaction.  SQLite guarantees that a
  transaction is either entirely in the file or not at all, so a process
  killed mid-write leaves no torn or half-written row -- unlike appending
  to a CSV/JSON-lines file, where a partial last line has to be detected
  and repaired by hand.
* **Safe concurrent writers.**  The database runs in WAL journal mode with a
  busy timeout, so several worker processes may open the same file and write
  concurrently; writers are serialised by SQLite's lock and simply wait
  (up to ``timeout`` seconds) instead of failing.  Readers never block
  writers.
* **Resume by primary key.**  ``runs.key`` is the primary key: a resumed
  batch asks :meth:`ResultStore.has` / :meth:`ResultStore.keys` and skips
  finished runs; a duplicate write is rejected by the database itself, even
  when two processes race.
* **No extra dependency.**  :mod:`sqlite3` is in the standard library, and
  the file is readable by any SQLite tool and by pandas, e.g.
  ``pandas.read_sql("SELECT * FROM runs", sqlite3.connect(path))``
  (or simply :meth:`ResultStore.to_dataframe`).

Caveats: WAL mode needs a local file system (not NFS/SMB); the ``-wal`` and
``-shm`` side files next to the database belong to it while it is open.

Schema (``PRAGMA user_version = 2``)
------------------------------------
``runs(key TEXT PRIMARY KEY, seq INTEGER UNIQUE, created REAL, study TEXT,
experiment TEXT, configuration TEXT, start_index INTEGER, ablation_hash TEXT,
input_hash TEXT, config_hash TEXT, meta TEXT, record TEXT)``
    One row per run; ``meta`` and ``record`` hold JSON text (declared
    ``TEXT``, not ``JSON``, because SQLite would give a ``JSON`` column
    numeric affinity and turn the JSON text ``"8"`` into the integer 8).
    ``seq`` is the insertion order, ``created`` a Unix timestamp.
    ``meta`` holds the full flat meta dict; its keys that match the
    indexed columns (``study``, ``experiment``, ``configuration``,
    ``start_index``, ``ablation_hash``, ``input_hash``, ``config_hash``) are
    also copied into those columns for querying.  ``input_hash`` is the run's
    identity (every resolved input, see :mod:`runners.studies.identity`), ``config_hash``
    the key of its inputs document in ``inputs``.
``inputs(hash TEXT PRIMARY KEY, doc TEXT)``
    Each distinct inputs document once (problem, preset, versions), so that a
    changed input can be named, not only detected.
``environment(key TEXT PRIMARY KEY, value TEXT)``
    The environment (machine, versions, ...) of the first
    :meth:`ResultStore.record_environment` call, one row per item.
``environment_history(id INTEGER PRIMARY KEY, recorded REAL, info TEXT)``
    Every *distinct* environment recorded, in order (the first one
    included), so that a run resumed on another machine stays visible.
``claims(key TEXT PRIMARY KEY, owner TEXT, host TEXT, pid INTEGER, heartbeat REAL)``
    The runs a process is executing now (:meth:`ResultStore.claim`), so that a second
    process on the same store skips them instead of repeating them. A claim is *stale*
    when its process is gone (same host) or its heartbeat is older than ``stale_after``;
    a stale claim may be taken over. :meth:`ResultStore.put` drops the run's claim in
    its own transaction. The table is created by the first claim (a store of an older
    idto-study gets it without a schema change: readers ignore it; a store that is only
    read or resumed without claims is left byte for byte as it was).

Version 1 stores (``settings_hash``, no identity) are migrated in place when opened
for writing; a store opened read-only (``readonly=True``: ``status``, ``report``,
``export``) is never written, not even its journal mode.  A file that is not a results
store (damaged, truncated, another database) raises :class:`StoreError` and is left
untouched. A read-only store with no writer reads the main file as immutable, so it
leaves no side files either (and works in a read-only folder).

A store opened for writing first checks that its file, its ``-wal``/``-shm`` files and its
folder are writable and that the disk has room (:data:`MIN_FREE`), before SQLite makes a
side file; a failure to write then or later (read-only file or folder, full disk, I/O
error, a lock held too long) raises :class:`StoreWriteError`, one line naming the cause:
the transaction is rolled back, so the store keeps what it held. "Damaged" is said only
when SQLite finds the content corrupt. A read-only store lists only the runs it can read
(:meth:`ResultStore.keys`, :meth:`ResultStore.identities`; the others are in
:meth:`ResultStore.damaged_keys`), so that ``status`` never counts a damaged run as done.
A store reached through a symlink (``RESULTS/<study>/runs.sqlite``, the file or its study
folder) that another study's runs are in is refused (:meth:`ResultStore.recorded_study`).

Records and meta are strict JSON written by :mod:`runners.engine.codec` (non-finite floats as
the strings "nan", "inf", "-inf"); the store imports no other project module.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import sqlite3
import tempfile
import time
import warnings
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from idto_study.runners.engine.codec import dumps, flatten, loads, to_jsonable

if TYPE_CHECKING:
    pass

__all__ = ["DamagedRecord", "ResultStore", "StoreError", "StoreWriteError"]

SCHEMA_VERSION = 2

#: Meta keys that get their own (indexed) column in ``runs``.
INDEXED_META = ("study", "experiment", "configuration", "start_index", "ablation_hash",
                "input_hash", "config_hash")

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS runs (
    key           TEXT PRIMARY KEY,
    seq           INTEGER NOT NULL UNIQUE,
    created       REAL NOT NULL,
    study         TEXT,
    experiment    TEXT,
    configuration TEXT,
    start_index   INTEGER,
    ablation_hash TEXT,
    input_hash    TEXT,
    config_hash   TEXT,
    meta          TEXT NOT NULL,  -- JSON
    record        TEXT NOT NULL   -- JSON
);
CREATE INDEX IF NOT EXISTS runs_study         ON runs(study);
CREATE INDEX IF NOT EXISTS runs_experiment    ON runs(experiment);
CREATE INDEX IF NOT EXISTS runs_configuration ON runs(configuration);
CREATE INDEX IF NOT EXISTS runs_start_index   ON runs(start_index);
CREATE INDEX IF NOT EXISTS runs_ablation_hash ON runs(ablation_hash);
CREATE TABLE IF NOT EXISTS inputs (
    hash TEXT PRIMARY KEY,
    doc  TEXT NOT NULL  -- JSON
);
CREATE TABLE IF NOT EXISTS environment (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL  -- JSON
);
CREATE TABLE IF NOT EXISTS environment_history (
    id       INTEGER PRIMARY KEY AUTOINCREMENT,
    recorded REAL NOT NULL,
    info     TEXT NOT NULL  -- JSON
);
PRAGMA user_version = {SCHEMA_VERSION};
"""

#: Version 1 -> 2: the ablation point's hash gets its name; run identity columns.
_MIGRATE_1_2 = f"""
ALTER TABLE runs RENAME COLUMN settings_hash TO ablation_hash;
ALTER TABLE runs ADD COLUMN input_hash TEXT;
ALTER TABLE runs ADD COLUMN config_hash TEXT;
DROP INDEX IF EXISTS runs_settings_hash;
CREATE INDEX IF NOT EXISTS runs_ablation_hash ON runs(ablation_hash);
UPDATE runs SET meta = json_remove(json_set(meta, '$.ablation_hash',
    json_extract(meta, '$.settings_hash')), '$.settings_hash')
    WHERE json_type(meta, '$.settings_hash') IS NOT NULL;
CREATE TABLE IF NOT EXISTS inputs (
    hash TEXT PRIMARY KEY,
    doc  TEXT NOT NULL
);
PRAGMA user_version = {SCHEMA_VERSION};
"""

_CLAIMS = """
CREATE TABLE IF NOT EXISTS claims (
    key       TEXT PRIMARY KEY,
    owner     TEXT NOT NULL,
    host      TEXT NOT NULL,
    pid       INTEGER NOT NULL,
    heartbeat REAL NOT NULL
)"""

_SQLITE_MAGIC = b"SQLite format 3\x00"

#: Free space [bytes] a writer needs to start: SQLite's 32 KiB ``-shm`` index and its first
#: WAL transactions. With less, the disk is reported full before any run starts.
MIN_FREE = 256 * 1024

#: Below this free space [bytes], an I/O error of SQLite is the full disk (a page of the
#: 32 KiB ``-shm`` index, or of the WAL, could not be allocated).
_IO_ROOM = 64 * 1024

#: SQLite result codes of a store that cannot be written now while its content is sound
#: (``sqlite3.Error.sqlite_errorname``; extended codes start with these).
_ENVIRONMENT_CODES = ("SQLITE_FULL", "SQLITE_READONLY", "SQLITE_IOERR", "SQLITE_CANTOPEN",
                      "SQLITE_PERM", "SQLITE_BUSY", "SQLITE_LOCKED", "SQLITE_NOLFS",
                      "SQLITE_PROTOCOL")
#: ... and those of a store whose content is corrupt: the only ones called "damaged".
_CORRUPT_CODES = ("SQLITE_CORRUPT", "SQLITE_NOTADB")


class StoreError(ValueError):
    """A results file that cannot be used (damaged, not a store, newer schema)."""


class StoreWriteError(StoreError):
    """A store that cannot be written (read-only file or folder, full disk, I/O error):
    one line naming the path, the cause and the fix. Its content is intact."""


class _Corrupt(sqlite3.DatabaseError):
    """SQLite's integrity check of the store failed."""


class DamagedRecord(StoreError):
    """One stored row whose JSON cannot be read; names the run by key."""

    def __init__(self, path: Path, key: str, exc: Exception) -> None:
        super().__init__(f"{path}: run {key!r}: damaged record ({type(exc).__name__}: {exc}) "
                         "-- fix: --skip-damaged leaves it out, or delete the row and re-run it")
        self.key = key


class ResultStore:
    """SQLite-backed store of batch-run results, one row per run.

    Parameters
    ----------
    path : str or Path
        Database file.  It, its parent directories and the schema are
        created if missing.
    timeout : float, optional
        Busy timeout in seconds: how long a writer waits for another
        process's write lock before raising ``sqlite3.OperationalError``.
    synchronous : {"FULL", "NORMAL", "OFF"}, optional
        SQLite ``PRAGMA synchronous``.  With WAL, both ``"FULL"`` and
        ``"NORMAL"`` (default) survive a killed process, which is what a
        resumable study needs; ``"FULL"`` also makes each commit durable across
        power loss, at an fsync per run (measured here: 0.47 ms per row against
        0.12 ms, about 4 % of a 28 ms planning call).
    readonly : bool, optional
        Never write (``status``, ``report``, ``export``).
    skip_damaged : bool, optional
        Leave out rows whose JSON cannot be read instead of raising :class:`DamagedRecord`.
    study : str, optional
        The study the store must be of: one whose runs are another study's is refused.
        Without it, a store reached through a symlink (the file or its folder) must be of
        the study its folder names (``RESULTS/<study>/runs.sqlite``).

    Raises
    ------
    StoreWriteError
        Opened for writing, the store cannot be written (the cause in one line).
    StoreError
        The file is not a usable results store, or is another study's.

    Notes
    -----
    A store holds one SQLite connection.  Each worker process should open
    its own :class:`ResultStore` on the same path; a store that is pickled
    (e.g. passed to a ``spawn`` worker) reopens the file by path, and a
    store used in a forked child transparently opens a fresh connection.
    The object is not meant to be shared between threads.

    Examples
    --------
    >>> with ResultStore("results/batch.sqlite") as store:      # doctest: +SKIP
    ...     key = run_key(experiment="exp1", configuration="paper-ip", start=3)
    ...     if not store.has(key):
    ...         store.put(key, {"cost": 1.5, "x": np.zeros(3)},
    ...                   meta={"experiment": "exp1", "start_index": 3})
    """

    def __init__(self, path: str | Path, *, timeout: float = 60.0, synchronous: str = "NORMAL",
                 readonly: bool = False, skip_damaged: bool = False,
                 study: str | None = None) -> None:
        self.path = Path(path)
        self.study = study
        #: Leave out rows whose JSON cannot be read (their keys in :attr:`damaged`)
        #: instead of raising :class:`DamagedRecord`.
        self.skip_damaged = bool(skip_damaged)
        self.damaged: list[str] = []
        self.timeout = float(timeout)
        self.synchronous = str(synchronous).upper()
        self.readonly = bool(readonly)
        if self.synchronous not in {"FULL", "NORMAL", "OFF", "EXTRA"}:
            raise ValueError(f"invalid synchronous mode {synchronous!r}")
        self._damaged_keys: list[str] | None = None  # cached when the file is immutable
        self._immutable = False
        if not self.readonly:
            self._check_writable()  # before SQLite makes a side file, or a run starts
        self._check_file()
        if not self.readonly and not self.path.exists():
            try:
                self._create()
            except (OSError, sqlite3.DatabaseError) as exc:  # e.g. the disk filled meanwhile
                raise self._write_error(exc) from None
        self._conn: sqlite3.Connection | None = None
        self._pid = os.getpid()
        self._closed = False
        self._conn = self._connect()
        self._inode = _inode(self.path)
        _OPEN[self._inode] = _OPEN.get(self._inode, 0) + 1

    # -- connection handling -------------------------------------------------
    def _check_writable(self) -> None:
        """Make the store's folder, and refuse a store that cannot be written now."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # e.g. a path through a file, or a read-only folder
            if exc.errno in (errno.EACCES, errno.EPERM):  # in the folder it was to be made in
                where = Path(exc.filename or self.path.parent).parent
                raise StoreWriteError(_write_line(
                    self.path, "permission denied (read-only folder)",
                    f"make {where} writable, {_ELSEWHERE}")) from None
            raise self._write_error(exc) from None
        problem = _fs_problem(self.path)
        if problem is not None:
            raise StoreWriteError(_write_line(self.path, *problem))

    def _write_error(self, exc: BaseException) -> StoreError:
        """The one-line error of a failure to write: "damaged" only for a corrupt store,
        else the cause the file system shows now, else the one SQLite or the OS gave."""
        if _is_corrupt(exc):
            return self._damaged(exc)
        problem = None if isinstance(exc, OSError) else _fs_problem(self.path)
        problem = problem or _cause(exc, self.path.parent, self.timeout)
        return StoreWriteError(_write_line(self.path, *problem))

    def _damaged(self, exc: BaseException) -> StoreError:
        return StoreError(f"{self.path}: damaged results store ({exc}) -- fix: restore it "
                          "from a copy, or move it away and re-run")

    @contextlib.contextmanager
    def _writing(self) -> Iterator[None]:
        """Turn a failure to write (read-only file or folder, full disk, I/O error, a lock
        held too long) into one :class:`StoreWriteError`; SQL errors (bugs), a duplicate
        key and a write to a store opened read-only stay as they are."""
        try:
            yield
        except (sqlite3.DatabaseError, OSError) as exc:
            if self.readonly or not (isinstance(exc, OSError) or _is_environment(exc)
                                     or _is_corrupt(exc)):
                raise
            raise self._write_error(exc) from None

    def _check_file(self) -> None:
        """Refuse, before SQLite touches it, a file that is not a store (an empty file
        would otherwise be silently turned into a new, empty store)."""
        if not self.path.exists():
            if self.readonly:
                raise StoreError(f"{self.path}: no such results store")
            return
        if not self.path.is_file():
            raise StoreError(f"{self.path}: not a results store (a folder or a special file) "
                             "-- fix: move it away, or give another --results folder")
        if _inode(self.path) in _OPEN:
            # Open in this process already (and so checked): reading it here would close
            # a descriptor of a file SQLite has locked, which drops every POSIX lock this
            # process holds on it (other processes would then miss our commits).
            return
        try:
            with open(self.path, "rb") as fh:
                head = fh.read(len(_SQLITE_MAGIC))
        except OSError as exc:
            raise StoreError(f"{self.path}: cannot read the results store ({exc.strerror}) -- "
                             "fix: check its permissions") from None
        if head != _SQLITE_MAGIC:
            what = "an empty file" if not head else "not an SQLite database"
            raise StoreError(f"{self.path}: not a results store ({what}) -- fix: move the file "
                             "away, or give another --results folder")

    def _create(self) -> None:
        """Make the store whole under a temporary name, then link it into place: another
        process never sees a half-made file (so an empty file can be called damaged),
        and of two processes creating it at once, the first link wins."""
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
        os.close(fd)
        os.unlink(tmp)  # SQLite makes its own file
        try:
            conn = sqlite3.connect(tmp, isolation_level=None)
            try:
                conn.execute("PRAGMA journal_mode = WAL")
                conn.executescript(_SCHEMA)
            finally:
                conn.close()
            with contextlib.suppress(FileExistsError):
                os.link(tmp, self.path)
        finally:
            for suffix in ("", "-wal", "-shm"):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp + suffix)

    def _connect(self) -> sqlite3.Connection:
        before = {s for s in ("-wal", "-shm") if _side(self.path, s).exists()}
        try:
            return self._open()
        except BaseException as exc:
            if not self.readonly:  # a failed open leaves no side file of its own behind
                _drop_new_side_files(self.path, before)
            if not isinstance(exc, sqlite3.DatabaseError):
                raise
            if _is_corrupt(exc):
                raise self._damaged(exc) from None
            if not self.readonly and _is_environment(exc):
                raise self._write_error(exc) from None
            raise StoreError(f"{self.path}: cannot read the results store ({exc}) -- fix: "
                             "check the file and its folder (permissions, disk), then run "
                             "again") from None

    def _open(self) -> sqlite3.Connection:
        if self.readonly:
            conn, self._immutable = _readonly_connection(self.path, self.timeout)
        else:
            conn = sqlite3.connect(self.path, timeout=self.timeout, isolation_level=None)
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(self.timeout * 1000)}")
            # tables first: a store being created by another process commits its tables
            # and its version together, so this order never sees tables without a version
            tables = {n for (n,) in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            version = conn.execute("PRAGMA user_version").fetchone()[0]
            if version == 0 and tables:
                raise StoreError(f"{self.path}: an SQLite database but not a results store "
                                 f"(tables {sorted(tables)}) -- fix: give another --results folder")
            if version > SCHEMA_VERSION:
                raise StoreError(f"{self.path}: schema version {version} is newer than this "
                                 f"idto-study reads ({SCHEMA_VERSION}) -- fix: upgrade idto-study")
            if conn.execute("PRAGMA quick_check(1)").fetchone()[0] != "ok":
                raise _Corrupt("integrity check failed")
            self._check_study(conn, tables)  # before a writer migrates anything
            if self.readonly:
                if version == 0:
                    raise StoreError(f"{self.path}: an empty database, not a results store")
                return conn
            mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                warnings.warn(
                    f"{self.path}: SQLite could not enable WAL mode (got {mode!r}); "
                    "concurrent writers will be slower",
                    RuntimeWarning,
                    stacklevel=3,
                )
            conn.execute(f"PRAGMA synchronous = {self.synchronous}")
            if version < SCHEMA_VERSION:
                script = _SCHEMA if version == 0 else _MIGRATE_1_2
                conn.execute("BEGIN IMMEDIATE")
                try:
                    for statement in script.split(";"):
                        if statement.strip():
                            conn.execute(statement)
                    conn.execute("COMMIT")
                except BaseException:
                    conn.execute("ROLLBACK")
                    raise
        except BaseException:
            conn.close()
            raise
        return conn

    @property
    def _db(self) -> sqlite3.Connection:
        if self._closed:
            raise ValueError(f"ResultStore({str(self.path)!r}) is closed")
        if self._pid != os.getpid():
            # Forked child: never reuse the parent's connection.
            self._pid = os.getpid()
            self._conn = self._connect()
        assert self._conn is not None
        return self._conn

    def _check_study(self, conn: sqlite3.Connection, tables: set[str]) -> None:
        """Refuse a store of another study: the one given, or, for a store reached through
        a symlink, the one its folder names (``RESULTS/<study>/runs.sqlite``)."""
        expected, linked = self.study, self.path.is_symlink() or self.path.parent.is_symlink()
        if expected is None and linked:
            expected = self.path.parent.name
        recorded = _recorded_study(conn, tables) if expected else None
        if recorded is None or recorded == expected:
            return
        via = f" (reached through a symlink to {self.path.resolve()})" if linked else ""
        raise StoreError(f"{self.path}: a store of study {recorded!r}, not of {expected!r}{via} "
                         f"-- fix: remove the link or point it at a store of {expected!r}, or "
                         "give --results a folder of its own")

    def recorded_study(self) -> str | None:
        """The study the store's runs are of: its recorded environment's ``study``, else
        the one study of its runs (None: not known)."""
        tables = {n for (n,) in self._db.execute("SELECT name FROM sqlite_master "
                                                 "WHERE type='table'")}
        return _recorded_study(self._db, tables)

    def _write(self, statements: Iterable[tuple[str, tuple]]) -> list[sqlite3.Cursor]:
        """Run ``statements`` in one ``BEGIN IMMEDIATE`` transaction."""
        with self._writing():
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                cursors = [db.execute(sql, params) for sql, params in statements]
                db.execute("COMMIT")
            except BaseException:
                _rollback(db)
                raise
        return cursors

    def close(self) -> None:
        """Close the database connection (idempotent)."""
        if self._conn is not None and self._pid == os.getpid():
            self._conn.close()
            if _OPEN.get(self._inode, 0) > 1:
                _OPEN[self._inode] -= 1
            else:
                _OPEN.pop(self._inode, None)
        self._conn = None
        self._closed = True

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        return {"path": self.path, "timeout": self.timeout, "synchronous": self.synchronous,
                "readonly": self.readonly, "skip_damaged": self.skip_damaged,
                "study": self.study}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["path"], timeout=state["timeout"], synchronous=state["synchronous"],
                      readonly=state.get("readonly", False),
                      skip_damaged=state.get("skip_damaged", False), study=state.get("study"))

    def __repr__(self) -> str:
        return f"ResultStore({str(self.path)!r})"

    # -- environment ---------------------------------------------------------
    def record_environment(self, info: Mapping[str, Any]) -> None:
        """Record the environment (machine, versions, ...) of this batch.

        The first call stores ``info`` in the ``environment`` table (one
        row per item) and as the first entry of ``environment_history``.
        Later calls never change ``environment``; if ``info`` differs from
        the most recent history entry it is appended to
        ``environment_history`` with a timestamp, so a run resumed on
        another machine is visible.

        Parameters
        ----------
        info : Mapping[str, Any]
            JSON-serialisable (via :func:`to_jsonable`) description.
        """
        info_json = dumps(dict(info), canonical=True)
        items = [(str(k), dumps(v)) for k, v in to_jsonable(dict(info)).items()]
        with self._writing():
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                n_env = db.execute("SELECT COUNT(*) FROM environment").fetchone()[0]
                if n_env == 0:
                    db.executemany("INSERT INTO environment(key, value) VALUES (?, ?)", items)
                last = db.execute("SELECT info FROM environment_history ORDER BY id DESC "
                                  "LIMIT 1").fetchone()
                if last is None or last[0] != info_json:
                    db.execute(
                        "INSERT INTO environment_history(recorded, info) VALUES (?, ?)",
                        (time.time(), info_json),
                    )
                db.execute("COMMIT")
            except BaseException:
                _rollback(db)
                raise

    def environment(self) -> dict[str, Any]:
        """Return the first recorded environment (``{}`` if none).

        Returns
        -------
        dict
            The environment stored by the first :meth:`record_environment`.
        """
        rows = self._db.execute("SELECT key, value FROM environment ORDER BY rowid").fetchall()
        return {k: loads(v) for k, v in rows}

    def environment_history(self) -> list[dict[str, Any]]:
        """Return every distinct environment recorded, oldest first.

        Returns
        -------
        list of dict
            Entries ``{"recorded": unix_time, "info": dict}``.
        """
        rows = self._db.execute("SELECT recorded, info FROM environment_history ORDER BY id").fetchall()
        return [{"recorded": t, "info": loads(info)} for t, info in rows]

    # -- runs ----------------------------------------------------------------
    def has(self, key: str) -> bool:
        """Return whether a run with ``key`` is stored.

        Parameters
        ----------
        key : str
            Run key.

        Returns
        -------
        bool
        """
        return self._db.execute("SELECT 1 FROM runs WHERE key = ?", (key,)).fetchone() is not None

    __contains__ = has

    def keys(self) -> set[str]:
        """Return the set of stored run keys.

        Returns
        -------
        set of str
            Every stored key; a read-only store leaves out the runs it cannot read
            (:meth:`damaged_keys`), so that ``status`` does not count them as done.
        """
        keys = {k for (k,) in self._db.execute("SELECT key FROM runs")}
        return keys - set(self.damaged_keys()) if self.readonly else keys

    def damaged_keys(self) -> list[str]:
        """Keys of the stored runs whose meta or record cannot be read, in insertion order.

        Returns
        -------
        list of str
            Empty for a sound store. SQLite's JSON check picks the suspects (fast: no
            record is decoded in Python), the decoder of :meth:`records` confirms them.
        """
        if self._damaged_keys is not None:
            return list(self._damaged_keys)
        suspects = self._db.execute(
            "SELECT key, meta, record FROM runs WHERE CASE WHEN json_valid(meta) AND "
            "json_valid(record) THEN json_type(meta) != 'object' OR json_type(record) != "
            "'object' ELSE 1 END ORDER BY seq").fetchall()
        out = []
        for key, meta_json, record_json in suspects:
            try:
                self._decode(key, meta_json, record_json)
            except DamagedRecord:
                out.append(key)
        if self._immutable:  # no writer: the answer cannot change
            self._damaged_keys = out
        return list(out)

    def __len__(self) -> int:
        return self._db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]

    def put(
        self,
        key: str,
        record: Mapping[str, Any],
        *,
        meta: Mapping[str, Any] | None = None,
        replace: bool = False,
        inputs: Mapping[str, Any] | None = None,
    ) -> None:
        """Store one run atomically (one transaction).

        Parameters
        ----------
        key : str
            Unique run id, e.g. from :func:`run_key`.
        record : Mapping[str, Any]
            The run's results; converted with :func:`to_jsonable`.
        meta : Mapping[str, Any], optional
            Flat dict of scalar indexing fields.  Stored as JSON in the
            ``meta`` column; the keys ``study``, ``experiment``,
            ``configuration``, ``start_index``, ``ablation_hash``, ``input_hash``
            and ``config_hash`` are also written to their own indexed columns.
        replace : bool, optional
            Overwrite an existing row with the same key.  The replacement
            gets a new ``seq`` (it moves to the end of the insertion order).
        inputs : Mapping[str, Any], optional
            The run's inputs document, stored once under ``meta["config_hash"]``
            in the same transaction (see :meth:`inputs`).

        Raises
        ------
        KeyError
            If ``key`` is already stored and ``replace`` is false.
        TypeError
            If ``record`` or ``meta`` cannot be converted to JSON, or
            ``meta`` is not flat.
        """
        if not isinstance(key, str) or not key:
            raise TypeError(f"key must be a non-empty str, got {key!r}")
        meta_data = to_jsonable(dict(meta or {}))
        for name, value in meta_data.items():
            if isinstance(value, (dict, list)):
                raise TypeError(f"meta must be flat; {name!r} is a {type(value).__name__}")
        record_json = dumps(dict(record))
        meta_json = json.dumps(meta_data, allow_nan=False)
        columns = [meta_data.get(name) for name in INDEXED_META]
        statements = []
        if inputs is not None:
            if not meta_data.get("config_hash"):
                raise TypeError("put: inputs need meta['config_hash'] to be stored under")
            statements.append(("INSERT OR IGNORE INTO inputs(hash, doc) VALUES (?, ?)",
                               (meta_data["config_hash"], dumps(dict(inputs), canonical=True))))
        if self._claims_table():
            statements.append(("DELETE FROM claims WHERE key = ?", (key,)))  # stored: done
        if replace:
            statements.append(("DELETE FROM runs WHERE key = ?", (key,)))
        statements.append(
            (
                "INSERT INTO runs(key, seq, created, "
                + ", ".join(INDEXED_META)
                + ", meta, record) VALUES (?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM runs), ?, "
                + ", ".join("?" * len(INDEXED_META))
                + ", ?, ?)",
                (key, time.time(), *columns, meta_json, record_json),
            )
        )
        try:
            self._write(statements)
        except sqlite3.IntegrityError as exc:
            if self.has(key):
                raise KeyError(f"run {key!r} already stored (pass replace=True to overwrite)") from exc
            raise

    def get(self, key: str, *, with_meta: bool = False) -> dict[str, Any]:
        """Return the record stored under ``key``.

        Parameters
        ----------
        key : str
            Run key.
        with_meta : bool, optional
            Merge the meta fields (and ``"key"``) in, as :meth:`records`.

        Returns
        -------
        dict
            The record, decoded (non-finite floats restored, arrays as lists).

        Raises
        ------
        KeyError
            If no run with ``key`` is stored.
        """
        row = self._db.execute("SELECT key, meta, record FROM runs WHERE key = ?", (key,)).fetchone()
        if row is None:
            raise KeyError(key)
        return self._merge(*row) if with_meta else self._decode(*row)[1]

    def amend(self, key: str, fields: Mapping[str, Any]) -> None:
        """Add ``fields`` to the record stored under ``key``, in place (its meta, position
        and identity kept): for figures derived from the stored record itself, such as a
        judge added after the run was made. ``KeyError`` if nothing is stored there."""
        record = self.get(key)
        record.update(to_jsonable(dict(fields)))
        self._write([("UPDATE runs SET record = ? WHERE key = ?", (dumps(record), key))])

    def _merge(self, key: str, meta_json: str, record_json: str) -> dict[str, Any]:
        meta, record = self._decode(key, meta_json, record_json)
        meta.update(record)
        meta["key"] = key
        return meta

    def _decode(self, key: str, meta_json: str, record_json: str) -> tuple[dict, dict]:
        try:
            meta, record = _meta(meta_json), loads(record_json)
            if not isinstance(meta, dict) or not isinstance(record, dict):
                raise ValueError("not a JSON object")
        except (ValueError, TypeError) as exc:
            raise DamagedRecord(self.path, key, exc) from None
        return meta, record

    def _rows(self) -> list[tuple[str, dict, dict]]:
        """Every row decoded, in insertion order; a damaged one raises
        :class:`DamagedRecord`, or with ``skip_damaged`` is left out (named in ``damaged``)."""
        out, self.damaged = [], []
        for key, meta_json, record_json in self._db.execute(
                "SELECT key, meta, record FROM runs ORDER BY seq"):
            try:
                out.append((key, *self._decode(key, meta_json, record_json)))
            except DamagedRecord:
                if not self.skip_damaged:
                    raise
                self.damaged.append(key)
        return out

    def records(self) -> list[dict[str, Any]]:
        """Return all records in insertion order, each merged with its meta.

        Returns
        -------
        list of dict
            ``{**meta, **record, "key": key}`` per run (record fields win
            over meta fields of the same name).

        Raises
        ------
        DamagedRecord
            A row cannot be decoded (unless the store skips damaged rows).
        """
        return [{**meta, **record, "key": key} for key, meta, record in self._rows()]

    def to_dataframe(self) -> Any:
        """Return one row per run as a :class:`pandas.DataFrame`.

        Returns
        -------
        pandas.DataFrame
            Columns ``key``, the meta fields and the record fields, nested
            dicts flattened with ``'.'`` (``{"a": {"b": 1}}`` -> ``a.b``);
            lists are kept as Python lists.  Rows are in insertion order.
        """
        import pandas as pd  # here, not at import: opening a store for a plan needs no pandas
        flat = []
        for key, meta, record in self._rows():
            row: dict[str, Any] = {"key": key}
            row.update(meta)
            row.update(flatten(record))
            row["key"] = key
            flat.append(row)
        if not flat:
            return pd.DataFrame(columns=["key"])
        columns = list(dict.fromkeys(c for row in flat for c in row))
        return pd.DataFrame.from_records(flat, columns=columns)

    def delete(self, keys: str | Iterable[str]) -> int:
        """Delete runs (one transaction).

        Parameters
        ----------
        keys : str or iterable of str
            Key or keys to delete; unknown keys are ignored.

        Returns
        -------
        int
            Number of rows deleted.
        """
        key_list = [keys] if isinstance(keys, str) else list(keys)
        if not key_list:
            return 0
        cursors = self._write(("DELETE FROM runs WHERE key = ?", (k,)) for k in key_list)
        return sum(max(c.rowcount, 0) for c in cursors)

    # -- claims --------------------------------------------------------------
    def _claims_table(self, create: bool = False) -> bool:
        """Whether the store has its ``claims`` table (made by the first claim, so that
        a store that is only read, or written without claims, is left as it was)."""
        if not getattr(self, "_has_claims", False):
            have = self._db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND "
                                    "name = 'claims'").fetchone() is not None
            if not have and create:
                self._db.execute(_CLAIMS)
                have = True
            self._has_claims = have
        return self._has_claims

    def claim(self, key: str, owner: str, *, stale_after: float = 60.0) -> bool:
        """Claim the run ``key`` for ``owner`` (one transaction); False if another live
        process holds it. A stale claim (its process gone on this host, or no heartbeat
        for ``stale_after`` seconds) is taken over."""
        now, host = time.time(), socket.gethostname()
        with self._writing():
            self._claims_table(create=True)
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                row = db.execute("SELECT owner, host, pid, heartbeat FROM claims WHERE key = ?",
                                 (key,)).fetchone()
                ours = row is None or row[0] == owner or _stale(row[1:], host, now, stale_after)
                if ours:
                    db.execute("INSERT OR REPLACE INTO claims(key, owner, host, pid, heartbeat) "
                               "VALUES (?, ?, ?, ?, ?)", (key, owner, host, os.getpid(), now))
                db.execute("COMMIT")
            except BaseException:
                _rollback(db)
                raise
        return ours

    def release(self, owner: str, keys: Iterable[str] | None = None) -> None:
        """Drop the claims of ``owner`` (all of them, or those of ``keys``)."""
        if not self._claims_table():
            return
        if keys is None:
            self._write([("DELETE FROM claims WHERE owner = ?", (owner,))])
        else:
            self._write(("DELETE FROM claims WHERE key = ? AND owner = ?", (k, owner))
                        for k in keys)

    def claims(self, stale_after: float = 60.0) -> dict[str, dict[str, Any]]:
        """Every claim held now, live or stale.

        Parameters
        ----------
        stale_after : float, optional
            Seconds without a heartbeat after which a claim is stale (as :meth:`claim`).

        Returns
        -------
        dict
            ``key -> {owner, host, pid, heartbeat, stale}``; ``stale``: its process is gone
            (known on its own host only) or silent for ``stale_after`` s, so the next
            claim of the key takes it over.
        """
        if not self._claims_table():  # no process has claimed anything in it yet
            return {}
        rows = self._db.execute("SELECT key, owner, host, pid, heartbeat FROM claims").fetchall()
        now, host = time.time(), socket.gethostname()
        return {k: dict(owner=o, host=h, pid=p, heartbeat=t,
                        stale=_stale((h, p, t), host, now, stale_after))
                for k, o, h, p, t in rows}

    # -- identity ------------------------------------------------------------
    def identities(self) -> dict[str, tuple[str | None, str | None]]:
        """``key -> (input_hash, config_hash)`` of every stored run (None: not recorded,
        a run stored before idto-study recorded run identity)."""
        if self._version() < 2:
            return {k: (None, None) for k in self.keys()}
        rows = self._db.execute("SELECT key, input_hash, config_hash FROM runs")
        out = {k: (h, c) for k, h, c in rows}
        for key in self.damaged_keys() if self.readonly else ():  # as keys(): not done
            out.pop(key, None)
        return out

    def created(self) -> dict[str, float]:
        """``key -> created`` of every stored run: the Unix time it was stored (the
        ``runs.created`` column, which :meth:`to_dataframe` leaves out)."""
        return dict(self._db.execute("SELECT key, created FROM runs").fetchall())

    def inputs(self, config_hash: str) -> dict[str, Any] | None:
        """The inputs document stored under ``config_hash`` (None if unknown)."""
        if self._version() < 2:
            return None
        row = self._db.execute("SELECT doc FROM inputs WHERE hash = ?", (config_hash,)).fetchone()
        return loads(row[0]) if row else None

    def stamp(self, identities: Mapping[str, tuple[str, str, Mapping[str, Any]]]) -> int:
        """Record ``key -> (input_hash, config_hash, inputs)`` on runs stored *without* an
        identity (one transaction); runs that have one are never re-stamped.

        Returns
        -------
        int
            Number of runs stamped.
        """
        statements: list[tuple[str, tuple]] = []
        for key, (ih, ch, doc) in identities.items():
            statements.append(("INSERT OR IGNORE INTO inputs(hash, doc) VALUES (?, ?)",
                               (ch, dumps(dict(doc), canonical=True))))
            statements.append((
                "UPDATE runs SET input_hash = ?, config_hash = ?, meta = json_set(meta, "
                "'$.input_hash', ?, '$.config_hash', ?) WHERE key = ? AND input_hash IS NULL",
                (ih, ch, ih, ch, key)))
        if not statements:
            return 0
        return sum(max(c.rowcount, 0) for c in self._write(statements)[1::2])

    def _version(self) -> int:
        return int(self._db.execute("PRAGMA user_version").fetchone()[0])


#: (device, inode) -> number of stores this process has open on that file.
_OPEN: dict[tuple[int, int], int] = {}


def _inode(path: Path) -> tuple[int, int]:
    try:
        st = path.stat()
    except OSError:
        return (-1, -1)
    return (st.st_dev, st.st_ino)


def beat_claims(path: str | Path, owner: str, stop: Any, period: float,
                timeout: float = 60.0) -> None:
    """Until ``stop`` (a :class:`threading.Event`) is set, mark the claims of ``owner``
    alive every ``period`` s, on a connection of this thread's own (SQLite connections
    are not shared between threads)."""
    conn = sqlite3.connect(path, timeout=timeout, isolation_level=None)
    try:
        while not stop.wait(period):
            conn.execute("UPDATE claims SET heartbeat = ? WHERE owner = ?", (time.time(), owner))
    finally:
        conn.close()


def _stale(holder: tuple[str, int, float], host: str, now: float, stale_after: float) -> bool:
    """Whether a claim ``(host, pid, heartbeat)`` is stale: its process is gone (known only
    on its own host) or it has not beaten for ``stale_after`` seconds."""
    c_host, pid, beat = holder
    if now - beat > stale_after:
        return True
    if c_host != host:
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _meta(meta_json: str) -> dict[str, Any]:
    """Decoded meta; a version-1 store's ``settings_hash`` read under its new name."""
    meta = loads(meta_json)
    if "settings_hash" in meta:
        meta.setdefault("ablation_hash", meta.pop("settings_hash"))
    return meta


def _readonly_connection(path: Path, timeout: float) -> tuple[sqlite3.Connection, bool]:
    """A connection that cannot write, and whether it reads the file as immutable. With no
    ``-wal`` file next to the store, nobody has it open for writing and every commit is in
    the main file: ``immutable=1`` reads it without making the ``-shm``/``-wal`` side files
    (a read-only folder works too). Otherwise (a run is writing) ``mode=ro``, which shares
    the writer's WAL index."""
    uri = path.resolve().as_uri()
    if not _side(path, "-wal").exists():
        return sqlite3.connect(f"{uri}?immutable=1", uri=True, timeout=timeout,
                               isolation_level=None), True
    return sqlite3.connect(f"{uri}?mode=ro", uri=True, timeout=timeout,
                           isolation_level=None), False


def _side(path: Path, suffix: str) -> Path:
    """SQLite's side file ``-wal`` or ``-shm`` of the store at ``path``."""
    return path.with_name(path.name + suffix)


def _rollback(db: sqlite3.Connection) -> None:
    """Roll back what is left of a failed transaction (SQLite may have done it already,
    e.g. on a full disk); a failure here must not hide the one that got us here."""
    if db.in_transaction:
        with contextlib.suppress(sqlite3.Error):
            db.execute("ROLLBACK")


def _recorded_study(conn: sqlite3.Connection, tables: set[str]) -> str | None:
    """The study recorded in a store: its environment's ``study``, else its runs' one."""
    if "environment" in tables:
        row = conn.execute("SELECT value FROM environment WHERE key = 'study'").fetchone()
        with contextlib.suppress(ValueError, TypeError):
            if row is not None and isinstance(name := json.loads(row[0]), str):
                return name
    if "runs" in tables:
        names = conn.execute("SELECT DISTINCT study FROM runs WHERE study IS NOT NULL "
                             "LIMIT 2").fetchall()
        if len(names) == 1:
            return str(names[0][0])
    return None


def _is_corrupt(exc: BaseException) -> bool:
    """Whether SQLite found the store's content corrupt (the only case called damaged)."""
    if isinstance(exc, _Corrupt):
        return True
    name = getattr(exc, "sqlite_errorname", None) or ""
    return isinstance(exc, sqlite3.DatabaseError) and name.startswith(_CORRUPT_CODES)


def _is_environment(exc: BaseException) -> bool:
    """Whether a SQLite error says the store cannot be written or read now (a read-only
    file or folder, a full disk, an I/O error, a lock), not that its content is bad."""
    name = getattr(exc, "sqlite_errorname", None) or ""
    return isinstance(exc, sqlite3.DatabaseError) and name.startswith(_ENVIRONMENT_CODES)


_ELSEWHERE = "or give --results a folder you can write"


def _no_space(folder: Path, free: int | None = None) -> tuple[str, str]:
    if free is None:
        free = _free_space(folder)
    room = "" if free is None else f" ({free // 1024} KiB free)"
    return ("no space left on device", f"free space on the disk of {folder}{room}, then run "
            "again: the runs stored so far are kept")


def _free_space(folder: Path) -> int | None:
    """Bytes this process may still write on the disk of ``folder`` (None: unknown)."""
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    if not st.f_blocks:  # a file system that does not report its size
        return None
    return (st.f_bfree if os.geteuid() == 0 else st.f_bavail) * st.f_frsize


def _fs_problem(path: Path) -> tuple[str, str] | None:
    """Why the store at ``path`` cannot be written, as the file system says now:
    ``(cause, fix)``, or None. It asks ``os.access`` rather than trying an open: closing a
    descriptor of a file SQLite has locked drops every lock this process holds on it."""
    folder = path.parent
    if path.is_dir():
        return "is a folder", "move it away, or give another --results folder"
    try:
        read_only_fs = bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        read_only_fs = False
    if read_only_fs:
        return "read-only file system", f"remount it read-write, {_ELSEWHERE}"
    if path.exists() and not os.access(path, os.W_OK):
        return ("permission denied (read-only file)",
                f"make it writable (chmod u+w {path}), {_ELSEWHERE}")
    for suffix in ("-wal", "-shm"):
        side = _side(path, suffix)
        if side.exists() and not os.access(side, os.W_OK):
            return (f"permission denied (read-only {side.name})",
                    f"make it writable too (chmod u+w {side}); do not delete it, it may "
                    "hold stored runs")
    if not os.access(folder, os.W_OK | os.X_OK):
        return ("permission denied (read-only folder)",
                f"make {folder} writable (SQLite keeps the -wal and -shm files of the store "
                f"next to it), {_ELSEWHERE}")
    free = _free_space(folder)
    if free is not None and free < MIN_FREE:
        return _no_space(folder, free)
    return None


def _cause(exc: BaseException, folder: Path, timeout: float) -> tuple[str, str]:
    """``(cause, fix)`` of a failure to write (in the store's ``folder``) that the file
    system does not show."""
    again = "then run again: the runs stored so far are kept"
    if isinstance(exc, OSError):
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return _no_space(folder)
        if exc.errno == errno.EROFS:
            return "read-only file system", f"remount it read-write, {_ELSEWHERE}"
        if exc.errno in (errno.EACCES, errno.EPERM):
            what = "folder" if exc.filename and Path(exc.filename).is_dir() else "file"
            return (f"permission denied (read-only {what})",
                    f"make {exc.filename or folder} writable, {_ELSEWHERE}")
        if exc.errno == errno.EISDIR:
            return "is a folder", "move it away, or give another --results folder"
        if exc.errno == errno.ENOTDIR:
            return (f"{exc.filename} is on a path through a file",
                    "give --results a folder you can write")
        return f"{exc.strerror or exc}", f"check the disk and the folder, {again}"
    name = getattr(exc, "sqlite_errorname", None) or ""
    free = _free_space(folder)
    if name.startswith("SQLITE_FULL") or (name.startswith("SQLITE_IOERR") and free is not None
                                          and free < _IO_ROOM):
        return _no_space(folder, free)
    if name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")):
        return (f"locked by another process for over {timeout:g} s ({exc})",
                f"let that process finish or stop it, {again}")
    if name.startswith("SQLITE_READONLY"):
        return (f"read-only ({exc})", f"make the store and its folder writable, {again}")
    return f"{exc}", f"check the disk and the folder, {again}"


def _write_line(path: Path, cause: str, fix: str) -> str:
    return f"{path}: cannot write the result store: {cause} -- fix: {fix}"


#: The byte of the ``-shm`` file every SQLite connection holds a shared lock on while it
#: has the store open ("DMS", os_unix.c: ``UNIX_SHM_BASE + SQLITE_SHM_NLOCK``).
_SHM_DMS_BYTE = 128


def _drop_new_side_files(path: Path, before: set[str]) -> None:
    """Remove the ``-wal``/``-shm`` files a failed open made (absent before it) when they
    hold nothing: a ``-wal`` without a frame, and no connection left on the ``-shm`` (the
    test SQLite makes itself before it deletes them). A ``-wal`` with frames is kept: it
    may hold committed runs."""
    wal, shm = _side(path, "-wal"), _side(path, "-shm")
    if before or _inode(path) in _OPEN:  # not ours, or this process uses the store
        return
    with contextlib.suppress(OSError):
        if wal.exists() and wal.stat().st_size > 32:  # 32: the header, no frame
            return
        if shm.exists():
            fd = os.open(shm, os.O_RDWR)
            try:
                fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, _SHM_DMS_BYTE)
            except OSError:  # another process has the store open: it needs them
                os.close(fd)
                return
            try:
                wal.unlink(missing_ok=True)
                shm.unlink()
            finally:
                os.close(fd)  # also drops the lock
        else:
            wal.unlink(missing_ok=True)
