"""Training Stable-Baselines3 agents on the V-formation environments: the shared parts.

* :class:`TrainConfig` — everything a run needs, validated; saved as ``config.json``
  beside ``model.zip`` together with what the run measured, so that
  :class:`agents.sb3.SB3Player` and :func:`make_env` can rebuild the model's
  environment (the game, the opponent, the learning view) for evaluation.
* :func:`make_env` / :func:`make_vec_env` — one environment from a Gymnasium id, and
  an SB3 :class:`~stable_baselines3.common.vec_env.VecEnv` of ``n_envs`` of them:
  ``"dummy"`` (SB3's :class:`~stable_baselines3.common.vec_env.DummyVecEnv`),
  ``"subproc"`` (one process per environment: for the attacker's side, whose
  scripted controller plans), ``"sync"`` (Gymnasium's ``SyncVectorEnv`` through
  :class:`GymnasiumVecEnv`) or ``"vector"`` (the id's own vector environment,
  :class:`~vformation_env.vector_env.FlockVectorEnv`, through :class:`GymnasiumVecEnv`
  — see the autoreset note there).
* :class:`GymnasiumVecEnv` — an SB3 ``VecEnv`` over a :class:`gymnasium.vector.VectorEnv`.
* :class:`WinRateCallback` — logs the learner's win rate (from ``info["outcome"]``)
  of the training episodes and of periodic deterministic evaluations, keeps the best
  model by evaluation win rate, and writes ``evaluations.json``.
* :func:`train` — runs one configuration and saves ``model.zip`` and ``config.json``.
* :func:`add_train_arguments` / :func:`config_from_args` — the command-line flags
  shared by :mod:`train.train_controller`, :mod:`train.train_attacker` and
  ``vformation train``.

Every model learns on the environments' learning view (``obs_mode="relative"``,
``action_mode="normalized"``; :data:`agents.sb3.LEARNING_VIEW`), which
:class:`agents.sb3.SB3Player` reproduces from the full observation.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.logger import configure, make_output_format
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecEnvWrapper,
    VecMonitor,
)

import vformation_env  # noqa: F401  (registers the ids)
from agents.sb3 import CONFIG_NAME, LEARNING_VIEW
from train.flags import (
    ALGOS,
    ATTACKER_IDS,
    CONTROLLER_IDS,
    REWARDS,
    VEC_ENVS,
    add_train_arguments,
)
from vformation_env.gym_envs import AttackerEnv, ControllerEnv

__all__ = [
    "ALGOS",
    "CONTROLLER_IDS",
    "ATTACKER_IDS",
    "EVAL_SEED",
    "SCHEMA",
    "VEC_ENVS",
    "GymnasiumVecEnv",
    "LogJReward",
    "ScaleAction",
    "TrainConfig",
    "WinRateCallback",
    "add_train_arguments",
    "algo_defaults",
    "config_from_args",
    "env_role",
    "evaluate",
    "make_env",
    "make_vec_env",
    "train",
    "write_config",
]

_ALGO_CLASSES = {"ppo": PPO, "sac": SAC}

#: Version of the layout of ``config.json``.
SCHEMA = 1
#: Evaluation episode ``i`` starts with ``reset(seed=EVAL_SEED + i)``: every evaluation
#: of every model plays the same games, and none of the training seeds.
EVAL_SEED = 1_000_000


# ------------------------------------------------------------------- hyper-parameters
def algo_defaults(algo: str, n_envs: int) -> dict[str, Any]:
    """The project's default hyper-parameters of ``algo`` for ``n_envs`` environments.

    PPO: rollouts of about 2048 steps (``n_steps = 2048 // n_envs``, at least 16),
    minibatches of 256, SB3's other defaults. SAC: SB3's defaults with a 200k buffer.
    """
    if algo == "ppo":
        n_steps = max(16, 2048 // n_envs)
        return {"n_steps": n_steps, "batch_size": min(256, n_steps * n_envs)}
    if algo == "sac":
        return {"buffer_size": 200_000}
    raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")


def _json_mapping(name: str, value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError as err:
            raise ValueError(f"{name} must be a JSON object: {err}") from None
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a JSON object (a dict), got {type(value).__name__}")
    out = dict(value)
    try:
        json.dumps(out)
    except TypeError as err:
        raise ValueError(f"{name} must hold JSON values only: {err}") from None
    return out


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    Parameters
    ----------
    env_id : str
        A controller id (:data:`CONTROLLER_IDS`) or the attacker's
        ``vformation/AttackAMPC-v0``.
    algo : {"ppo", "sac"}
    timesteps : int
        Environment steps to learn from (summed over the environments).
    seed : int
        Seeds the model and the training environments (environment ``i`` gets
        ``seed + i``).
    env_kwargs : dict
        Keyword arguments of ``gymnasium.make(env_id, ...)`` (game parameters such as
        ``removed``, ``M``, ``R``; ``opponent`` and ``opponent_options``; flock
        constants; ``outcome_bonus``). ``obs_mode``/``action_mode`` are always the
        learning view's and may only be given with those values.
    n_envs : int
        Environments stepped together.
    vec_env : {"auto", "dummy", "subproc", "sync", "vector"}
        How (module docstring). ``"auto"``: the id's own vector environment if its
        autoreset mode can be served to SB3, else ``"dummy"``.
    hyperparams : dict
        Keyword arguments of the SB3 algorithm, over :func:`algo_defaults`.
    policy_kwargs : dict
        SB3 ``policy_kwargs`` (e.g. ``{"net_arch": [64, 64]}``).
    eval_freq : int
        Evaluate every ``eval_freq`` timesteps (0: only at the end).
    eval_episodes : int
        Episodes per evaluation (0: none).
    reward : {"env", "log_j"}
        ``"env"`` (default): the environment's reward (the decrease of ``J`` plus the
        outcome bonus). ``"log_j"``: :class:`LogJReward`, the decrease of
        ``log(J + reward_eps)`` plus the same bonus (training only; evaluation and the
        win rate are the game's). docs/rl.md has the comparison.
    reward_eps : float
        ``eps`` of ``"log_j"``, ``> 0``.
    action_scale : float
        The model's action ``u`` in ``[-1, 1]`` enters the environment as
        ``action_scale * u`` (:class:`ScaleAction`): ``0.2`` lets the controller change
        a bird's velocity by at most 20 % of the control bound per step, so that the
        exploration noise of a fresh policy does not scatter the flock. ``(0, 1]``;
        saved in ``config.json`` and applied by :class:`agents.sb3.SB3Player`.
    device : str
        Torch device.
    torch_threads : int
        ``torch.set_num_threads`` during training (small MLPs train fastest on 1).
    """

    env_id: str = "vformation/RemoveBirds-v0"
    algo: str = "ppo"
    timesteps: int = 100_000
    seed: int = 0
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    n_envs: int = 8
    vec_env: str = "auto"
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    policy_kwargs: Mapping[str, Any] = field(default_factory=dict)
    eval_freq: int = 0
    eval_episodes: int = 50
    reward: str = "env"
    reward_eps: float = 1e-4
    action_scale: float = 1.0
    device: str = "cpu"
    torch_threads: int = 1

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.env_id not in CONTROLLER_IDS + ATTACKER_IDS:
            raise ValueError(
                f"env_id must be one of {list(CONTROLLER_IDS + ATTACKER_IDS)}, got {self.env_id!r}"
            )
        for name, low in (
            ("timesteps", 1),
            ("n_envs", 1),
            ("seed", 0),
            ("eval_freq", 0),
            ("eval_episodes", 0),
            ("torch_threads", 1),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {self.reward!r}")
        if not (isinstance(self.reward_eps, int | float) and self.reward_eps > 0):
            raise ValueError(f"reward_eps must be a number > 0, got {self.reward_eps!r}")
        scale = self.action_scale
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0 < scale <= 1:
            raise ValueError(f"action_scale must be in (0, 1], got {scale!r}")
        env_kwargs = _json_mapping("env_kwargs", self.env_kwargs)
        for key, value in LEARNING_VIEW.items():
            if env_kwargs.get(key, value) != value:
                raise ValueError(
                    f"env_kwargs {key}={env_kwargs[key]!r}: the models learn on the "
                    f"learning view ({key}={value!r})"
                )
            env_kwargs[key] = value
        if "render_mode" in env_kwargs:
            raise ValueError("env_kwargs must not set render_mode")
        object.__setattr__(self, "env_kwargs", env_kwargs)
        object.__setattr__(self, "hyperparams", _json_mapping("hyperparams", self.hyperparams))
        object.__setattr__(
            self, "policy_kwargs", _json_mapping("policy_kwargs", self.policy_kwargs)
        )

    @property
    def role(self) -> str:
        """``"controller"`` or ``"attacker"``: the side the agent learns."""
        return "attacker" if self.env_id in ATTACKER_IDS else "controller"

    def algo_kwargs(self) -> dict[str, Any]:
        """The algorithm's keyword arguments: :func:`algo_defaults` updated by
        :attr:`hyperparams`."""
        return {**algo_defaults(self.algo, self.n_envs), **self.hyperparams}

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (what ``config.json`` holds under ``"train"``)."""
        out = asdict(self)
        out["env_kwargs"] = dict(self.env_kwargs)
        out["hyperparams"] = dict(self.hyperparams)
        out["policy_kwargs"] = dict(self.policy_kwargs)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown TrainConfig field(s) {sorted(unknown)}")
        return cls(**dict(data))


# ----------------------------------------------------------------------- environments
def env_role(env: gym.Env) -> str:
    """``"controller"`` or ``"attacker"``: the side an environment's agent plays."""
    base = env.unwrapped
    if isinstance(base, AttackerEnv):
        return "attacker"
    if isinstance(base, ControllerEnv):
        return "controller"
    raise ValueError(f"not a V-formation environment: {type(base).__name__}")


def make_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """``gymnasium.make(env_id, **env_kwargs)`` on the learning view (``render_mode=None``)."""
    kwargs = {**LEARNING_VIEW, **dict(env_kwargs or {})}
    kwargs["render_mode"] = None
    return gym.make(env_id, **kwargs)


def _env_factory(env_id: str, env_kwargs: Mapping[str, Any]) -> Callable[[], gym.Env]:
    kwargs = dict(env_kwargs)

    def build() -> gym.Env:
        import vformation_env  # noqa: F401  (a fresh subprocess registers the ids)

        return make_env(env_id, kwargs)

    return build


def _autoreset_mode(venv: gym.vector.VectorEnv) -> AutoresetMode:
    mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    return AutoresetMode(mode) if isinstance(mode, str) else mode


def make_vec_env(
    env_id: str,
    env_kwargs: Mapping[str, Any] | None = None,
    n_envs: int = 1,
    vec_env: str = "auto",
) -> tuple[Any, str]:
    """An SB3 ``VecEnv`` of ``n_envs`` environments of ``env_id``.

    Parameters
    ----------
    env_id : str
    env_kwargs : dict, optional
        As for :func:`make_env`.
    n_envs : int
    vec_env : {"auto", "dummy", "subproc", "sync", "vector"}
        See the module docstring.

    Returns
    -------
    venv : stable_baselines3 VecEnv
        Wrapped in a ``VecMonitor`` (episode returns and lengths for SB3's logger).
    kind : str
        The kind used (``"auto"`` resolved).

    Raises
    ------
    ValueError
        ``"vector"`` for an id without a vector entry point, or one whose vector
        environment only offers ``AutoresetMode.NEXT_STEP`` (see :class:`GymnasiumVecEnv`).
    """
    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    kwargs = {**LEARNING_VIEW, **dict(env_kwargs or {})}
    has_vector = gym.spec(env_id).vector_entry_point is not None
    kind = vec_env
    venv: Any = None
    if vec_env in ("auto", "vector"):
        if not has_vector:
            if vec_env == "vector":
                raise ValueError(
                    f"{env_id} has no vector entry point; use vec_env 'dummy', 'subproc' or 'sync'"
                )
            kind = "dummy"
        else:
            gvec = gym.make_vec(
                env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", **kwargs
            )
            if _autoreset_mode(gvec) == AutoresetMode.NEXT_STEP:
                gvec.close()
                if vec_env == "vector":
                    raise ValueError(
                        f"the vector environment of {env_id} resets in AutoresetMode.NEXT_STEP, "
                        "which SB3 cannot learn from without a wasted transition per episode "
                        "(see train.common.GymnasiumVecEnv); use vec_env 'dummy' or 'sync'"
                    )
                kind = "dummy"
            else:
                venv, kind = GymnasiumVecEnv(gvec), "vector"
    if venv is None:
        fns = [_env_factory(env_id, kwargs) for _ in range(n_envs)]
        if kind == "dummy":
            venv = DummyVecEnv(fns)
        elif kind == "subproc":
            venv = SubprocVecEnv(fns)
        else:  # sync
            gvec = gym.vector.SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)
            venv = GymnasiumVecEnv(gvec)
    return VecMonitor(venv), kind


def _index(obs: Any, i: int) -> Any:
    if isinstance(obs, Mapping):
        return {k: np.array(v[i]) for k, v in obs.items()}
    return np.array(obs[i])


def _unbatch_info(info: Mapping[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's batched info (``key`` arrays with ``_key`` masks) -> one dict per env."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get("_" + key)
        if isinstance(value, Mapping):
            parts = _unbatch_info(value, n)
            for i in range(n):
                if mask is None or mask[i]:
                    out[i][key] = parts[i]
            continue
        for i in range(n):
            if mask is None or mask[i]:
                item = value[i]
                out[i][key] = item.item() if isinstance(item, np.generic) else item
    return out


class GymnasiumVecEnv(VecEnv):
    """A :class:`gymnasium.vector.VectorEnv` as a Stable-Baselines3 ``VecEnv``.

    SB3 expects a finished sub-environment to be reset inside the same ``step``: the
    returned observation is the new episode's first one, the last one is in
    ``info["terminal_observation"]``, and ``info["TimeLimit.truncated"]`` tells a
    truncation from a termination. This adapter maps Gymnasium's autoreset modes onto
    that:

    * ``AutoresetMode.SAME_STEP`` (``SyncVectorEnv(..., autoreset_mode=SAME_STEP)``):
      the final observation and info are in ``info["final_obs"]`` /
      ``info["final_info"]``; the adapter moves them into the SB3 infos;
    * ``AutoresetMode.DISABLED``: the adapter resets the finished environments itself
      with ``reset(options={"reset_mask": done})``;
    * ``AutoresetMode.NEXT_STEP`` (Gymnasium's default) is refused: there the reset
      happens at the *next* ``step``, which ignores the actions of the reset
      environments and returns reward 0; SB3 would record it as a real transition (one
      per episode, 2.5 % of the data for 40-step games) and learn from it.

    Parameters
    ----------
    venv : gymnasium.vector.VectorEnv
        With ``metadata["autoreset_mode"]`` SAME_STEP or DISABLED.

    Raises
    ------
    ValueError
        For a NEXT_STEP vector environment.
    """

    def __init__(self, venv: gym.vector.VectorEnv) -> None:
        mode = _autoreset_mode(venv)
        if mode == AutoresetMode.NEXT_STEP:
            raise ValueError(
                f"{type(venv).__name__} resets in AutoresetMode.NEXT_STEP; GymnasiumVecEnv "
                "needs SAME_STEP or DISABLED (see its docstring)"
            )
        self.venv = venv
        self.autoreset_mode = mode
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> Any:
        seed = self._seeds[0]
        options = self._options[0] or None
        obs, info = self.venv.reset(seed=seed, options=options)
        self.reset_infos = _unbatch_info(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        n = self.num_envs
        infos = _unbatch_info(info, n)
        if dones.any():
            done_idx = np.flatnonzero(dones)
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                finals = _unbatch_info(info.get("final_info", {}), n)
                final_obs = info["final_obs"]
                for i in done_idx:
                    self.reset_infos[i] = infos[i]  # the new episode's reset info
                    infos[i] = {**finals[i], "terminal_observation": final_obs[i]}
            else:  # DISABLED: reset the finished environments here
                for i in done_idx:
                    infos[i]["terminal_observation"] = _index(obs, i)
                obs, reset_info = self.venv.reset(options={"reset_mask": dones})
                resets = _unbatch_info(reset_info, n)
                for i in done_idx:
                    self.reset_infos[i] = resets[i]
        for i in range(n):
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def _targets(self, indices: Any) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        idx = self._targets(indices)
        if hasattr(self.venv, "envs"):
            return [self.venv.envs[i].get_wrapper_attr(attr_name) for i in idx]
        return [getattr(self.venv, attr_name)] * len(idx)

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        if not hasattr(self.venv, "envs"):
            raise AttributeError(f"{type(self.venv).__name__} has no sub-environments")
        for i in self._targets(indices):
            setattr(self.venv.envs[i], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        if not hasattr(self.venv, "envs"):
            raise AttributeError(f"{type(self.venv).__name__} has no sub-environments")
        return [
            self.venv.envs[i].get_wrapper_attr(method_name)(*method_args, **method_kwargs)
            for i in self._targets(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        if not hasattr(self.venv, "envs"):
            return [False] * len(self._targets(indices))
        return [is_wrapped(self.venv.envs[i], wrapper_class) for i in self._targets(indices)]

    def get_images(self) -> list[None]:
        return [None] * self.num_envs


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


# ------------------------------------------------------------------------ evaluation
def _learner_won(info: Mapping[str, Any], role: str) -> bool:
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
        A V-formation environment on the learning view (:func:`make_env`).
    episodes : int
    seed : int
        Episode ``i`` starts with ``reset(seed=seed + i)``.
    deterministic : bool
    action_scale : float
        The policy's action is multiplied by it (as in training, :class:`ScaleAction`).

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
        wins += _learner_won(info, role)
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


class WinRateCallback(BaseCallback):
    """Win rates while learning: of the training episodes and of periodic evaluations.

    Logs ``rollout/win_rate`` (the learner's side, over the last ``window`` finished
    training episodes) at every rollout, and every ``eval_freq`` timesteps (and at the
    end of training) runs :func:`evaluate` on ``eval_env`` and logs ``eval/win_rate``,
    ``eval/mean_reward``, ``eval/mean_length``, ``eval/mean_convergence``. The model
    with the best evaluation win rate (ties: the higher mean reward) is saved as
    ``best_model.zip`` in ``out``, and the history as ``evaluations.json``.

    Parameters
    ----------
    role : {"controller", "attacker"}
    eval_env : gymnasium.Env or None
    eval_freq : int
        Timesteps between evaluations (0: only at the end).
    eval_episodes : int
    out : path-like or None
        Where ``best_model.zip`` and ``evaluations.json`` go (None: not saved).
    window : int
        Training episodes in the running win rate.
    action_scale : float
        As :class:`TrainConfig` (applied to the model's actions in evaluation).
    """

    def __init__(
        self,
        role: str,
        eval_env: gym.Env | None = None,
        eval_freq: int = 0,
        eval_episodes: int = 0,
        out: str | os.PathLike[str] | None = None,
        window: int = 100,
        action_scale: float = 1.0,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.role = role
        self.action_scale = action_scale
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.eval_episodes = eval_episodes if eval_env is not None else 0
        self.out = None if out is None else Path(out)
        self.recent: deque[bool] = deque(maxlen=window)
        self.train_episodes = 0
        self.train_wins = 0
        self.history: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self._next_eval = eval_freq if eval_freq > 0 else math.inf
        self._start = time.perf_counter()

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        infos = self.locals.get("infos")
        if dones is not None and infos is not None:
            for done, info in zip(dones, infos, strict=False):
                if done:
                    won = _learner_won(info, self.role)
                    self.recent.append(won)
                    self.train_episodes += 1
                    self.train_wins += won
        if self.num_timesteps >= self._next_eval:
            while self._next_eval <= self.num_timesteps:
                self._next_eval += self.eval_freq
            self._evaluate()
        return True

    def _on_rollout_end(self) -> None:
        if self.recent:
            self.logger.record("rollout/win_rate", float(np.mean(self.recent)))
        self.logger.record("rollout/episodes", self.train_episodes)

    def _on_training_end(self) -> None:
        if self.eval_episodes and (
            not self.history or self.history[-1]["timesteps"] != self.num_timesteps
        ):
            self._evaluate()
        self._write()

    def _evaluate(self) -> None:
        if not self.eval_episodes:
            return
        stats = evaluate(
            self.model, self.eval_env, self.eval_episodes, action_scale=self.action_scale
        )
        stats["timesteps"] = int(self.num_timesteps)
        stats["wall_time"] = time.perf_counter() - self._start
        stats["train_win_rate"] = float(np.mean(self.recent)) if self.recent else None
        self.history.append(stats)
        for key in ("win_rate", "mean_reward", "mean_length", "mean_convergence", "mean_final_J"):
            if stats[key] is not None:
                self.logger.record(f"eval/{key}", stats[key])
        self.logger.dump(self.num_timesteps)
        better = self.best is None or (stats["win_rate"], stats["mean_reward"]) > (
            self.best["win_rate"],
            self.best["mean_reward"],
        )
        if better:
            self.best = stats
            if self.out is not None:
                self.model.save(self.out / "best_model.zip")
        self._write()

    def _write(self) -> None:
        if self.out is None:
            return
        data = {"role": self.role, "evaluations": self.history, "best": self.best}
        (self.out / "evaluations.json").write_text(json.dumps(data, indent=2) + "\n")


class _TqdmCallback(BaseCallback):
    """A tqdm progress bar over the timesteps (SB3's own needs ``rich``)."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total = total
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, unit="step", dynamic_ncols=True)

    def _on_step(self) -> bool:
        self.bar.update(self.model.n_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


# -------------------------------------------------------------------------- training
def _versions() -> dict[str, str]:
    import stable_baselines3

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "gymnasium": gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "vformation_env": vformation_env.__version__,
    }


def write_config(out: str | os.PathLike[str], data: Mapping[str, Any]) -> Path:
    """Write ``config.json`` (what :class:`agents.sb3.SB3Player` reads) into ``out``."""
    path = Path(out) / CONFIG_NAME
    path.write_text(json.dumps(dict(data), indent=2, default=_json_default) + "\n")
    return path


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | set):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def model_config(
    role: str,
    algo: str,
    env: gym.Env,
    env_id: str | None,
    env_kwargs: Mapping[str, Any] | None,
    **extra: Any,
) -> dict[str, Any]:
    """The part of ``config.json`` that :class:`agents.sb3.SB3Player` needs, for a model
    that learned on ``env`` (an environment on the learning view)."""
    base = env.unwrapped
    spec = base.game_spec
    return {
        "schema": SCHEMA,
        "role": role,
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": dict(env_kwargs or {}),
        "game": spec.to_dict(),
        "n_birds": spec.flock.n_birds,
        "obs_mode": base.options.obs_mode,
        "action_mode": base.options.action_mode,
        "observation_shape": list(env.observation_space.shape),
        "action_shape": list(env.action_space.shape),
        **extra,
    }


def train(
    config: TrainConfig,
    out: str | os.PathLike[str],
    *,
    progress_bar: bool = False,
    tensorboard: str | os.PathLike[str] | None = None,
    verbose: int = 1,
    log_interval: int = 10,
    overwrite: bool = True,
) -> dict[str, Any]:
    """Train ``config`` and save ``model.zip``, ``config.json`` and ``evaluations.json``.

    Parameters
    ----------
    config : TrainConfig
    out : path-like
        Output directory (created). It also receives SB3's ``progress.csv`` and
        ``best_model.zip`` (best evaluation win rate).
    progress_bar : bool
        A tqdm bar on stderr.
    tensorboard : path-like, optional
        Also log for TensorBoard into this directory.
    verbose : int
        SB3 verbosity (1: the logger's tables on stdout).
    log_interval : int
        PPO: log every ``log_interval`` rollouts; SAC: every ``log_interval`` episodes.
    overwrite : bool
        With ``False``, an ``out`` that already holds a ``model.zip`` or a
        ``config.json`` is refused (ValueError) before anything is trained or written.

    Returns
    -------
    dict
        The content of ``config.json``: the model's description (role, algo, game,
        view, shapes), ``train`` (:meth:`TrainConfig.to_dict`), ``hyperparams``
        (resolved), ``vec_env`` (resolved), ``wall_time``, ``timesteps_per_second``,
        ``final_eval``, ``best_eval``, ``versions``.
    """
    out = Path(out)
    if not overwrite and any((out / name).exists() for name in ("model.zip", CONFIG_NAME)):
        raise ValueError(
            f"--out {str(out)!r} already holds a saved model; choose another directory or "
            "pass --overwrite to replace it"
        )
    out.mkdir(parents=True, exist_ok=True)
    threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    try:
        eval_env = make_env(config.env_id, config.env_kwargs)
        role = env_role(eval_env)
        if role != config.role:  # the ids' sides are fixed; guard against a mismatch
            raise ValueError(f"{config.env_id} is a {role} environment")
        venv, kind = make_vec_env(config.env_id, config.env_kwargs, config.n_envs, config.vec_env)
        if config.reward == "log_j":
            venv = LogJReward(venv, role, config.reward_eps)
        if config.action_scale != 1.0:
            venv = ScaleAction(venv, config.action_scale)
        venv.seed(config.seed)
        algo_kwargs = config.algo_kwargs()
        cls = _ALGO_CLASSES[config.algo]
        model = cls(
            "MlpPolicy",
            venv,
            seed=config.seed,
            device=config.device,
            verbose=verbose,
            policy_kwargs=dict(config.policy_kwargs) or None,
            **algo_kwargs,
        )
        formats = ["csv"] + (["stdout"] if verbose else [])
        logger = configure(str(out), formats)
        if tensorboard is not None:
            tb_dir = Path(tensorboard) / out.name
            logger.output_formats.append(make_output_format("tensorboard", str(tb_dir)))
        model.set_logger(logger)
        win = WinRateCallback(
            role,
            eval_env,
            config.eval_freq,
            config.eval_episodes,
            out,
            action_scale=config.action_scale,
            verbose=verbose,
        )
        callbacks: list[Any] = [win]
        if progress_bar:
            callbacks.append(_TqdmCallback(config.timesteps))
        start = time.perf_counter()
        model.learn(config.timesteps, callback=CallbackList(callbacks), log_interval=log_interval)
        wall = time.perf_counter() - start
        model.save(out / "model.zip")
        venv.close()
        data = model_config(
            role,
            config.algo,
            eval_env,
            config.env_id,
            config.env_kwargs,
            train=config.to_dict(),
            hyperparams=algo_kwargs,
            policy_kwargs=dict(config.policy_kwargs),
            action_scale=config.action_scale,
            reward=config.reward,
            vec_env=kind,
            timesteps=int(model.num_timesteps),
            wall_time=wall,
            timesteps_per_second=model.num_timesteps / wall if wall > 0 else None,
            final_eval=win.history[-1] if win.history else None,
            best_eval=win.best,
            train_episodes=win.train_episodes,
            train_win_rate=win.train_wins / win.train_episodes if win.train_episodes else None,
            versions=_versions(),
        )
        eval_env.close()
        write_config(out, data)
        return data
    finally:
        torch.set_num_threads(threads)


# ---------------------------------------------------------------------- command line
def config_from_args(args: argparse.Namespace, role: str) -> TrainConfig:
    """The :class:`TrainConfig` of parsed :func:`add_train_arguments` flags."""
    env_kwargs = dict(args.env_kwargs)
    if role == "attacker":
        env_kwargs.setdefault("opponent", args.opponent)
        if args.opponent_options:
            env_kwargs.setdefault("opponent_options", dict(args.opponent_options))
    return TrainConfig(
        env_id=args.env,
        algo=args.algo,
        timesteps=args.timesteps,
        seed=args.seed,
        env_kwargs=env_kwargs,
        n_envs=args.n_envs,
        vec_env=args.vec_env,
        hyperparams=args.hyperparams,
        policy_kwargs=args.policy_kwargs,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        reward=args.reward,
        reward_eps=args.reward_eps,
        action_scale=args.action_scale,
        device=args.device,
        torch_threads=args.torch_threads,
    )


def run_from_args(args: argparse.Namespace, role: str) -> int:
    """Train from parsed flags; prints a one-line summary. Returns the exit status."""
    config = config_from_args(args, role)
    data = train(
        config,
        args.out,
        progress_bar=args.progress_bar,
        tensorboard=args.tensorboard,
        verbose=0 if args.quiet else 1,
        overwrite=args.overwrite,
    )
    final = data.get("final_eval") or {}
    rate = final.get("win_rate")
    print(
        f"saved {Path(args.out) / 'model.zip'}: {data['timesteps']} steps in "
        f"{data['wall_time']:.1f} s ({data['timesteps_per_second']:.0f} steps/s, "
        f"{data['vec_env']}); eval win rate "
        + ("n/a" if rate is None else f"{rate:.3f} over {final['episodes']} episodes")
    )
    return 0


def main_for(role: str, argv: Sequence[str] | None, prog: str, description: str) -> int:
    """The ``main`` of :mod:`train.train_controller` / :mod:`train.train_attacker`."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_train_arguments(parser, role)
    args = parser.parse_args(argv)
    return run_from_args(args, role)
