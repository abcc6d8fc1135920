"""Environment steps per second: one flock, the vector environment, and PettingZoo MPE.

Run with ``python -m benchmarks.env`` from the repository root. Random actions (drawn
before the clock starts, no planner), resets included, each figure the median (and
best) of ``--repeats`` runs of ``--seconds`` seconds:

* one flock: :class:`~vformation_env.gym_envs.ControllerEnv` (``reach`` and RBG, the
  full and the relative observation), the same through ``gymnasium.make`` (with its
  checker and order-enforcing wrappers), and the two-player PettingZoo env (RDG);
* the vector environment at ``K = 1024`` flocks (``gymnasium.make_vec``), flock-steps
  per second, on one numba thread and on all of them;
* the baseline in the same run: PettingZoo MPE ``simple_spread`` (package ``mpe2``,
  ``N = 3``, continuous actions), steps of the parallel env per second, if installed.

Targets: 30,000 steps/s for one flock and 1,000,000 flock-steps/s vectorised. The
load average is printed: on a shared machine the figures move with it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings
from collections.abc import Callable

import gymnasium as gym
import numba
import numpy as np

import vformation_env as vf

TARGET_SINGLE = 30_000
TARGET_VECTOR = 1_000_000


def _rate(run: Callable[[float], int], seconds: float, repeats: int) -> tuple[float, float]:
    """Median and best of ``repeats`` runs of ``run(seconds) -> steps``, steps per second."""
    run(min(seconds, 0.2))  # warm-up (compilation, caches)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        steps = run(seconds)
        rates.append(steps / (time.perf_counter() - start))
    return statistics.median(rates), max(rates)


def _gym_loop(env: gym.Env, n_actions: int = 1024) -> Callable[[float], int]:
    rng = np.random.default_rng(0)
    space = env.action_space
    actions = rng.uniform(space.low, space.high, (n_actions, *space.shape)).astype(space.dtype)
    env.reset(seed=0)

    def run(seconds: float) -> int:
        steps = 0
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            for k in range(256):
                _, _, terminated, truncated, _ = env.step(actions[(steps + k) % n_actions])
                if terminated or truncated:
                    env.reset()
            steps += 256
        return steps

    return run


def _parallel_loop(env, n_actions: int = 1024) -> Callable[[float], int]:
    rng = np.random.default_rng(0)
    actions = []
    for _ in range(n_actions):
        step = {}
        for agent in env.possible_agents:
            space = env.action_space(agent)
            step[agent] = rng.uniform(space.low, space.high, space.shape).astype(space.dtype)
        actions.append(step)
    env.reset(seed=0)

    def run(seconds: float) -> int:
        steps = 0
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            for k in range(256):
                if not env.agents:
                    env.reset()
                act = actions[(steps + k) % n_actions]
                env.step({a: act[a] for a in env.agents})
            steps += 256
        return steps

    return run


def _vector_loop(envs, n_actions: int = 16) -> Callable[[float], int]:
    rng = np.random.default_rng(0)
    space = envs.single_action_space
    shape = (n_actions, envs.num_envs, *space.shape)
    actions = rng.uniform(space.low, space.high, shape).astype(space.dtype)
    envs.reset(seed=0)

    def run(seconds: float) -> int:
        steps = 0
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            envs.step(actions[steps % n_actions])
            steps += 1
        return steps * envs.num_envs

    return run


def _row(name: str, rates: tuple[float, float], unit: str, target: float | None = None) -> None:
    median, best = rates
    mark = ""
    if target is not None:
        mark = "  meets target" if median >= target else f"  below target {target:,.0f}"
    print(f"{name:58} {median:14,.0f} {best:14,.0f}  {unit}{mark}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="time per run")
    parser.add_argument("--repeats", type=int, default=5, help="runs per figure")
    parser.add_argument("--num-envs", type=int, default=1024, help="flocks of the vector env")
    args = parser.parse_args(argv)
    sec, rep = args.seconds, args.repeats
    threads = numba.config.NUMBA_NUM_THREADS
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"{os.cpu_count()} CPUs, numba threads available: {threads}, load average (1 min): "
        f"{load:.2f}"
    )
    print(f"{'':58} {'median':>14} {'best':>14}")
    warnings.simplefilter("ignore")  # the passive checker's notes on unbounded spaces

    _row(
        "ControllerEnv reach, full obs",
        _rate(_gym_loop(vf.ControllerEnv("reach")), sec, rep),
        "steps/s",
        TARGET_SINGLE,
    )
    rel = vf.ControllerEnv("reach", obs_mode="relative")
    _row(
        "ControllerEnv reach, relative obs",
        _rate(_gym_loop(rel), sec, rep),
        "steps/s",
        TARGET_SINGLE,
    )
    rbg = vf.ControllerEnv("remove_birds")
    _row(
        "ControllerEnv remove_birds (bird 2), full obs",
        _rate(_gym_loop(rbg), sec, rep),
        "steps/s",
        TARGET_SINGLE,
    )
    made = gym.make("vformation/Reach-v0")
    _row(
        "gymnasium.make('vformation/Reach-v0') (wrappers)",
        _rate(_gym_loop(made), sec, rep),
        "steps/s",
    )
    par = vf.parallel_env("random_displacement")
    _row(
        "parallel_env random_displacement, 2 agents",
        _rate(_parallel_loop(par), sec, rep),
        "steps/s",
    )

    k = args.num_envs
    envs = gym.make_vec("vformation/Reach-v0", num_envs=k)
    for n_threads in sorted({1, threads}):
        numba.set_num_threads(n_threads)
        _row(
            f"make_vec('vformation/Reach-v0', num_envs={k}), {n_threads} thread(s)",
            _rate(_vector_loop(envs), sec, rep),
            "flock-steps/s",
            TARGET_VECTOR,
        )
    numba.set_num_threads(threads)
    rel_envs = vf.FlockVectorEnv(k, "reach", obs_mode="relative")
    _row(
        f"FlockVectorEnv reach, relative obs, {threads} thread(s)",
        _rate(_vector_loop(rel_envs), sec, rep),
        "flock-steps/s",
        TARGET_VECTOR,
    )

    import importlib

    spread = None
    for version in ("simple_spread_v4", "simple_spread_v3"):  # mpe2 >= 1.2 ships v4
        try:
            spread = importlib.import_module(f"mpe2.{version}")
            break
        except ImportError:
            continue
    if spread is None:
        print("mpe2 is not installed (pip install mpe2): no MPE baseline")
        return
    mpe = spread.parallel_env(N=3, continuous_actions=True)
    _row(
        f"baseline: MPE {version} (N=3, continuous), parallel",
        _rate(_parallel_loop(mpe), sec, rep),
        "steps/s",
    )


if __name__ == "__main__":
    main()
