"""What a training run is and what it leaves behind.

* :class:`TrainConfig` — everything a single-agent run needs, validated; saved under
  ``"train"`` in ``config.json``.
* :func:`algo_defaults` — the project's default hyper-parameters per algorithm (and
  the PPO preset of the vector path); :func:`resolve_vec_env` and
  :func:`default_n_envs` — what ``vec_env="auto"`` and ``n_envs=None`` become.
* :func:`model_config` / :func:`write_config` — ``config.json`` beside ``model.zip``:
  the model's game, view and spaces, which :class:`agents.sb3.SB3Player` and
  :func:`train.vec_env.make_env` read to rebuild the model's environment, with what
  the run measured (:func:`versions` of the libraries included).
* :func:`refuse_saved` — the ``--out`` check: a directory that already holds a run is
  refused unless ``--overwrite`` is given.

Importable without Stable-Baselines3.
"""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import vformation_env
from agents.sb3 import CONFIG_NAME, LEARNING_VIEW, load_config
from train.flags import (
    ALGOS,
    ATTACKER_IDS,
    BUDGET_ENDS,
    CONTROLLER_IDS,
    LEARNERS,
    REWARDS,
    VEC_ENVS,
)
from vformation.envs import has_vector_env
from vformation_env.games import GameSpec

__all__ = [
    "SCHEMA",
    "VECTOR_N_ENVS",
    "VECTOR_PPO_BATCH",
    "VECTOR_PPO_EPOCHS",
    "VECTOR_PPO_ROLLOUT",
    "TrainConfig",
    "algo_defaults",
    "default_n_envs",
    "model_config",
    "refuse_saved",
    "resolve_vec_env",
    "versions",
    "write_config",
]

#: Version of the layout of ``config.json``.
SCHEMA = 1


#: ``n_envs`` of the vector path when none is given: 1,024 flocks per compiled call.
VECTOR_N_ENVS = 1024

#: PPO on the vector path (``vec_env="vector"``): steps collected per rollout (summed
#: over the environments; ``n_steps = VECTOR_PPO_ROLLOUT // n_envs``, at least 16),
#: the largest minibatch and the epochs. See :func:`algo_defaults`.
VECTOR_PPO_ROLLOUT = 16_384
VECTOR_PPO_BATCH = 4_096
VECTOR_PPO_EPOCHS = 4


def resolve_vec_env(env_id: str, vec_env: str, env_kwargs: Mapping[str, Any] | None = None) -> str:
    """The kind :func:`train.vec_env.make_vec_env` uses for ``vec_env``: ``"auto"`` is
    ``"vector"`` for an id whose vector environment plays with ``env_kwargs``
    (:func:`vformation.envs.has_vector_env`: an attacker id needs a batched
    controller as its opponent), else ``"dummy"``."""
    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    if vec_env != "auto":
        return vec_env
    return "vector" if has_vector_env(env_id, env_kwargs) else "dummy"


def default_n_envs(role: str, vec_env: str, algo: str = "ppo") -> int:
    """``n_envs`` when none is given: :data:`VECTOR_N_ENVS` for PPO on the vector path,
    else 8 for the controller and 2 for the attacker (whose environments plan). (SAC
    takes a gradient step per vector step: a thousand environments would give it a
    thousand transitions per step.)"""
    if vec_env == "vector" and algo == "ppo":
        return VECTOR_N_ENVS
    return 8 if role == "controller" else 2


