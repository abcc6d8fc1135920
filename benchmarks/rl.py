"""RL throughput: PPO on the compiled vector env next to DummyVecEnv(8) and Pendulum-v1.

Run: ``python -m benchmarks.rl [--quick] [--vector-envs 64 256 1024] [--repeats 2]
[--json PATH]``.

Measured in the same run, interleaved (``--repeats`` rounds, the best of each row
kept, so that a busy machine affects every row alike; the load average is printed
before and after):

* PPO training timesteps/s (SB3 ``MlpPolicy``, one torch thread, what
  :func:`train.training.train` builds: :func:`train.vec_env.make_vec_env`,
  :func:`train.config.algo_defaults` and the :class:`train.training.TimeoutBootstrap`
  callback) on ``vformation/RemoveBirds-v0``:

  - through the vector path (``vec_env="vector"``: one
    :class:`~vformation_env.vector_env.FlockVectorEnv` in ``SAME_STEP`` mode stepping
    ``K`` flocks per compiled call, through :class:`train.vec_env.GymnasiumVecEnv`)
    with the vector PPO preset, for each ``K`` of ``--vector-envs``;
  - through SB3's ``DummyVecEnv`` of 8 environments with the PPO defaults of the other
    kinds (rollouts of 2048 steps, minibatches of 256, 10 epochs): the path of
    ``--vec-env dummy``, what training used before the vector path;
  - Gymnasium's ``Pendulum-v1`` in the same ``DummyVecEnv(8)`` setting.

  Targets: the vector path at >= 30,000 PPO timesteps/s and at about 10 times
  ``DummyVecEnv(8)``.
  "per CPU-s" divides the timesteps by the process's CPU time instead of the wall
  clock: every row runs on one thread, so it is the rate the row would reach on a core
  of its own (on a shared machine the wall-clock rate is lower by the share of the
  cores the other processes take).
* Environment steps/s alone (random actions) for the same rows, and the bare
  ``FlockVectorEnv`` of the largest ``K`` (no SB3 adapter).
* Seconds per action: a trained :class:`agents.sb3.SB3Player` (the first
  ``results/rl/*/model.zip``, else a freshly initialised PPO policy: the cost does not
  depend on the weights) and the distilled neural controller
  (:class:`agents.neural.NeuralController`: the committed ``distilled`` model, else
  freshly initialised per-bird and flat policies) against the AMPC and MPC
  controllers, on the RBG (bird 2) start state, on an RDG attack step and on a flock
  near a V (``J`` about 0.002), each also with the settling search on
  (``settle_below`` = :data:`agents.settle.SETTLE_BELOW`: it runs near a V only).
  Target for the distilled controller: at most 1 ms a decision on one core.
* The attacker's side (``--no-attacker`` skips it): environment steps/s of the
  :class:`~vformation_env.attacker_vector_env.AttackerVectorEnv` of
  ``vformation/AttackAMPC-v0`` (M = 1.0, random actions, 256 flocks) against the
  committed ``distilled`` controller and against the first saved PPO controller, beside
  the bare controller-side ``FlockVectorEnv`` of 256 flocks measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import vformation_env
from agents.neural import ARCHITECTURES, NeuralController, build_policy, save_policy
from agents.sb3 import LEARNING_VIEW, SB3Player
from agents.settle import SETTLE_BELOW
from train.batched_ppo import BatchedPPO
from train.config import TrainConfig, algo_defaults
from train.training import TimeoutBootstrap, make_model, train
from train.vec_env import GymnasiumVecEnv, make_vec_env, make_vector_env
from vformation.registry import DISTILLED_MODEL, make_player
from vformation_env.fitness import fitness
from vformation_env.formations import ideal_v
from vformation_env.games import Game, make_game_spec
from vformation_env.match import observe
from vformation_env.players import PHASE_FREE

ENV_ID = "vformation/RemoveBirds-v0"
#: The settings of docs/rl.md's RBG runs, each benchmarked with SB3's loop and with
#: BatchedPPO: name -> (flocks, PPO hyper-parameters).
LEARNING_SETTINGS: dict[str, tuple[int, dict[str, Any]]] = {
    "RBG setting 256x16, 512x5": (256, {"n_steps": 16, "batch_size": 512, "n_epochs": 5}),
    "RBG setting 512x16, 1024x3": (512, {"n_steps": 16, "batch_size": 1024, "n_epochs": 3}),
}
#: The rows' names: the baselines, then one per vector ``K``.
PENDULUM = "Pendulum-v1, DummyVecEnv(8)"
DUMMY = "RemoveBirds-v0, DummyVecEnv(8)"
DUMMY_ENVS = 8
TARGET = 30_000


def _vector_row(k: int) -> str:
    return f"RemoveBirds-v0, vector K={k}"


class Row:
    """One benchmarked setting: how to build its environments, its PPO parameters
    (``hyperparams`` over the defaults of ``kind``) and who runs PPO's loop
    (``learner``: ``"sb3"``, ``model.learn`` on a ``VecEnv``; ``"batched"``,
    :class:`train.batched_ppo.BatchedPPO` on the vector environment itself)."""

    def __init__(
        self,
        make: Callable[[], Any],
        n_envs: int,
        kind: str,
        hyperparams: dict[str, Any] | None = None,
        learner: str = "sb3",
    ) -> None:
        self.make = make
        self.n_envs = n_envs
        self.hyperparams = {**algo_defaults("ppo", n_envs, kind), **(hyperparams or {})}
        self.learner = learner

    @property
    def rollout(self) -> int:
        """Timesteps per PPO rollout."""
        return self.hyperparams["n_steps"] * self.n_envs


def _pendulum() -> Any:
    return VecMonitor(DummyVecEnv([lambda: gym.make("Pendulum-v1") for _ in range(DUMMY_ENVS)]))


def _rows(vector_envs: list[int], settings: bool = True) -> dict[str, Row]:
    rows = {
        PENDULUM: Row(_pendulum, DUMMY_ENVS, "dummy"),
        DUMMY: Row(lambda: make_vec_env(ENV_ID, {}, DUMMY_ENVS, "dummy")[0], DUMMY_ENVS, "dummy"),
    }
    for k in vector_envs:
        rows[_vector_row(k)] = Row(
            lambda k=k: make_vec_env(ENV_ID, {}, k, "vector")[0], k, "vector"
        )
    if not settings:
        return rows
    for name, (k, hyperparams) in LEARNING_SETTINGS.items():
        for learner in ("sb3", "batched"):
            make = (
                (lambda k=k: make_vec_env(ENV_ID, {}, k, "vector")[0])
                if learner == "sb3"
                else (lambda k=k: make_vector_env(ENV_ID, {}, k))
            )
            rows[f"{name}, {learner}"] = Row(make, k, "vector", hyperparams, learner)
    return rows


def _batched_rate(row: Row, timesteps: int) -> dict[str, float]:
    """:func:`_ppo_rate` for a row of :class:`train.batched_ppo.BatchedPPO`."""
    gvec = row.make()
    model = make_model("ppo", GymnasiumVecEnv(gvec, info_keys=()), seed=0, **row.hyperparams)
    learner = BatchedPPO(model, gvec, seed=0)
    learner.learn(row.rollout, log_interval=0)  # warm-up: compile, allocate
    rounds = max(1, round(timesteps / row.rollout))
    spent = {"collect": 0.0, "update": 0.0}
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(rounds):
        tick = time.perf_counter()
        learner.collect_rollout()
        tock = time.perf_counter()
        learner.update()
        spent["collect"] += tock - tick
        spent["update"] += time.perf_counter() - tock
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu
    gvec.close()
    steps = rounds * row.rollout
    return {
        "rate": steps / wall,
        "cpu_rate": steps / cpu,
        "collect_s": spent["collect"],
        "update_s": spent["update"],
    }


def _ppo_rate(row: Row, timesteps: int) -> dict[str, float]:
    """PPO timesteps/s over ``timesteps`` (whole rollouts) after one warm-up rollout,
    with the time split between collecting and updating."""
    if row.learner == "batched":
        return _batched_rate(row, timesteps)
    venv = row.make()
    model = make_model("ppo", venv, seed=0, **row.hyperparams)
    model.set_logger(Logger(folder=None, output_formats=[]))  # no log folder in /tmp
    spent = {"collect": 0.0, "update": 0.0}
    collect, update = model.collect_rollouts, model.train

    def timed_collect(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        out = collect(*args, **kwargs)
        spent["collect"] += time.perf_counter() - start
        return out

    def timed_update() -> None:
        start = time.perf_counter()
        update()
        spent["update"] += time.perf_counter() - start

    model.collect_rollouts, model.train = timed_collect, timed_update
    model.learn(row.rollout, callback=TimeoutBootstrap())  # warm-up: compile, allocate
    spent.update(collect=0.0, update=0.0)
    steps = max(1, round(timesteps / row.rollout)) * row.rollout
    start, cpu = time.perf_counter(), time.process_time()
    model.learn(steps, reset_num_timesteps=False, callback=TimeoutBootstrap())
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu
    venv.close()
    return {
        "rate": steps / wall,
        "cpu_rate": steps / cpu,
        "collect_s": spent["collect"],
        "update_s": spent["update"],
    }


def _step_rate(venv: Any, steps: int) -> float:
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    shape = (venv.num_envs, *venv.action_space.shape)
    actions = rng.uniform(-1, 1, shape).astype(np.float32)
    venv.step(actions)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(actions)
    rate = steps * venv.num_envs / (time.perf_counter() - start)
    venv.close()
    return rate


def _raw_vector_rate(n_envs: int, steps: int) -> float:
    venv = gym.make_vec(
        ENV_ID,
        num_envs=n_envs,
        obs_mode="relative",
        parallel=False,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    venv.reset(seed=0)
    actions = np.zeros((n_envs, 14), dtype=np.float32)
    venv.step(actions)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(actions)
    return steps * n_envs / (time.perf_counter() - start)


def _attacker_rates(tmp: Path, steps: int) -> dict[str, float]:
    """Env steps/s of the attacker's vector env against batched controllers, and the
    bare controller-side vector env beside them (256 flocks each)."""
    from vformation.envs import make_attacker_vector_env

    n_envs = 256
    rounds = max(1, steps // n_envs)
    out = {"controller side (FlockVectorEnv, no opponent)": _raw_vector_rate(n_envs, rounds)}
    opponents = {"vs distilled (per-bird network)": "distilled"}
    opponents["vs PPO MlpPolicy (sb3:)"] = f"sb3:{_model_path(tmp)}"
    rng = np.random.default_rng(0)
    for name, opponent in opponents.items():
        venv = make_attacker_vector_env(
            "vformation/AttackAMPC-v0", n_envs, opponent=opponent, M=1.0, parallel=False,
            autoreset_mode=AutoresetMode.SAME_STEP, **LEARNING_VIEW,
        )  # fmt: skip
        venv.reset(seed=0)
        actions = rng.uniform(-1, 1, (n_envs, 14)).astype(np.float32)
        venv.step(actions)
        start = time.perf_counter()
        for _ in range(rounds):
            venv.step(actions)
        out[name] = rounds * n_envs / (time.perf_counter() - start)
        venv.close()
    return out


def _model_path(tmp: Path) -> Path:
    found = sorted(Path("results/rl").glob("*/model.zip"))
    for path in found:
        try:
            cfg = json.loads((path.parent / "config.json").read_text())
        except OSError:
            continue
        if cfg.get("role") == "controller" and cfg.get("n_birds") == 7:
            return path
    cfg = TrainConfig(env_id=ENV_ID, timesteps=64, n_envs=1, eval_episodes=0,
                      hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 1})  # fmt: skip
    train(cfg, tmp, verbose=0)
    return tmp / "model.zip"


def _neural_models(tmp: Path) -> dict[str, Path]:
    """The committed distilled model if there is one, else freshly initialised per-bird
    (width 64) and flat (width 256) policies: a decision's cost does not depend on the
    weights."""
    if (DISTILLED_MODEL / "model.json").is_file():
        return {"committed": DISTILLED_MODEL}
    out = {}
    for arch in ARCHITECTURES:
        out[arch] = save_policy(build_policy(arch, 7), tmp / f"neural_{arch}", rho=1.0)
    return out


def _near_v_observation(n_birds: int) -> dict[str, Any]:
    """A full observation of all ``n_birds`` near a V: the ideal V with each position
    nudged by 0.03 times a standard normal (``J`` about 0.0018 at ``B = 7``, above
    ``phi`` and below :data:`~agents.settle.SETTLE_BELOW`: the settling search runs),
    at step 20 of the free phase."""
    pos, vel = ideal_v(n_birds)
    pos = pos + 0.03 * np.random.default_rng(0).standard_normal(pos.shape)
    alive = np.ones(n_birds, dtype=bool)
    assert fitness(pos, vel, alive).J < SETTLE_BELOW
    return {
        "pos": pos,
        "vel": vel,
        "alive": alive,
        "step": np.array([20]),
        "phase": np.array([PHASE_FREE]),
    }


def _seconds_per_action(player: Any, obs: dict[str, Any], repeats: int) -> float:
    player.reset(seed=0)
    player.act(obs)
    start = time.perf_counter()
    for _ in range(repeats):
        player.act(obs)
    return (time.perf_counter() - start) / repeats


def _action_costs(tmp: Path, quick: bool) -> tuple[str, dict[str, dict[str, float]]]:
    model = _model_path(tmp)
    neural = _neural_models(tmp)
    n_neural = 500 if not quick else 50
    out: dict[str, dict[str, float]] = {}
    cases = {
        "RBG bird 2, t=0": (make_game_spec("rbg", removed=(2,)), 0),
        "RDG M=0.5, t=3": (make_game_spec("rdg", M=0.5), 3),
        "near a V (J < 0.005), t=20": (make_game_spec("rbg", removed=(2,)), None),
    }
    for name, (spec, t) in cases.items():
        game = Game(spec)
        game.reset(np.random.default_rng(0))
        attacker = make_player("attacker", "random", spec) if spec.attack_window else None
        zero = np.zeros((spec.flock.n_birds, 2))
        for _ in range(t or 0):
            disp = attacker.act(observe(game))[0] if attacker is not None else None
            game.step(zero, disp)
        obs = observe(game) if t is not None else _near_v_observation(spec.flock.n_birds)
        players = {
            "sb3 (PPO MlpPolicy)": (SB3Player(model, spec), 2000 if not quick else 200),
            **{
                f"distilled ({arch})": (NeuralController(path, spec), n_neural)
                for arch, path in neural.items()
            },
            **{
                f"distilled ({arch}) + settle": (
                    NeuralController(path, spec, settle_below=SETTLE_BELOW),
                    n_neural,
                )
                for arch, path in neural.items()
            },
            "ampc (default)": (make_player("controller", "ampc", spec), 3 if not quick else 1),
            "mpc (horizon 1)": (make_player("controller", "mpc", spec), 5 if not quick else 1),
        }
        out[name] = {k: _seconds_per_action(p, obs, n) for k, (p, n) in players.items()}
    return str(model), out


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} {five:.2f} {fifteen:.2f} (1/5/15 min, {os.cpu_count()} cores)"


def _measure(
    rows: dict[str, Row], args: argparse.Namespace
) -> tuple[dict[str, dict[str, float]], dict[str, float]]:
    """Interleaved rounds over the rows; the best of each kept."""
    ppo: dict[str, dict[str, float]] = {}
    steps: dict[str, float] = {}
    largest = max(args.vector_envs)
    raw_name = f"RemoveBirds-v0, FlockVectorEnv K={largest} (bare, serial)"
    for _ in range(args.repeats):
        for name, row in rows.items():
            vector = row.n_envs > DUMMY_ENVS
            budget = args.vector_timesteps if vector else args.timesteps
            got = _ppo_rate(row, budget)
            if got["rate"] > ppo.get(name, {"rate": 0.0})["rate"]:
                ppo[name] = got
            if row.learner == "sb3":
                n_steps = max(20, args.env_steps // row.n_envs)
                steps[name] = max(steps.get(name, 0.0), _step_rate(row.make(), n_steps))
        raw = _raw_vector_rate(largest, max(20, args.env_steps // largest))
        steps[raw_name] = max(steps.get(raw_name, 0.0), raw)
    return ppo, steps


def _report(
    rows: dict[str, Row], ppo: dict[str, dict[str, float]], steps: dict[str, float]
) -> None:
    base, today = ppo[PENDULUM]["rate"], ppo[DUMMY]["rate"]
    head = f"{'setting':<46} {'rollout/batch/epochs':>21} {'PPO steps/s':>12} {'per CPU-s':>10} "
    print(head + f"{'x dummy(8)':>10} {'x Pendulum':>10} {'update %':>9} {'env steps/s':>12}")
    for name, row in rows.items():
        hp = row.hyperparams
        shape = f"{row.rollout}/{hp['batch_size']}/{hp.get('n_epochs', 10)}"
        got = ppo[name]
        share = got["update_s"] / (got["collect_s"] + got["update_s"])
        env_rate = f"{steps[name]:>12,.0f}" if name in steps else f"{'-':>12}"
        print(
            f"{name:<46} {shape:>21} {got['rate']:>12,.0f} {got['cpu_rate']:>10,.0f} "
            f"{got['rate'] / today:>9.1f}x {got['rate'] / base:>9.1f}x {share:>8.0%} "
            f"{env_rate}"
        )
    for name in steps.keys() - rows.keys():
        dashes = " ".join(f"{'-':>{w}}" for w in (21, 12, 10, 10, 10, 9))
        print(f"{name:<46} {dashes} {steps[name]:>12,.0f}")
    vector = {k: v["rate"] for k, v in ppo.items() if k.startswith("RemoveBirds-v0, vector")}
    best_name = max(vector, key=vector.__getitem__)
    best = vector[best_name]
    met = "met" if best >= TARGET else "not met"
    cpu = ppo[best_name]["cpu_rate"]
    print(
        f"target >= {TARGET:,} PPO timesteps/s on the vector path: {met} ({best:,.0f}, "
        f"{best_name}; {cpu:,.0f} per CPU-second, the rate of an idle core); "
        f"{best / today:.1f}x DummyVecEnv(8) (target about 10x)"
    )
    for setting in LEARNING_SETTINGS:
        sb3, batched = (ppo.get(f"{setting}, {learner}") for learner in ("sb3", "batched"))
        if sb3 is None or batched is None:
            continue
        met = "met" if batched["rate"] >= TARGET else "not met"
        print(
            f"{setting} (learns RBG, docs/rl.md): BatchedPPO {batched['rate']:,.0f} "
            f"steps/s, SB3's loop {sb3['rate']:,.0f} ({batched['rate'] / sb3['rate']:.2f}x); "
            f"target >= {TARGET:,}: {met}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.rl", description=__doc__)
    parser.add_argument(
        "--vector-envs", type=int, nargs="+", default=[64, 256, 1024], help="K of the vector rows"
    )
    parser.add_argument(
        "--vector-timesteps",
        type=int,
        default=131_072,
        help="PPO timesteps per vector row (whole rollouts; 131072)",
    )
    parser.add_argument(
        "--timesteps", type=int, default=20_480, help="PPO timesteps per DummyVecEnv row (20480)"
    )
    parser.add_argument(
        "--env-steps", type=int, default=32_768, help="env steps per env-only row (32768)"
    )
    parser.add_argument("--repeats", type=int, default=2, help="interleaved rounds (best kept)")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a short run: one round, 1 rollout per vector row, 4096 DummyVecEnv timesteps, "
        "fewer action timings",
    )
    parser.add_argument("--no-actions", action="store_true", help="skip the seconds per action")
    parser.add_argument(
        "--no-settings",
        action="store_true",
        help="skip the rows of the RBG learning settings (SB3's loop and BatchedPPO)",
    )
    parser.add_argument(
        "--no-attacker", action="store_true", help="skip the attacker's vector env rates"
    )
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args(argv)
    if min(args.vector_envs) < 1:
        parser.error("--vector-envs must be integers >= 1")
    if args.quick:
        args.repeats, args.vector_timesteps, args.timesteps = 1, 16_384, 4_096
        args.env_steps = 8_192
    torch.set_num_threads(1)
    load_before = _load()
    rows = _rows(args.vector_envs, settings=not args.no_settings)
    ppo, steps = _measure(rows, args)
    load_after = _load()
    print(
        f"PPO training on {ENV_ID}, one torch thread, best of {args.repeats}; load average "
        f"before {load_before}, after {load_after}"
    )
    _report(rows, ppo, steps)
    costs: dict[str, dict[str, float]] = {}
    model = None
    if not args.no_actions:
        with tempfile.TemporaryDirectory() as tmp:
            model, costs = _action_costs(Path(tmp), args.quick)
        print(f"\nseconds per action (model {model})")
        for case, row in costs.items():
            cells = ", ".join(f"{k}: {v * 1e3:.3g} ms" for k, v in row.items())
            sb3 = row["sb3 (PPO MlpPolicy)"]
            print(f"  {case}: {cells}; AMPC/SB3 = {row['ampc (default)'] / sb3:.0f}x")
            for name, seconds in row.items():
                if name.startswith("distilled"):
                    met = "met" if seconds <= 1e-3 else "not met"
                    print(
                        f"    {name}: AMPC/distilled = {row['ampc (default)'] / seconds:.0f}x; "
                        f"target <= 1 ms a decision: {met}"
                    )
    attacker: dict[str, float] = {}
    if not args.no_attacker:
        with tempfile.TemporaryDirectory() as tmp:
            attacker = _attacker_rates(Path(tmp), args.env_steps)
        base = attacker["controller side (FlockVectorEnv, no opponent)"]
        print("\nattacker's side, vformation/AttackAMPC-v0, 256 flocks: env steps/s")
        for name, rate in attacker.items():
            print(f"  {name}: {rate:,.0f} ({rate / base:.0%} of the controller side)")
    if args.json:
        data = {
            "command": " ".join(
                ["python -m benchmarks.rl", *(sys.argv[1:] if argv is None else argv)]
            ),
            "version": vformation_env.__version__,
            "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
            "load_before": load_before,
            "load_after": load_after,
            "repeats": args.repeats,
            "hyperparams": {k: r.hyperparams for k, r in rows.items()},
            "ppo": ppo,
            "ppo_steps_per_second": {k: v["rate"] for k, v in ppo.items()},
            "ratio_to_dummy": {k: v["rate"] / ppo[DUMMY]["rate"] for k, v in ppo.items()},
            "ratio_to_pendulum": {k: v["rate"] / ppo[PENDULUM]["rate"] for k, v in ppo.items()},
            "env_steps_per_second": steps,
            "seconds_per_action": costs,
            "attacker_env_steps_per_second": attacker,
            "model": model,
        }
        Path(args.json).write_text(json.dumps(data, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
