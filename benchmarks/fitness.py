"""Fitness evaluations per second: the compiled kernel against the NumPy oracle.

Run with ``python -m benchmarks.fitness`` from the repository root. Prints, for
7 birds at batch sizes 1, 140, 700 and 10,000 (and 15 birds), the J evaluations per
second of ``vformation_env.fitness`` (public, validated), of the unchecked kernel
path the planners use (the lane kernel of ``vformation_env.lanes``), of the scalar
kernel ``state_fitness`` called flock by flock, and of the plain NumPy oracle of
``tests/fitness_oracle.py``, all measured in the same run on one core. Two kinds of
states: perturbed ideal Vs (what a planner evaluates) and uniform random flocks (more
blocking pairs, more unsaturated ``erf``). Each figure is the best of ``--repeats``
windows of ``--seconds``: on a shared machine the best window is the one least
disturbed by other work. Target: 4,000,000 evaluations/s for 7 birds at batch >= 140.
"""

from __future__ import annotations

import argparse
import os
import time
from functools import partial

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numba  # noqa: E402
import numpy as np  # noqa: E402

import vformation_env as vf  # noqa: E402
from tests.fitness_oracle import oracle_fitness  # noqa: E402
from vformation_env.config import FlockConfig  # noqa: E402
from vformation_env.fitness import fitness_unchecked, state_fitness  # noqa: E402

_C = FlockConfig()
_W, _D0, _LAM, _THETA = _C.w, _C.d0, _C.lam, _C.theta


@numba.njit(cache=True)
def _scalar_kernel(pos, vel, alive, out):
    scratch = np.empty((3, pos.shape[1]))
    for k in range(pos.shape[0]):
        out[k] = state_fitness(pos[k], vel[k], alive[k], _W, _D0, _LAM, _THETA, scratch)[0]


def _states(kind: str, n: int, n_birds: int, rng: np.random.Generator):
    if kind == "near_v":
        pos0, vel0 = vf.ideal_v(n_birds, heading=0.4, speed=0.8)
        pos = pos0 + rng.normal(0, 0.3, (n, n_birds, 2))
        vel = vel0 + rng.normal(0, 0.1, (n, n_birds, 2))
    else:
        pos = rng.uniform(0, 5, (n, n_birds, 2))
        vel = rng.uniform(0.25, 0.75, (n, n_birds, 2))
    return np.ascontiguousarray(pos), np.ascontiguousarray(vel)


def _rate(fn, n_per_call: int, seconds: float, repeats: int) -> float:
    fn()
    best = 0.0
    for _ in range(repeats):
        calls = 0
        start = time.perf_counter()
        while True:
            fn()
            calls += 1
            elapsed = time.perf_counter() - start
            if elapsed >= seconds:
                break
        best = max(best, calls * n_per_call / elapsed)
    return best


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.4, help="time per window")
    parser.add_argument("--repeats", type=int, default=5, help="windows per figure (best)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    print(
        f"{'states':8} {'B':>3} {'batch':>6} {'fitness()':>12} {'kernel':>12} {'scalar':>12} "
        f"{'oracle':>10} {'kernel/scalar':>13} {'kernel/oracle':>13}   (J evaluations/s, one core)"
    )
    for kind in ("near_v", "random"):
        for n_birds, batch in [(7, 1), (7, 140), (7, 700), (7, 10_000), (15, 140), (15, 10_000)]:
            pos, vel = _states(kind, batch, n_birds, rng)
            alive = np.ones((batch, n_birds), dtype=bool)
            out = np.empty(batch)
            rate = partial(_rate, n_per_call=batch, seconds=args.seconds, repeats=args.repeats)
            public = rate(partial(vf.fitness, pos, vel, alive))
            kernel = rate(partial(fitness_unchecked, pos, vel, alive))
            scalar = rate(partial(_scalar_kernel, pos, vel, alive, out))
            oracle = rate(partial(oracle_fitness, pos, vel, alive))
            print(
                f"{kind:8} {n_birds:3d} {batch:6d} {public:12,.0f} {kernel:12,.0f} "
                f"{scalar:12,.0f} {oracle:10,.0f} {kernel / scalar:12.2f}x {kernel / oracle:12.1f}x"
            )


if __name__ == "__main__":
    main()
