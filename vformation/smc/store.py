"""An SQLite store of finished games, one committed row per game, for resumable SMC runs.

Every finished game is written in its own transaction as soon as its result is known, so
a run killed at any moment keeps every game it finished, and the next run of the same
configuration skips them (see :func:`vformation.smc.runner.run_smc`). The file uses
SQLite's WAL journal; nothing but the standard library's :mod:`sqlite3` is needed to read
it.

Schema (version 1)
------------------
``meta`` — one row per key::

    key    TEXT PRIMARY KEY   -- 'schema_version' ('1'), 'created_at' (ISO 8601, UTC),
    value  TEXT NOT NULL      -- 'package_version' (vformation's version at creation)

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

For example, the success rate of every configuration::

    SELECT label, COUNT(*) AS runs, AVG(won) AS success_rate,
           AVG(CASE WHEN won THEN duration END) AS mean_duration
    FROM runs JOIN configs USING (config_id) GROUP BY config_id;

Examples
--------
>>> import tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "smc.sqlite")
>>> with Store(path) as store:
...     cid = store.register_config({"game": "rbg", "removed": [4]}, label="bird 4")
...     _ = store.add_run(cid, RunRecord(game_index=0, master_seed=1, won=True,
...         duration=12.0, mean_horizon=3.5, steps=12, collisions=0, final_J=5e-4, wall_time=0.3))
...     sorted(store.done_indices(cid))
[0]
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import sqlite3
from dataclasses import dataclass, field
from numbers import Integral, Real
from typing import Any

import numpy as np

__all__ = ["SCHEMA_VERSION", "RunRecord", "Store", "StoreError", "canonical_json", "config_id"]

SCHEMA_VERSION = 1

_SCHEMA = """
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

_RUN_COLUMNS = (
    "game_index, master_seed, won, duration, mean_horizon, steps, collisions, final_J, "
    "wall_time, extra_json"
)


class StoreError(ValueError):
    """The store file cannot be used as asked: what is wrong, and how to fix it."""


