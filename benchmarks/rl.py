"""RL throughput: PPO on the controller env next to PPO on Pendulum-v1, and s/action.

Run: ``python -m benchmarks.rl [--timesteps 20480] [--n-envs 8] [--repeats 2]
[--json PATH]``.

Measured in the same run, interleaved (``--repeats`` rounds, the best of each kept,
so a busy machine affects every row alike):

* PPO training timesteps/s (SB3 ``MlpPolicy``, the project's PPO defaults:
  ``n_steps = 2048 / n_envs``, minibatch 256, 10 epochs; one torch thread) on
  ``vformation/RemoveBirds-v0`` through each usable SB3 vector env (``dummy``:
  SB3's DummyVecEnv; ``sync``: Gymnasium's SyncVectorEnv through
  :class:`train.vec_env.GymnasiumVecEnv`; ``vector``: the id's own vector env, when
  its autoreset mode allows) next to Gymnasium's ``Pendulum-v1`` in a DummyVecEnv.
  Target: the controller env at >= 80 % of Pendulum's rate.
* Environment steps/s alone (random actions) for the same vector envs, and the raw
  :class:`~vformation_env.vector_env.FlockVectorEnv` (which SB3 cannot use while it
  autoresets in NEXT_STEP mode).
* Seconds per action: a trained :class:`agents.sb3.SB3Player` (the first
  ``results/rl/*/model.zip``, else a freshly initialised PPO policy: the cost does not
  depend on the weights) against the AMPC and MPC controllers, on the RBG (bird 2)
  start state and on an RDG attack step.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import vformation_env  # noqa: F401
from agents.sb3 import SB3Player
from train.config import TrainConfig, algo_defaults
from train.training import train
from train.vec_env import make_vec_env
from vformation.registry import make_player
from vformation_env.games import Game, make_game_spec
from vformation_env.match import observe

ENV_ID = "vformation/RemoveBirds-v0"


def _pendulum(n_envs: int) -> Any:
    return VecMonitor(DummyVecEnv([lambda: gym.make("Pendulum-v1") for _ in range(n_envs)]))


def _venvs(n_envs: int) -> dict[str, Any]:
    out = {"Pendulum-v1 (dummy)": lambda: _pendulum(n_envs)}
    for kind in ("dummy", "sync", "vector"):
        try:
            make_vec_env(ENV_ID, {}, n_envs, kind)[0].close()
        except ValueError:
            continue
        out[f"RemoveBirds-v0 ({kind})"] = lambda kind=kind: make_vec_env(ENV_ID, {}, n_envs, kind)[
            0
        ]
    return out


def _ppo_rate(make: Any, timesteps: int, n_envs: int) -> float:
    venv = make()
    model = PPO("MlpPolicy", venv, seed=0, device="cpu", verbose=0, **algo_defaults("ppo", n_envs))
    model.learn(2048)  # warm-up: first rollout, compilation, allocation
    start = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    rate = timesteps / (time.perf_counter() - start)
    venv.close()
    return rate


def _step_rate(venv: Any, steps: int) -> float:
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    shape = (venv.num_envs, *venv.action_space.shape)
    actions = rng.uniform(-1, 1, shape).astype(np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(actions)
    rate = steps * venv.num_envs / (time.perf_counter() - start)
    venv.close()
    return rate


def _raw_vector_rate(n_envs: int, steps: int) -> float:
    venv = gym.make_vec(ENV_ID, num_envs=n_envs, obs_mode="relative", parallel=False)
    venv.reset(seed=0)
    actions = np.zeros((n_envs, 14), dtype=np.float32)
    venv.step(actions)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(actions)
    return steps * n_envs / (time.perf_counter() - start)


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


def _seconds_per_action(player: Any, obs: dict[str, Any], repeats: int) -> float:
    player.reset(seed=0)
    player.act(obs)
    start = time.perf_counter()
    for _ in range(repeats):
        player.act(obs)
    return (time.perf_counter() - start) / repeats


def _action_costs(tmp: Path, quick: bool) -> tuple[str, dict[str, dict[str, float]]]:
    model = _model_path(tmp)
    out: dict[str, dict[str, float]] = {}
    cases = {
        "RBG bird 2, t=0": (make_game_spec("rbg", removed=(2,)), 0),
        "RDG M=0.5, t=3": (make_game_spec("rdg", M=0.5), 3),
    }
    for name, (spec, t) in cases.items():
        game = Game(spec)
        game.reset(np.random.default_rng(0))
        attacker = make_player("attacker", "random", spec) if spec.attack_window else None
        zero = np.zeros((spec.flock.n_birds, 2))
        for _ in range(t):
            disp = attacker.act(observe(game))[0] if attacker is not None else None
            game.step(zero, disp)
        obs = observe(game)
        players = {
            "sb3 (PPO MlpPolicy)": (SB3Player(model, spec), 2000 if not quick else 200),
            "ampc (default)": (make_player("controller", "ampc", spec), 3 if not quick else 1),
            "mpc (horizon 1)": (make_player("controller", "mpc", spec), 5 if not quick else 1),
        }
        out[name] = {k: _seconds_per_action(p, obs, n) for k, (p, n) in players.items()}
    return str(model), out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.rl", description=__doc__)
    parser.add_argument("--timesteps", type=int, default=20480, help="PPO timesteps per row")
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=2, help="interleaved rounds (best kept)")
    parser.add_argument("--quick", action="store_true", help="fewer action timings")
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    makers = _venvs(args.n_envs)
    ppo: dict[str, float] = {}
    steps: dict[str, float] = {}
    for _ in range(args.repeats):
        for name, make in makers.items():
            ppo[name] = max(ppo.get(name, 0.0), _ppo_rate(make, args.timesteps, args.n_envs))
            steps[name] = max(steps.get(name, 0.0), _step_rate(make(), 2000))
        raw = _raw_vector_rate(args.n_envs, 2000)
        steps["RemoveBirds-v0 FlockVectorEnv (raw, serial)"] = max(
            steps.get("RemoveBirds-v0 FlockVectorEnv (raw, serial)", 0.0), raw
        )
    base = ppo["Pendulum-v1 (dummy)"]
    print(f"PPO training, n_envs={args.n_envs}, {args.timesteps} timesteps per row, best of "
          f"{args.repeats}")  # fmt: skip
    print(f"{'vector env':<44} {'PPO steps/s':>12} {'vs Pendulum':>12} {'env steps/s':>12}")
    for name in makers:
        print(f"{name:<44} {ppo[name]:>12.0f} {ppo[name] / base:>11.0%} {steps[name]:>12.0f}")
    raw_name = "RemoveBirds-v0 FlockVectorEnv (raw, serial)"
    print(f"{raw_name:<44} {'-':>12} {'-':>12} {steps[raw_name]:>12.0f}")
    best = max(v for k, v in ppo.items() if k.startswith("RemoveBirds"))
    verdict = "meets" if best >= 0.8 * base else "misses"
    print(f"target: controller env >= 80% of Pendulum's PPO rate: {verdict} ({best / base:.0%})")
    with tempfile.TemporaryDirectory() as tmp:
        model, costs = _action_costs(Path(tmp), args.quick)
    print(f"\nseconds per action (model {model})")
    for case, row in costs.items():
        cells = ", ".join(f"{k}: {v * 1e3:.3g} ms" for k, v in row.items())
        sb3 = row["sb3 (PPO MlpPolicy)"]
        print(f"  {case}: {cells}; AMPC/SB3 = {row['ampc (default)'] / sb3:.0f}x")
    if args.json:
        data = {
            "n_envs": args.n_envs,
            "timesteps": args.timesteps,
            "ppo_steps_per_second": ppo,
            "env_steps_per_second": steps,
            "ratio_to_pendulum": {k: v / base for k, v in ppo.items()},
            "seconds_per_action": costs,
            "model": model,
        }
        Path(args.json).write_text(json.dumps(data, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
