"""Games per second of Table 1's rows on 1 and 2 workers, and the projected time of Table 1.

Run with ``python -m benchmarks.smc`` from the repository root (``nice`` it on a shared
machine). For each row of the paper's Table 1 (RBG, one bird removed, ``m = 40``) it
plays the same ``--games`` games (master seed ``--seed``, indices ``0 .. games - 1``)
with the AMPC controller (``--preset``, default ``"default"``; ``h_max = 5``) through
:func:`vformation.experiments.run_experiment`, once in this process (1 worker) and
once in a pool of 2 worker processes, each into a fresh store. Measured in the same run:

* the baseline: the zero controller on the same rows, i.e. what the SMC pipeline
  (spec, players, match loop, record, SQLite commit) costs without any planning;
* the start-up of a 2-process pool (spawn, imports, loading the compiled kernels), from
  a zero-controller run of 2 games, which a long run pays once per row.

It then projects Table 1 at 2,000 runs per row on 2 workers:
``sum over rows (2000 / busy_rate(row) + startup)`` with ``busy_rate = 2 games / (mean
wall time of a game in the 2-worker run)``: a long run keeps both workers busy, while a
short sample's 2-worker time is set by its slowest game (the "2 workers" column). The
games are heavy-tailed (a lost bird-3 game tries every horizon at every step), so a
few games per row give a rough projection; ``--games 40`` or more gives a steadier
one, and the time of a real run (``vformation reproduce table1 --runs N``) is the
measurement. It compares the projection with the target of 2 hours on a 2-core
machine. Without :mod:`agents.ampc` it says so and times the zero controller only.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import dataclass

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from vformation.experiments import (  # noqa: E402
    PAPER_RUNS,
    TABLES,
    Experiment,
    play_experiment,
    run_experiment,
)
from vformation.smc import RunOptions, Store, Summary  # noqa: E402

TARGET_HOURS = 2.0


@dataclass
class Timing:
    games: int
    elapsed: float
    summary: Summary
    slowest: float
    mean_lost: float | None
    busy: float  # the games' own wall times, summed over the workers

    @property
    def rate(self) -> float:
        return self.games / self.elapsed


def _time(exp: Experiment, games: int, seed: int, workers: int, folder: str, tag: str) -> Timing:
    db = os.path.join(folder, f"{tag}.sqlite")
    start = time.perf_counter()
    summary = run_experiment(
        exp, games, seed, db, options=RunOptions(workers=workers, progress=False)
    )
    elapsed = time.perf_counter() - start
    with Store(db) as store:
        runs = store.runs(summary.config_id)
    lost = [r.wall_time for r in runs if not r.won]
    slowest = max(r.wall_time for r in runs)
    busy = sum(r.wall_time for r in runs)
    return Timing(games, elapsed, summary, slowest, sum(lost) / len(lost) if lost else None, busy)


def _ampc_available() -> str | None:
    try:
        import agents.ampc  # noqa: F401
    except ImportError as exc:
        return str(exc)
    return None


def _fmt_hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h ({seconds / 60:.0f} min)"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", type=int, default=8, help="games per row and setting (8)")
    parser.add_argument("--seed", type=int, default=0, help="master seed (0)")
    parser.add_argument("--preset", default="default", help="AMPC search preset (default)")
    parser.add_argument("--rows", nargs="*", help="only these Table 1 rows (labels)")
    args = parser.parse_args(argv)
    if args.games < 2:
        parser.error("--games must be >= 2")

    table = TABLES["table1"]
    rows = [table.row(label) for label in args.rows] if args.rows else list(table.rows)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"cores available: {len(os.sched_getaffinity(0))}, load average (1 min): {load:.2f}")
    missing = _ampc_available()
    if missing is not None:
        print(
            f"agents.ampc is not importable ({missing}): timing the zero controller only; "
            "the projection below is of the pipeline, not of the paper's controller"
        )

    with tempfile.TemporaryDirectory() as folder:
        # baseline: the zero controller (no planning) on the same rows, 1 worker
        zero_rates = []
        for row in rows:
            exp = row.experiment.with_controller("zero")
            play_experiment(exp.to_config(), 0, args.seed + 1)  # warm: load compiled kernels
            zero_rates.append(_time(exp, 50, args.seed, 1, folder, f"zero-{row.label}").rate)
        # pool start-up: 2 processes, 2 near-free games
        startup = _time(
            rows[0].experiment.with_controller("zero"), 2, args.seed, 2, folder, "startup"
        ).elapsed

        print(
            "\nbaseline (zero controller, 1 worker): "
            + ", ".join(f"{r.label} {z:.0f} games/s" for r, z in zip(rows, zero_rates, strict=True))
        )
        print(f"2-process pool start-up: {startup:.1f} s per run_smc call\n")
        if missing is not None:
            return

        print(
            f"AMPC preset {args.preset!r}, h_max 5, m 40; {args.games} games per row "
            f"(master seed {args.seed}), the same games on 1 and 2 workers"
        )
        print(
            f"{'row':<8} {'1 worker':>10} {'2 workers':>10} {'2w busy':>10} {'speed-up':>9} "
            f"{'s/game':>7} {'slowest':>8} {'s/loss':>7} {'wins':>6} {'conv':>6} {'horizon':>8}"
            "   (games/s; s: seconds of one game, 1 worker)"
        )
        projected = 0.0
        for row in rows:
            exp = row.experiment.with_controller(preset=args.preset)
            play_experiment(exp.to_config(), 0, args.seed + 1)  # warm: compile / load
            one = _time(exp, args.games, args.seed, 1, folder, f"one-{row.label}")
            two = _time(exp, args.games, args.seed, 2, folder, f"two-{row.label}")
            # A short sample's 2-worker time is set by its slowest game while the other
            # worker idles; a long run keeps both busy, so it plays 2 games per mean
            # game time measured with both workers running.
            steady = 2 * args.games / max(two.busy, 1e-9)
            projected += PAPER_RUNS / steady + startup
            s = one.summary
            conv = "-" if s.mean_duration is None else f"{s.mean_duration:.2f}"
            hor = "-" if s.mean_horizon is None else f"{s.mean_horizon:.2f}"
            print(
                f"{row.label:<8} {one.rate:>10.3f} {two.rate:>10.3f} {steady:>10.3f} "
                f"{two.rate / one.rate:>8.2f}x {s.mean_wall_time:>7.2f} {one.slowest:>8.1f} "
                f"{'-' if one.mean_lost is None else f'{one.mean_lost:.1f}':>7} "
                f"{s.wins:>3}/{s.runs:<2} {conv:>6} {hor:>8}"
            )
            assert one.summary.wins == two.summary.wins, "1 and 2 workers disagree"

        print(
            f"\nprojected Table 1 at {PAPER_RUNS} runs per row on 2 workers: "
            f"{_fmt_hours(projected)}; target {TARGET_HOURS:.0f} h: "
            + ("met" if projected <= TARGET_HOURS * 3600 else "NOT met")
        )


if __name__ == "__main__":
    main()
