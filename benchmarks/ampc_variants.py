"""Search variants of the AMPC controller on the paper's RBG (Table 1 settings).

Run with ``python -m benchmarks.ampc_variants`` from the repository root. Every
variant plays the same seeds (``play_match`` seeds ``start .. start + seeds - 1``) of
the remove-birds game with ``B = 7``, ``m = 40``, ``h_max = 5`` and one bird removed,
and the table reports per variant and bird: wins, mean convergence steps and mean
horizon over the games won, and the mean seconds per game. Each finished game is
appended as one JSON line to ``--out`` (an existing file is resumed: games already in
it are not played again), so a long run can be stopped and restarted.

Examples
--------
Screen every variant on 10 seeds, two games at a time::

    nice python -m benchmarks.ampc_variants --seeds 10 --jobs 2 --out /tmp/variants.jsonl

Confirm one variant on 50 seeds::

    nice python -m benchmarks.ampc_variants --variants polar+cartesian --seeds 50 \\
        --out /tmp/default50.jsonl
"""

from __future__ import annotations

import argparse
import json
import os
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

#: name -> (preset, overrides). "docs" = inertia adapted only after improving
#: iterations (MATLAB's documentation); otherwise after every iteration.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "polar-docs": ("paper", {"adapt_inertia_on_stall": False}),
    "polar": ("paper", {}),
    "cartesian": ("paper", {"encodings": ("cartesian",)}),
    "cartesian-warm": ("paper", {"encodings": ("cartesian",), "warm_start": True}),
    "polar+cartesian-docs": ("default", {"adapt_inertia_on_stall": False}),
    "polar+cartesian": ("default", {}),
    "polar+cartesian-warm": ("default", {"warm_start": True}),
    "reference": ("reference", {}),
}


def play_one(variant: str, bird: int, seed: int, m: int, h_max: int) -> dict[str, Any]:
    """Play one RBG game and return its row."""
    from agents.ampc import AMPCController
    from vformation_env.games import RemoveBirdsGame
    from vformation_env.match import play_match

    preset, overrides = VARIANTS[variant]
    spec = RemoveBirdsGame(removed=(bird,), m=m)
    controller = AMPCController(spec, preset=preset, h_max=h_max, **overrides)
    rec = play_match(spec, controller, seed=seed)
    return {
        "variant": variant,
        "bird": bird,
        "seed": seed,
        "won": rec.won,
        "steps": rec.convergence_step,
        "horizon": rec.mean_horizon,
        "seconds": rec.wall_time,
        "collisions": rec.collisions,
        "final_J": rec.final_J,
    }


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One line per (variant, bird): wins, mean steps/horizon over wins, mean seconds."""
    groups: dict[tuple[str, int], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[(r["variant"], r["bird"])].append(r)
    order = {v: k for k, v in enumerate(VARIANTS)}
    out = []
    keys = sorted(groups, key=lambda k: (order.get(k[0], 99), k[1]))
    for variant, bird in keys:
        rs = groups[(variant, bird)]
        won = [r for r in rs if r["won"]]
        out.append(
            {
                "variant": variant,
                "bird": bird,
                "games": len(rs),
                "wins": len(won),
                "steps": sum(r["steps"] for r in won) / len(won) if won else None,
                "horizon": sum(r["horizon"] for r in won) / len(won) if won else None,
                "seconds": sum(r["seconds"] for r in rs) / len(rs),
                "median_seconds": sorted(r["seconds"] for r in rs)[len(rs) // 2],
            }
        )
    return out


def format_table(summary: list[dict[str, Any]]) -> str:
    """Markdown table of :func:`summarise`."""
    lines = [
        "| variant | bird | wins | steps | horizon | s/game (mean) | s/game (median) |",
        "|---|---|---|---|---|---|---|",
    ]

    def f(x: float | None, nd: int) -> str:
        return "–" if x is None else f"{x:.{nd}f}"

    for s in summary:
        lines.append(
            f"| {s['variant']} | {s['bird']} | {s['wins']}/{s['games']} | {f(s['steps'], 2)} | "
            f"{f(s['horizon'], 2)} | {f(s['seconds'], 1)} | {f(s['median_seconds'], 1)} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--birds", nargs="+", type=int, default=[4, 3, 2])
    parser.add_argument("--seeds", type=int, default=10, help="games per variant and bird")
    parser.add_argument("--start", type=int, default=0, help="first seed")
    parser.add_argument("--m", type=int, default=40, help="step budget")
    parser.add_argument("--h-max", type=int, default=5)
    parser.add_argument("--jobs", type=int, default=1, help="games played in parallel")
    parser.add_argument("--out", type=Path, default=None, help="JSON-lines file (resumed)")
    args = parser.parse_args(argv)

    rows: list[dict[str, Any]] = []
    if args.out is not None and args.out.exists():
        rows = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()]
    done = {(r["variant"], r["bird"], r["seed"]) for r in rows}
    todo = [
        (v, b, s)
        for b in args.birds
        for v in args.variants
        for s in range(args.start, args.start + args.seeds)
        if (v, b, s) not in done
    ]

    def record(row: dict[str, Any]) -> None:
        rows.append(row)
        if args.out is not None:
            with args.out.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
        print(
            f"{row['variant']:>22} bird {row['bird']} seed {row['seed']:>4}: "
            f"{'won ' if row['won'] else 'lost'} steps={row['steps']} "
            f"horizon={row['horizon'] and round(row['horizon'], 2)} {row['seconds']:.1f}s",
            flush=True,
        )

    if args.jobs <= 1:
        for v, b, s in todo:
            record(play_one(v, b, s, args.m, args.h_max))
    else:
        with ProcessPoolExecutor(args.jobs) as pool:
            futures = [pool.submit(play_one, v, b, s, args.m, args.h_max) for v, b, s in todo]
            for fut in futures:
                record(fut.result())

    wanted = {(v, b) for v in args.variants for b in args.birds}
    seeds = set(range(args.start, args.start + args.seeds))
    chosen = [r for r in rows if (r["variant"], r["bird"]) in wanted and r["seed"] in seeds]
    print()
    print(format_table(summarise(chosen)))


if __name__ == "__main__":
    main()
