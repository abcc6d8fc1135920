"""Distilling an expert controller into a neural policy: labels, behaviour cloning, DAgger.

The pipeline (docs/distill.md has the whole story and the dataset format):

1. **Behaviour cloning labels.** The expert (AMPC by default) plays its own games; every
   state it acts in, with the acceleration it applied, is a label. Games are played in
   index order until the games ``0 .. k`` hold ``labels`` labels.
2. **Training** (:func:`train_policy`): MSE on the accelerations of the birds in the
   flock (world units), Adam, shuffled minibatches; the inputs' normalisation is fitted
   on the training states.
3. **DAgger rounds** (Ross, Gordon and Bagnell, 2011): the learner plays ``games``
   games; the states it visited are relabelled by the expert (a fresh expert per state,
   seeded by the state's key) -- the states of the *lost* games first, up to the round's
   label budget -- they join the dataset and the policy is trained again on all of it.

Expert labels are expensive, so every label is committed to the :class:`LabelStore`
(SQLite, WAL) as soon as it is made, each in its own transaction: an expert game's
states and actions in one, a relabelled state in one. A run killed at any point and run
again with the same arguments keeps everything it labelled and labels only what is
missing; the primary key ``(dataset, source, game, step)`` makes a duplicate
impossible. A DAgger round first stores the states its learner visited (unlabelled,
in one transaction), so a resumed round labels those same states, whatever the
retrained learner would do.

Labelling runs in worker processes (``spawn``, like the SMC runner's local executor,
:mod:`vformation.smc.executors`) that build the players once each from a picklable
``players`` factory: ``players() -> (spec, expert, attacker)``. This module imports no
player: the composition layer (``vformation distill``) passes the factory.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import multiprocessing
import os
import signal
import sqlite3
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vformation_env.games import GameSpec
from vformation_env.match import play_match
from vformation_env.players import PHASE_ATTACK, Observation, Player, observation

__all__ = [
    "DistillOptions",
    "DistillResult",
    "LabelSet",
    "LabelStore",
    "PlayersFactory",
    "STORE_FORMAT",
    "STORE_VERSION",
    "dataset_id",
    "distill",
    "label_expert_games",
    "label_states",
    "train_policy",
]

#: ``players() -> (spec, expert, attacker or None)``; picklable for worker processes.
PlayersFactory = Callable[[], tuple[GameSpec, Player, Player | None]]
Progress = Callable[[str], None]

STORE_FORMAT = "vformation-labels"
STORE_VERSION = 1
#: The source of the expert's own games (behaviour cloning).
EXPERT_SOURCE = "expert"

_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
    "CREATE TABLE IF NOT EXISTS datasets (dataset TEXT PRIMARY KEY, config_json TEXT NOT NULL, "
    "created TEXT NOT NULL)",
    "CREATE TABLE IF NOT EXISTS games (dataset TEXT NOT NULL, source TEXT NOT NULL, "
    "game INTEGER NOT NULL, won INTEGER NOT NULL, steps INTEGER NOT NULL, final_J REAL, "
    "PRIMARY KEY (dataset, source, game))",
    "CREATE TABLE IF NOT EXISTS labels (dataset TEXT NOT NULL, source TEXT NOT NULL, "
    "game INTEGER NOT NULL, step INTEGER NOT NULL, priority INTEGER NOT NULL, "
    "n_birds INTEGER NOT NULL, phase INTEGER NOT NULL, max_steps INTEGER NOT NULL, "
    "pos BLOB NOT NULL, vel BLOB NOT NULL, alive BLOB NOT NULL, acc BLOB, info_json TEXT, "
    "labelled_at TEXT, PRIMARY KEY (dataset, source, game, step))",
)


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def dataset_id(config: Mapping[str, Any]) -> str:
    """The key of a dataset: SHA-256 (first 16 hex digits) of its canonical JSON config."""
    return hashlib.sha256(_canonical(dict(config)).encode()).hexdigest()[:16]


def _f64(a: NDArray) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


# ----------------------------------------------------------------------- the data
@dataclass
class LabelSet:
    """Labelled states, stacked.

    Attributes
    ----------
    pos, vel : ndarray ``(N, B, 2)``
    alive : bool ndarray ``(N, B)``
    step, phase, max_steps : int ndarray ``(N,)``
        The time index ``t``, the phase and the game's budget ``T``.
    acc : ndarray ``(N, B, 2)``
        The expert's accelerations.
    source : list of str
    """

    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    alive: NDArray[np.bool_]
    step: NDArray[np.int64]
    phase: NDArray[np.int64]
    max_steps: NDArray[np.int64]
    acc: NDArray[np.float64]
    source: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.pos.shape[0])

    @staticmethod
    def concat(sets: Sequence[LabelSet]) -> LabelSet:
        """The states of ``sets`` one after the other (all of the same ``B``)."""
        sizes = sorted({int(x.pos.shape[1]) for x in sets})
        if len(sizes) != 1:
            raise ValueError(f"label sets of different flock sizes B = {sizes} cannot be joined")
        return LabelSet(
            **{
                k: np.concatenate([getattr(x, k) for x in sets])
                for k in ("pos", "vel", "alive", "step", "phase", "max_steps", "acc")
            },
            source=[src for x in sets for src in x.source],
        )

    def inputs(self) -> tuple[Any, ...]:
        """The policies' inputs (:func:`agents.neural.as_tensors`)."""
        from agents.neural import as_tensors

        return as_tensors(
            self.pos,
            self.vel,
            self.alive,
            self.step / self.max_steps,
            (self.phase == PHASE_ATTACK).astype(np.float64),
        )


