"""Alternating two-player training of a controller and an attacker on the PettingZoo game.

The two sides of :func:`vformation_env.parallel_env` have different roles (and, in a
removal game, different action spaces) and see the *same* observation (the game is of
full information), so one shared policy (SuperSuit's ``pettingzoo_env_to_vec_env_v1``,
which needs identical spaces and makes every agent a slot of one policy) could not even
tell which side it plays. Instead the sides take turns: round ``k`` trains one side
with SB3 in :class:`TwoPlayerVecEnv` — ``n_envs`` two-player games in which the other
side is frozen (the last model of that side, or a scripted starter for the first
round) — then the other side trains against the result. Each round continues the
side's own model (``reset_num_timesteps=False``) and saves it with a ``config.json``
that :class:`agents.sb3.SB3Player` loads.

After every round the latest controller and attacker meet in ``eval_episodes`` games of
:func:`~vformation_env.match.play_match` (the match loop, through the players' API,
so the evaluation also checks the adapters), and each meets the scripted opponent of
the other side. ``selfplay.json`` in the output directory records the rounds.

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
import copy
import json
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from agents.sb3 import LEARNING_VIEW, SB3Player, encode_acceleration, encode_displacement
from agents.sb3 import learning_view as _learning_view
from train.common import (
    _ALGO_CLASSES,
    LogJReward,
    ScaleAction,
    _versions,
    algo_defaults,
    write_config,
)
from train.flags import ALGOS, SELFPLAY_GAMES, add_selfplay_arguments
from vformation.registry import make_player
from vformation_env.games import GameSpec
from vformation_env.match import play_match
from vformation_env.parallel_env import ATTACKER, CONTROLLER, parallel_env

__all__ = ["SELFPLAY_GAMES", "TwoPlayerVecEnv", "main", "selfplay"]

_OTHER = {CONTROLLER: ATTACKER, ATTACKER: CONTROLLER}


class TwoPlayerVecEnv(VecEnv):
    """``n_envs`` two-player games as an SB3 ``VecEnv`` of one side, the other frozen.

    Parameters
    ----------
    n_envs : int
    game : str
        A displacement game (:data:`SELFPLAY_GAMES`).
    learner : {"controller", "attacker"}
        The side SB3 controls.
    opponent : object
        The other side: a model with ``predict(views, deterministic=True)`` acting on
        the learning view (an SB3 model, batched over the games), or a
        :class:`~vformation_env.players.Player` acting on the full observation (its
        world-frame action is encoded into the environment's normalized action with
        :func:`agents.sb3.encode_acceleration` / :func:`~agents.sb3.encode_displacement`),
        or None (the zero action). A Player is copied for each game (scripted players
        keep per-game state), a list of ``n_envs`` players is used as given.
    env_kwargs : dict, optional
        Game parameters and flock constants of :func:`vformation_env.parallel_env`
        (the learning view is always used).
    opponent_scale : float
        The ``action_scale`` of a model opponent: its action ``u`` enters the game as
        ``opponent_scale * u`` (the learner's own scale is a
        :class:`~train.common.ScaleAction` around this env).

    Notes
    -----
    A finished game is reset inside the step (SB3's convention): its last
    observation is in ``info["terminal_observation"]`` and
    ``info["TimeLimit.truncated"]`` marks a spent budget.
    """

    def __init__(
        self,
        n_envs: int,
        game: str,
        learner: str,
        opponent: Any,
        env_kwargs: Mapping[str, Any] | None = None,
        opponent_scale: float = 1.0,
    ) -> None:
        if game not in SELFPLAY_GAMES:
            raise ValueError(f"game must be one of {SELFPLAY_GAMES}, got {game!r}")
        if learner not in _OTHER:
            raise ValueError(f"learner must be 'controller' or 'attacker', got {learner!r}")
        kwargs = {**dict(env_kwargs or {}), **LEARNING_VIEW}
        self.games = [parallel_env(game, **kwargs) for _ in range(n_envs)]
        first = self.games[0]
        self.game_spec: GameSpec = first.game_spec
        self.learner = learner
        self.other = _OTHER[learner]
        if hasattr(opponent, "act"):
            opponent = [copy.deepcopy(opponent) for _ in range(n_envs)]
        if isinstance(opponent, list | tuple):
            if len(opponent) != n_envs or not all(hasattr(p, "act") for p in opponent):
                raise ValueError(f"opponent must be a list of {n_envs} players")
            self._players: list[Any] | None = list(opponent)
            opponent = None
        else:
            self._players = None
        self.opponent = opponent
        self.opponent_scale = np.float32(opponent_scale)
        self.render_mode = None
        super().__init__(n_envs, first.observation_space(learner), first.action_space(learner))
        self._other_space = first.action_space(self.other)
        self._obs = np.zeros((n_envs, *self.observation_space.shape), dtype=np.float32)
        self._actions: np.ndarray | None = None

    # the opponent's move for every game, in the environment's normalized units
    def _opponent_actions(self) -> np.ndarray:
        n = self.num_envs
        if self._players is not None:  # players: world units from the full observation
            out = np.zeros((n, *self._other_space.shape), dtype=np.float32)
            spec = self.game_spec
            for i, g in enumerate(self.games):
                full = g.full_observation
                move, _ = self._players[i].act(full)
                _, frame = _learning_view(full, spec.max_steps)
                if self.other == CONTROLLER:
                    alive = np.asarray(full["alive"], dtype=bool)
                    out[i] = encode_acceleration(move, full["vel"], alive, frame, spec.flock.rho)
                else:
                    out[i] = encode_displacement(move, frame, spec.displacement_bound)
            return out
        if self.opponent is None:
            return np.zeros((n, *self._other_space.shape), dtype=np.float32)
        actions, _ = self.opponent.predict(self._obs, deterministic=True)
        return np.asarray(actions, dtype=np.float32) * self.opponent_scale

    def reset(self) -> np.ndarray:
        for i, g in enumerate(self.games):
            obs, infos = g.reset(seed=self._seeds[i])
            self._obs[i] = obs[self.learner]
            self.reset_infos[i] = infos[self.learner]
            if self._players is not None:
                self._players[i].reset(seed=None if self._seeds[i] is None else self._seeds[i] + 1)
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        other = self._opponent_actions()
        n = self.num_envs
        rewards = np.zeros(n, dtype=np.float32)
        dones = np.zeros(n, dtype=bool)
        infos: list[dict[str, Any]] = []
        for i, g in enumerate(self.games):
            actions = {self.learner: self._actions[i], self.other: other[i]}
            obs, rew, term, trunc, info = g.step({a: actions[a] for a in g.agents})
            me = self.learner
            info_i = dict(info[me])
            rewards[i] = rew[me]
            done = bool(term[me] or trunc[me])
            info_i["TimeLimit.truncated"] = bool(trunc[me] and not term[me])
            if done:
                info_i["terminal_observation"] = obs[me]
                obs, reset_info = g.reset()
                self.reset_infos[i] = reset_info[me]
                if self._players is not None:
                    self._players[i].reset()
            dones[i] = done
            self._obs[i] = obs[me]
            infos.append(info_i)
        return self._obs.copy(), rewards, dones, infos

    def close(self) -> None:
        for g in self.games:
            g.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.games[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for i in self._get_indices(indices):
            setattr(self.games[i], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        return [
            getattr(self.games[i], method_name)(*method_args, **method_kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> list[None]:
        return [None] * self.num_envs


def _model_config(
    side: str, algo: str, spec: GameSpec, game: str, env_kwargs: Mapping[str, Any], **extra: Any
) -> dict[str, Any]:
    n_birds = spec.flock.n_birds
    # the single-agent id on which the model can be evaluated against a scripted side
    env_id = (
        "vformation/RandomDisplacement-v0"
        if side == CONTROLLER and game == "random_displacement"
        else "vformation/AMPCAttack-v0"
        if side == CONTROLLER
        else "vformation/AttackAMPC-v0"
    )
    return {
        "schema": 1,
        "role": side,
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": {**dict(env_kwargs), **LEARNING_VIEW},
        "game": spec.to_dict(),
        "n_birds": n_birds,
        **LEARNING_VIEW,
        "observation_shape": [5 * n_birds + 4],
        "action_shape": [2 * n_birds],
        **extra,
    }


def _match_rate(
    spec: GameSpec, controller: Any, attacker: Any, episodes: int, seed: int
) -> dict[str, Any]:
    records = [play_match(spec, controller, attacker, seed=seed + i) for i in range(episodes)]
    wins = [r for r in records if r.won]
    return {
        "games": episodes,
        "controller_wins": len(wins),
        "controller_win_rate": len(wins) / max(episodes, 1),
        "mean_convergence": (float(np.mean([r.convergence_step for r in wins])) if wins else None),
        "mean_final_J": float(np.mean([r.final_J for r in records])) if records else None,
    }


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
        ``selfplay.json``.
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
        Over :func:`~train.common.algo_defaults`.
    reward : {"env", "log_j"}
        As :class:`~train.common.TrainConfig`.
    action_scale : float
        As :class:`~train.common.TrainConfig`, for both sides.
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
    if first not in _OTHER:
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
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for k in range(rounds):
            side = first if k % 2 == 0 else _OTHER[first]
            other = _OTHER[side]
            opponent = models.get(other, scripted[other])
            opponent_name = (
                str(paths[other]) if other in paths else scripted[other].__class__.__name__
            )
            two = TwoPlayerVecEnv(n_envs, game, side, opponent, env_kwargs, action_scale)
            venv: Any = VecMonitor(two)
            if reward == "log_j":
                venv = LogJReward(venv, side)
            if action_scale != 1.0:
                venv = ScaleAction(venv, action_scale)
            venv.seed(seed + 1000 * k)
            start = time.perf_counter()
            if side in models:
                model = models[side]
                model.set_env(venv)
                model.learn(round_steps, reset_num_timesteps=False)
            else:
                model = _ALGO_CLASSES[algo](
                    "MlpPolicy",
                    venv,
                    seed=seed + k,
                    device="cpu",
                    verbose=verbose,
                    policy_kwargs=dict(policy_kwargs or {}) or None,
                    **kwargs,
                )
                model.learn(round_steps)
            wall = time.perf_counter() - start
            venv.close()
            models[side] = model
            where = out / f"round{k}_{side}"
            where.mkdir(exist_ok=True)
            model.save(where / "model.zip")
            write_config(
                where,
                _model_config(
                    side, algo, spec, game, env_kwargs,
                    selfplay={"round": k, "opponent": opponent_name, "game": game},
                    hyperparams=kwargs, timesteps=int(model.num_timesteps), wall_time=wall,
                    reward=reward, action_scale=action_scale,
                    policy_kwargs=dict(policy_kwargs or {}), versions=_versions(),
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
                eval_seed = 2_000_000
                if CONTROLLER in players and ATTACKER in players:
                    entry["learned_vs_learned"] = _match_rate(
                        spec, players[CONTROLLER], players[ATTACKER], eval_episodes, eval_seed
                    )
                if CONTROLLER in players:
                    entry["controller_vs_scripted"] = _match_rate(
                        spec, players[CONTROLLER], scripted[ATTACKER], eval_episodes, eval_seed
                    )
                if ATTACKER in players:
                    entry["attacker_vs_scripted"] = _match_rate(
                        spec, scripted[CONTROLLER], players[ATTACKER], eval_episodes, eval_seed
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
    finally:
        torch.set_num_threads(threads)
    return summary


def run_from_args(args: argparse.Namespace) -> int:
    """Self-play from parsed flags; returns the exit status."""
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
