"""Alternating two-player training of a controller and an attacker on the PettingZoo game.

Each side has its own model, and the sides take turns: round ``k`` trains one side with
SB3 in :class:`~train.vec_env.TwoPlayerVecEnv` — ``n_envs`` two-player games of one
:class:`~vformation_env.batched_parallel_env.BatchedParallelEnv` (both sides' actions
of all games advanced by one compiled call) in which the other side is frozen (the
last model of that side, or a scripted starter for the first round) — then the other
side trains against the result. Each model observes the relative view of
:func:`vformation_env.parallel_env` without its side entries (a model plays one side
only). Each round continues the side's own model (``reset_num_timesteps=False``) and
saves it with a ``config.json`` that :class:`agents.sb3.SB3Player` loads. (One shared
policy for both sides, SuperSuit's ``pettingzoo_env_to_vec_env_v1`` over the parallel
env, which tells each agent its side, is the alternative this module does not take:
see ``docs/multiagent.md``.)

After every round the latest controller and attacker meet in ``eval_episodes`` games of
:func:`~vformation_env.match.play_match` (:func:`train.evaluation.match_rate`: the match
loop, through the players' API, so the evaluation also checks the adapters), and each
meets the scripted opponent of the other side. ``selfplay.json`` in the output
directory records the rounds.

Only the displacement games (``"random_displacement"``, ``"ampc_attack"``: in both the
attacker agent displaces ``R`` birds by at most ``M`` during the attack window) are
offered: in a removal game the attacker has one move at ``t = 0``, a bandit that needs
no self-play.

Example::

    python -m train.selfplay --game ampc_attack --env-kwargs '{"M": 1.0}' --rounds 4 \\
        --round-steps 50000 --out runs/selfplay_M1
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor

from agents.sb3 import LEARNING_VIEW, SB3Player
from train.config import algo_defaults, model_config, refuse_saved, versions, write_config
from train.evaluation import match_rate
from train.flags import ALGOS, SELFPLAY_GAMES, add_selfplay_arguments
from train.training import make_model, torch_threads
from train.vec_env import OTHER_SIDE, TwoPlayerVecEnv
from train.wrappers import wrap_for_training
from vformation.registry import make_player
from vformation_env.parallel_env import ATTACKER, CONTROLLER

__all__ = ["SELFPLAY_GAMES", "main", "run_from_args", "selfplay"]


def _eval_env_id(side: str, game: str) -> str:
    """The single-agent id on which a model of ``side`` can be evaluated against a
    scripted other side."""
    if side == ATTACKER:
        return "vformation/AttackAMPC-v0"
    if game == "random_displacement":
        return "vformation/RandomDisplacement-v0"
    return "vformation/AMPCAttack-v0"


def selfplay(
    out: str | os.PathLike[str],
    *,
    game: str = "ampc_attack",
    env_kwargs: Mapping[str, Any] | None = None,
    algo: str = "ppo",
    rounds: int = 4,
    round_steps: int = 50_000,
    n_envs: int = 8,
    seed: int = 0,
    first: str = "controller",
    scripted_controller: str = "mpc",
    scripted_attacker: str = "random",
    eval_episodes: int = 20,
    hyperparams: Mapping[str, Any] | None = None,
    reward: str = "env",
    action_scale: float = 1.0,
    policy_kwargs: Mapping[str, Any] | None = None,
    verbose: int = 0,
) -> dict[str, Any]:
    """Alternate ``rounds`` rounds of training, starting with the ``first`` side.

    Parameters
    ----------
    out : path-like
        Output directory: ``round{k}_{side}/model.zip`` + ``config.json`` per round,
        ``log_{side}/progress.csv`` (SB3's log of each side) and ``selfplay.json``.
    game : {"random_displacement", "ampc_attack"}
    env_kwargs : dict, optional
        Game parameters and flock constants (e.g. ``{"M": 1.0}``).
    algo : {"ppo", "sac"}
    rounds : int
        Training rounds, ``>= 1``.
    round_steps : int
        Timesteps per round.
    n_envs : int
        Games stepped together.
    seed : int
    first : {"controller", "attacker"}
        The side trained in round 0; its opponent there is the scripted player of the
        other side (``scripted_controller`` / ``scripted_attacker``).
    scripted_controller, scripted_attacker : str
        Registry names of the scripted players (starters and evaluation opponents).
    eval_episodes : int
        Games per evaluation match after each round (0: none).
    hyperparams : dict, optional
        Over :func:`~train.config.algo_defaults`.
    reward : {"env", "log_j"}
        As :class:`~train.config.TrainConfig`.
    action_scale : float
        As :class:`~train.config.TrainConfig`, for both sides.
    policy_kwargs : dict, optional
        SB3 ``policy_kwargs`` of both sides.
    verbose : int

    Returns
    -------
    dict
        What ``selfplay.json`` holds.
    """
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    if first not in OTHER_SIDE:
        raise ValueError(f"first must be 'controller' or 'attacker', got {first!r}")
    for name, value in (("rounds", rounds), ("round_steps", round_steps), ("n_envs", n_envs)):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = dict(env_kwargs or {})
    probe = TwoPlayerVecEnv(1, game, CONTROLLER, None, env_kwargs)
    spec = probe.game_spec
    probe.close()
    scripted = {
        CONTROLLER: make_player(CONTROLLER, scripted_controller, spec),
        ATTACKER: make_player(ATTACKER, scripted_attacker, spec),
    }
    models: dict[str, Any] = {}
    paths: dict[str, Path] = {}
    kwargs = {**algo_defaults(algo, n_envs), **dict(hyperparams or {})}
    history: list[dict[str, Any]] = []
    with torch_threads(1):
        for k in range(rounds):
            side = first if k % 2 == 0 else OTHER_SIDE[first]
            other = OTHER_SIDE[side]
            opponent = models.get(other, scripted[other])
            opponent_name = (
                str(paths[other]) if other in paths else scripted[other].__class__.__name__
            )
            two = TwoPlayerVecEnv(n_envs, game, side, opponent, env_kwargs, action_scale)
            venv = wrap_for_training(
                VecMonitor(two), side, reward=reward, action_scale=action_scale
            )
            venv.seed(seed + 1000 * k)
            start = time.perf_counter()
            if side in models:
                model = models[side]
                model.set_env(venv)
                model.learn(round_steps, reset_num_timesteps=False)
            else:
                model = make_model(
                    algo,
                    venv,
                    seed=seed + k,
                    verbose=verbose,
                    policy_kwargs=policy_kwargs,
                    **kwargs,
                )
                # SB3 would log into a fresh folder of the system's temp dir each
                # round; this side's progress goes next to its rounds instead.
                formats = ["csv"] + (["stdout"] if verbose else [])
                model.set_logger(configure(str(out / f"log_{side}"), formats))
                model.learn(round_steps)
            wall = time.perf_counter() - start
            venv.close()
            models[side] = model
            where = out / f"round{k}_{side}"
            where.mkdir(exist_ok=True)
            model.save(where / "model.zip")
            write_config(
                where,
                model_config(
                    side, algo, spec, two.observation_space, two.action_space,
                    _eval_env_id(side, game), {**env_kwargs, **LEARNING_VIEW},
                    selfplay={"round": k, "opponent": opponent_name, "game": game},
                    hyperparams=kwargs, timesteps=int(model.num_timesteps), wall_time=wall,
                    reward=reward, action_scale=action_scale,
                    policy_kwargs=dict(policy_kwargs or {}), versions=versions(),
                ),
            )  # fmt: skip
            paths[side] = where / "model.zip"
            entry: dict[str, Any] = {
                "round": k,
                "side": side,
                "opponent": opponent_name,
                "timesteps": int(model.num_timesteps),
                "wall_time": wall,
                "model": str(paths[side]),
            }
            if eval_episodes:
                players = {s: SB3Player(paths[s], spec, role=s) for s in paths}
                if CONTROLLER in players and ATTACKER in players:
                    entry["learned_vs_learned"] = match_rate(
                        spec, players[CONTROLLER], players[ATTACKER], eval_episodes
                    )
                if CONTROLLER in players:
                    entry["controller_vs_scripted"] = match_rate(
                        spec, players[CONTROLLER], scripted[ATTACKER], eval_episodes
                    )
                if ATTACKER in players:
                    entry["attacker_vs_scripted"] = match_rate(
                        spec, scripted[CONTROLLER], players[ATTACKER], eval_episodes
                    )
            history.append(entry)
            print(json.dumps(entry), flush=True)
            summary = {
                "game": game,
                "env_kwargs": env_kwargs,
                "algo": algo,
                "reward": reward,
                "action_scale": action_scale,
                "scripted_controller": scripted_controller,
                "scripted_attacker": scripted_attacker,
                "rounds": history,
            }
            (out / "selfplay.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def run_from_args(args: argparse.Namespace) -> int:
    """Self-play from parsed flags; returns the exit status.

    Raises
    ------
    ValueError
        If ``--out`` already holds a self-play run (``selfplay.json`` or a round's
        model) and ``--overwrite`` was not given; checked before anything is trained.
    """
    out = Path(args.out)
    if not getattr(args, "overwrite", False):
        saved = [
            out / "selfplay.json",
            *out.glob("round*_controller"),
            *out.glob("round*_attacker"),
        ]
        refuse_saved(out, saved, "a self-play run")
    selfplay(
        args.out,
        game=args.game,
        env_kwargs=args.env_kwargs,
        algo=args.algo,
        rounds=args.rounds,
        round_steps=args.round_steps,
        n_envs=args.n_envs,
        seed=args.seed,
        first=args.first,
        scripted_controller=args.scripted_controller,
        scripted_attacker=args.scripted_attacker,
        eval_episodes=args.eval_episodes,
        hyperparams=args.hyperparams,
        reward=args.reward,
        action_scale=args.action_scale,
        policy_kwargs=args.policy_kwargs,
    )
    print(f"saved {Path(args.out) / 'selfplay.json'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of the self-play training (``--help`` for the flags)."""
    parser = argparse.ArgumentParser(
        prog="python -m train.selfplay",
        description="Alternate PPO/SAC training of a controller and an attacker on the "
        "two-player PettingZoo game (the other side frozen each round).",
    )
    add_selfplay_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
