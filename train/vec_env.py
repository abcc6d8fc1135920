"""Environments for Stable-Baselines3: one from a Gymnasium id, ``VecEnv`` s of them.

* :func:`make_env` — ``gymnasium.make`` on the learning view
  (:data:`agents.sb3.LEARNING_VIEW`); :func:`env_role` — the side its agent plays.
* :func:`make_vec_env` — an SB3 :class:`~stable_baselines3.common.vec_env.VecEnv` of
  ``n_envs`` of them: ``"dummy"`` (SB3's
  :class:`~stable_baselines3.common.vec_env.DummyVecEnv`), ``"subproc"`` (one process
  per environment: for the attacker's side, whose scripted controller plans),
  ``"sync"`` (Gymnasium's ``SyncVectorEnv`` through :class:`GymnasiumVecEnv`) or
  ``"vector"`` (the id's own vector environment,
  :class:`~vformation_env.vector_env.FlockVectorEnv`, through :class:`GymnasiumVecEnv`
  — see the autoreset note there).
* :class:`GymnasiumVecEnv` — an SB3 ``VecEnv`` over a :class:`gymnasium.vector.VectorEnv`.
* :class:`TwoPlayerVecEnv` — ``n_envs`` games of :func:`vformation_env.parallel_env`
  as a ``VecEnv`` of one side, the other side frozen (:mod:`train.selfplay`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor

import vformation_env  # noqa: F401  (registers the ids)
from agents.sb3 import LEARNING_VIEW, encode_acceleration, encode_displacement, learning_view
from train.flags import SELFPLAY_GAMES, VEC_ENVS
from vformation_env.games import GameSpec
from vformation_env.gym_envs import AttackerEnv, ControllerEnv
from vformation_env.parallel_env import ATTACKER, CONTROLLER, parallel_env

__all__ = [
    "OTHER_SIDE",
    "GymnasiumVecEnv",
    "TwoPlayerVecEnv",
    "env_role",
    "make_env",
    "make_vec_env",
]

#: The other side of the two-player game.
OTHER_SIDE = {CONTROLLER: ATTACKER, ATTACKER: CONTROLLER}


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
        import vformation_env  # noqa: F401, F811  (a fresh subprocess registers the ids)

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
                        "(see train.vec_env.GymnasiumVecEnv); use vec_env 'dummy' or 'sync'"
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
        :class:`~train.wrappers.ScaleAction` around this env).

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
        if learner not in OTHER_SIDE:
            raise ValueError(f"learner must be 'controller' or 'attacker', got {learner!r}")
        kwargs = {**dict(env_kwargs or {}), **LEARNING_VIEW}
        self.games = [parallel_env(game, **kwargs) for _ in range(n_envs)]
        first = self.games[0]
        self.game_spec: GameSpec = first.game_spec
        self.learner = learner
        self.other = OTHER_SIDE[learner]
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
                _, frame = learning_view(full, spec.max_steps)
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