def algo_defaults(algo: str, n_envs: int, vec_env: str = "dummy") -> dict[str, Any]:
    """The project's default hyper-parameters of ``algo`` for ``n_envs`` environments.

    Parameters
    ----------
    algo : {"ppo", "sac"}
    n_envs : int
    vec_env : str
        The resolved kind of vector env (:func:`resolve_vec_env`).

    Returns
    -------
    dict
        PPO, the vector path (``vec_env="vector"``: one compiled call steps all the
        flocks, so samples are cheap and the learner's update is the cost): rollouts of
        about :data:`VECTOR_PPO_ROLLOUT` steps (``n_steps = 16384 // n_envs``, at
        least 16: 16 steps of 1,024 flocks), minibatches of at most
        :data:`VECTOR_PPO_BATCH` (equal ones: 4 per rollout of 16,384),
        :data:`VECTOR_PPO_EPOCHS` epochs: 16 gradient steps per rollout, the
        large-batch, few-epochs regime of PPO on massively parallel simulators;
        learning rate, ``gamma``, ``gae_lambda``, clipping and the ``[64, 64]``
        networks are SB3's. ``docs/benchmarks.md`` ("RL throughput") has the
        measurements behind it. PPO on the other kinds: rollouts of about 2048 steps
        (``n_steps = 2048 // n_envs``, at least 16), minibatches of 256, SB3's other
        defaults (10 epochs). SAC: SB3's defaults with a 200k buffer.
    """
    if algo == "ppo":
        if vec_env == "vector":
            n_steps = max(16, VECTOR_PPO_ROLLOUT // n_envs)
            rollout = n_steps * n_envs
            n_batches = -(-rollout // VECTOR_PPO_BATCH)  # ceil
            return {
                "n_steps": n_steps,
                "batch_size": rollout // n_batches,
                "n_epochs": VECTOR_PPO_EPOCHS,
            }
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


def _learning_env_kwargs(name: str, value: Any) -> dict[str, Any]:
    """``value`` as JSON ``gymnasium.make`` keywords on the learning view
    (:data:`agents.sb3.LEARNING_VIEW`, filled in; another view is an error), without a
    ``render_mode``."""
    kwargs = _json_mapping(name, value)
    for key, view in LEARNING_VIEW.items():
        if kwargs.setdefault(key, view) != view:
            raise ValueError(
                f"{name} {key}={kwargs[key]!r}: the models learn on the learning view "
                f"({key}={view!r})"
            )
    if "render_mode" in kwargs:
        raise ValueError(f"{name} must not set render_mode")
    return kwargs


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
    n_envs : int or None
        Environments stepped together; None (default): :func:`default_n_envs` (1,024
        for PPO on the vector path), resolved when the config is built.
    vec_env : {"auto", "dummy", "subproc", "sync", "vector"}
        How (:func:`train.vec_env.make_vec_env`). ``"auto"``: the id's own vector
        environment (:class:`~vformation_env.vector_env.FlockVectorEnv`, the fast path)
        for the ids that have one, else ``"dummy"``.
    hyperparams : dict
        Keyword arguments of the SB3 algorithm, over :func:`algo_defaults` (which
        depend on the resolved ``vec_env``: the vector path has its own PPO preset).
    policy_kwargs : dict
        SB3 ``policy_kwargs`` (e.g. ``{"net_arch": [64, 64]}``).
    eval_freq : int
        Evaluate every ``eval_freq`` timesteps (0: only at the end).
    eval_episodes : int
        Episodes per evaluation (0: none).
    reward : {"env", "log_j"}
        ``"env"`` (default): the environment's reward (the decrease of ``J`` plus the
        outcome bonus). ``"log_j"``: :class:`~train.wrappers.LogJReward`, the decrease of
        ``log(J + reward_eps)`` plus the same bonus (training only; evaluation and the
        win rate are the game's). docs/rl.md has the comparison.
    reward_eps : float
        ``eps`` of ``"log_j"``, ``> 0``.
    action_scale : float
        The model's action ``u`` in ``[-1, 1]`` enters the environment as
        ``action_scale * u`` (:class:`~train.wrappers.ScaleAction`): ``0.2`` lets the
        controller change a bird's velocity by at most 20 % of the control bound per
        step, so that the exploration noise of a fresh policy does not scatter the
        flock. ``(0, 1]``;
        saved in ``config.json`` and applied by :class:`agents.sb3.SB3Player`.
    budget_end : {"terminal", "bootstrap"}
        How the end of a game's budget reaches the learner. The environments flag it
        as a truncation (``truncated=True``), and SB3 then adds ``gamma * V`` of the
        last observation to the last reward. But the budget is part of the game: the
        view holds ``t / T`` and at ``t = T`` the game is decided, so that state's
        value is 0, and a critic that never sees ``t / T = 1`` only guesses it.
        ``"terminal"`` (default, :class:`~train.wrappers.BudgetEndIsTerminal`): no
        bootstrap; ``"bootstrap"``: SB3's (docs/rl.md measures both).
    learner : {"sb3", "batched"}
        Who runs PPO's loop. ``"sb3"`` (default): ``model.learn``. ``"batched"``:
        :class:`train.batched_ppo.BatchedPPO`, the same PPO (policy, optimiser, update
        rule, hyper-parameters) on the vector environment's arrays, without SB3's
        per-environment bookkeeping; it needs ``algo="ppo"``, the vector path
        (``vec_env`` ``"vector"``, or ``"auto"`` for an id with one) and
        ``reward="env"``. ``docs/rl.md`` measures both.
    mix : list of dict
        More games in the same rollouts (``learner="batched"`` only): each entry
        ``{"env_id": ..., "env_kwargs": {...}, "n_envs": N}`` adds ``N`` flocks of that
        id's vector environment beside the ``n_envs`` of ``env_id``
        (:class:`~vformation_env.mixed_vector_env.MixedVectorEnv`; the same flock size).
        The evaluations play ``env_id``'s game. Default: none.
    init_from : str or None
        A per-bird model directory (``vformation distill --arch per_bird``; the format of
        ``docs/distill.md``) to fine-tune: the policy is then
        :class:`agents.neural_sb3.PerBirdActorCriticPolicy` with that network as its
        action mean (a controller id, ``algo="ppo"`` and ``action_scale=1`` only; the
        network's output is already the normalized action). None (default): SB3's
        ``MlpPolicy`` from scratch.
    resume_from : str or None
        A model saved by :func:`train.training.train` (its directory or ``model.zip``,
        with ``config.json`` beside it) to continue: its policy, optimiser state and
        hyper-parameters, over which :attr:`hyperparams` apply; ``timesteps`` more
        steps are learned. The saved model must be of the same side, algorithm, number
        of birds and action scale, and ``policy_kwargs`` must be empty (the network is
        the saved one). Not with ``init_from``. None (default): a fresh model.
    max_wall_time : float or None
        Stop learning after this many seconds of ``learn`` (the evaluations
        included), ``> 0``; the model is then saved and evaluated as at the end of any
        run. ``timesteps`` stays the upper bound. None (default): no limit.
    device : str
        Torch device.
    torch_threads : int
        ``torch.set_num_threads`` during training (small MLPs train fastest on 1; with
        more, set ``OMP_WAIT_POLICY=passive`` in the environment, or torch's and
        numba's OpenMP threads spin against each other: ``docs/benchmarks.md``, RL).
    """

    env_id: str = "vformation/RemoveBirds-v0"
    algo: str = "ppo"
    timesteps: int = 100_000
    seed: int = 0
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    n_envs: int | None = None
    vec_env: str = "auto"
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    policy_kwargs: Mapping[str, Any] = field(default_factory=dict)
    eval_freq: int = 0
    eval_episodes: int = 50
    reward: str = "env"
    reward_eps: float = 1e-4
    action_scale: float = 1.0
    budget_end: str = "terminal"
    learner: str = "sb3"
    mix: tuple[Mapping[str, Any], ...] = ()
    init_from: str | None = None
    resume_from: str | None = None
    max_wall_time: float | None = None
    device: str = "cpu"
    torch_threads: int = 1

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.env_id not in CONTROLLER_IDS + ATTACKER_IDS:
            raise ValueError(
                f"env_id must be one of {list(CONTROLLER_IDS + ATTACKER_IDS)}, got {self.env_id!r}"
            )
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
        if self.n_envs is None:
            kind = resolve_vec_env(self.env_id, self.vec_env, self.env_kwargs)
            object.__setattr__(self, "n_envs", default_n_envs(self.role, kind, self.algo))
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
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {self.reward!r}")
        if not (isinstance(self.reward_eps, int | float) and self.reward_eps > 0):
            raise ValueError(f"reward_eps must be a number > 0, got {self.reward_eps!r}")
        if self.budget_end not in BUDGET_ENDS:
            raise ValueError(f"budget_end must be one of {BUDGET_ENDS}, got {self.budget_end!r}")
        if self.learner not in LEARNERS:
            raise ValueError(f"learner must be one of {LEARNERS}, got {self.learner!r}")
        if self.learner == "batched":
            kind = resolve_vec_env(self.env_id, self.vec_env, self.env_kwargs)
            wrong = []
            if self.algo != "ppo":
                wrong.append(f"algo 'ppo' (got {self.algo!r})")
            if kind != "vector":
                wrong.append(
                    f"the vector path, vec_env 'vector' or 'auto' on an id with a vector "
                    f"env (got vec_env {self.vec_env!r} for {self.env_id}: {kind!r})"
                )
            if self.reward != "env":
                wrong.append(f"reward 'env' (got {self.reward!r})")
            if wrong:
                raise ValueError(
                    "learner 'batched' runs PPO on the vector environment with the "
                    "environment's reward; it needs " + "; ".join(wrong)
                )
        object.__setattr__(self, "mix", self._check_mix(self.mix))
        if self.init_from is not None:
            wrong = []
            if not isinstance(self.init_from, str) or not self.init_from:
                wrong.append(f"a model directory path (got {self.init_from!r})")
            if self.role != "controller":
                wrong.append(f"a controller id (got {self.env_id})")
            if self.algo != "ppo":
                wrong.append(f"algo 'ppo' (got {self.algo!r})")
            if self.action_scale != 1:
                wrong.append(f"action_scale 1 (got {self.action_scale!r})")
            if wrong:
                raise ValueError(
                    "init_from fine-tunes a distilled per-bird controller with PPO; it needs "
                    + "; ".join(wrong)
                )
        if self.resume_from is not None:
            self._check_resume()
        limit = self.max_wall_time
        if limit is not None and (
            isinstance(limit, bool) or not isinstance(limit, int | float) or not limit > 0
        ):
            raise ValueError(
                f"max_wall_time must be None or a number of seconds > 0, got {limit!r}"
            )
        scale = self.action_scale
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0 < scale <= 1:
            raise ValueError(f"action_scale must be in (0, 1], got {scale!r}")
        object.__setattr__(self, "env_kwargs", _learning_env_kwargs("env_kwargs", self.env_kwargs))
        object.__setattr__(self, "hyperparams", _json_mapping("hyperparams", self.hyperparams))
        object.__setattr__(
            self, "policy_kwargs", _json_mapping("policy_kwargs", self.policy_kwargs)
        )

    def _check_resume(self) -> None:
        """Refuse a :attr:`resume_from` that this run cannot continue (before anything
        is built): each mismatch with the saved ``config.json`` is named."""
        if not isinstance(self.resume_from, str | os.PathLike) or not str(self.resume_from):
            raise ValueError(
                f"resume_from must be the path of a saved model, got {self.resume_from!r}"
            )
        object.__setattr__(self, "resume_from", str(self.resume_from))
        try:
            saved = load_config(self.resume_from)
        except ValueError as exc:
            raise ValueError(f"resume_from: {exc}") from None
        wrong = []
        if self.init_from is not None:
            wrong.append("no init_from (the saved model already has its network)")
        if self.policy_kwargs:
            wrong.append(f"no policy_kwargs (got {dict(self.policy_kwargs)!r})")
        for name, mine in (
            ("role", self.role),
            ("algo", self.algo),
            ("action_scale", float(self.action_scale)),
        ):
            theirs = saved.get(name)
            if name == "action_scale":
                theirs = float(theirs if theirs is not None else 1.0)
            if theirs != mine:
                wrong.append(f"{name} {theirs!r} as the saved model (got {mine!r})")
        if wrong:
            raise ValueError(
                f"resume_from {str(self.resume_from)!r} continues a saved model; it needs "
                + "; ".join(wrong)
            )

    def _check_mix(self, mix: Any) -> tuple[dict[str, Any], ...]:
        if isinstance(mix, Mapping) or not isinstance(mix, list | tuple):
            raise ValueError(f"mix must be a list of games, got {mix!r}")
        if mix and self.learner != "batched":
            raise ValueError("mix needs learner 'batched' (it steps the vector environments)")
        out = []
        for k, entry in enumerate(mix):
            if not isinstance(entry, Mapping) or set(entry) - {"env_id", "env_kwargs", "n_envs"}:
                raise ValueError(
                    f"mix[{k}] must be a dict with the keys env_id, env_kwargs and n_envs, "
                    f"got {entry!r}"
                )
            env_id = entry.get("env_id")
            ids = ATTACKER_IDS if self.role == "attacker" else CONTROLLER_IDS
            raw_kwargs = entry.get("env_kwargs", {})
            if env_id not in ids or resolve_vec_env(env_id, "auto", raw_kwargs) != "vector":
                raise ValueError(
                    f"mix[{k}].env_id must be {'an' if self.role == 'attacker' else 'a'} "
                    f"{self.role} id with a vector environment (an attacker id: with a "
                    f"batched opponent in its env_kwargs), got {env_id!r}"
                )
            n = entry.get("n_envs")
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ValueError(f"mix[{k}].n_envs must be an integer >= 1, got {n!r}")
            kwargs = _learning_env_kwargs(f"mix[{k}].env_kwargs", raw_kwargs)
            out.append({"env_id": env_id, "env_kwargs": kwargs, "n_envs": n})
        return tuple(out)

    @property
    def role(self) -> str:
        """``"controller"`` or ``"attacker"``: the side the agent learns."""
        return "attacker" if self.env_id in ATTACKER_IDS else "controller"

    @property
    def resolved_vec_env(self) -> str:
        """The kind of vector env :attr:`vec_env` stands for (:func:`resolve_vec_env`)."""
        return resolve_vec_env(self.env_id, self.vec_env, self.env_kwargs)

    def algo_kwargs(self, vec_env: str | None = None) -> dict[str, Any]:
        """The algorithm's keyword arguments: :func:`algo_defaults` (for ``vec_env``,
        default :attr:`resolved_vec_env`) updated by :attr:`hyperparams`."""
        kind = self.resolved_vec_env if vec_env is None else vec_env
        return {**algo_defaults(self.algo, self.n_envs, kind), **self.hyperparams}

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (what ``config.json`` holds under ``"train"``)."""
        out = asdict(self)
        out["env_kwargs"] = dict(self.env_kwargs)
        out["hyperparams"] = dict(self.hyperparams)
        out["policy_kwargs"] = dict(self.policy_kwargs)
        out["mix"] = [dict(m) for m in self.mix]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown TrainConfig field(s) {sorted(unknown)}")
        return cls(**dict(data))


# ------------------------------------------------------------------------ config.json
def versions() -> dict[str, str]:
    """The versions of Python and of the libraries a model was trained with."""
    import stable_baselines3
    import torch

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
    spec: GameSpec,
    observation_space: gym.Space,
    action_space: gym.Space,
    env_id: str | None,
    env_kwargs: Mapping[str, Any] | None,
    **extra: Any,
) -> dict[str, Any]:
    """The part of ``config.json`` that :class:`agents.sb3.SB3Player` needs, for a model
    of ``role`` that learned on the game ``spec`` through the learning view
    (:data:`agents.sb3.LEARNING_VIEW`) with these spaces; ``extra`` follows."""
    return {
        "schema": SCHEMA,
        "role": role,
        "algo": algo,
        "env_id": env_id,
        "env_kwargs": dict(env_kwargs or {}),
        "game": spec.to_dict(),
        "n_birds": spec.flock.n_birds,
        **LEARNING_VIEW,
        "observation_shape": list(observation_space.shape),
        "action_shape": list(action_space.shape),
        **extra,
    }


def refuse_saved(out: str | os.PathLike[str], saved: Iterable[Path], what: str) -> None:
    """Refuse an ``--out`` that already holds ``what`` (any path of ``saved`` exists).

    Raises
    ------
    ValueError
        Naming ``--out`` and ``--overwrite``; raised before anything is trained or
        written.
    """
    if any(Path(p).exists() for p in saved):
        raise ValueError(
            f"--out {str(out)!r} already holds {what}; choose another directory or "
            "pass --overwrite to replace it"
        )
