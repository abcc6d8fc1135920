"""Speed of the AMPC controller: control steps per horizon and whole RBG games.

Run with ``python -m benchmarks.ampc`` from the repository root (one core:
``NUMBA_NUM_THREADS=1``). It prints

1. the planning objective's throughput (plans scored per second at horizon 3) for the
   compiled kernel and, as the baseline measured in the same run, a NumPy rollout with
   the public model functions;
2. seconds per control step at horizons ``h = 1..5`` for the ``paper`` and
   ``reference`` presets: one :class:`~agents.ampc.MPCController` step with horizon
   ``h`` from an ideal 7-bird V with bird 2 removed (``J = 1``: a step that must plan;
   one PSO call of that horizon, as Algorithm 1 makes for each horizon it tries). The
   authors' C code took 8.9 s per step at their budget (the ``reference`` preset);
3. the median wall time of a whole RBG game (bird 2 removed, ``m = 40``,
   ``h_max = 5``) for the ``paper`` and ``default`` presets over ``--games`` seeds.

``--quick`` limits the reference preset to ``h <= 2`` and plays fewer games.
Targets: a reference-budget control step ``<= 0.9 s``; an RBG game (bird 2, paper
preset) ``<= 3 s`` median.

``--birds 7,9,11,15`` instead measures larger flocks with the ``default`` preset (what
``vformation smc`` uses) and the paper's budget rules (``p = 2 beta B h``, ``200 nvars``
iterations, stall window 20): per flock size ``B``, seconds per control step at
``h = 1..5`` (one :class:`~agents.ampc.MPCController` step from an ideal ``B``-bird V
with bird 3 removed, the median of ``--repeats`` seeds) and the median wall time of a
whole RBG game (bird 3 removed, ``m = 40``, ``h_max = 5``) over ``--games`` seeds
(``--games 0`` skips the games). List ``B = 7`` first: it is the in-run baseline. Target:
``<= 1 s`` per control step at ``B = 15``, ``h = 5``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import statistics
import time
from collections.abc import Iterator

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import agents.objectives as objectives  # noqa: E402
import vformation_env as vf  # noqa: E402
from agents.ampc import AMPCController, MPCController  # noqa: E402
from agents.objectives import ControlProblem  # noqa: E402
from vformation_env.collisions import collision_pairs  # noqa: E402
from vformation_env.config import FlockConfig  # noqa: E402
from vformation_env.games import RemoveBirdsGame  # noqa: E402
from vformation_env.match import play_match  # noqa: E402
from vformation_env.players import PHASE_FREE, observation  # noqa: E402

AUTHORS_C_STEP_SECONDS = 8.9


def _start_state(seed: int = 0, n_birds: int = 7, removed: int = 2):
    """An ideal V of ``n_birds`` with bird ``removed`` (1-based) out of the flock."""
    pos, vel = vf.sample_ideal_v(n_birds, seed)
    alive = np.ones(n_birds, dtype=bool)
    alive[removed - 1] = False
    return pos, vel, alive


def _numpy_objective(problem: ControlProblem, X: np.ndarray) -> np.ndarray:
    """The objective written with the public (validated, batched NumPy) functions."""
    acc = np.stack([problem.accelerations(x) for x in X], axis=1)  # (h, p, B, 2)
    p = X.shape[0]
    pos = np.broadcast_to(problem.pos, (p,) + problem.pos.shape)
    vel = np.broadcast_to(problem.vel, (p,) + problem.vel.shape)
    best = np.full(p, np.inf)
    feasible = np.ones(p, dtype=bool)
    for tau in range(problem.horizon):
        nxt, nvel = vf.step(pos, vel, acc[tau])
        if tau == 0:
            hits = collision_pairs(pos, nxt, problem.alive).any(axis=(-2, -1))
            feasible &= ~hits
        stopped = (np.einsum("pbk,pbk->pb", nvel, nvel) == 0.0) & problem.alive
        feasible &= ~stopped.any(axis=1)
        safe_vel = np.where(stopped[..., None], 1.0, nvel)
        best = np.minimum(best, vf.fitness(nxt, safe_vel, problem.alive).J)
        pos, vel = nxt, nvel
    return np.where(feasible, best, np.inf)


def objective_rates(seconds: float) -> None:
    pos, vel, alive = _start_state()
    problem = ControlProblem(pos, vel, alive, 3, "polar", FlockConfig())
    lb, ub = problem.bounds()
    X = lb + (ub - lb) * np.random.default_rng(0).random((360, lb.size))
    np.testing.assert_allclose(problem(X), _numpy_objective(problem, X), rtol=1e-10)
    for name, fn in (("compiled kernel", problem), ("NumPy baseline", None)):
        call = fn if fn is not None else (lambda Z: _numpy_objective(problem, Z))
        call(X)
        n = 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            call(X)
            n += 1
        rate = n * X.shape[0] / (time.perf_counter() - start)
        print(f"  {name:16} {rate:12,.0f} plans/s (h = 3, 6 birds, 360 plans per call)")


def step_seconds(preset: str, horizons: list[int], repeats: int) -> None:
    spec = RemoveBirdsGame(removed=(2,), m=40)
    pos, vel, alive = _start_state()
    obs = observation(pos, vel, alive, 0, PHASE_FREE)
    warm = MPCController(spec, horizon=1, preset=preset, iters_per_var=1)
    warm.reset(seed=0)
    warm.act(obs)  # compile
    for h in horizons:
        times, evals, iters = [], [], []
        for r in range(repeats):
            ctrl = MPCController(spec, horizon=h, preset=preset)
            ctrl.reset(seed=r)
            start = time.perf_counter()
            _, info = ctrl.act(obs)
            times.append(time.perf_counter() - start)
            evals.append(info["evaluations"])
            iters.append(info["pso_iterations"])
        print(
            f"  {preset:9} h = {h}: {statistics.median(times):8.3f} s/step "
            f"(median of {repeats}; {int(np.mean(evals)):>10,} plans scored, "
            f"{int(np.mean(iters))} iterations)",
            flush=True,
        )


def game_seconds(preset: str, games: int) -> None:
    spec = RemoveBirdsGame(removed=(2,), m=40)
    play_match(spec, AMPCController(spec, preset=preset, m=2), seed=0)  # compile
    recs = [play_match(spec, AMPCController(spec, preset=preset), seed=s) for s in range(games)]
    wall = [r.wall_time for r in recs]
    wins = sum(r.won for r in recs)
    print(
        f"  {preset:9} median {statistics.median(wall):6.2f} s/game, mean "
        f"{statistics.mean(wall):6.2f}, max {max(wall):6.2f} over {games} games "
        f"(won {wins}/{games})",
        flush=True,
    )


class _GameTimeout(Exception):
    """A game ran past ``--game-timeout``."""


class _TimedController(AMPCController):
    """:class:`AMPCController` that stops its game (raises :class:`_GameTimeout`) at the
    first step it is asked for after ``deadline`` (``time.perf_counter`` seconds); it
    counts its steps and keeps the last level it observed. The check runs between
    planning calls, so a game overruns by at most one control step."""

    deadline = math.inf
    n_steps = 0
    last_level = math.nan

    def act(self, obs):
        if time.perf_counter() > self.deadline:
            raise _GameTimeout
        action, info = super().act(obs)
        self.n_steps += 1
        self.last_level = info["level"]
        return action, info


@contextlib.contextmanager
def _kernel(prune: bool) -> Iterator[None]:
    """Run the block with the pruned (``True``) or the plain objective kernel."""
    saved = objectives.PRUNE_STATES
    objectives.PRUNE_STATES = prune
    try:
        yield
    finally:
        objectives.PRUNE_STATES = saved


def _step_row(spec, obs, horizons: list[int], repeats: int) -> tuple[list, list, list]:
    """Wall and CPU seconds (medians over ``repeats`` seeds) of one control step per
    horizon, and what each step returned (action bytes, prediction, evaluations)."""
    walls, cpus, results = [], [], []
    for h in horizons:
        times, cpu = [], []
        for r in range(repeats):
            ctrl = MPCController(spec, horizon=h)
            ctrl.reset(seed=r)
            start, start_cpu = time.perf_counter(), time.process_time()
            action, info = ctrl.act(obs)
            times.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
            results.append((np.asarray(action).tobytes(), info["predicted_J"], info["evaluations"]))
        walls.append(statistics.median(times))
        cpus.append(statistics.median(cpu))
    return walls, cpus, results


def _games(spec, games: int, timeout: float | None) -> tuple[list, int]:
    """Play ``games`` RBG games (seeds 0..); returns the finished records and how many
    ran past ``timeout``."""
    recs, unfinished = [], 0
    for seed in range(games):
        ctrl = _TimedController(spec)
        ctrl.deadline = time.perf_counter() + (timeout or math.inf)
        start_cpu = time.process_time()
        try:
            rec = play_match(spec, ctrl, seed=seed)
        except _GameTimeout:
            unfinished += 1
            print(
                f"    seed {seed}: stopped after {timeout:.0f} s, {ctrl.n_steps} steps, "
                f"level J = {ctrl.last_level:.4g}, "
                f"{time.process_time() - start_cpu:.0f} s CPU",
                flush=True,
            )
            continue
        recs.append((rec, time.process_time() - start_cpu))
    return recs, unfinished


def _game_line(n_birds: int, label: str, games: list, unfinished: int, timeout) -> str:
    """One line: the median wall time of the games (unfinished ones counted as longer
    than any), their mean and max, CPU seconds, wins and steps."""
    recs = [r for r, _ in games]
    wall = [r.wall_time for r in recs] + [math.inf] * unfinished
    median = statistics.median(wall)
    med = f"> {timeout:.0f}" if math.isinf(median) else f"{median:.2f}"
    cpu = [c for _, c in games] + [math.inf] * unfinished
    cpu_med = statistics.median(cpu)
    done = (
        f"mean {statistics.mean(r.wall_time for r in recs):.2f}, max "
        f"{max(r.wall_time for r in recs):.2f}; CPU median "
        + (f"> {timeout:.0f}" if math.isinf(cpu_med) else f"{cpu_med:.2f}")
        + f" s; won {sum(r.won for r in recs)}/{len(recs)}, steps "
        f"{statistics.mean(r.steps for r in recs):.1f}"
        if recs
        else "none finished"
    )
    late = f"; {unfinished} unfinished after {timeout:.0f} s" if unfinished else ""
    return f"  B = {n_birds:2}: RBG game{label} median {med} s ({done}{late})"


def _same_game(a, b) -> bool:
    """Two records of one game are equal but for the wall time."""
    return (
        a.won == b.won
        and a.steps == b.steps
        and a.convergence_step == b.convergence_step
        and a.horizons == b.horizons
        and np.array_equal(np.asarray(a.J), np.asarray(b.J))
    )


def flock_sizes(
    birds: list[int],
    horizons: list[int],
    repeats: int,
    games: int,
    compare_plain: bool = False,
    game_timeout: float | None = None,
) -> None:
    """Seconds per control step at each horizon and the median RBG game time, per ``B``
    (``default`` preset, bird 3 removed); with ``compare_plain`` the plain kernel's
    step times beside them."""
    for b_index, n_birds in enumerate(birds):
        spec = RemoveBirdsGame(flock=FlockConfig(n_birds=n_birds), removed=(3,), m=40)
        obs = observation(*_start_state(0, n_birds, 3), 0, PHASE_FREE)
        kernels = (False, True) if compare_plain else (True,)
        results = {}
        for prune in kernels:
            with _kernel(prune):
                warm = MPCController(spec, horizon=1, iters_per_var=1)
                warm.reset(seed=0)
                warm.act(obs)  # compile
                walls, cpus, results[prune] = _step_row(spec, obs, horizons, repeats)
            name = "pruned" if prune else "plain "
            # CPU time as well: on a shared machine the wall time includes waiting for a core
            for kind, row in (("wall", walls), ("CPU ", cpus)):
                cells = " | ".join(f"h={h} {t:6.3f}" for h, t in zip(horizons, row, strict=True))
                print(f"  B = {n_birds:2}: {name} s/step ({kind}) {cells}", flush=True)
        if compare_plain:
            same = results[False] == results[True]
            print(f"  B = {n_birds:2}: same actions, J_hat and evaluations: {same}", flush=True)
        if games <= 0:
            continue
        recs, unfinished = _games(spec, games, game_timeout)
        print(_game_line(n_birds, "", recs, unfinished, game_timeout), flush=True)
        if compare_plain and b_index == 0:
            with _kernel(False):
                plain, plain_late = _games(spec, games, game_timeout)
            print(_game_line(n_birds, " (plain kernel)", plain, plain_late, game_timeout))
            same = len(plain) == len(recs) and all(
                _same_game(a, b) for (a, _), (b, _) in zip(plain, recs, strict=True)
            )
            print(f"  B = {n_birds:2}: the same games with both kernels: {same}", flush=True)


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        msg = f"expected integers like 7,9,11,15, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if not values or min(values) < 4:
        raise argparse.ArgumentTypeError(f"flock sizes must be integers >= 4, got {text!r}")
    return values


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="reference h <= 2, fewer games")
    parser.add_argument("--games", type=int, default=None, help="RBG games per preset")
    parser.add_argument("--seconds", type=float, default=1.0, help="time per rate measurement")
    parser.add_argument(
        "--birds", type=_int_list, default=None,
        help="flock sizes, e.g. 7,9,11,15: control steps and RBG games per B (default preset)",
    )  # fmt: skip
    parser.add_argument("--repeats", type=int, default=None, help="seeds per step timing")
    parser.add_argument(
        "--compare-plain", action="store_true",
        help="with --birds: also time the plain objective kernel (no skipped states)",
    )  # fmt: skip
    parser.add_argument(
        "--game-timeout", type=float, default=None,
        help="with --birds: stop a game after this many seconds (reported unfinished)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    games = args.games if args.games is not None else (5 if args.quick else 15)
    if args.birds is not None:
        games = args.games if args.games is not None else (1 if args.quick else 3)
        repeats = args.repeats or (1 if args.quick else 3)
        horizons = [1, 5] if args.quick else [1, 2, 3, 4, 5]
        print(
            "Flock sizes, default preset, bird 3 removed (seconds per control step; "
            "target <= 1 s at B = 15, h = 5):"
        )
        flock_sizes(args.birds, horizons, repeats, games, args.compare_plain, args.game_timeout)
        return

    print("Planning objective, one core:")
    objective_rates(args.seconds)
    print(f"Seconds per control step (authors' C at the reference budget: "
          f"{AUTHORS_C_STEP_SECONDS} s; target <= 0.9 s):")  # fmt: skip
    step_seconds("paper", [1, 2, 3, 4, 5], repeats=3)
    step_seconds("reference", [1, 2] if args.quick else [1, 2, 3, 4, 5], repeats=1)
    print("Whole RBG game, bird 2 removed, m = 40, h_max = 5 (target: paper <= 3 s median):")
    game_seconds("paper", games)
    game_seconds("default", games)


if __name__ == "__main__":
    main()
