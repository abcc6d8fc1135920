"""Replay stored games and compare them with the store: do the same seeds still give the same games?

Every game in an SMC store is a function of its configuration, its master seed and its
index, so playing it again with the current code must give an equal
:class:`~vformation.smc.RunRecord` (every field but the wall time). This is how a change
to the engine, the kernels or the players is checked against the committed results::

    python -m vformation.replay --table table1 --games 200 --workers 2
    python -m vformation.replay --table table2 --games 50 --row "birds 2, 4"

It reads the store read-only (the committed ``results/vformation.sqlite`` unless
``--db`` names another), replays the first ``--games`` stored games of each row of the
table, and prints one line per row and one per game that differs, with the fields that
differ. The exit status is 0 when every replayed game is equal, 1 otherwise.

Filling traces. Games stored before traces (schema version 1) have none; since a game
is a function of its seed, replaying it gives its trace::

    python -m vformation.replay --fill-traces --db COPY.sqlite [--table table1 --row ...]

replays the games of ``--db`` (every configuration, the rows of ``--table``, or the
configurations labelled ``--label``) that
lack a trace, the first ``--games`` of each configuration (default: all), and stores a
replayed game's trace only when its record equals the stored one
(:func:`differences`); the others are listed and left without a trace. Each trace is
committed as soon as it is known, so a killed fill resumes where it stopped (filled
games are skipped). ``--db`` is required: the committed store is never written.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from vformation.argtypes import positive_int
from vformation.experiments import TABLES, play_experiment
from vformation.smc import RunRecord, Store, committed_store_path, config_id

__all__ = ["FillResult", "RowReplay", "differences", "fill_traces", "main", "replay_row"]

#: Fields of a record compared exactly (floats to 1e-12 relative, see :func:`differences`).
_FIELDS = ("won", "duration", "mean_horizon", "steps", "collisions", "final_J", "extra")


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return True
        # the store keeps doubles through SQLite REAL and JSON: exact unless rounded by repr
        return a == b or math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def differences(stored: RunRecord, replayed: RunRecord) -> list[str]:
    """The fields in which two records of the same game differ, as ``"name: a -> b"``.

    ``wall_time`` is never compared. The traces are compared (exactly, signal by
    signal) only when both records have one; a record without a trace (a game stored
    before traces) is compared on its outcome fields.
    """
    out = []
    for name in _FIELDS:
        a, b = getattr(stored, name), getattr(replayed, name)
        if not _same(a, b):
            out.append(f"{name}: {a!r} -> {b!r}")
    if stored.trace is not None and replayed.trace is not None and stored.trace != replayed.trace:
        if len(stored.trace) != len(replayed.trace):
            out.append(f"trace: {len(stored.trace)} rows -> {len(replayed.trace)}")
        else:
            a_map, b_map = stored.trace.as_mapping(), replayed.trace.as_mapping()
            names = [k for k in a_map if not np.array_equal(a_map[k], b_map[k], equal_nan=True)]
            out.append(f"trace: signal(s) {', '.join(names)} differ")
    return out


@dataclass(frozen=True)
class RowReplay:
    """What replaying one row gave.

    Attributes
    ----------
    label : str
        The row.
    replayed : int
        Games replayed.
    differing : tuple of (int, list of str)
        ``(game_index, differences)`` of every game that differs.
    seconds : float
        Wall-clock time of the replay.
    """

    label: str
    replayed: int
    differing: tuple[tuple[int, list[str]], ...]
    seconds: float


def _replay_one(config: dict[str, Any], game_index: int, master_seed: int) -> RunRecord:
    return play_experiment(config, game_index, master_seed)


def replay_row(
    store: Store,
    config: dict[str, Any],
    label: str,
    games: int,
    master_seed: int = 0,
    workers: int = 1,
) -> RowReplay:
    """Replay the first ``games`` stored games of ``config`` and compare each with the store.

    Parameters
    ----------
    store : Store
        Read from only.
    config : dict
        The experiment's :meth:`~vformation.experiments.Experiment.to_config`.
    label : str
        Printed name of the row.
    games : int
        ``>= 1``; the stored games with the lowest indices are replayed (fewer if fewer
        are stored).
    master_seed : int, default 0
    workers : int, default 1
        Processes to replay in.

    Returns
    -------
    RowReplay
    """
    cid = config_id(config)
    stored = sorted(store.runs(cid, master_seed), key=lambda r: r.game_index)[:games]
    t0 = time.perf_counter()
    if workers == 1:
        replayed = [_replay_one(config, r.game_index, master_seed) for r in stored]
    else:
        with ProcessPoolExecutor(workers) as pool:
            replayed = list(
                pool.map(
                    _replay_one,
                    [config] * len(stored),
                    [r.game_index for r in stored],
                    [master_seed] * len(stored),
                )
            )
    differing = tuple(
        (s.game_index, d) for s, r in zip(stored, replayed, strict=True) if (d := differences(s, r))
    )
    return RowReplay(label, len(stored), differing, time.perf_counter() - t0)


@dataclass(frozen=True)
class FillResult:
    """What filling the traces of one configuration gave.

    Attributes
    ----------
    label : str
        The configuration's label.
    missing : int
        Games stored without a trace before the fill.
    filled : int
        Traces stored.
    differing : tuple of (int, list of str)
        ``(game_index, differences)`` of every replayed game whose record differs from
        the stored one (left without a trace).
    seconds : float
        Wall-clock time.
    """

    label: str
    missing: int
    filled: int
    differing: tuple[tuple[int, list[str]], ...]
    seconds: float


def _replayed(
    config: dict[str, Any], indices: list[int], master_seed: int, workers: int
) -> Iterator[RunRecord]:
    """The replayed records of ``indices``, in order, each as soon as it is known."""
    if workers == 1:
        for index in indices:
            yield _replay_one(config, index, master_seed)
        return
    with ProcessPoolExecutor(workers) as pool:
        yield from pool.map(
            _replay_one, [config] * len(indices), indices, [master_seed] * len(indices)
        )


def fill_traces(
    store: Store,
    config_id_: str,
    games: int | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> FillResult:
    """Replay the games of a configuration stored without a trace, and store their traces.

    A trace is stored only when the replayed record equals the stored one
    (:func:`differences` is empty); each is committed at once, so a killed fill resumes
    (games with a trace are not replayed again).

    Parameters
    ----------
    store : Store
        Writable; its own games are filled (not its sources').
    config_id_ : str
        A registered configuration, an experiment's
        :meth:`~vformation.experiments.Experiment.to_config`.
    games : int, optional
        ``>= 1``: fill at most this many (the lowest indices without a trace); default all.
    workers : int, default 1
        Processes to replay in.
    progress : callable, optional
        Called with ``(done, total)`` after each replayed game.

    Returns
    -------
    FillResult
    """
    if games is not None and (isinstance(games, bool) or games < 1):
        raise ValueError(f"games must be an integer >= 1 or None, got {games!r}")
    store.require_writable("store traces")
    config, label = store.config(config_id_)
    t0 = time.perf_counter()
    missing = store.missing_traces(config_id_)
    todo = missing if games is None else missing[:games]
    stored = {r.game_index: r for r in store.runs(config_id_) if r.game_index in set(todo)}
    seed = store.master_seed(config_id_, sources=False)
    filled, differing = 0, []
    if todo:
        assert seed is not None
        for done, replayed in enumerate(_replayed(config, todo, seed, workers), start=1):
            record = stored[replayed.game_index]
            diffs = differences(record, replayed)
            if replayed.trace is None:
                diffs.append("trace: the game function recorded none")
            if diffs:
                differing.append((replayed.game_index, diffs))
            elif store.add_trace(config_id_, replayed.game_index, replayed.trace):
                filled += 1
            if progress is not None:
                progress(done, len(todo))
    return FillResult(label, len(missing), filled, tuple(differing), time.perf_counter() - t0)


def _fill_main(args: argparse.Namespace, parser: argparse.ArgumentParser, err: TextIO) -> int:
    """``--fill-traces``: 0 when every replayed game's trace was stored, else 1."""
    if args.db is None:
        parser.error("--fill-traces needs --db (the committed store is never written)")
    if not os.path.isfile(args.db):
        parser.error(f"no store at {args.db!r}: --fill-traces fills an existing store")
    store = Store(args.db)
    bad = 0
    try:
        if args.table is not None:
            table = TABLES[args.table]
            rows = table.rows if not args.row else tuple(table.row(r) for r in args.row)
            known = store.configs()
            ids = [config_id(row.experiment.to_config()) for row in rows]
            for row, cid in zip(rows, ids, strict=True):
                if cid not in known:
                    print(f"  {row.label}: not in {args.db}", file=err)
            ids = [cid for cid in ids if cid in known]
        else:
            ids = list(store.configs())
        if args.label:
            labels = {cid: store.config(cid)[1] for cid in ids}
            missing = sorted(set(args.label) - set(labels.values()))
            if missing:
                parser.error(
                    f"--label: no configuration of {args.db} is labelled {missing} "
                    f"(its labels: {sorted(set(labels.values()))})"
                )
            ids = [cid for cid in ids if labels[cid] in args.label]
        print(f"filling traces in {args.db}", flush=True)
        for cid in ids:
            label = store.config(cid)[1]

            def progress(done: int, total: int, label: str = label) -> None:
                print(f"\r  {label}: {done}/{total} replayed", end="", file=err, flush=True)

            try:
                result = fill_traces(store, cid, args.games, args.workers, progress)
            except (ValueError, KeyError, TypeError) as exc:  # not an experiment's config
                print(f"  {label}: skipped, cannot replay it ({exc})", flush=True)
                bad += 1
                continue
            if result.missing:
                print(file=err)
            left = result.missing - result.filled
            print(
                f"  {label}: {result.filled} traces filled, {left} still without one, "
                f"{len(result.differing)} differ ({result.seconds:.1f} s)",
                flush=True,
            )
            for index, diffs in result.differing:
                print(f"    game {index}: " + "; ".join(diffs), flush=True)
            bad += len(result.differing)
    finally:
        store.close()
    return 0 if bad == 0 else 1


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m vformation.replay``."""
    parser = argparse.ArgumentParser(
        prog="python -m vformation.replay",
        description="Replay the stored games of a paper table and compare them with the store.",
        epilog="examples:\n"
        "  python -m vformation.replay --table table1 --games 200 --workers 2\n"
        "  python -m vformation.replay --table table3 --games 50 --row 'RDG M=0.50'\n"
        "  python -m vformation.replay --fill-traces --db copy.sqlite --table table1",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--table", choices=sorted(TABLES), help="the paper table (required unless --fill-traces)"
    )
    parser.add_argument(
        "--games",
        type=positive_int,
        default=None,
        help="games replayed per row (50; with --fill-traces: every game without a trace)",
    )
    parser.add_argument(
        "--fill-traces",
        action="store_true",
        help="replay the games of --db stored without a trace and store their traces",
    )
    parser.add_argument(
        "--row", action="append", default=None, help="only this row (repeatable; default all)"
    )
    parser.add_argument(
        "--label",
        action="append",
        default=None,
        help="with --fill-traces: only the configurations of --db with this label "
        "(repeatable; a label may name several; default all)",
    )
    parser.add_argument("--seed", type=int, default=0, help="master seed of the stored games (0)")
    parser.add_argument("--workers", type=positive_int, default=1, help="processes (1)")
    parser.add_argument(
        "--db", default=None, help="the store (default: the committed results/vformation.sqlite)"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the replay; 0 when every replayed game equals its stored record, else 1."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.fill_traces:
        return _fill_main(args, parser, sys.stderr)
    if args.table is None:
        parser.error("--table is required (or pass --fill-traces --db PATH)")
    if args.games is None:
        args.games = 50
    path = args.db if args.db is not None else committed_store_path()
    if path is None:
        parser.error("no committed store in this checkout: pass --db")
    table = TABLES[args.table]
    rows = table.rows
    if args.row:
        rows = tuple(table.row(label) for label in args.row)
    store = Store(path, read_only=True)
    print(f"replaying {args.table} from {path}, master seed {args.seed}, {args.games} per row")
    bad = 0
    try:
        for row in rows:
            config = row.experiment.to_config()
            result = replay_row(store, config, row.label, args.games, args.seed, args.workers)
            status = "same" if not result.differing else f"{len(result.differing)} differ"
            took = f"{result.seconds:.1f} s"
            print(f"  {row.label}: {result.replayed} games replayed, {status} ({took})")
            for index, diffs in result.differing:
                print(f"    game {index}: " + "; ".join(diffs))
            bad += len(result.differing)
            if result.replayed == 0:
                print(f"    no stored games of {row.label!r} with master seed {args.seed}")
                bad += 1
    finally:
        store.close()
    sys.stdout.flush()
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