def _label_row(dataset: str, source: str, game: int, s: dict[str, Any], labelled: bool) -> tuple:
    """One ``labels`` row of state ``s``; the label columns are NULL until labelled."""
    return (
        dataset,
        source,
        int(game),
        int(s["step"]),
        int(s["priority"]),
        int(s["alive"].size),
        int(s["phase"]),
        int(s["max_steps"]),
        _f64(s["pos"]),
        _f64(s["vel"]),
        np.asarray(s["alive"], np.uint8).tobytes(),
        _f64(s["acc"]) if labelled else None,
        _canonical(s.get("info", {})) if labelled else None,
        _now() if labelled else None,
    )


class LabelStore:
    """The SQLite file of expert labels (schema in docs/distill.md).

    Parameters
    ----------
    path : path-like
        Created if missing (with its folder).
    timeout : float, default 30
        Seconds to wait for a lock held by another process.

    Raises
    ------
    ValueError
        If ``path`` is a directory, not SQLite, or a store of another format/version.
    """

    def __init__(self, path: str | os.PathLike[str], timeout: float = 30.0) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise ValueError(f"label store {str(path)!r} is a directory; give a file path")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._conn = sqlite3.connect(self.path, timeout=timeout, isolation_level=None)
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=NORMAL")
            with self._tx():
                for sql in _SCHEMA:
                    self._conn.execute(sql)
                meta = dict(self._conn.execute("SELECT key, value FROM meta"))
                if not meta:
                    self._conn.executemany(
                        "INSERT INTO meta VALUES (?, ?)",
                        [("format", STORE_FORMAT), ("version", str(STORE_VERSION))],
                    )
                    meta = {"format": STORE_FORMAT, "version": str(STORE_VERSION)}
        except sqlite3.DatabaseError as exc:
            raise ValueError(f"cannot open label store {str(path)!r}: {exc}") from None
        if meta.get("format") != STORE_FORMAT or meta.get("version") != str(STORE_VERSION):
            self.close()
            raise ValueError(
                f"{str(path)!r} is not a {STORE_FORMAT} store of version {STORE_VERSION} "
                f"(meta {meta}); pass another --db"
            )

    @contextlib.contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    def close(self) -> None:
        """Close the connection (idempotent)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None  # type: ignore[assignment]

    def __enter__(self) -> LabelStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --------------------------------------------------------------- datasets
    def register(self, config: Mapping[str, Any]) -> str:
        """Register (or find) the dataset of ``config``; returns its :func:`dataset_id`."""
        text = _canonical(dict(config))
        did = dataset_id(config)
        with self._tx() as conn:
            row = conn.execute(
                "SELECT config_json FROM datasets WHERE dataset = ?", (did,)
            ).fetchone()
            if row is None:
                conn.execute("INSERT INTO datasets VALUES (?, ?, ?)", (did, text, _now()))
            elif row[0] != text:
                raise ValueError(f"label store {self.path} holds another config under id {did}")
        return did

    # ------------------------------------------------------------------ writes
    def add_game(
        self,
        dataset: str,
        source: str,
        game: int,
        won: bool,
        steps: int,
        final_j: float,
        states: list[dict[str, Any]],
        labelled: bool,
    ) -> bool:
        """Commit a game and its states in one transaction; ``False`` if already stored.

        ``states``: dicts with ``step``, ``phase``, ``max_steps``, ``pos``, ``vel``,
        ``alive``, ``priority`` and, if ``labelled``, ``acc`` and ``info``.
        """
        with self._tx() as conn:
            row = conn.execute(
                "SELECT 1 FROM games WHERE dataset = ? AND source = ? AND game = ?",
                (dataset, source, game),
            ).fetchone()
            if row is not None:
                return False
            fj = float(final_j) if math.isfinite(final_j) else None
            conn.execute(
                "INSERT INTO games VALUES (?, ?, ?, ?, ?, ?)",
                (dataset, source, game, int(won), int(steps), fj),
            )
            conn.executemany(
                "INSERT INTO labels VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [_label_row(dataset, source, game, s, labelled) for s in states],
            )
        return True

    def add_round(self, dataset: str, source: str, games: list[tuple], states: list[dict]) -> bool:
        """Commit a DAgger round's games ``(game, won, steps, final_J)`` and its unlabelled
        states in one transaction; ``False`` (nothing written) if the round is stored."""
        with self._tx() as conn:
            if self.has_games(dataset, source):
                return False
            for game, won, steps, final_j in games:
                fj = float(final_j) if math.isfinite(final_j) else None
                conn.execute(
                    "INSERT INTO games VALUES (?, ?, ?, ?, ?, ?)",
                    (dataset, source, int(game), int(won), int(steps), fj),
                )
            conn.executemany(
                "INSERT INTO labels VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [_label_row(dataset, source, int(s["game"]), s, False) for s in states],
            )
        return True

    def set_label(
        self, dataset: str, source: str, game: int, step: int, acc: NDArray, info: Mapping
    ) -> bool:
        """Commit the label of a pending state; ``False`` if it was labelled already."""
        with self._tx() as conn:
            cur = conn.execute(
                "UPDATE labels SET acc = ?, info_json = ?, labelled_at = ? WHERE dataset = ? "
                "AND source = ? AND game = ? AND step = ? AND acc IS NULL",
                (_f64(acc), _canonical(dict(info)), _now(), dataset, source, game, step),
            )
        return cur.rowcount == 1

    # ------------------------------------------------------------------- reads
    def has_games(self, dataset: str, source: str) -> bool:
        row = self._conn.execute(
            "SELECT 1 FROM games WHERE dataset = ? AND source = ? LIMIT 1", (dataset, source)
        ).fetchone()
        return row is not None

    def games(self, dataset: str, source: str) -> dict[int, tuple[bool, int, float | None]]:
        """``{game: (won, steps, final_J)}`` of a source."""
        rows = self._conn.execute(
            "SELECT game, won, steps, final_J FROM games WHERE dataset = ? AND source = ?",
            (dataset, source),
        )
        return {g: (bool(w), s, j) for g, w, s, j in rows}

    def label_counts(self, dataset: str, source: str) -> dict[int, int]:
        """``{game: labelled states}`` of a source."""
        rows = self._conn.execute(
            "SELECT game, COUNT(*) FROM labels WHERE dataset = ? AND source = ? AND acc IS NOT "
            "NULL GROUP BY game",
            (dataset, source),
        )
        return dict(rows)

    def pending(self, dataset: str, source: str) -> list[tuple[int, int, Observation]]:
        """``(game, step, observation)`` of the unlabelled states, in labelling order."""
        rows = self._conn.execute(
            "SELECT game, step, phase, n_birds, pos, vel, alive FROM labels WHERE dataset = ? "
            "AND source = ? AND acc IS NULL ORDER BY priority, game, step",
            (dataset, source),
        )
        out = []
        for game, step, phase, b, pos, vel, alive in rows:
            obs = observation(
                np.frombuffer(pos, "<f8").reshape(b, 2),
                np.frombuffer(vel, "<f8").reshape(b, 2),
                np.frombuffer(alive, np.uint8).astype(bool),
                step,
                phase,
            )
            out.append((game, step, obs))
        return out

    def count(self, dataset: str, source: str | None = None, labelled: bool = True) -> int:
        """Rows of a dataset (of one source), labelled or pending."""
        sql = "SELECT COUNT(*) FROM labels WHERE dataset = ? AND acc IS " + (
            "NOT NULL" if labelled else "NULL"
        )
        args: tuple = (dataset,)
        if source is not None:
            sql += " AND source = ?"
            args += (source,)
        return int(self._conn.execute(sql, args).fetchone()[0])

    def training_labels(self, dataset: str, keep_lost: bool = False) -> tuple[LabelSet, LabelSet]:
        """``(all, expert)``: the labelled states of a dataset that its own distillation
        trains on (the expert's won games, or all with ``keep_lost``, and every DAgger
        round), and those of the expert alone.

        Raises
        ------
        ValueError
            If the store holds no labelled state of ``dataset``.
        """
        sources = [
            src
            for (src,) in self._conn.execute(
                "SELECT DISTINCT source FROM labels WHERE dataset = ? AND acc IS NOT NULL "
                "ORDER BY source",
                (dataset,),
            )
        ]
        if EXPERT_SOURCE not in sources:
            known = [d for (d,) in self._conn.execute("SELECT dataset FROM datasets")]
            raise ValueError(
                f"dataset {dataset!r} has no expert labels in {self.path} (its datasets: {known})"
            )
        won = {g for g, (w, _, _) in self.games(dataset, EXPERT_SOURCE).items() if w or keep_lost}
        games = {EXPERT_SOURCE: won}
        rounds = [src for src in sources if src != EXPERT_SOURCE]
        expert = self.load(dataset, [EXPERT_SOURCE], games)
        return self.load(dataset, [EXPERT_SOURCE, *rounds], games), expert

    def load(
        self, dataset: str, sources: Iterable[str], games: Mapping[str, Iterable[int]] | None = None
    ) -> LabelSet:
        """The labelled states of ``sources`` (only ``games[source]`` where given), in
        ``(source, game, step)`` order."""
        cols: dict[str, list] = {
            k: [] for k in ("pos", "vel", "alive", "step", "phase", "T", "acc", "src")
        }
        for source in sources:
            keep = None if games is None or source not in games else set(games[source])
            rows = self._conn.execute(
                "SELECT game, step, phase, max_steps, n_birds, pos, vel, alive, acc FROM labels "
                "WHERE dataset = ? AND source = ? AND acc IS NOT NULL ORDER BY game, step",
                (dataset, source),
            )
            for game, step, phase, t_max, b, pos, vel, alive, acc in rows:
                if keep is not None and game not in keep:
                    continue
                cols["pos"].append(np.frombuffer(pos, "<f8").reshape(b, 2))
                cols["vel"].append(np.frombuffer(vel, "<f8").reshape(b, 2))
                cols["alive"].append(np.frombuffer(alive, np.uint8).astype(bool))
                cols["acc"].append(np.frombuffer(acc, "<f8").reshape(b, 2))
                cols["step"].append(step)
                cols["phase"].append(phase)
                cols["T"].append(t_max)
                cols["src"].append(source)
        if not cols["pos"]:
            raise ValueError(f"dataset {dataset} has no labelled states in {list(sources)}")
        return LabelSet(
            pos=np.stack(cols["pos"]),
            vel=np.stack(cols["vel"]),
            alive=np.stack(cols["alive"]),
            step=np.asarray(cols["step"]),
            phase=np.asarray(cols["phase"]),
            max_steps=np.asarray(cols["T"]),
            acc=np.stack(cols["acc"]),
            source=cols["src"],
        )


# ------------------------------------------------------------------ worker side
_WORKER: dict[str, Any] = {}


def _exit_when_orphaned(parent_pid: int) -> None:
    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            os._exit(1)


def _init_worker(players: PlayersFactory, parent_pid: int | None) -> None:
    """Build the players once per process; a pool worker leaves Ctrl-C to the parent and
    exits if the parent dies (as the SMC runner's workers do)."""
    if parent_pid is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), daemon=True).start()
    _WORKER["players"] = players()


