"""Training-only ``VecEnv`` wrappers: the reward the agent learns from and the size of
its action. Evaluation and the win rates always use the game's own reward and outcome.

* :class:`LogJReward` — the decrease of ``log(J + eps)`` instead of that of ``J``;
* :class:`ScaleAction` — the environments receive ``scale * u``;
* :func:`wrap_for_training` — both, as a :class:`~train.config.TrainConfig` (or a
  self-play round) asks.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

__all__ = ["LogJReward", "ScaleAction", "wrap_for_training"]


class LogJReward(VecEnvWrapper):
    """Training reward on a log scale of ``J``: equal credit for each factor of ``J``.

    The environments reward the controller with the decrease of ``J`` per step plus
    ``+-outcome_bonus`` at the end; ``J`` spans ``1e2`` (a scattered flock) to
    ``phi = 1e-3`` (a V), so the last factor of 10 that wins the game is worth
    ``1e-2`` against ``1e2`` for avoiding chaos. This wrapper replaces the ``J`` part
    by ``log(J_t + eps) - log(J_{t+1} + eps)`` (a potential-based shaping, which
    keeps the optimal policies of the undiscounted game) and keeps the outcome bonus:
    ``r' = sign * (log(J_t + eps) - log(J_{t+1} + eps)) + (r - sign * (J_t - J_{t+1}))``,
    ``sign = +1`` for the controller and ``-1`` for the attacker. A step reaching an
    undefined ``J`` (a bird stopped dead, which ends the game) keeps the environment's
    reward. It reads ``J`` from ``info["J"]`` (the terminal info at the end of an
    episode, the reset infos at its start).

    Parameters
    ----------
    venv : VecEnv
    role : {"controller", "attacker"}
    eps : float
        ``> 0``.
    """

    def __init__(self, venv: VecEnv, role: str, eps: float = 1e-4) -> None:
        super().__init__(venv)
        self.sign = 1.0 if role == "controller" else -1.0
        self.eps = float(eps)
        self._j = np.zeros(self.num_envs)

    def _reset_j(self, i: int) -> float:
        return float(self.venv.unwrapped.reset_infos[i].get("J", np.nan))

    def reset(self) -> Any:
        obs = self.venv.reset()
        self._j = np.array([self._reset_j(i) for i in range(self.num_envs)])
        return obs

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards = np.array(rewards, dtype=np.float64)
        for i, info in enumerate(infos):
            j_old, j_new = self._j[i], float(info.get("J", np.nan))
            if math.isfinite(j_old) and math.isfinite(j_new):
                bonus = rewards[i] - self.sign * (j_old - j_new)
                shaped = math.log(j_old + self.eps) - math.log(j_new + self.eps)
                rewards[i] = self.sign * shaped + bonus
            self._j[i] = self._reset_j(i) if dones[i] else j_new
        return obs, rewards.astype(np.float32), dones, infos


class ScaleAction(VecEnvWrapper):
    """Pass ``scale * u`` to the environments for the agent's action ``u``.

    SB3 clips ``u`` into the action box ``[-1, 1]`` first, so the environments see
    ``[-scale, scale]``: with the normalized controller action, at most ``scale`` times
    the control bound ``rho ||v_i||`` per bird and step (displacements: ``scale * M``).
    :class:`agents.sb3.SB3Player` multiplies by the ``action_scale`` of the model's
    ``config.json`` in the same way.
    """

    def __init__(self, venv: VecEnv, scale: float) -> None:
        super().__init__(venv)
        self.scale = np.float32(scale)

    def reset(self) -> Any:
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(np.asarray(actions) * self.scale)

    def step_wait(self) -> Any:
        return self.venv.step_wait()


def wrap_for_training(
    venv: VecEnv,
    role: str,
    *,
    reward: str = "env",
    reward_eps: float = 1e-4,
    action_scale: float = 1.0,
) -> VecEnv:
    """``venv`` with the training reward and the action scale of a run.

    Parameters
    ----------
    venv : VecEnv
    role : {"controller", "attacker"}
        The learner's side.
    reward : {"env", "log_j"}
        ``"log_j"``: wrapped in :class:`LogJReward` with ``reward_eps``.
    reward_eps : float
    action_scale : float
        Not 1: wrapped in :class:`ScaleAction` (outermost).
    """
    if reward == "log_j":
        venv = LogJReward(venv, role, reward_eps)
    if action_scale != 1.0:
        venv = ScaleAction(venv, action_scale)
    return venv
