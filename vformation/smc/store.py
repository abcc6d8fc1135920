"""The SQLite store of finished games, one committed row per game, for resumable SMC runs.

Every finished game is written in its own transaction as soon as its result is known, so
a run killed at any moment keeps every game it finished, and the next run of the same
configuration skips them (see :func:`vformation.smc.runner.run_smc`). Nothing but the
standard library's :mod:`sqlite3` is needed to read the file; its schema, and how a file
is created and checked, are in :mod:`vformation.smc.schema`.

A file is checked before anything is written to it and left unchanged when refused; a
store that cannot be written is opened read-only; failures of SQLite (a full disk, a
lock held too long, a changed schema) raise one-line :class:`StoreError` messages.
:func:`vformation.smc.locations.open_store` gives the store a command uses by default.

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

import contextlib
import json
import math
import os
import sqlite3
from collections.abc import Iterable, Iterator
from numbers import Real
from typing import Any

from vformation_env.trace import TRACE_FORMAT, GameTrace

from . import schema
from .errors import StoreError, sqlite_cause
from .records import RunRecord, canonical_json, config_id

__all__ = ["DEFAULT_TIMEOUT", "RunRecord", "Store", "StoreError", "config_id"]

#: Seconds a store waits for a lock another process holds before giving up.
DEFAULT_TIMEOUT = 30.0

#: The columns of ``runs`` that make a :class:`RunRecord`, in its fields' order.
_RUN_COLUMNS = (
    "game_index, master_seed, won, duration, mean_horizon, steps, collisions, final_J, "
    "wall_time, extra_json"
)

_INSERT_RUN = (
    f"INSERT INTO runs ({', '.join(schema.TABLES['runs'])}) "
    f"VALUES ({', '.join('?' * len(schema.TABLES['runs']))})"
)

_INSERT_TRACE = "INSERT INTO traces (config_id, game_index, format, n, data) VALUES (?, ?, ?, ?, ?)"


class Store:
    """An SQLite file of finished games (schema in :mod:`vformation.smc.schema`).

    Opening a missing file creates a store there (built beside it under a temporary name
    and linked into place, so two processes creating it at once both end up with the
    same complete store). An existing file is checked before anything is written to it:
    an empty (0-byte) file, a file that is not SQLite, an SQLite database of something
    else, a store of another schema version or one whose tables were changed is refused
    unchanged. A store that cannot be written (the file or its folder read-only) is
    opened read-only: its games can be read, and a write raises :class:`StoreError`.
    Use as a context manager, or call :meth:`close`.

    Parameters
    ----------
    path : str or os.PathLike
        The database file (created if missing, unless ``read_only``).
    timeout : float, optional
        Seconds to wait for a lock held by another connection (default
        :data:`DEFAULT_TIMEOUT`, 30 s); ``> 0``.
    read_only : bool, default False
        Open without write access and never create the file.
    sources : iterable of str or os.PathLike, default ()
        Other stores, opened read-only, whose games count as stored: the reads
        (:meth:`configs`, :meth:`config`, :meth:`done_indices`, :meth:`master_seed`,
        :meth:`runs`, :meth:`trace`, :meth:`traces`) see this store's games and, for
        game indices it lacks, theirs (with the same master seed); writes go to this
        store only.

    Notes
    -----
    A store of schema version 1 (before traces) opened writable is migrated to
    version 2 (:mod:`vformation.smc.schema`, "Versions"), keeping every row; opened
    read-only it is read as it is and has no traces (:attr:`has_traces`).

    Raises
    ------
    StoreError
        If ``path`` cannot be opened or created, or is refused (see above); the message
        names the file, the cause and what to do.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        timeout: float | None = None,
        *,
        read_only: bool = False,
        sources: Iterable[str | os.PathLike[str]] = (),
    ):
        self.path = os.fspath(path)
        self._conn: sqlite3.Connection | None = None
        self._has_traces = False
        self.sources: tuple[Store, ...] = ()
        timeout = DEFAULT_TIMEOUT if timeout is None else timeout
        if isinstance(timeout, bool) or not isinstance(timeout, Real) or not timeout > 0:
            raise ValueError(f"timeout must be a number of seconds > 0, got {timeout!r}")
        self.timeout = float(timeout)
        if os.path.isdir(self.path):
            raise StoreError(f"{self.path!r} is a directory; give a file path for the store")
        if not os.path.exists(self.path):
            if read_only:
                raise StoreError(
                    f"no SMC store at {self.path!r}: run 'vformation smc' or 'vformation "
                    "reproduce' first, or pass another --db"
                )
            schema.create(self.path)
        self._read_only_reason: str | None = "opened read-only" if read_only else None
        try:
            schema.check_header(self.path)
            if self._read_only_reason is None:
                self._read_only_reason = schema.unwritable_reason(self.path)
            self._conn, self._read_only_reason = schema.connect(
                self.path, self.timeout, self._read_only_reason
            )
            self._has_traces = schema.has_traces(self._conn)
        except sqlite3.Error as exc:
            self.close()
            cause, todo = sqlite_cause(exc, self.timeout)
            raise StoreError(f"cannot open store {self.path!r}: {cause} ({exc}); {todo}") from None
        except BaseException:
            self.close()
            raise
        opened = []
        try:
            for source in sources:
                if os.path.exists(source) and os.path.samefile(source, self.path):
                    continue
                opened.append(Store(source, self.timeout, read_only=True))
        except BaseException:
            for store in opened:
                store.close()
            self.close()
            raise
        self.sources = tuple(opened)

    @contextlib.contextmanager
    def _sql(self, doing: str) -> Iterator[sqlite3.Connection]:
        """Run SQL for ``doing``; roll back and raise :class:`StoreError` if SQLite fails."""
        conn = self.conn
        try:
            yield conn
        except BaseException as exc:
            if conn.in_transaction:
                with contextlib.suppress(sqlite3.Error):
                    conn.execute("ROLLBACK")
            if isinstance(exc, sqlite3.Error):
                cause, todo = sqlite_cause(exc, self.timeout)
                raise StoreError(
                    f"cannot {doing} in store {self.path!r}: {cause} ({exc}); {todo}; the "
                    "games stored before are kept"
                ) from None
            raise

    # --------------------------------------------------------------- lifecycle
    def close(self) -> None:
        """Close the connection and those of the sources (idempotent)."""
        for source in self.sources:
            source.close()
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

    @property
    def has_traces(self) -> bool:
        """Whether this store (not its sources) has the ``traces`` table (version >= 2)."""
        return self._has_traces

    @property
    def writable(self) -> bool:
        """Whether games can be written (``False`` for a store opened read-only)."""
        return self._read_only_reason is None

    def require_writable(self, doing: str) -> None:
        """Raise :class:`StoreError` naming ``doing`` if the store is read-only.

        Parameters
        ----------
        doing : str
            What needs writing, e.g. ``"store 12 new games"``.
        """
        if self._read_only_reason is not None:
            raise StoreError(
                f"cannot {doing}: store {self.path!r} is read-only ({self._read_only_reason}); "
                "make it writable, or pass another --db (the games it holds can be read)"
            )

    # ----------------------------------------------------------------- configs
    @property
    def meta(self) -> dict[str, str]:
        """The ``meta`` table as a dict."""
        with self._sql("read the meta table") as conn:
            return dict(conn.execute("SELECT key, value FROM meta"))

    def register_config(self, config: dict[str, Any], label: str) -> str:
        """Record a configuration (idempotent) and return its ``config_id``.

        Parameters
        ----------
        config : dict
            A JSON-serialisable configuration; its canonical JSON identifies it.
        label : str
            A human-readable name. Registering the same configuration again with another
            label renames it (not in a read-only store).

        Returns
        -------
        str
            ``config_id``, the sha256 hex digest of the canonical JSON.

        Raises
        ------
        StoreError
            If the store holds this ``config_id`` with a different ``config_json``, or must
            record it but is read-only.
        ValueError
            If ``config`` is not a JSON-serialisable dict or ``label`` is not a string.
        """
        if not isinstance(config, dict):
            raise ValueError(f"config must be a dict, got {type(config).__name__}")
        if not isinstance(label, str):
            raise ValueError(f"label must be a str, got {type(label).__name__}")
        text = canonical_json(config)
        cid = config_id(config)
        if not self.writable:
            row = self._config_row(cid)
            if row is None:
                self.require_writable(f"record the configuration {label!r}")
            self._check_same_config(cid, row[0], text)
            return cid
        with self._sql(f"record the configuration {label!r}") as conn:
            conn.execute("BEGIN IMMEDIATE")
            row = self._own_config_row(cid)
            if row is None:
                conn.execute(
                    "INSERT INTO configs (config_id, config_json, label) VALUES (?, ?, ?)",
                    (cid, text, label),
                )
            else:
                self._check_same_config(cid, row[0], text)
                if row[1] != label:
                    conn.execute("UPDATE configs SET label = ? WHERE config_id = ?", (label, cid))
            conn.execute("COMMIT")
        return cid

    def _check_same_config(self, cid: str, stored: str, text: str) -> None:
        if stored != text:
            raise StoreError(
                f"store {self.path!r} holds config_id {cid[:12]}... with config_json "
                f"{stored!r}, which differs from the given configuration {text!r}: the "
                "file was edited or written by another canonicalisation; pass another "
                "path (e.g. another --db)"
            )

    def _own_config_row(self, config_id: str) -> tuple[str, str] | None:
        """``(config_json, label)`` of ``config_id`` in this store (not its sources)."""
        with self._sql("read a configuration") as conn:
            return conn.execute(
                "SELECT config_json, label FROM configs WHERE config_id = ?", (config_id,)
            ).fetchone()

    def _not_registered(self, config_id: str) -> StoreError:
        return StoreError(
            f"config_id {config_id!r} is not registered in {self.path!r}; call "
            "register_config(config, label) first"
        )

    def _config_row(self, config_id: str) -> tuple[str, str] | None:
        """``(config_json, label)`` from this store or, failing that, a source."""
        row = self._own_config_row(config_id)
        for source in self.sources:
            if row is not None:
                break
            row = source._config_row(config_id)
        return row

    def config(self, config_id: str) -> tuple[dict[str, Any], str]:
        """The stored ``(config, label)`` of ``config_id``.

        Raises
        ------
        StoreError
            If ``config_id`` is not registered.
        """
        row = self._config_row(config_id)
        if row is None:
            raise self._not_registered(config_id)
        return json.loads(row[0]), row[1]

    def configs(self) -> dict[str, str]:
        """Every registered ``config_id`` and its label (of the sources too), by label."""
        merged: dict[str, str] = {}
        for source in reversed(self.sources):
            merged.update(source.configs())
        with self._sql("read the configurations") as conn:
            merged.update(conn.execute("SELECT config_id, label FROM configs"))
        return dict(sorted(merged.items(), key=lambda item: (item[1], item[0])))

    # -------------------------------------------------------------------- runs
    def _own_seed(self, config_id: str) -> int | None:
        with self._sql("read the runs") as conn:
            row = conn.execute(
                "SELECT master_seed FROM runs WHERE config_id = ? LIMIT 1", (config_id,)
            ).fetchone()
        return None if row is None else row[0]

    def require_master_seed(
        self, config_id: str, master_seed: int, label: str | None = None
    ) -> None:
        """Raise :class:`StoreError` if this store's runs of ``config_id`` have another seed.

        A store holds one sample of a configuration: its own runs fix the master seed
        (the sources' games of another seed are left out, see :meth:`runs`).

        Parameters
        ----------
        config_id : str
        master_seed : int
            The seed of the games to add.
        label : str, optional
            The configuration's name in the message (default: its ``config_id``'s start).
        """
        seed = self._own_seed(config_id)
        if seed is not None and seed != master_seed:
            name = f"config {config_id[:12]}..." if label is None else repr(label)
            raise StoreError(
                f"store {self.path!r} holds runs of {name} with master_seed {seed}, not "
                f"{master_seed}: resume with master_seed={seed}, or pass another path "
                "(e.g. another --db)"
            )

    def _source_seed(self, config_id: str, master_seed: int | None) -> int | None:
        """The master seed whose games the sources contribute (see :meth:`runs`)."""
        own = self._own_seed(config_id)
        return own if own is not None else master_seed

    def done_indices(self, config_id: str, master_seed: int | None = None) -> set[int]:
        """The game indices of ``config_id`` already stored (here or in a source).

        Parameters
        ----------
        config_id : str
        master_seed : int, optional
            With sources: the seed whose games count from them when this store has no
            runs of ``config_id`` (default: :meth:`master_seed`), as in :meth:`runs`.
        """
        with self._sql("read the runs") as conn:
            rows = conn.execute("SELECT game_index FROM runs WHERE config_id = ?", (config_id,))
            done = {row[0] for row in rows}
        if self.sources:
            seed = self._source_seed(config_id, master_seed)
            for source in self.sources:
                if seed is None or source.master_seed(config_id) == seed:
                    done |= source.done_indices(config_id)
                    seed = source.master_seed(config_id)
        return done

    def master_seed(self, config_id: str, *, sources: bool = True) -> int | None:
        """The master seed of the stored runs of ``config_id`` (``None`` if none).

        This store's own runs decide; without any (and with ``sources``), the first
        source that has runs.
        """
        seed = self._own_seed(config_id)
        for source in self.sources if sources else ():
            if seed is not None:
                break
            seed = source.master_seed(config_id)
        return seed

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
            identical re-insert is harmless; ``wall_time`` and the trace are not
            compared).

        Notes
        -----
        ``record.trace``, when given, is written in the same transaction as the run
        row, so a game is never stored with half of it. Re-adding a stored game whose
        row has no trace yet adds the record's trace (and still returns ``False``).

        Raises
        ------
        StoreError
            If ``config_id`` is not registered, the store holds a different result for this
            game index, or its runs of this configuration used another master seed; or if
            the write fails (read-only store, full disk, a lock held longer than the
            timeout): the games committed before stay.
        """
        if not isinstance(record, RunRecord):
            raise ValueError(f"record must be a RunRecord, got {type(record).__name__}")
        self.require_writable(f"store game {record.game_index}")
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
            schema.utc_now(),
        )
        with self._sql(f"store game {record.game_index}") as conn:
            conn.execute("BEGIN IMMEDIATE")
            if self._own_config_row(config_id) is None:
                raise self._not_registered(config_id)
            row = conn.execute(
                f"SELECT {_RUN_COLUMNS} FROM runs WHERE config_id = ? AND game_index = ?",
                (config_id, record.game_index),
            ).fetchone()
            if row is not None:
                stored = _record_from_row(row)
                if stored == record:
                    if (
                        record.trace is not None
                        and self._own_trace_row(config_id, record.game_index) is None
                    ):
                        self._insert_trace(conn, config_id, record.game_index, record.trace)
                        conn.execute("COMMIT")
                    else:
                        conn.execute("ROLLBACK")
                    return False
                raise StoreError(
                    f"store {self.path!r} already holds a different result for game "
                    f"{record.game_index} of config {config_id[:12]}...: stored {stored}, "
                    f"new {record}; games must be deterministic in (config, master_seed, "
                    "game_index); pass another path (e.g. another --db) for a changed game"
                )
            self.require_master_seed(config_id, record.master_seed)
            conn.execute(_INSERT_RUN, values)
            if record.trace is not None:
                self._insert_trace(conn, config_id, record.game_index, record.trace)
            conn.execute("COMMIT")
        return True

    # ------------------------------------------------------------------ traces
    def _insert_trace(
        self, conn: sqlite3.Connection, config_id: str, game_index: int, trace: GameTrace
    ) -> None:
        if not self._has_traces:  # a writable store was migrated when opened
            raise StoreError(f"store {self.path!r} has no traces table (schema version 1)")
        conn.execute(
            _INSERT_TRACE, (config_id, game_index, TRACE_FORMAT, len(trace), trace.to_bytes())
        )

    def _own_trace_row(self, config_id: str, game_index: int) -> tuple[int, int, bytes] | None:
        if not self._has_traces:
            return None
        with self._sql("read a trace") as conn:
            return conn.execute(
                "SELECT format, n, data FROM traces WHERE config_id = ? AND game_index = ?",
                (config_id, game_index),
            ).fetchone()

    def _decode(self, config_id: str, game_index: int, row: tuple) -> GameTrace:
        fmt, n, data = row
        try:
            trace = GameTrace.from_bytes(data)
        except ValueError as exc:
            raise StoreError(
                f"cannot read the trace of game {game_index} of config {config_id[:12]}... "
                f"in store {self.path!r}: {exc}"
            ) from None
        if fmt != TRACE_FORMAT or n != len(trace):
            raise StoreError(
                f"the trace row of game {game_index} of config {config_id[:12]}... in store "
                f"{self.path!r} says format {fmt}, n = {n}; its data is format "
                f"{TRACE_FORMAT}, n = {len(trace)}: the file was edited outside vformation"
            )
        return trace

    def add_trace(self, config_id: str, game_index: int, trace: GameTrace) -> bool:
        """Store the trace of a game stored here without one (e.g. one replayed).

        Parameters
        ----------
        config_id : str
        game_index : int
            A game in this store's own ``runs`` (not a source's).
        trace : GameTrace
            Of length ``steps + 1`` of the stored game.

        Returns
        -------
        bool
            ``True`` if written; ``False`` if an equal trace was stored already.

        Raises
        ------
        StoreError
            If the game is not stored here, a different trace is, the lengths disagree,
            or the write fails (read-only store, full disk, lock).
        """
        if not isinstance(trace, GameTrace):
            raise ValueError(f"trace must be a GameTrace, got {type(trace).__name__}")
        self.require_writable(f"store the trace of game {game_index}")
        with self._sql(f"store the trace of game {game_index}") as conn:
            conn.execute("BEGIN IMMEDIATE")
            row = conn.execute(
                "SELECT steps FROM runs WHERE config_id = ? AND game_index = ?",
                (config_id, game_index),
            ).fetchone()
            if row is None:
                raise StoreError(
                    f"store {self.path!r} holds no game {game_index} of config "
                    f"{config_id[:12]}...: store the game (add_run) before its trace"
                )
            if len(trace) != row[0] + 1:
                raise StoreError(
                    f"the trace of game {game_index} has {len(trace)} rows, the stored "
                    f"game {row[0]} steps (steps + 1 = {row[0] + 1} rows expected)"
                )
            stored = self._own_trace_row(config_id, game_index)
            if stored is not None:
                conn.execute("ROLLBACK")
                if self._decode(config_id, game_index, stored) == trace:
                    return False
                raise StoreError(
                    f"store {self.path!r} already holds a different trace for game "
                    f"{game_index} of config {config_id[:12]}...; games must be "
                    "deterministic in (config, master_seed, game_index)"
                )
            self._insert_trace(conn, config_id, game_index, trace)
            conn.execute("COMMIT")
        return True

    def missing_traces(self, config_id: str) -> list[int]:
        """The game indices of ``config_id`` stored here (not in a source) without a trace."""
        with self._sql("read the runs") as conn:
            if not self._has_traces:
                rows = conn.execute(
                    "SELECT game_index FROM runs WHERE config_id = ? ORDER BY game_index",
                    (config_id,),
                )
            else:
                rows = conn.execute(
                    "SELECT game_index FROM runs WHERE config_id = ? AND game_index NOT IN "
                    "(SELECT game_index FROM traces WHERE config_id = ?) ORDER BY game_index",
                    (config_id, config_id),
                )
            return [row[0] for row in rows]

    def _own_traces(self, config_id: str) -> dict[int, GameTrace]:
        if not self._has_traces:
            return {}
        with self._sql("read the traces") as conn:
            rows = conn.execute(
                "SELECT game_index, format, n, data FROM traces WHERE config_id = ? "
                "ORDER BY game_index",
                (config_id,),
            ).fetchall()
        return {row[0]: self._decode(config_id, row[0], row[1:]) for row in rows}

    def traces(self, config_id: str, master_seed: int | None = None) -> dict[int, GameTrace]:
        """The stored traces of ``config_id``'s games, by game index (in index order).

        The games are those of :meth:`runs` (same ``master_seed`` rule): a game's trace
        comes from the store its run comes from, and a game stored without a trace (a
        store of schema version 1, or a game played before traces) has none here.

        Parameters
        ----------
        config_id : str
        master_seed : int, optional
            As in :meth:`runs`.
        """
        with self._sql("read the runs") as conn:
            own = {
                row[0]
                for row in conn.execute(
                    "SELECT game_index FROM runs WHERE config_id = ?", (config_id,)
                )
            }
        found = self._own_traces(config_id)
        if self.sources:
            seed = self._source_seed(config_id, master_seed)
            taken = set(own)
            for source in self.sources:
                source_seed = source.master_seed(config_id)
                if source_seed is None or (seed is not None and source_seed != seed):
                    continue
                seed = source_seed
                indices = source.done_indices(config_id) - taken
                for index, trace in source.traces(config_id).items():
                    if index in indices:
                        found[index] = trace
                taken |= indices
        return {index: found[index] for index in sorted(found)}

    def trace(self, config_id: str, game_index: int) -> GameTrace | None:
        """The trace of one game (``None`` if the game or its trace is not stored).

        Read like :meth:`traces`: this store's row when it holds the game, else the
        first source (with the master seed of :meth:`runs`) that does.
        """
        with self._sql("read the runs") as conn:
            here = conn.execute(
                "SELECT 1 FROM runs WHERE config_id = ? AND game_index = ?",
                (config_id, game_index),
            ).fetchone()
        if here is not None:
            row = self._own_trace_row(config_id, game_index)
            return None if row is None else self._decode(config_id, game_index, row)
        seed = self._source_seed(config_id, None)
        for source in self.sources:
            source_seed = source.master_seed(config_id)
            if source_seed is None or (seed is not None and source_seed != seed):
                continue
            if game_index in source.done_indices(config_id):
                return source.trace(config_id, game_index)
            seed = source_seed
        return None

    def runs(self, config_id: str, master_seed: int | None = None) -> list[RunRecord]:
        """Every stored game of ``config_id``, in ``game_index`` order.

        Parameters
        ----------
        config_id : str
        master_seed : int, optional
            Which games the sources add, for the indices this store lacks: those with
            the master seed of this store's own runs of ``config_id``; when it has none,
            those with ``master_seed`` (default: the first source's that has runs). A
            source's games of another seed are left out, so the records never mix two
            samples.
        """
        with self._sql("read the runs") as conn:
            rows = conn.execute(
                f"SELECT {_RUN_COLUMNS} FROM runs WHERE config_id = ? ORDER BY game_index",
                (config_id,),
            )
            found = {record.game_index: record for record in map(_record_from_row, rows)}
        if self.sources:
            seed = self._source_seed(config_id, master_seed)
            for source in self.sources:
                if seed is not None and source.master_seed(config_id) != seed:
                    continue
                for record in source.runs(config_id):
                    found.setdefault(record.game_index, record)
                    seed = record.master_seed
        return [found[i] for i in sorted(found)]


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
