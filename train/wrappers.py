"""Training-only ``VecEnv`` wrappers: the reward the agent learns from and the size of
its action. Evaluation and the win rates always use the game's own reward and outcome.

* :class:`LogJReward` — the decrease of ``log(J + eps)`` (unscaled, ``eps`` of the
  run) instead of the environment's own ``J`` part: the training reward of the runs
  made before the environments' default reward became the scaled decrease of
  ``log(J + 1e-4)`` (``reward="log_j"``, :mod:`vformation_env.engine.options`); new
  runs need no wrapper;
* :class:`ScaleAction` — the environments receive ``scale * u``;
* :class:`BudgetEndIsTerminal` — the end of a game's budget is a terminal state, not a
  truncation to bootstrap (:class:`~train.config.TrainConfig` ``budget_end``);
* :func:`wrap_for_training` — both, as a :class:`~train.config.TrainConfig` (or a
  self-play round) asks.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from vformation_env.engine.options import REWARD_MODES, j_reward

__all__ = ["BudgetEndIsTerminal", "LogJReward", "ScaleAction", "wrap_for_training"]


def _env_reward(venv: VecEnv) -> str:
    """The ``reward`` mode of the environments of ``venv`` (one for all)."""
    try:
        modes = {options.reward for options in venv.get_attr("options")}
    except (AttributeError, TypeError) as err:
        raise ValueError(
            f"cannot read the environments' reward mode ({err}); pass env_reward"
        ) from None
    if len(modes) != 1:
        raise ValueError(f"the environments have several reward modes {sorted(modes)}")
    return modes.pop()


def _info_j(info: dict[str, Any]) -> float:
    """``info["J"]``; a missing key is an error (NaN is a stopped bird, kept as is)."""
    try:
        return float(info["J"])
    except KeyError:
        raise ValueError(
            "LogJReward needs info['J'] from every environment; with the vector env "
            "keep 'J' in vector_info_keys"
        ) from None


class LogJReward(VecEnvWrapper):
    """Training reward on a log scale of ``J``: equal credit for each factor of ``J``.

    ``J`` spans ``1e2`` (a scattered flock) to ``phi = 1e-3`` (a V), so with the raw
    decrease of ``J`` the last factor of 10 that wins the game is worth ``1e-2``
    against ``1e2`` for avoiding chaos. This wrapper replaces the ``J`` part of the
    environment's reward ``r`` by ``log(J_t + eps) - log(J_{t+1} + eps)`` (a
    potential-based shaping, which keeps the optimal policies of the undiscounted game)
    and keeps the outcome bonus:
    ``r' = sign * (log(J_t + eps) - log(J_{t+1} + eps)) + (r - sign * g(J_t, J_{t+1}))``
    with ``g`` the environment's own ``J`` part
    (:func:`vformation_env.engine.options.j_reward` of its ``reward`` mode: ``J_t -
    J_{t+1}`` for ``"j"``, the scaled log decrease for ``"log_j"``), ``sign = +1`` for
    the controller and ``-1`` for the attacker. So ``r'`` is the same whatever the
    environment's reward mode: the training reward of the runs of ``docs/rl.md`` made
    with ``--reward log_j``. A step reaching an undefined ``J`` (a bird stopped dead,
    which ends the game) keeps the environment's reward. It reads ``J`` from
    ``info["J"]`` (the terminal info at the end of an episode, the reset infos at its
    start).

    Parameters
    ----------
    venv : VecEnv
    role : {"controller", "attacker"}
    eps : float
        ``> 0``.
    env_reward : {"log_j", "j"}, optional
        The environments' ``reward`` mode; default: read from their ``options``
        (``venv.get_attr("options")``).

    Raises
    ------
    ValueError
        ``env_reward`` not given and not readable from the environments, or not one
        mode for all of them.
    """

    def __init__(
        self, venv: VecEnv, role: str, eps: float = 1e-4, env_reward: str | None = None
    ) -> None:
        super().__init__(venv)
        self.sign = 1.0 if role == "controller" else -1.0
        self.eps = float(eps)
        self.env_reward = _env_reward(venv) if env_reward is None else env_reward
        if self.env_reward not in REWARD_MODES:
            raise ValueError(f"env_reward must be one of {REWARD_MODES}, got {self.env_reward!r}")
        self._j = np.zeros(self.num_envs)

    def _reset_j(self, i: int) -> float:
        return _info_j(self.venv.unwrapped.reset_infos[i])

    def reset(self) -> Any:
        obs = self.venv.reset()
        self._j = np.array([self._reset_j(i) for i in range(self.num_envs)])
        return obs

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards = np.array(rewards, dtype=np.float64)
        for i, info in enumerate(infos):
            j_old, j_new = self._j[i], _info_j(info)
            if math.isfinite(j_old) and math.isfinite(j_new):
                own = j_reward(self.env_reward, np.array([j_old]), np.array([j_new]))[0]
                bonus = rewards[i] - self.sign * own
                shaped = math.log(j_old + self.eps) - math.log(j_new + self.eps)
                rewards[i] = self.sign * shaped + bonus
            self._j[i] = self._reset_j(i) if dones[i] else j_new
        return obs, rewards.astype(np.float32), dones, infos


class BudgetEndIsTerminal(VecEnvWrapper):
    """Every episode end is a termination: ``info["TimeLimit.truncated"]`` cleared.

    The games end themselves at their budget ``T``, decided (docs/model.md), and the
    learning view holds ``t / T``: the last state is terminal, its value 0. Reported
    as a truncation, it would make an on-policy learner add the critic's guess of that
    value (see :class:`~train.config.TrainConfig`, ``budget_end``). Observations,
    rewards, ``dones`` and the terminal observations pass unchanged.
    """

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones).tolist():
            if infos[i].get("TimeLimit.truncated"):
                infos[i]["TimeLimit.truncated"] = False
        return obs, rewards, dones, infos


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
    budget_end: str = "bootstrap",
) -> VecEnv:
    """``venv`` with the training reward, the action scale and the budget's end of a run.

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
    budget_end : {"bootstrap", "terminal"}
        ``"terminal"``: wrapped in :class:`BudgetEndIsTerminal` (innermost).
    """
    if budget_end == "terminal":
        venv = BudgetEndIsTerminal(venv)
    elif budget_end != "bootstrap":
        raise ValueError(f"budget_end must be 'terminal' or 'bootstrap', got {budget_end!r}")
    if reward == "log_j":
        venv = LogJReward(venv, role, reward_eps)
    if action_scale != 1.0:
        venv = ScaleAction(venv, action_scale)
    return venv
