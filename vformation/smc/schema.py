"""The store's file format: its schema, how a file is created, and how one is checked.

:func:`create` builds a complete store under a temporary name and links it into place,
so two processes creating the same store both end up with the one complete file.
:func:`connect` checks an existing file before anything is written to it — an empty
(0-byte) file, a file that is not SQLite, an SQLite database of something else, a store
of a newer (or unknown) schema version or one whose tables were changed is refused
unchanged — and opens it, read-only when it cannot (or must not) be written; a writable
store of an older version is migrated (see "Versions" below). The file uses SQLite's WAL
journal; nothing but the standard library's :mod:`sqlite3` is needed to read it.

Schema (version 2)
------------------
``meta`` — one row per key::

    key    TEXT PRIMARY KEY   -- 'schema_version' ('2'), 'created_at' (ISO 8601, UTC),
    value  TEXT NOT NULL      -- 'package_version' (vformation's version at creation);
                              -- after a migration: 'migrated_from' ('1'), 'migrated_at'

``configs`` — one row per game configuration::

    config_id    TEXT PRIMARY KEY  -- sha256 hex digest of config_json
    config_json  TEXT NOT NULL     -- canonical JSON: sorted keys, no spaces, UTF-8
    label        TEXT NOT NULL     -- a human-readable name, e.g. 'RBG bird 4'

``runs`` — one row per finished game::

    config_id    TEXT NOT NULL REFERENCES configs(config_id)
    game_index   INTEGER NOT NULL  -- 0, 1, 2, ...: the game's place in the i.i.d. sample
    master_seed  INTEGER NOT NULL  -- the game's randomness is
                                   -- numpy.random.SeedSequence([master_seed, game_index])
    won          INTEGER NOT NULL  -- 1 if the controller won, else 0
    duration     REAL              -- convergence steps; NULL when lost
    mean_horizon REAL              -- mean planning horizon the controller used; NULL if none
    steps        INTEGER NOT NULL  -- steps played
    collisions   INTEGER NOT NULL  -- collisions counted
    final_J      REAL              -- fitness J at the end (NULL stands for NaN)
    wall_time    REAL NOT NULL     -- seconds the game took
    extra_json   TEXT NOT NULL     -- game-specific JSON object, '{}' if none
    finished_at  TEXT NOT NULL     -- ISO 8601 UTC time of the commit
    PRIMARY KEY (config_id, game_index)

``traces`` — at most one row per run, written in the run's transaction (version 2)::

    config_id    TEXT NOT NULL
    game_index   INTEGER NOT NULL
    format       INTEGER NOT NULL  -- the byte form's version (vformation_env.trace, 1)
    n            INTEGER NOT NULL  -- rows of the trace: steps + 1 (t = 0 .. steps)
    data         BLOB NOT NULL     -- GameTrace.to_bytes(): header, then zlib of the
                                   -- signals t, J, VM, CV, UB, mindist, heading,
                                   -- dheading, disp, collisions, horizon
    PRIMARY KEY (config_id, game_index)
    FOREIGN KEY (config_id, game_index) REFERENCES runs(config_id, game_index)

A game stored before traces has no ``traces`` row (``python -m vformation.replay
--fill-traces`` replays such games and adds theirs).

Versions. A version-1 store (no ``traces`` table) opened writable is migrated in one
transaction: the ``traces`` table is created, ``schema_version`` becomes '2' and
``migrated_from``/``migrated_at`` are recorded; every other row is left as it was. One
opened read-only (e.g. the committed store as a source) is read as it is, without
traces. A store of a newer version than :data:`SCHEMA_VERSION` is refused.

For example, the success rate of every configuration::

    SELECT label, COUNT(*) AS runs, AVG(won) AS success_rate,
           AVG(CASE WHEN won THEN duration END) AS mean_duration
    FROM runs JOIN configs USING (config_id) GROUP BY config_id;
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import os
import secrets
import sqlite3
from pathlib import Path

from .errors import StoreError, sqlite_cause

__all__ = [
    "SCHEMA_VERSION",
    "TABLES",
    "check_header",
    "connect",
    "create",
    "has_traces",
    "stored_version",
    "unwritable_reason",
    "utc_now",
]

SCHEMA_VERSION = 2

#: The versions this code reads (older ones are migrated when opened writable).
READABLE_VERSIONS = (1, 2)

_HEADER = b"SQLite format 3\x00"

#: The columns every store of this schema version has, table by table, in schema order.
TABLES = {
    "meta": ("key", "value"),
    "configs": ("config_id", "config_json", "label"),
    "runs": (
        "config_id", "game_index", "master_seed", "won", "duration", "mean_horizon", "steps",
        "collisions", "final_J", "wall_time", "extra_json", "finished_at",
    ),
    "traces": ("config_id", "game_index", "format", "n", "data"),
}  # fmt: skip

#: The tables of each readable version.
_VERSION_TABLES = {1: ("meta", "configs", "runs"), 2: tuple(TABLES)}

_TRACES_TABLE = """
CREATE TABLE IF NOT EXISTS traces (
    config_id  TEXT NOT NULL,
    game_index INTEGER NOT NULL,
    format     INTEGER NOT NULL,
    n          INTEGER NOT NULL CHECK (n >= 1),
    data       BLOB NOT NULL,
    PRIMARY KEY (config_id, game_index),
    FOREIGN KEY (config_id, game_index) REFERENCES runs(config_id, game_index)
)
"""

_SCHEMA = (
    """
