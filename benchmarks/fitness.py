"""Fitness evaluations per second: the compiled kernel against the NumPy oracle.

Run with ``python -m benchmarks.fitness`` from the repository root. Prints, for
7 birds at batch sizes 1, 140, 700 and 10,000 (and 15 birds), the J evaluations per
second of ``vformation_env.fitness`` (public, validated), of the unchecked kernel
path the planners use, and of the plain NumPy oracle of ``tests/fitness_oracle.py``,
all measured in the same run on one core. Two kinds of states: perturbed ideal Vs
(what a planner evaluates) and uniform random flocks (more blocking pairs).
"""

from __future__ import annotations

import argparse
import os
import time
from functools import partial

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import vformation_env as vf  # noqa: E402
from tests.fitness_oracle import oracle_fitness  # noqa: E402
from vformation_env.fitness import fitness_unchecked  # noqa: E402


def _states(kind: str, n: int, n_birds: int, rng: np.random.Generator):
    if kind == "near_v":
        pos0, vel0 = vf.ideal_v(n_birds, heading=0.4, speed=0.8)
        pos = pos0 + rng.normal(0, 0.3, (n, n_birds, 2))
        vel = vel0 + rng.normal(0, 0.1, (n, n_birds, 2))
    else:
        pos = rng.uniform(0, 5, (n, n_birds, 2))
        vel = rng.uniform(0.25, 0.75, (n, n_birds, 2))
    return np.ascontiguousarray(pos), np.ascontiguousarray(vel)


def _rate(fn, n_per_call: int, seconds: float) -> float:
    fn()
    calls = 0
    start = time.perf_counter()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return calls * n_per_call / elapsed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    print(
        f"{'states':8} {'B':>3} {'batch':>6} {'fitness()':>12} {'kernel':>12} {'oracle':>12} "
        f"{'kernel/oracle':>13}   (J evaluations per second, one core)"
    )
    for kind in ("near_v", "random"):
        for n_birds, batch in [(7, 1), (7, 140), (7, 700), (7, 10_000), (15, 140), (15, 10_000)]:
            pos, vel = _states(kind, batch, n_birds, rng)
            alive = np.ones((batch, n_birds), dtype=bool)
            public = _rate(partial(vf.fitness, pos, vel, alive), batch, args.seconds)
            kernel = _rate(partial(fitness_unchecked, pos, vel, alive), batch, args.seconds)
            oracle = _rate(partial(oracle_fitness, pos, vel, alive), batch, args.seconds)
            print(
                f"{kind:8} {n_birds:3d} {batch:6d} {public:12,.0f} {kernel:12,.0f} "
                f"{oracle:12,.0f} {kernel / oracle:12.1f}x"
            )


if __name__ == "__main__":
    main()
