"""Evaluating trained models: win rates over fixed seeds.

* :func:`evaluate` — a model (``predict``) on a single-agent environment, episodes
  ``reset(seed=EVAL_SEED + i)``; what :class:`~train.callbacks.WinRateCallback`
  logs and ``config.json`` records.
* :func:`match_rate` — a controller against an attacker (the players' API) in
  :func:`~vformation_env.match.play_match` games: the self-play evaluation.
* :func:`learner_won` — whether an episode's final ``info`` is a win of a side.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from train.vec_env import env_role
from vformation_env.games import GameSpec
from vformation_env.match import play_match

__all__ = ["EVAL_SEED", "MATCH_SEED", "evaluate", "learner_won", "match_rate"]

#: Evaluation episode ``i`` starts with ``reset(seed=EVAL_SEED + i)``: every evaluation
#: of every model plays the same games, and none of the training seeds.
EVAL_SEED = 1_000_000
#: Match ``i`` of a self-play evaluation is played with ``seed=MATCH_SEED + i``.
MATCH_SEED = 2_000_000


def learner_won(info: Mapping[str, Any], role: str) -> bool:
    """Whether the episode that ended with ``info`` was won by ``role``."""
    return info.get("outcome") == role


def evaluate(
    policy: Any,
    env: gym.Env,
    episodes: int,
    *,
    seed: int = EVAL_SEED,
    deterministic: bool = True,
    action_scale: float = 1.0,
) -> dict[str, Any]:
    """Play ``episodes`` episodes of ``env`` with ``policy.predict``.

    Parameters
    ----------
    policy : object with ``predict(obs, deterministic=...)``
        An SB3 model (acting on the learning view).
    env : gymnasium.Env
        A V-formation environment on the learning view (:func:`train.vec_env.make_env`).
    episodes : int
    seed : int
        Episode ``i`` starts with ``reset(seed=seed + i)``.
    deterministic : bool
    action_scale : float
        The policy's action is multiplied by it (as in training,
        :class:`~train.wrappers.ScaleAction`).

    Returns
    -------
    dict
        ``episodes``, ``wins`` and ``win_rate`` (of the learner's side, from
        ``info["outcome"]``), ``controller_win_rate``, ``mean_reward``, ``mean_length``,
        ``mean_convergence`` (steps from the counted window to the win, over the
        controller's wins; None without any), ``mean_final_J``, ``collisions``.
    """
    role = env_role(env)
    wins = controller_wins = collisions = 0
    rewards, lengths, conv, final_j = [], [], [], []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        total, steps, done = 0.0, 0, False
        while not done:
            action, _ = policy.predict(obs, deterministic=deterministic)
            if action_scale != 1.0:
                action = action * np.float32(action_scale)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            steps += 1
            done = terminated or truncated
        wins += learner_won(info, role)
        if info.get("outcome") == "controller":
            controller_wins += 1
            conv.append(info["convergence_step"])
        collisions += int(info.get("total_collisions", 0))
        rewards.append(total)
        lengths.append(steps)
        final_j.append(float(info["J"]))
    n = max(episodes, 1)
    return {
        "episodes": episodes,
        "wins": wins,
        "win_rate": wins / n,
        "controller_win_rate": controller_wins / n,
        "mean_reward": float(np.mean(rewards)) if rewards else None,
        "mean_length": float(np.mean(lengths)) if lengths else None,
        "mean_convergence": float(np.mean(conv)) if conv else None,
        "mean_final_J": float(np.mean(final_j)) if final_j else None,
        "collisions": collisions,
    }


def match_rate(
    spec: GameSpec, controller: Any, attacker: Any, episodes: int, seed: int = MATCH_SEED
) -> dict[str, Any]:
    """The controller's win rate in ``episodes`` matches of ``spec``, match ``i`` played
    with ``seed + i`` (players with ``act``/``reset``, e.g. :class:`agents.sb3.SB3Player`).

    Returns
    -------
    dict
        ``games``, ``controller_wins``, ``controller_win_rate``, ``mean_convergence``
        (over the wins; None without any), ``mean_final_J``.
    """
    records = [play_match(spec, controller, attacker, seed=seed + i) for i in range(episodes)]
    wins = [r for r in records if r.won]
    return {
        "games": episodes,
        "controller_wins": len(wins),
        "controller_win_rate": len(wins) / max(episodes, 1),
        "mean_convergence": (float(np.mean([r.convergence_step for r in wins])) if wins else None),
        "mean_final_J": float(np.mean([r.final_J for r in records])) if records else None,
    }