CREATE TABLE meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE configs (
    config_id   TEXT PRIMARY KEY,
    config_json TEXT NOT NULL,
    label       TEXT NOT NULL
);
CREATE TABLE runs (
    config_id    TEXT NOT NULL REFERENCES configs(config_id),
    game_index   INTEGER NOT NULL,
    master_seed  INTEGER NOT NULL,
    won          INTEGER NOT NULL CHECK (won IN (0, 1)),
    duration     REAL,
    mean_horizon REAL,
    steps        INTEGER NOT NULL,
    collisions   INTEGER NOT NULL,
    final_J      REAL,
    wall_time    REAL NOT NULL,
    extra_json   TEXT NOT NULL,
    finished_at  TEXT NOT NULL,
    PRIMARY KEY (config_id, game_index)
);
"""
    + _TRACES_TABLE
)


def utc_now() -> str:
    """The current UTC time in ISO 8601, to the second (``created_at``, ``finished_at``)."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _package_version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("vformation")
    except PackageNotFoundError:
        return "unknown"


# -------------------------------------------------------------------------- creating
def create(path: str) -> None:
    """Build a complete store under a temporary name and link it to ``path``.

    ``os.link`` fails if the name exists, so of two processes creating the same store
    the second keeps the first one's file, never a half-made one.

    Raises
    ------
    StoreError
        If the store cannot be created (e.g. the folder is not writable).
    """
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    tmp = os.path.join(folder, f".{base}.{os.getpid()}-{secrets.token_hex(4)}.creating")
    try:
        try:
            conn = sqlite3.connect(tmp, isolation_level=None)
            try:
                conn.execute("PRAGMA journal_mode=WAL")
                conn.execute("BEGIN IMMEDIATE")
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        conn.execute(statement)
                conn.executemany(
                    "INSERT INTO meta (key, value) VALUES (?, ?)",
                    [
                        ("schema_version", str(SCHEMA_VERSION)),
                        ("created_at", utc_now()),
                        ("package_version", _package_version()),
                    ],
                )
                conn.execute("COMMIT")
            finally:
                conn.close()
        except sqlite3.Error as exc:
            cause, _ = sqlite_cause(exc, 0.0)
            raise StoreError(
                f"cannot create store {path!r}: {cause} ({exc}); pass a path in a "
                "writable folder (--db, or set VFORMATION_DB)"
            ) from None
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass  # another process created it first: use its store
        except OSError as exc:
            if exc.errno in (errno.EACCES, errno.EROFS, errno.ENOSPC, errno.ENOENT):
                raise StoreError(
                    f"cannot create store {path!r}: {exc.strerror}; pass a path "
                    "in a writable folder (--db, or set VFORMATION_DB)"
                ) from None
            _copy_exclusively(tmp, path)  # a file system without hard links
    except OSError as exc:
        raise StoreError(
            f"cannot create store {path!r}: {exc.strerror}; pass a path in a "
            "writable folder (--db, or set VFORMATION_DB)"
        ) from None
    finally:
        for leftover in (tmp, tmp + "-wal", tmp + "-shm", tmp + "-journal"):
            with contextlib.suppress(FileNotFoundError):
                os.remove(leftover)