class _Recorder:
    """A controller proxy that records each observation and the action it returned."""

    role = "controller"

    def __init__(self, player: Player) -> None:
        self.player = player
        self.steps: list[tuple[Observation, NDArray, dict]] = []

    def reset(self, seed: Any = None) -> None:
        self.steps = []
        self.player.reset(seed=seed)

    def act(self, obs: Observation) -> tuple[NDArray, dict]:
        acc, info = self.player.act(obs)
        self.steps.append((obs, np.array(acc, dtype=np.float64), info))
        return acc, info


def _info(info: Mapping[str, Any]) -> dict[str, Any]:
    """The JSON-able scalars of an expert's info (horizon, predicted_J, ...)."""
    out = {}
    for k, v in info.items():
        if isinstance(v, bool | int | str) or (isinstance(v, float) and math.isfinite(v)):
            out[k] = v
    return out


def _states(steps: list, max_steps: int, labelled: bool) -> list[dict[str, Any]]:
    out = []
    for k, (obs, acc, info) in enumerate(steps):
        s = {
            "step": obs["step"],
            "phase": obs["phase"],
            "max_steps": max_steps,
            "pos": obs["pos"],
            "vel": obs["vel"],
            "alive": np.asarray(obs["alive"]).astype(bool),
            "priority": k,
        }
        if labelled:
            s.update(acc=acc, info=_info(info))
        out.append(s)
    return out


