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
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

from vformation.argtypes import positive_int
from vformation.experiments import TABLES, play_experiment
from vformation.smc import RunRecord, Store, committed_store_path, config_id

__all__ = ["RowReplay", "differences", "replay_row", "main"]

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

    ``wall_time`` is never compared.
    """
    out = []
    for name in _FIELDS:
        a, b = getattr(stored, name), getattr(replayed, name)
        if not _same(a, b):
            out.append(f"{name}: {a!r} -> {b!r}")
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


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m vformation.replay``."""
    parser = argparse.ArgumentParser(
        prog="python -m vformation.replay",
        description="Replay the stored games of a paper table and compare them with the store.",
        epilog="examples:\n"
        "  python -m vformation.replay --table table1 --games 200 --workers 2\n"
        "  python -m vformation.replay --table table3 --games 50 --row 'RDG M=0.50'",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--table", required=True, choices=sorted(TABLES), help="the paper table")
    parser.add_argument(
        "--games", type=positive_int, default=50, help="games replayed per row (50)"
    )
    parser.add_argument(
        "--row", action="append", default=None, help="only this row (repeatable; default all)"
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