@dataclass(frozen=True)
class RunRecord:
    """The outcome of one game.

    Parameters
    ----------
    game_index : int
        The game's index in the sample, ``>= 0``.
    master_seed : int
        The master seed; the game's randomness is
        ``numpy.random.SeedSequence([master_seed, game_index])``.
    won : bool
        Whether the controller won.
    duration : float or None
        Convergence duration in steps (first counted step with ``J < phi``, from the start
        of the counted window); ``None`` when lost.
    mean_horizon : float or None
        Mean planning horizon the controller used.
    steps : int
        Steps played.
    collisions : int
        Collisions counted.
    final_J : float
        Fitness ``J`` at the end of the game.
    wall_time : float
        Seconds the game took. Not part of a record's identity: two records that differ
        only in ``wall_time`` compare equal.
    extra : dict
        Game-specific, JSON-serialisable details.
    """

    game_index: int
    master_seed: int
    won: bool
    duration: float | None
    mean_horizon: float | None
    steps: int
    collisions: int
    final_J: float
    wall_time: float = field(default=0.0, compare=False)
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("game_index", "master_seed", "steps", "collisions"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, Integral) or value < 0:
                raise ValueError(f"RunRecord.{name} must be an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not isinstance(self.won, (bool, np.bool_, Integral)) or self.won not in (0, 1):
            raise ValueError(f"RunRecord.won must be a bool, got {self.won!r}")
        object.__setattr__(self, "won", bool(self.won))
        for name in ("duration", "mean_horizon"):
            value = getattr(self, name)
            if value is not None:
                if isinstance(value, bool) or not isinstance(value, Real) or math.isnan(value):
                    raise ValueError(f"RunRecord.{name} must be a number or None, got {value!r}")
                object.__setattr__(self, name, float(value))
        for name in ("final_J", "wall_time"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, Real):
                raise ValueError(f"RunRecord.{name} must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not isinstance(self.extra, dict):
            raise ValueError(f"RunRecord.extra must be a dict, got {type(self.extra).__name__}")
        try:
            json.dumps(self.extra, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"RunRecord.extra must be JSON-serialisable: {exc}") from None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RunRecord):
            return NotImplemented
        return _identity(self) == _identity(other)

    def __hash__(self) -> int:
        return hash(_identity(self)[:3])

    def to_dict(self) -> dict[str, Any]:
        """The record as a JSON-serialisable dict (``final_J`` NaN becomes ``None``)."""
        return {
            "game_index": self.game_index,
            "master_seed": self.master_seed,
            "won": self.won,
            "duration": self.duration,
            "mean_horizon": self.mean_horizon,
            "steps": self.steps,
            "collisions": self.collisions,
            "final_J": None if math.isnan(self.final_J) else self.final_J,
            "wall_time": self.wall_time,
            "extra": self.extra,
        }


def _identity(record: RunRecord) -> tuple:
    """Everything that makes two records the same game result (not ``wall_time``)."""
    final_j = "nan" if math.isnan(record.final_J) else record.final_J
    return (
        record.game_index,
        record.master_seed,
        record.won,
        record.duration,
        record.mean_horizon,
        record.steps,
        record.collisions,
        final_j,
        canonical_json(record.extra),
    )


def canonical_json(obj: Any) -> str:
    """Canonical JSON of ``obj``: sorted keys, no whitespace, no NaN or infinity.

    Raises
    ------
    ValueError
        If ``obj`` is not JSON-serialisable (the message names the offending type).
    """
    try:
        return json.dumps(
            obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
        )
    except (TypeError, ValueError) as exc:
        raise ValueError(f"configuration must be JSON-serialisable: {exc}") from None


def config_id(config: dict[str, Any]) -> str:
    """The sha256 hex digest of ``canonical_json(config)``: a configuration's identity."""
    return hashlib.sha256(canonical_json(config).encode("utf-8")).hexdigest()


def _package_version() -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("vformation")
    except PackageNotFoundError:
        return "unknown"


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


class Store:
    """An SQLite file of finished games (schema in the module docstring).

    Opening a new or empty file creates the schema; opening an existing store checks its
    ``schema_version``. Use as a context manager, or call :meth:`close`.

    Parameters
    ----------
    path : str or os.PathLike
        The database file (created if missing).
    timeout : float, default 30.0
        Seconds to wait for a lock held by another connection.

    Raises
    ------
    StoreError
        If ``path`` is not an SQLite database, is an SQLite database of something else, or
        has another schema version.
    """

    def __init__(self, path: str | os.PathLike[str], timeout: float = 30.0):
        self.path = os.fspath(path)
        if os.path.isdir(self.path):
            raise StoreError(f"{self.path!r} is a directory; give a file path for the store")
        try:
            self._conn = sqlite3.connect(self.path, timeout=timeout, isolation_level=None)
        except sqlite3.Error as exc:
            raise StoreError(f"cannot open store {self.path!r}: {exc}") from None
        try:
            self._open()
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            raise StoreError(
                f"{self.path!r} is not a usable SQLite database ({exc}); it may be corrupt or "
                "another kind of file: pass another path (e.g. another --db) or move it away"
            ) from None
        except BaseException:
            self._conn.close()
            raise

    # ------------------------------------------------------------------ opening
    def _open(self) -> None:
        conn = self._conn
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")
        conn.execute("PRAGMA foreign_keys=ON")
        tables = {row[0] for row in conn.execute("SELECT name FROM sqlite_master")}
        if not tables:
            self._create()
            return
        if "meta" not in tables:
            raise StoreError(
                f"{self.path!r} is an SQLite database but not a vformation SMC store (no 'meta' "
                f"table; it has {sorted(tables)}): pass another path (e.g. another --db)"
            )
        row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        if row is None or row[0] != str(SCHEMA_VERSION):
            found = None if row is None else row[0]
            raise StoreError(
                f"{self.path!r} has store schema_version {found!r}, this vformation reads "
                f"version {SCHEMA_VERSION}: pass another path (e.g. another --db), or open it "
                "with the vformation version that wrote it"
            )

    def _create(self) -> None:
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    conn.execute(statement)
            conn.executemany(
                "INSERT INTO meta (key, value) VALUES (?, ?)",
                [
                    ("schema_version", str(SCHEMA_VERSION)),
                    ("created_at", _now()),
                    ("package_version", _package_version()),
                ],
            )
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    # --------------------------------------------------------------- lifecycle
    def close(self) -> None:
        """Close the connection (idempotent)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Store({self.path!r})"

    @property
    def conn(self) -> sqlite3.Connection:
        """The open connection (for plain-SQL queries)."""
        if self._conn is None:
            raise StoreError(f"store {self.path!r} is closed")
        return self._conn

    # ----------------------------------------------------------------- configs
    @property
    def meta(self) -> dict[str, str]:
        """The ``meta`` table as a dict."""
        return dict(self.conn.execute("SELECT key, value FROM meta"))

    def register_config(self, config: dict[str, Any], label: str) -> str:
        """Record a configuration (idempotent) and return its ``config_id``.

        Parameters
        ----------
        config : dict
            A JSON-serialisable configuration; its canonical JSON identifies it.
        label : str
            A human-readable name. Registering the same configuration again with another
            label renames it.

        Returns
        -------
        str
            ``config_id``, the sha256 hex digest of the canonical JSON.

        Raises
        ------
        StoreError
            If the store holds this ``config_id`` with a different ``config_json``.
        ValueError
            If ``config`` is not a JSON-serialisable dict or ``label`` is not a string.
        """
        if not isinstance(config, dict):
            raise ValueError(f"config must be a dict, got {type(config).__name__}")
        if not isinstance(label, str):
            raise ValueError(f"label must be a str, got {type(label).__name__}")
        text = canonical_json(config)
        cid = hashlib.sha256(text.encode("utf-8")).hexdigest()
        conn = self.conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            row = conn.execute(
                "SELECT config_json, label FROM configs WHERE config_id = ?", (cid,)
            ).fetchone()
            if row is None:
                conn.execute(
                    "INSERT INTO configs (config_id, config_json, label) VALUES (?, ?, ?)",
                    (cid, text, label),
                )
            elif row[0] != text:
                raise StoreError(
                    f"store {self.path!r} holds config_id {cid[:12]}... with config_json "
                    f"{row[0]!r}, which differs from the given configuration {text!r}: the "
                    "file was edited or written by another canonicalisation; pass another "
                    "path (e.g. another --db)"
                )
            elif row[1] != label:
                conn.execute("UPDATE configs SET label = ? WHERE config_id = ?", (label, cid))
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
        return cid

    def config(self, config_id: str) -> tuple[dict[str, Any], str]:
        """The stored ``(config, label)`` of ``config_id``.

        Raises
        ------
        StoreError
            If ``config_id`` is not registered.
        """
        row = self.conn.execute(
            "SELECT config_json, label FROM configs WHERE config_id = ?", (config_id,)
        ).fetchone()
        if row is None:
            raise StoreError(
                f"config_id {config_id!r} is not registered in {self.path!r}; call "
                "register_config(config, label) first"
            )
        return json.loads(row[0]), row[1]

    def configs(self) -> dict[str, str]:
        """Every registered ``config_id`` and its label."""
        return dict(self.conn.execute("SELECT config_id, label FROM configs ORDER BY label"))

    # -------------------------------------------------------------------- runs
    def done_indices(self, config_id: str) -> set[int]:
        """The game indices of ``config_id`` already stored."""
        rows = self.conn.execute("SELECT game_index FROM runs WHERE config_id = ?", (config_id,))
        return {row[0] for row in rows}

    def master_seed(self, config_id: str) -> int | None:
        """The master seed of the stored runs of ``config_id`` (``None`` if none)."""
        row = self.conn.execute(
            "SELECT master_seed FROM runs WHERE config_id = ? LIMIT 1", (config_id,)
        ).fetchone()
        return None if row is None else row[0]

    def add_run(self, config_id: str, record: RunRecord) -> bool:
        """Commit one finished game, in its own transaction.

        Parameters
        ----------
        config_id : str
            A registered configuration.
        record : RunRecord
            The game's outcome.

        Returns
        -------
        bool
            ``True`` if written; ``False`` if the same result was already stored (an
            identical re-insert is harmless; ``wall_time`` is not compared).

        Raises
        ------
        StoreError
            If ``config_id`` is not registered, the store holds a different result for this
            game index, or its runs of this configuration used another master seed.
        """
        if not isinstance(record, RunRecord):
            raise ValueError(f"record must be a RunRecord, got {type(record).__name__}")
        final_j = None if math.isnan(record.final_J) else record.final_J
        values = (
            config_id,
            record.game_index,
            record.master_seed,
            int(record.won),
            record.duration,
            record.mean_horizon,
            record.steps,
            record.collisions,
            final_j,
            record.wall_time,
            canonical_json(record.extra),
            _now(),
        )
        conn = self.conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            if (
                conn.execute("SELECT 1 FROM configs WHERE config_id = ?", (config_id,)).fetchone()
                is None
            ):
                raise StoreError(
                    f"config_id {config_id!r} is not registered in {self.path!r}; call "
                    "register_config(config, label) first"
                )
            row = conn.execute(
                f"SELECT {_RUN_COLUMNS} FROM runs WHERE config_id = ? AND game_index = ?",
                (config_id, record.game_index),
            ).fetchone()
            if row is not None:
                stored = _record_from_row(row)
                if stored == record:
                    conn.execute("ROLLBACK")
                    return False
                raise StoreError(
                    f"store {self.path!r} already holds a different result for game "
                    f"{record.game_index} of config {config_id[:12]}...: stored {stored}, "
                    f"new {record}; games must be deterministic in (config, master_seed, "
                    "game_index); pass another path (e.g. another --db) for a changed game"
                )
            seed = conn.execute(
                "SELECT master_seed FROM runs WHERE config_id = ? LIMIT 1", (config_id,)
            ).fetchone()
            if seed is not None and seed[0] != record.master_seed:
                raise StoreError(
                    f"store {self.path!r} holds runs of config {config_id[:12]}... with "
                    f"master_seed {seed[0]}, not {record.master_seed}: resume with "
                    f"master_seed={seed[0]}, or pass another path (e.g. another --db)"
                )
            conn.execute(
                "INSERT INTO runs (config_id, game_index, master_seed, won, duration, "
                "mean_horizon, steps, collisions, final_J, wall_time, extra_json, finished_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                values,
            )
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
        return True

    def runs(self, config_id: str) -> list[RunRecord]:
        """Every stored game of ``config_id``, in ``game_index`` order."""
        rows = self.conn.execute(
            f"SELECT {_RUN_COLUMNS} FROM runs WHERE config_id = ? ORDER BY game_index",
            (config_id,),
        )
        return [_record_from_row(row) for row in rows]


def _record_from_row(row: tuple) -> RunRecord:
    (index, seed, won, duration, horizon, steps, collisions, final_j, wall, extra) = row
    return RunRecord(
        game_index=index,
        master_seed=seed,
        won=bool(won),
        duration=duration,
        mean_horizon=horizon,
        steps=steps,
        collisions=collisions,
        final_J=math.nan if final_j is None else final_j,
        wall_time=wall,
        extra=json.loads(extra),
    )