def _expert_game(task: tuple[int, int]) -> dict[str, Any]:
    """Worker: the expert plays game ``game`` of master seed ``seed``; its states and actions."""
    seed, game = task
    spec, expert, attacker = _WORKER["players"]
    rec = _Recorder(expert)
    record = play_match(spec, rec, attacker, np.random.SeedSequence([seed, 0, game]))
    return {
        "won": record.won,
        "steps": record.steps,
        "final_J": record.final_J,
        "states": _states(rec.steps, spec.max_steps, labelled=True),
    }


def _label_seed(seed: int, source: str, game: int, step: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, zlib.crc32(source.encode()), game, step])


def _label_state(task: tuple[np.random.SeedSequence, Observation]) -> tuple[NDArray, dict]:
    """Worker: a fresh expert's action in one state (AMPC's levels depend only on the
    state and ``t``: docs/distill.md)."""
    seed, obs = task
    _, expert, _ = _WORKER["players"]
    expert.reset(seed=seed)
    acc, info = expert.act(obs)
    return np.array(acc, dtype=np.float64), _info(info)


def _abort(pool: ProcessPoolExecutor) -> None:
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=5)


def _parallel(
    fn: Callable[[Any], Any],
    tasks: Iterable[tuple[Any, Any]],
    players: PlayersFactory,
    workers: int,
) -> Iterator[tuple[Any, Any]]:
    """``(key, fn(arg))`` for each ``(key, arg)`` of ``tasks``, as they finish.

    ``workers == 1``: in this process. Otherwise a ``spawn`` process pool with at most
    ``2 workers`` tasks in flight; closing the generator stops the workers.
    """
    if workers == 1:
        _init_worker(players, None)
        for key, arg in tasks:
            yield key, fn(arg)
        return
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(players, os.getpid()),
    )
    pending: dict = {}
    todo = iter(tasks)
    finished = False
    try:
        while True:
            while len(pending) < 2 * workers:
                nxt = next(todo, None)
                if nxt is None:
                    break
                pending[pool.submit(fn, nxt[1])] = nxt[0]
            if not pending:
                break
            for future in wait(pending, return_when=FIRST_COMPLETED)[0]:
                yield pending.pop(future), future.result()
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:
            _abort(pool)