def _copy_exclusively(tmp: str, path: str) -> None:
    """Where hard links are not supported: claim the name with ``O_EXCL``, then copy."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        return
    with os.fdopen(fd, "wb") as out, open(tmp, "rb") as src:
        out.write(src.read())
        out.flush()
        os.fsync(out.fileno())


# -------------------------------------------------------------------------- checking
def _header(path: str) -> bytes:
    with open(path, "rb") as f:
        return f.read(100)


def check_header(path: str) -> None:
    """Refuse, before any SQL, a file that is empty or not SQLite.

    Raises
    ------
    StoreError
        If ``path`` cannot be read, is empty, or lacks the SQLite header.
    """
    try:
        header = _header(path)
    except OSError as exc:
        raise StoreError(
            f"cannot read store {path!r}: {exc.strerror}; check the file's "
            "permissions, or pass another --db"
        ) from None
    if not header:
        raise StoreError(
            f"{path!r} is an empty file (0 bytes), not a vformation SMC store; "
            "vformation creates a store where no file is: delete the empty file, or "
            "pass another path (e.g. another --db)"
        )
    if not header.startswith(_HEADER):
        raise StoreError(
            f"{path!r} is not a usable SQLite database (no SQLite header); it may be "
            "corrupt or another kind of file: pass another path (e.g. another --db) or "
            "move it away"
        )


def unwritable_reason(path: str) -> str | None:
    """Why ``path`` cannot be written, or ``None`` (as far as the OS tells beforehand)."""
    if not os.access(path, os.W_OK):
        return "the file is not writable"
    folder = os.path.dirname(os.path.abspath(path))
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"its folder {folder!r} is not writable (SQLite keeps -wal and -shm files there)"
    return None


def _validate(conn: sqlite3.Connection, path: str) -> None:
    """Refuse a database that is not a vformation store of a readable schema version."""
    tables = {row[0] for row in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if not tables:
        raise StoreError(
            f"{path!r} is an SQLite database without tables, not a vformation SMC "
            "store; vformation creates a store where no file is: delete it, or pass "
            "another path (e.g. another --db)"
        )
    if "meta" not in tables and not {"configs", "runs"} <= tables:
        raise StoreError(
            f"{path!r} is an SQLite database but not a vformation SMC store (no 'meta' "
            f"table; it has {sorted(tables)}): pass another path (e.g. another --db)"
        )
    row = None
    version = SCHEMA_VERSION
    if "meta" in tables:
        try:
            row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        except sqlite3.OperationalError:
            row = None
        if row is not None:
            readable = {str(v): v for v in READABLE_VERSIONS}
            if row[0] not in readable:
                raise StoreError(
                    f"{path!r} has store schema_version {row[0]!r}, this vformation reads "
                    f"versions {', '.join(readable)}: pass another path (e.g. another "
                    "--db), or open it with the vformation version that wrote it"
                )
            version = readable[row[0]]
    problems = []
    for table in _VERSION_TABLES[version]:
        columns = TABLES[table]
        if table not in tables:
            problems.append(f"table {table!r} is missing")
            continue
        have = {row[1] for row in conn.execute(f"PRAGMA table_info({table})")}
        lacking = [c for c in columns if c not in have]
        if lacking:
            problems.append(f"table {table!r} lacks the column(s) {', '.join(lacking)}")
    if row is None and not problems:
        problems.append("'meta' has no schema_version")
    if problems:
        raise StoreError(
            f"{path!r} is a vformation SMC store whose schema was changed outside "
            f"vformation ({'; '.join(problems)}): restore it from a backup, or pass "
            "another path (e.g. another --db); nothing was written to it"
        )


def stored_version(conn: sqlite3.Connection) -> int:
    """The ``schema_version`` of a store that passed the checks of :func:`connect`."""
    row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    return int(row[0])


def has_traces(conn: sqlite3.Connection) -> bool:
    """Whether the store has the ``traces`` table (version 2 and later)."""
    row = conn.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'traces'"
    ).fetchone()
    return row is not None


def _migrate(conn: sqlite3.Connection) -> None:
    """Bring a writable store of an older version to :data:`SCHEMA_VERSION`, in one transaction.

    Version 1 to 2: create ``traces``, set ``schema_version``, record
    ``migrated_from`` and ``migrated_at``. The version is read again inside the
    transaction, so of two processes migrating at once the second finds nothing to do.
    """
    if stored_version(conn) == SCHEMA_VERSION:
        return
    conn.execute("BEGIN IMMEDIATE")
    try:
        old = stored_version(conn)
        if old == 1:
            conn.execute(_TRACES_TABLE)
            conn.executemany(
                "INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                [
                    ("schema_version", str(SCHEMA_VERSION)),
                    ("migrated_from", str(old)),
                    ("migrated_at", utc_now()),
                ],
            )
        conn.execute("COMMIT")
    except BaseException:
        if conn.in_transaction:
            with contextlib.suppress(sqlite3.Error):
                conn.execute("ROLLBACK")
        raise


# -------------------------------------------------------------------------- connecting
def _connect_read_only(path: str, timeout: float) -> sqlite3.Connection:
    """A connection that cannot write, and leaves no -wal or -shm file behind.

    A WAL database read with ``mode=ro`` creates its -wal and -shm files (and cannot,
    in a read-only folder); when no writer has it open (no -wal file), it is read as
    ``immutable=1`` instead, which opens nothing beside it. Otherwise (a writer is at
    work, or a rollback journal) ``mode=ro`` takes the ordinary shared locks.
    """
    header = _header(path)
    wal = len(header) > 19 and header[18] == 2 and header[19] == 2
    if wal and not os.path.exists(path + "-wal"):
        query = "immutable=1"
    else:
        query = "mode=ro"
    uri = f"{Path(os.path.abspath(path)).as_uri()}?{query}"
    return sqlite3.connect(uri, timeout=timeout, isolation_level=None, uri=True)


def connect(
    path: str, timeout: float, read_only_reason: str | None
) -> tuple[sqlite3.Connection, str | None]:
    """Check the store at ``path`` read-only, then open it for writing if it may be written.

    Parameters
    ----------
    path : str
        An existing file that passed :func:`check_header`.
    timeout : float
        Seconds a connection waits for another process's lock.
    read_only_reason : str or None
        Why the store must not be written (``None``: open it for writing if SQLite can).

    Returns
    -------
    (sqlite3.Connection, str or None)
        The connection (autocommit; WAL, ``synchronous=FULL`` and foreign keys when
        writable), and why it is read-only (``None`` when writable). A writable store
        of an older version is migrated first (see the module docstring); a read-only
        one is left as it is (:func:`has_traces` tells whether it has traces).

    Raises
    ------
    StoreError
        If the file is not a usable store of a readable schema version (nothing is
        written).
    sqlite3.Error
        If SQLite fails otherwise.
    """
    try:
        conn = _connect_read_only(path, timeout)
    except sqlite3.Error as exc:
        raise StoreError(f"cannot open store {path!r}: {exc}") from None
    try:
        _validate(conn, path)
    except sqlite3.DatabaseError as exc:
        conn.close()
        raise StoreError(
            f"{path!r} is not a usable SQLite database ({exc}); it may be corrupt or "
            "another kind of file: pass another path (e.g. another --db) or move it away"
        ) from None
    except BaseException:
        conn.close()
        raise
    if read_only_reason is not None:
        return conn, read_only_reason
    conn.close()
    conn = sqlite3.connect(path, timeout=timeout, isolation_level=None)
    try:
        if conn.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
            conn.execute("PRAGMA journal_mode=WAL")
    except sqlite3.OperationalError as exc:
        conn.close()
        if "readonly" not in str(exc):
            raise
        return _connect_read_only(path, timeout), f"SQLite cannot write it: {exc}"
    conn.execute("PRAGMA synchronous=FULL")
    conn.execute("PRAGMA foreign_keys=ON")
    try:
        _migrate(conn)
    except sqlite3.OperationalError as exc:
        conn.close()
        if "readonly" not in str(exc):
            raise
        return _connect_read_only(path, timeout), f"SQLite cannot write it: {exc}"
    return conn, None
