"""Two-player training with RLlib: one PPO policy per side of the PettingZoo game.

Where :mod:`train.selfplay` trains the sides in turns with Stable-Baselines3 on one
machine, this script trains both at once with RLlib, the path for runs that outgrow
one machine. The game is :func:`vformation_env.parallel_env` (agents ``"controller"``
and ``"attacker"``), wrapped by RLlib's
:class:`~ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv`; each agent is
mapped to a PPO policy (an RLModule) of its own, ``"controller"`` and ``"attacker"``,
and both learn from the same games (the rewards are zero-sum). The script uses RLlib's
new API stack (RLModule, Learner, EnvRunner), the default of Ray 2.61.

Every iteration samples ``train_batch_size`` env steps and prints the mean episode
return of each side over the episodes RLlib reported (its smoothing window of the last
100 episodes). At the end the algorithm is saved in ``OUT/checkpoint`` (RLlib's
checkpoint directory: ``Algorithm.from_checkpoint`` restores it whole, and
``OUT/checkpoint/learner_group/learner/rl_module/SIDE`` holds each side's RLModule,
which :func:`load_policies` reads), the two policies restored from it play
``eval_games`` greedy games (:func:`evaluate`), and the rows and that evaluation are
written to ``OUT/rllib_selfplay.json``.

The defaults suit a laptop: sampling and learning run in the driver process
(``num_env_runners=0``, ``num_learners=0``). ``--num-env-runners N`` samples in ``N``
Ray actors, ``--address`` joins a running Ray cluster (``ray start --head`` on one
machine, ``ray start --address=HEAD:6379`` on the others): see ``docs/rllib.md``.

Needs the ``rllib`` extra (``pip install -e ".[rllib]"``, which pins the Gymnasium
version that Ray's ``rllib`` extra requires; ``docs/rllib.md``).

Example::

    python -m train.rllib_selfplay --game random_displacement --iterations 2 \\
        --train-batch-size 400 --out runs/rllib_rdg
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from train.flags import _json_object
from vformation.argtypes import nonnegative_int, positive_int
from vformation_env.parallel_env import ATTACKER, CONTROLLER, parallel_env

if TYPE_CHECKING:
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.rl_module import RLModule
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

__all__ = [
    "ENV_NAME",
    "GAMES",
    "LEARNING_VIEW",
    "POLICIES",
    "build_config",
    "evaluate",
    "greedy_actions",
    "load_policies",
    "main",
    "make_env",
    "policy_for_agent",
    "side_returns",
    "train",
]

#: The name under which the game is registered with RLlib (``ray.tune.register_env``).
ENV_NAME = "vformation_parallel_v0"
#: The games in which both sides have a move at every step of the attack window.
GAMES = ("random_displacement", "ampc_attack")
#: One policy per side, named as the agent it plays.
POLICIES = (CONTROLLER, ATTACKER)
#: The observation and action options the example passes to the env, explicitly: a
#: flat float32 observation and actions in ``[-1, 1]``, which RLlib's default PPO
#: module handles (a Box in, a diagonal Gaussian out).
LEARNING_VIEW = {"obs_mode": "relative", "action_mode": "normalized"}
#: The file of per-iteration rows written beside the checkpoint.
HISTORY_NAME = "rllib_selfplay.json"
#: The directory of RLlib's checkpoint in the output directory.
CHECKPOINT_NAME = "checkpoint"


def make_env(env_config: Mapping[str, Any]) -> ParallelPettingZooEnv:
    """The RLlib env creator: the two-player game wrapped by ``ParallelPettingZooEnv``.

    Parameters
    ----------
    env_config : mapping
        ``game`` (default ``"random_displacement"``) and the keyword arguments of
        :func:`vformation_env.parallel_env` (``max_cycles``, ``render_mode``,
        ``obs_mode``, ``M``, ...). RLlib passes an ``EnvContext``, a dict with the
        worker index as attributes.

    Raises
    ------
    ValueError
        The game does not have both agents (e.g. ``"reach"``, or ``"remove_birds"``
        with named birds), or its keyword arguments are invalid.
    """
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    kwargs = dict(env_config)
    game = kwargs.pop("game", GAMES[0])
    par_env = parallel_env(game, **kwargs)
    if tuple(par_env.possible_agents) != POLICIES:
        raise ValueError(
            f"game {game!r} with {kwargs} has the agents {par_env.possible_agents}; the "
            f"two-player example needs both {list(POLICIES)} (games {list(GAMES)})"
        )
    return ParallelPettingZooEnv(par_env)


def policy_for_agent(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
    """RLlib's ``policy_mapping_fn``: each agent plays the policy of its own name.

    Raises
    ------
    ValueError
        ``agent_id`` is not one of :data:`POLICIES`.
    """
    if agent_id not in POLICIES:
        raise ValueError(f"agent_id must be one of {list(POLICIES)}, got {agent_id!r}")
    return agent_id


def build_config(
    *,
    game: str = "random_displacement",
    env_kwargs: Mapping[str, Any] | None = None,
    num_env_runners: int = 0,
    num_envs_per_env_runner: int = 1,
    train_batch_size: int = 800,
    minibatch_size: int = 200,
    num_epochs: int = 4,
    lr: float = 3e-4,
    hidden: Sequence[int] = (64, 64),
    seed: int | None = 0,
) -> PPOConfig:
    """The PPO configuration: one RLModule per side, new API stack, torch.

    Parameters
    ----------
    game : {"random_displacement", "ampc_attack"}
    env_kwargs : mapping, optional
        Keyword arguments of :func:`vformation_env.parallel_env` on top of
        :data:`LEARNING_VIEW` (which they may override).
    num_env_runners : int, default 0
        Ray actors that sample (``>= 0``; 0: the driver samples).
    num_envs_per_env_runner : int, default 1
        Games stepped by each sampler (``>= 1``).
    train_batch_size : int, default 800
        Env steps per iteration (``>= 1``); each side trains on the same number of
        its own agent steps.
    minibatch_size : int, default 200
        ``1 .. train_batch_size``.
    num_epochs : int, default 4
        Passes over each batch (``>= 1``).
    lr : float, default 3e-4
        Adam learning rate (``> 0``).
    hidden : sequence of int, default (64, 64)
        Hidden layer widths of each side's policy and value networks (each ``>= 1``).
    seed : int, optional
        Seeds RLlib (networks, sampling) and the envs.

    Raises
    ------
    ValueError
        A game not in :data:`GAMES` (or a ``game`` key in ``env_kwargs``), invalid
        env arguments, or a value outside the ranges above.
    """
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    if game not in GAMES:
        raise ValueError(f"game must be one of {list(GAMES)}, got {game!r}")
    if "game" in (env_kwargs or {}):
        raise ValueError("env_kwargs must not hold 'game': pass it as game= (--game)")
    _check_int("num_env_runners", num_env_runners, 0)
    _check_int("num_envs_per_env_runner", num_envs_per_env_runner, 1)
    _check_int("train_batch_size", train_batch_size, 1)
    _check_int("minibatch_size", minibatch_size, 1)
    _check_int("num_epochs", num_epochs, 1)
    if minibatch_size > train_batch_size:
        raise ValueError(
            f"minibatch_size must be in 1 .. train_batch_size={train_batch_size}, "
            f"got {minibatch_size}"
        )
    if not (isinstance(lr, int | float) and math.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be a finite number > 0, got {lr!r}")
    hidden = list(hidden)
    if not hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden):
        raise ValueError(f"hidden must be a non-empty sequence of ints >= 1, got {hidden!r}")
    env_config = {"game": game, **LEARNING_VIEW, **dict(env_kwargs or {})}
    make_env(env_config).close()  # invalid env arguments fail here, not in a worker
    return (
        PPOConfig()
        .framework("torch")
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=num_envs_per_env_runner,
            rollout_fragment_length="auto",
        )
        .learners(num_learners=0)
        .training(
            train_batch_size_per_learner=train_batch_size,
            minibatch_size=minibatch_size,
            num_epochs=num_epochs,
            lr=lr,
        )
        .multi_agent(policies=set(POLICIES), policy_mapping_fn=policy_for_agent)
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(rl_module_specs={p: RLModuleSpec() for p in POLICIES}),
            model_config=DefaultModelConfig(fcnet_hiddens=hidden, vf_share_layers=False),
        )
        .debugging(seed=seed)
    )


def side_returns(result: Mapping[str, Any]) -> dict[str, float]:
    """The mean episode return of each side in a result of ``Algorithm.train()`` (NaN
    for a side with no finished episode yet)."""
    returns = result.get("env_runners", {}).get("agent_episode_returns_mean", {})
    return {side: float(returns.get(side, math.nan)) for side in POLICIES}


def load_policies(checkpoint: str | os.PathLike[str]) -> dict[str, RLModule]:
    """Each side's trained RLModule from a checkpoint of :func:`train`.

    Parameters
    ----------
    checkpoint : path
        ``OUT/checkpoint`` (the algorithm's checkpoint directory).

    Raises
    ------
    FileNotFoundError
        A side's module is not in ``checkpoint``.
    """
    from ray.rllib.core.rl_module.rl_module import RLModule

    modules = Path(checkpoint) / "learner_group" / "learner" / "rl_module"
    missing = [side for side in POLICIES if not (modules / side).is_dir()]
    if missing:
        raise FileNotFoundError(f"no RLModule {missing} in {modules}")
    return {side: RLModule.from_checkpoint(modules / side) for side in POLICIES}


def greedy_actions(
    policies: Mapping[str, RLModule], observations: Mapping[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """The deterministic actions (the Gaussian means, clipped onto ``[-1, 1]`` as RLlib
    clips what it samples) of the live agents.

    Parameters
    ----------
    policies : mapping
        ``{side: RLModule}`` (:func:`load_policies`).
    observations : mapping
        ``{agent: (5 B + 6,) float32}`` of the parallel env, one per live agent.

    Returns
    -------
    dict
        ``{agent: (2 B,) float32}``.
    """
    import torch
    from ray.rllib.core.columns import Columns

    actions = {}
    for agent, obs in observations.items():
        module = policies[policy_for_agent(agent)]
        batch = {Columns.OBS: torch.as_tensor(np.asarray(obs, dtype=np.float32)[None])}
        with torch.no_grad():
            logits = module.forward_inference(batch)[Columns.ACTION_DIST_INPUTS]
        dist = module.get_inference_action_dist_cls().from_logits(logits)
        action = dist.to_deterministic().sample()[0].numpy()
        actions[agent] = np.clip(action, -1.0, 1.0).astype(np.float32)
    return actions


def evaluate(
    policies: Mapping[str, RLModule],
    env_config: Mapping[str, Any],
    games: int = 10,
    seed: int = 0,
) -> dict[str, Any]:
    """Play ``games`` games of the two greedy policies in the parallel env.

    Parameters
    ----------
    policies : mapping
        ``{side: RLModule}`` (:func:`load_policies`).
    env_config : mapping
        What :func:`make_env` takes (``game`` and the env's keyword arguments).
    games : int, default 10
        ``>= 1``; game ``i`` starts from ``reset(seed=seed + i)``.
    seed : int, default 0

    Returns
    -------
    dict
        ``games``, ``controller_wins`` (games that ended with ``outcome ==
        "controller"``) and ``returns`` ``{side: mean episode return}``.
    """
    _check_int("games", games, 1)
    kwargs = dict(env_config)
    par_env = parallel_env(kwargs.pop("game", GAMES[0]), **kwargs)
    wins, totals = 0, dict.fromkeys(POLICIES, 0.0)
    for i in range(games):
        observations, infos = par_env.reset(seed=seed + i)
        while par_env.agents:
            actions = greedy_actions(policies, observations)
            observations, rewards, _, _, infos = par_env.step(actions)
            for agent, reward in rewards.items():
                totals[agent] += float(reward)
        wins += infos[CONTROLLER]["outcome"] == CONTROLLER
    par_env.close()
    returns = {side: total / games for side, total in totals.items()}
    return {"games": games, "controller_wins": int(wins), "returns": returns}


def train(
    out: str | os.PathLike[str],
    *,
    iterations: int = 10,
    eval_games: int = 10,
    address: str | None = None,
    num_cpus: int | None = None,
    torch_threads: int = 1,
    overwrite: bool = False,
    log: Callable[[str], None] | None = print,
    **config: Any,
) -> dict[str, Any]:
    """Train both sides for ``iterations`` PPO iterations and save the checkpoint.

    Parameters
    ----------
    out : path
        Output directory: ``checkpoint/`` (RLlib's) and ``rllib_selfplay.json``.
    iterations : int, default 10
        ``Algorithm.train()`` calls (``>= 1``).
    eval_games : int, default 10
        Games of the two saved policies, restored from the checkpoint and played
        greedily (:func:`evaluate`, seeds ``0 .. eval_games - 1``) after training
        (``>= 0``; 0: none).
    address : str, optional
        A running Ray cluster to join (``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``);
        None: join the one this process already started, or start a local one.
    num_cpus : int, optional
        CPUs of the local Ray instance (``>= 1``; None: all); ignored with ``address``.
    torch_threads : int, default 1
        ``torch.set_num_threads`` of this process while it trains (``>= 1``).
    overwrite : bool, default False
        Replace an existing checkpoint in ``out``.
    log : callable, optional
        Receives the table's lines (None: silent).
    **config
        The arguments of :func:`build_config`.

    Returns
    -------
    dict
        ``history`` (one row per iteration: ``iteration``, ``env_steps``,
        ``episodes``, ``returns`` ``{side: mean return}``, ``seconds``),
        ``checkpoint`` (its path), ``evaluation`` (what :func:`evaluate` returns; None
        with ``eval_games=0``), ``config`` (these arguments) and ``versions``.

    Raises
    ------
    ValueError
        An argument outside its range (see :func:`build_config`).
    FileExistsError
        ``out`` holds a checkpoint and ``overwrite`` is False.
    """
    import ray
    import torch
    from ray.tune.registry import register_env

    _check_int("iterations", iterations, 1)
    _check_int("eval_games", eval_games, 0)
    _check_int("torch_threads", torch_threads, 1)
    if num_cpus is not None:
        _check_int("num_cpus", num_cpus, 1)
    out = Path(out)
    checkpoint = out / CHECKPOINT_NAME
    if checkpoint.exists() and not overwrite:
        raise FileExistsError(f"{checkpoint} exists: pass overwrite=True (--overwrite)")
    algo_config = build_config(**config)
    out.mkdir(parents=True, exist_ok=True)
    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address,
            num_cpus=None if address else num_cpus,
            include_dashboard=False,
            log_to_driver=False,
        )
    register_env(ENV_NAME, make_env)
    threads = torch.get_num_threads()
    torch.set_num_threads(torch_threads)
    try:
        algo = algo_config.build_algo()
        try:
            history = _train_loop(algo, iterations, log)
            saved = str(algo.save_to_path(str(checkpoint.resolve())))
        finally:
            algo.stop()
    finally:
        torch.set_num_threads(threads)
        if started:
            ray.shutdown()
    evaluation = None
    if eval_games:
        policies = load_policies(saved)
        evaluation = evaluate(policies, algo_config.env_config, eval_games)
    report = {
        "history": history,
        "checkpoint": saved,
        "evaluation": evaluation,
        "config": {"iterations": iterations, "eval_games": eval_games, "address": address} | config,
        "versions": _versions(),
    }
    (out / HISTORY_NAME).write_text(json.dumps(report, indent=2) + "\n")
    if log is not None:
        log(f"checkpoint: {saved}")
        if evaluation is not None:
            r = evaluation["returns"]
            log(
                f"greedy play, {eval_games} games: controller won {evaluation['controller_wins']}; "
                f"mean returns controller {r[CONTROLLER]:.3f}, attacker {r[ATTACKER]:.3f}"
            )
    return report


def _train_loop(algo: Any, iterations: int, log: Callable[[str], None] | None) -> list[dict]:
    """``iterations`` calls of ``algo.train()``, one row (and one logged line) each."""
    if log is not None:
        columns = ("iter", 4), ("env steps", 9), ("episodes", 8), *((s, 10) for s in POLICIES)
        log(" ".join(f"{name:>{width}}" for name, width in (*columns, ("s", 6))))
    history = []
    for _ in range(iterations):
        result = algo.train()
        runners = result.get("env_runners", {})
        row = {
            "iteration": int(result["training_iteration"]),
            "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0)),
            "episodes": int(runners.get("num_episodes_lifetime", 0)),
            "returns": side_returns(result),
            "seconds": float(result["time_total_s"]),
        }
        history.append(row)
        if log is not None:
            r = row["returns"]
            log(
                f"{row['iteration']:>4} {row['env_steps']:>9} {row['episodes']:>8} "
                f"{r[CONTROLLER]:>10.3f} {r[ATTACKER]:>10.3f} {row['seconds']:>6.1f}"
            )
    return history


def _check_int(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _versions() -> dict[str, str]:
    import gymnasium
    import numpy as np
    import pettingzoo
    import ray
    import torch

    import vformation_env

    return {
        "ray": ray.__version__,
        "gymnasium": gymnasium.__version__,
        "pettingzoo": pettingzoo.__version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "vformation_env": vformation_env.__version__,
    }


def _hidden(text: str) -> list[int]:
    try:
        return [positive_int(part) for part in text.split(",")]
    except argparse.ArgumentTypeError as err:
        raise argparse.ArgumentTypeError(f"comma-separated ints >= 1, e.g. 64,64: {err}") from None


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m train.rllib_selfplay``."""
    parser = argparse.ArgumentParser(
        prog="python -m train.rllib_selfplay",
        description="Train the controller and the attacker at once with RLlib PPO, one "
        "policy per side, on the PettingZoo game (see docs/rllib.md).",
    )
    parser.add_argument("--game", choices=GAMES, default="random_displacement")
    parser.add_argument(
        "--env-kwargs",
        type=_json_object,
        default={},
        help="JSON object of vformation_env.parallel_env arguments, e.g. "
        '\'{"M": 1.0, "max_cycles": 40}\' (on top of obs_mode="relative", '
        'action_mode="normalized")',
    )
    parser.add_argument("--iterations", type=positive_int, default=10)
    parser.add_argument(
        "--eval-games",
        type=nonnegative_int,
        default=10,
        help="greedy games of the saved policies after training (0: none)",
    )
    parser.add_argument("--train-batch-size", type=positive_int, default=800)
    parser.add_argument("--minibatch-size", type=positive_int, default=200)
    parser.add_argument("--num-epochs", type=positive_int, default=4)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--hidden", type=_hidden, default=[64, 64], help="e.g. 64,64")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--num-env-runners",
        type=nonnegative_int,
        default=0,
        help="sampling actors (0: sample in this process)",
    )
    parser.add_argument("--num-envs-per-env-runner", type=positive_int, default=1)
    parser.add_argument(
        "--address", default=None, help="a Ray cluster to join, e.g. auto or HOST:6379"
    )
    parser.add_argument(
        "--num-cpus", type=positive_int, default=None, help="CPUs of a local Ray instance"
    )
    parser.add_argument("--torch-threads", type=positive_int, default=1)
    parser.add_argument("--out", default="runs/rllib_selfplay")
    parser.add_argument("--overwrite", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; 0 on success, 1 when Ray's RLlib is not installed or
    the output holds a checkpoint, 2 for invalid arguments."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        import ray.rllib  # noqa: F401
    except ImportError as err:
        print(
            f"error: RLlib is not installed ({err}); install the extra: "
            "pip install torch==2.13.0 && pip install -e '.[rllib]' (see docs/rllib.md)",
            file=sys.stderr,
        )
        return 1
    t0 = time.perf_counter()
    try:
        train(
            args.out,
            iterations=args.iterations,
            eval_games=args.eval_games,
            address=args.address,
            num_cpus=args.num_cpus,
            torch_threads=args.torch_threads,
            overwrite=args.overwrite,
            game=args.game,
            env_kwargs=args.env_kwargs,
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.num_envs_per_env_runner,
            train_batch_size=args.train_batch_size,
            minibatch_size=args.minibatch_size,
            num_epochs=args.num_epochs,
            lr=args.lr,
            hidden=args.hidden,
            seed=args.seed,
        )
    except FileExistsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except ValueError as err:
        parser.error(str(err))
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