class _Reporter:
    """Progress lines, at most one per ``every`` seconds (and the last)."""

    def __init__(self, progress: Progress | None, every: float = 2.0) -> None:
        self.progress, self.every, self.last = progress, every, -math.inf

    def __call__(self, msg: str, force: bool = False) -> None:
        now = time.monotonic()
        if self.progress is not None and (force or now - self.last >= self.every):
            self.last = now
            self.progress(msg)


# ------------------------------------------------------------------- labelling
def _prefix(counts: Mapping[int, int], done: Iterable[int], need: int) -> list[int] | None:
    """The games ``0 .. k`` whose labels first reach ``need``, or ``None`` if not yet."""
    done_set, total, out = set(done), 0, []
    g = 0
    while g in done_set:
        out.append(g)
        total += counts.get(g, 0)
        if total >= need:
            return out
        g += 1
    return None


def label_expert_games(
    store: LabelStore,
    dataset: str,
    players: PlayersFactory,
    labels: int,
    seed: int,
    workers: int = 1,
    progress: Progress | None = None,
    max_games: int = 100_000,
    keep_lost: bool = False,
    no_win_limit: int = 50,
) -> list[int]:
    """Behaviour-cloning labels: the expert's own games until games ``0 .. k`` hold
    ``labels`` labels; each game committed as it finishes.

    Returns
    -------
    list of int
        The games whose labels are for training: those of ``0 .. k`` the expert won
        (all of them with ``keep_lost``). A lost game's states are stored, but by default
        neither counted nor trained on: a lost game's flock often speeds up without
        bound, states no winning player visits.

    Raises
    ------
    ValueError
        If ``max_games`` games do not give ``labels`` labels, or if, without
        ``keep_lost``, the expert won none of its first ``no_win_limit`` games (it would
        otherwise play on for ever: only won games give labels). The games played are
        kept in the store.
    """
    report = _Reporter(progress)

    def usable(done: Mapping[int, tuple], counts: Mapping[int, int]) -> dict[int, int]:
        return {g: n for g, n in counts.items() if keep_lost or done.get(g, (False,))[0]}

    def hopeless(done: Mapping[int, tuple]) -> bool:
        return not keep_lost and len(done) >= no_win_limit and not any(w for w, *_ in done.values())

    while True:
        done = store.games(dataset, EXPERT_SOURCE)
        counts = store.label_counts(dataset, EXPERT_SOURCE)
        chosen = _prefix(usable(done, counts), done, labels)
        if chosen is not None:
            chosen = [g for g in chosen if keep_lost or done[g][0]]
            n = sum(counts.get(g, 0) for g in chosen)
            report(f"expert labels {n}/{labels} from {len(chosen)} games (stored)", force=True)
            return chosen
        if hopeless(done):
            raise ValueError(
                f"the expert won none of its {len(done)} games, and only won games give "
                "labels: use an expert that wins this game, or keep the lost games "
                "(--keep-lost-expert-games)"
            )
        # Play the missing games in index order; stop once the prefix is long enough.
        stored = sum(usable(done, counts).values())
        mean = max(1.0, stored / max(1, len(done)))
        ahead = int(math.ceil(max(0, labels - stored) / mean)) + workers
        todo = [g for g in range(max_games) if g not in done][:ahead]
        if not todo:
            raise ValueError(f"{max_games} expert games give fewer than {labels} labels")
        run = _parallel(_expert_game, ((g, (seed, g)) for g in todo), players, workers)
        try:
            for g, out in run:
                store.add_game(
                    dataset,
                    EXPERT_SOURCE,
                    g,
                    out["won"],
                    out["steps"],
                    out["final_J"],
                    out["states"],
                    labelled=True,
                )
                done[g] = (out["won"], out["steps"], out["final_J"])
                counts[g] = len(out["states"])
                n = sum(usable(done, counts).values())
                report(f"expert labels {n}/{labels} ({len(done)} games)")
                if _prefix(usable(done, counts), done, labels) is not None or hopeless(done):
                    break
        finally:
            run.close()


def label_states(
    store: LabelStore,
    dataset: str,
    source: str,
    players: PlayersFactory,
    seed: int,
    workers: int = 1,
    progress: Progress | None = None,
) -> int:
    """Label the pending states of ``source`` (in priority order), each committed as it
    is made. Returns the number labelled now."""
    pending = store.pending(dataset, source)
    report = _Reporter(progress)
    tasks = (((g, t), (_label_seed(seed, source, g, t), obs)) for g, t, obs in pending)
    n = 0
    run = _parallel(_label_state, tasks, players, workers)
    try:
        for (g, t), (acc, info) in run:
            n += store.set_label(dataset, source, g, t, acc, info)
            report(f"{source}: labelled {n}/{len(pending)}")
    finally:
        run.close()
    if pending:
        report(f"{source}: labelled {n}/{len(pending)}", force=True)
    return n


# -------------------------------------------------------------------- training
def train_policy(
    policy: Any,
    data: LabelSet,
    *,
    rho: float = 1.0,
    epochs: int = 200,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
    normalise_on: LabelSet | None = None,
    progress: Progress | None = None,
) -> list[float]:
    """Behaviour cloning: fit the normalisation, then minimise the mean square error of
    the accelerations of the birds in the flock with Adam.

    The error of bird ``i`` is measured in units of its control bound ``rho ||v_i||``
    (the bound scales with the speed, so in world units a few fast states of a lost
    game would outweigh all the others).

    Parameters
    ----------
    policy : PerBirdPolicy or FlatPolicy
    data : LabelSet
    rho : float
        Control bound factor of the game.
    epochs, batch_size, lr, seed
        Adam's settings; ``seed`` seeds the initial weights and the minibatch order.
    normalise_on : LabelSet, optional
        The states to fit the input normalisation on (default ``data``).
    progress : callable, optional

    Returns
    -------
    list of float
        The RMS acceleration error (in units of the bound) of each epoch.
    """
    import torch

    _check_int("epochs", epochs, 1, 100_000)
    _check_int("batch_size", batch_size, 1, 1_000_000)
    if not (isinstance(lr, float | int) and 0 < lr <= 1):
        raise ValueError(f"lr must be a number in (0, 1], got {lr!r}")
    torch.manual_seed(seed)
    x = data.inputs()
    target = torch.as_tensor(data.acc)
    mask = x[2]
    if getattr(policy, "centred", False):
        # the expert's accelerations relative to the flock's mean one (docs/distill.md)
        w = mask[..., None].to(target.dtype)
        target = (
            target - (target * w).sum(1, keepdim=True) / w.sum(1, keepdim=True).clamp(min=1)
        ) * w
    bound = rho * torch.linalg.vector_norm(x[1], dim=-1)
    mask = mask & (bound > 0)
    weight = 1.0 / torch.where(mask, bound, 1.0) ** 2
    policy.fit_normalisation(*(x if normalise_on is None else normalise_on.inputs()))
    feats = policy.features(*x)  # the inputs do not change: computed once
    policy.train()
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    report = _Reporter(progress)
    history = []
    n = len(data)
    for epoch in range(epochs):
        total, count = 0.0, 0
        for idx in torch.randperm(n, generator=gen).split(batch_size):
            pred = policy.from_features(*(f[idx] for f in feats), rho=rho)
            err = (((pred - target[idx]) ** 2).sum(-1) * weight[idx])[mask[idx]]
            loss = err.mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(err.detach().sum())
            count += int(err.numel())
        history.append(math.sqrt(total / max(count, 1)))
        report(
            f"epoch {epoch + 1}/{epochs}: rms error {history[-1]:.4f} (of the bound)",
            force=epoch + 1 == epochs,
        )
    policy.eval()
    return history


def _check_int(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return value


# ---------------------------------------------------------------------- DAgger
@dataclass(frozen=True)
class DistillOptions:
    """The settings of :func:`distill` (each checked; ValueError names the field).

    Attributes
    ----------
    arch : {"per_bird", "flat"}
    labels : int
        Behaviour-cloning labels (the expert's own games), ``>= 1``.
    dagger_rounds : int
        DAgger rounds, ``>= 0``.
    dagger_games : int
        Games the learner plays per round, ``>= 1``.
    dagger_labels : int
        Most states relabelled per round (lost games first), ``>= 1``.
    keep_lost_expert_games : bool
        Train also on the expert's lost games (see :func:`label_expert_games`).
    centred : bool
        Imitate the accelerations relative to the flock's mean one (docs/distill.md,
        "The flock's mean acceleration"); ``False`` imitates the raw ones.
    hidden : int or None
        Width of the MLPs (default per architecture: 64 per-bird, 256 flat).
    neighbours : int or None
        Per-bird only: each bird sees its ``neighbours`` nearest others
        (:func:`agents.neural.neighbour_mask`); ``None``: all of them.
    epochs, batch_size, lr : training (:func:`train_policy`).
    seed : int
        Master seed of the games, the labels and the training, ``>= 0``.
    workers : int
        Labelling processes, ``>= 1``.
    also : tuple of str
        Other datasets of the same store (their 16-hex-digit ids, as the progress
        lines and the model header name them) whose training labels
        (:meth:`LabelStore.training_labels`) are added to every training: one network
        for several games (the same ``B``). Their states are labelled by their own runs;
        this run adds none to them.
    """

    arch: str = "per_bird"
    labels: int = 2000
    dagger_rounds: int = 2
    dagger_games: int = 20
    dagger_labels: int = 1000
    keep_lost_expert_games: bool = False
    centred: bool = True
    hidden: int | None = None
    neighbours: int | None = None
    epochs: int = 200
    batch_size: int = 256
    lr: float = 1e-3
    seed: int = 0
    workers: int = 1
    also: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        from agents.neural import ARCHITECTURES

        also = self.also
        if isinstance(also, str) or not all(
            isinstance(d, str) and len(d) == 16 and all(c in "0123456789abcdef" for c in d)
            for d in also
        ):
            raise ValueError(f"also must be dataset ids (16 hex digits each), got {also!r}")
        object.__setattr__(self, "also", tuple(also))

        if self.arch not in ARCHITECTURES:
            raise ValueError(f"arch must be one of {list(ARCHITECTURES)}, got {self.arch!r}")
        _check_int("labels", self.labels, 1, 10**8)
        _check_int("dagger_rounds", self.dagger_rounds, 0, 1000)
        _check_int("dagger_games", self.dagger_games, 1, 10**6)
        _check_int("dagger_labels", self.dagger_labels, 1, 10**8)
        _check_int("epochs", self.epochs, 1, 100_000)
        _check_int("batch_size", self.batch_size, 1, 1_000_000)
        _check_int("seed", self.seed, 0, 2**63 - 1)
        _check_int("workers", self.workers, 1, 1024)
        if self.hidden is not None:
            _check_int("hidden", self.hidden, 4, 4096)
        if self.neighbours is not None:
            _check_int("neighbours", self.neighbours, 1, 1024)
            if self.arch != "per_bird":
                raise ValueError(
                    f"neighbours is an option of the per_bird architecture, not of {self.arch!r}"
                )
        for name in ("keep_lost_expert_games", "centred"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if not (isinstance(self.lr, float | int) and 0 < self.lr <= 1):
            raise ValueError(f"lr must be a number in (0, 1], got {self.lr!r}")


@dataclass
class DistillResult:
    """What :func:`distill` did: the model, the label counts, each round's learner games."""

    policy: Any
    dataset: str
    labels: dict[str, int]
    rounds: list[dict[str, Any]]
    loss: list[float]
    path: Path | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "dataset": self.dataset,
            "labels": self.labels,
            "rounds": self.rounds,
            "final_rms_error": self.loss[-1] if self.loss else None,
            "path": None if self.path is None else str(self.path),
        }


def _dagger_source(arch: str, k: int, neighbours: int | None = None) -> str:
    """The label source of DAgger round ``k``: the learner differs with the architecture
    (and the neighbours it sees), so its rounds are its own."""
    learner = arch if neighbours is None else f"{arch}-k{neighbours}"
    return f"dagger:{learner}:{k}"


def _learner_round(
    spec: GameSpec,
    learner: Player,
    attacker: Player | None,
    seed: int,
    k: int,
    games: int,
    budget: int,
) -> tuple[list[tuple], list[dict[str, Any]]]:
    """The learner plays ``games`` games; the visited states to label, at most ``budget``:
    those of the lost games first, earliest steps first."""
    played, lost, won = [], [], []
    for g in range(games):
        rec = _Recorder(learner)
        r = play_match(spec, rec, attacker, np.random.SeedSequence([seed, k, g]))
        played.append((g, r.won, r.steps, r.final_J))
        states = _states(rec.steps, spec.max_steps, labelled=False)
        for s in states:
            s["game"] = g
        (won if r.won else lost).extend(states)
    # Lost games first; within them the earliest steps first, across the games: where
    # the learner starts to go wrong, before the states it reached by going wrong.
    order = sorted(lost, key=lambda s: (s["step"], s["game"]))
    chosen = (order + sorted(won, key=lambda s: (s["step"], s["game"])))[:budget]
    for i, s in enumerate(chosen):
        s["priority"] = i
    return played, chosen


def distill(
    players: PlayersFactory,
    config: Mapping[str, Any],
    store: LabelStore,
    options: DistillOptions,
    out: str | os.PathLike[str] | None = None,
    progress: Progress | None = None,
) -> DistillResult:
    """Behaviour cloning on the expert's games, then DAgger rounds; save the model.

    Parameters
    ----------
    players : callable
        Picklable ``players() -> (spec, expert, attacker or None)``.
    config : mapping
        JSON description of the game, the expert and the attacker: the dataset's key
        (with ``options.seed``), stored with the labels.
    store : LabelStore
    options : DistillOptions
    out : path-like, optional
        Model directory to write (:func:`agents.neural.save_policy`).
    progress : callable, optional
        Receives progress lines (the CLI prints them on stderr).

    Returns
    -------
    DistillResult
    """
    from agents.neural import build_policy, save_policy

    if not isinstance(options, DistillOptions):
        raise ValueError(f"options must be DistillOptions, got {type(options).__name__}")
    say = progress or (lambda msg: None)
    dataset = store.register({**dict(config), "seed": options.seed})
    spec, _, attacker = players()
    say(f"dataset {dataset} in {store.path}")
    chosen = label_expert_games(
        store,
        dataset,
        players,
        options.labels,
        options.seed,
        options.workers,
        progress,
        keep_lost=options.keep_lost_expert_games,
    )
    games = {EXPERT_SOURCE: chosen}
    sources = [EXPERT_SOURCE]
    rounds: list[dict[str, Any]] = []
    others = []
    for other in options.also:
        if other == dataset:
            raise ValueError(f"also: {other} is this run's own dataset")
        others.append(store.training_labels(other, keep_lost=options.keep_lost_expert_games))

    def fit() -> tuple[Any, list[float]]:
        data = LabelSet.concat([store.load(dataset, sources, games), *(a for a, _ in others)])
        bc = LabelSet.concat([store.load(dataset, [EXPERT_SOURCE], games), *(e for _, e in others)])
        also = f" and {len(others)} other dataset(s)" if others else ""
        say(f"training {options.arch} on {len(data)} labels ({', '.join(sources)}{also})")
        policy = build_policy(
            options.arch, spec.flock.n_birds, options.hidden, options.centred, options.neighbours
        )
        loss = train_policy(
            policy,
            data,
            rho=spec.flock.rho,
            epochs=options.epochs,
            batch_size=options.batch_size,
            lr=options.lr,
            seed=options.seed,
            normalise_on=bc,
            progress=progress,
        )
        return policy, loss

    # Each training starts afresh on the labels so far, so a training is needed only
    # to play a round not yet stored (after a kill, the stored rounds are not replayed)
    # and at the end.
    policy, loss, trained_on = None, [], -1
    for k in range(1, options.dagger_rounds + 1):
        source = _dagger_source(options.arch, k, options.neighbours)
        if not store.has_games(dataset, source):
            if trained_on != k - 1:
                policy, loss = fit()
                trained_on = k - 1
            learner = _PolicyPlayer(policy, spec)
            played, states = _learner_round(
                spec,
                learner,
                attacker,
                options.seed,
                k,
                options.dagger_games,
                options.dagger_labels,
            )
            store.add_round(dataset, source, played, states)
        record = store.games(dataset, source)
        n_won = sum(w for w, _, _ in record.values())
        say(f"round {k}: learner won {n_won}/{len(record)} games; labelling its states")
        label_states(store, dataset, source, players, options.seed, options.workers, progress)
        rounds.append(
            {
                "round": k,
                "games": len(record),
                "learner_won": n_won,
                "labels": store.count(dataset, source),
            }
        )
        sources.append(source)
    if trained_on != options.dagger_rounds:
        policy, loss = fit()
    labels = {s: store.count(dataset, s) for s in sources}
    counts = store.label_counts(dataset, EXPERT_SOURCE)
    labels[EXPERT_SOURCE] = sum(counts.get(g, 0) for g in chosen)
    for other, (data, _) in zip(options.also, others, strict=True):
        labels[f"also:{other}"] = len(data)
    result = DistillResult(policy, dataset, labels, rounds, loss)
    if out is not None:
        extra = {
            "dataset": dataset,
            "config": dict(config),
            "options": options.__dict__,
            "labels": labels,
            "rounds": rounds,
            "final_rms_error": loss[-1],
        }
        result.path = save_policy(policy, out, spec.flock.rho, extra)
        say(f"model written to {result.path}")
    return result


class _PolicyPlayer:
    """An in-memory policy as a controller (what :class:`agents.neural.NeuralController`
    does for a saved one)."""

    role = "controller"

    def __init__(self, policy: Any, spec: GameSpec) -> None:
        self.policy, self.spec = policy, spec

    def reset(self, seed: Any = None) -> None:
        pass

    def act(self, obs: Observation) -> tuple[NDArray, dict]:
        from agents.neural import act_policy

        return act_policy(self.policy, obs, self.spec), {"horizon": 0}
