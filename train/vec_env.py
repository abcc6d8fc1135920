"""Environments for Stable-Baselines3: one from a Gymnasium id, ``VecEnv`` s of them.

* :func:`make_env` — ``gymnasium.make`` on the learning view
  (:data:`agents.sb3.LEARNING_VIEW`); :func:`env_role` — the side its agent plays.
* :func:`make_vec_env` — an SB3 :class:`~stable_baselines3.common.vec_env.VecEnv` of
  ``n_envs`` of them: ``"dummy"`` (SB3's
  :class:`~stable_baselines3.common.vec_env.DummyVecEnv`), ``"subproc"`` (one process
  per environment: for the attacker's side, whose scripted controller plans),
  ``"sync"`` (Gymnasium's ``SyncVectorEnv`` through :class:`GymnasiumVecEnv`) or
  ``"vector"`` (the id's own vector environment,
  :class:`~vformation_env.vector_env.FlockVectorEnv` in ``AutoresetMode.SAME_STEP``,
  through :class:`GymnasiumVecEnv`: ``K`` flocks per compiled call, the fast path;
  ``"auto"`` picks it for the ids that have one).
* :class:`GymnasiumVecEnv` — an SB3 ``VecEnv`` over a :class:`gymnasium.vector.VectorEnv`.
* :class:`TwoPlayerVecEnv` — ``n_envs`` two-player games
  (:class:`~vformation_env.batched_parallel_env.BatchedParallelEnv`, one compiled call)
  as a ``VecEnv`` of one side, the other side frozen (:mod:`train.selfplay`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor

import vformation_env  # noqa: F401  (registers the ids)
from agents.sb3 import LEARNING_VIEW, encode_acceleration, encode_displacement, learning_view
from train.flags import SELFPLAY_GAMES, VEC_ENVS
from vformation.envs import has_vector_env
from vformation_env.batched_parallel_env import BatchedParallelEnv
from vformation_env.games import GameSpec
from vformation_env.gym_envs import AttackerEnv, ControllerEnv
from vformation_env.parallel_env import ATTACKER, CONTROLLER
from vformation_env.spaces import relative_observation_size, relative_observation_space

__all__ = [
    "OTHER_SIDE",
    "VECTOR_INFO_KEYS",
    "VECTOR_OPTIONS",
    "GymnasiumVecEnv",
    "TwoPlayerVecEnv",
    "env_role",
    "make_env",
    "make_vec_env",
    "make_vector_env",
]

#: The info keys the ``"vector"`` kind of :func:`make_vec_env` copies into every
#: environment's dict at every step (finished environments get their whole info).
VECTOR_INFO_KEYS = ("J",)

#: The entries of a SAME_STEP vector env's info about the episodes that just ended.
_FINAL_KEYS = frozenset({"final_obs", "_final_obs", "final_info", "_final_info"})

#: The options of the ``"vector"`` kind's environment (:func:`make_vec_env`).
VECTOR_OPTIONS: dict[str, Any] = {"parallel": False}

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


def make_vector_env(
    env_id: str,
    env_kwargs: Mapping[str, Any] | None = None,
    n_envs: int = 1,
    vector_kwargs: Mapping[str, Any] | None = None,
) -> gym.vector.VectorEnv:
    """The id's own vector environment of ``n_envs`` flocks on the learning view, in
    ``AutoresetMode.SAME_STEP`` where it offers it (``gymnasium.make_vec`` with
    ``vectorization_mode="vector_entry_point"``; options :data:`VECTOR_OPTIONS` under
    ``vector_kwargs``). What the ``"vector"`` kind of :func:`make_vec_env` adapts, and
    what :class:`train.batched_ppo.BatchedPPO` steps directly."""
    kwargs = {**LEARNING_VIEW, **dict(env_kwargs or {})}
    return gym.make_vec(
        env_id,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        **{**kwargs, **VECTOR_OPTIONS, **dict(vector_kwargs or {})},
    )


def make_vec_env(
    env_id: str,
    env_kwargs: Mapping[str, Any] | None = None,
    n_envs: int = 1,
    vec_env: str = "auto",
    vector_kwargs: Mapping[str, Any] | None = None,
    vector_info_keys: Collection[str] | None = VECTOR_INFO_KEYS,
) -> tuple[Any, str]:
    """An SB3 ``VecEnv`` of ``n_envs`` environments of ``env_id``.

    Parameters
    ----------
    env_id : str
    env_kwargs : dict, optional
        As for :func:`make_env`.
    n_envs : int
    vec_env : {"auto", "dummy", "subproc", "sync", "vector"}
        See the module docstring. ``"auto"``: ``"vector"`` for the ids with a vector
        entry point (Reach, RemoveBirds, RandomDisplacement), else ``"dummy"``.
    vector_kwargs : dict, optional
        Options of the vector environment alone (the ``"vector"`` kind) over
        :data:`VECTOR_OPTIONS` (``{"parallel": False}``: the flocks stepped on one
        thread; a learner's threads and other processes share the cores, and numba's
        spinning threads were measured slowing PPO 7 to 15 times on 2 loaded cores).
    vector_info_keys : collection of str or None
        The ``info_keys`` of :class:`GymnasiumVecEnv` for the ``"vector"`` kind: the
        info keys every environment's dict gets at every step (default
        :data:`VECTOR_INFO_KEYS`, ``("J",)``, which :class:`~train.wrappers.LogJReward`
        reads; None: all, as the other kinds give). Finished environments always get
        their whole final info.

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
    if vec_env == "auto":
        has_vector = has_vector_env(env_id, env_kwargs)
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
            gvec = make_vector_env(env_id, env_kwargs, n_envs, vector_kwargs)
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
                venv, kind = GymnasiumVecEnv(gvec, info_keys=vector_info_keys), "vector"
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


def _per_env(value: Any) -> list[Any]:
    """A batched info entry as one item per environment: Python scalars for a 1-D
    numeric array (``tolist``, no per-item call), rows (views) for a 2-D one, the
    objects of an object array."""
    if isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype != object:
        return value.tolist()
    return list(value)


def _unbatch_info(
    info: Mapping[str, Any],
    n: int,
    *,
    keys: Collection[str] | None = None,
    envs: Sequence[int] | None = None,
) -> list[dict[str, Any]]:
    """Gymnasium's batched info (``key`` arrays with ``_key`` masks) -> one dict per env.

    Parameters
    ----------
    info : dict
        A vector environment's info.
    n : int
        Number of environments.
    keys : collection of str, optional
        Only these top-level keys (default all).
    envs : sequence of int, optional
        Fill only these environments' dicts (default all); the others stay empty.

    Returns
    -------
    list of ``n`` fresh dicts
        A key whose mask is all True is filled in one pass over the environments.
    """
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in info.items():
        if key.startswith("_") or (keys is not None and key not in keys):
            continue
        mask = info.get("_" + key)
        if isinstance(value, Mapping):
            items: list[Any] = _unbatch_info(value, n, envs=envs)
        else:
            items = _per_env(value)
        full = mask is None or bool(np.all(mask))
        if envs is None and full:
            for d, item in zip(out, items, strict=True):
                d[key] = item
            continue
        rows = range(n) if envs is None else envs
        has = None if full else np.asarray(mask, dtype=bool).tolist()
        for i in rows:
            if has is None or has[i]:
                out[i][key] = items[i]
    return out


class GymnasiumVecEnv(VecEnv):
    """A :class:`gymnasium.vector.VectorEnv` as a Stable-Baselines3 ``VecEnv``.

    SB3 expects a finished sub-environment to be reset inside the same ``step``: the
    returned observation is the new episode's first one, the last one is in
    ``info["terminal_observation"]``, and ``info["TimeLimit.truncated"]`` tells a
    truncation from a termination. This adapter maps Gymnasium's autoreset modes onto
    that:

    * ``AutoresetMode.SAME_STEP`` (``SyncVectorEnv(..., autoreset_mode=SAME_STEP)``,
      ``FlockVectorEnv(..., autoreset_mode=SAME_STEP)``): the final observation and
      info are in ``info["final_obs"]`` / ``info["final_info"]``; the adapter moves
      them into the SB3 infos;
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
    info_keys : collection of str, optional
        The keys of the batched info copied into every environment's dict at every
        step. None (default): all of them, as ``DummyVecEnv`` gives. A collection
        (e.g. ``()``, or ``("J",)`` for :class:`~train.wrappers.LogJReward`): only
        those; building ten keys into 1,024 dicts costs about as much as the compiled
        step of 1,024 flocks, which is the point of this option. Either way a finished
        environment's dict holds its whole final info, ``"terminal_observation"`` and
        ``"TimeLimit.truncated"``, and :attr:`reset_infos` the whole first info of the
        new episode.

    Raises
    ------
    ValueError
        For a NEXT_STEP vector environment.

    Notes
    -----
    Each ``step`` returns ``num_envs`` fresh dicts (SB3's :class:`VecMonitor` writes
    ``"episode"`` into the finished ones, so dicts cannot be reused); Python loops run
    over the finished environments only, except the one pass per copied key.
    """

    def __init__(
        self, venv: gym.vector.VectorEnv, info_keys: Collection[str] | None = None
    ) -> None:
        mode = _autoreset_mode(venv)
        if mode == AutoresetMode.NEXT_STEP:
            raise ValueError(
                f"{type(venv).__name__} resets in AutoresetMode.NEXT_STEP; GymnasiumVecEnv "
                "needs SAME_STEP or DISABLED (see its docstring)"
            )
        if isinstance(info_keys, str):
            raise ValueError(f"info_keys must be a collection of keys, got the str {info_keys!r}")
        self.venv = venv
        self.autoreset_mode = mode
        self.info_keys = None if info_keys is None else frozenset(info_keys)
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
        every = self.info_keys is None
        # this step's info without the SAME_STEP final entries (SB3 gets those as
        # "terminal_observation" and the finished episode's own info)
        current = {k: v for k, v in info.items() if k not in _FINAL_KEYS}
        infos = _unbatch_info(current, n, keys=self.info_keys)
        time_limit = truncated & ~terminated
        if dones.any():
            done_idx = np.flatnonzero(dones).tolist()  # Python loops: finished envs only
            # the whole info of this step for the finished environments
            whole = infos if every else _unbatch_info(current, n, envs=done_idx)
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                finals = _unbatch_info(info.get("final_info", {}), n, envs=done_idx)
                final_obs = info["final_obs"]
                for i in done_idx:
                    self.reset_infos[i] = whole[i]  # the new episode's first info
                    infos[i] = {**finals[i], "terminal_observation": final_obs[i]}
            else:  # DISABLED: reset the finished environments here
                for i in done_idx:
                    infos[i] = whole[i]
                    infos[i]["terminal_observation"] = _index(obs, i)
                obs, reset_info = self.venv.reset(options={"reset_mask": dones})
                resets = _unbatch_info(reset_info, n, envs=done_idx)
                for i in done_idx:
                    self.reset_infos[i] = resets[i]
            if not every:
                for i in done_idx:
                    infos[i]["TimeLimit.truncated"] = bool(time_limit[i])
        if every:
            for d, flag in zip(infos, time_limit.tolist(), strict=True):
                d["TimeLimit.truncated"] = flag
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

    The games are one :class:`~vformation_env.batched_parallel_env.BatchedParallelEnv`
    (``SAME_STEP`` autoreset): both sides' actions of all games enter one compiled
    step. The learner observes the relative view of its game, ``(5 B + 4,)``, without
    the env's side entries (each side has its own model, so they tell it nothing; the
    view is what :class:`agents.sb3.SB3Player` feeds a saved model).

    Parameters
    ----------
    n_envs : int
    game : str
        A displacement game (:data:`SELFPLAY_GAMES`).
    learner : {"controller", "attacker"}
        The side SB3 controls.
    opponent : object
        The other side: a model with ``predict(views, deterministic=True)`` acting on
        the learning view (an SB3 model, batched over the games: one call per step), or
        a :class:`~vformation_env.players.Player` acting on the full observation (its
        world-frame action is encoded into the environment's normalized action with
        :func:`agents.sb3.encode_acceleration` / :func:`~agents.sb3.encode_displacement`;
        a Python call per game and step), or None (the zero action). A Player is
        copied for each game (scripted players keep per-game state), a list of
        ``n_envs`` players is used as given.
    env_kwargs : dict, optional
        Game parameters, flock constants and options (e.g. ``reward``) of
        :func:`vformation_env.parallel_env` (the learning view is always used).
    opponent_scale : float
        The ``action_scale`` of a model opponent: its action ``u`` enters the game as
        ``opponent_scale * u`` (the learner's own scale is a
        :class:`~train.wrappers.ScaleAction` around this env).
    parallel : bool, default False
        Step the games on all of numba's threads (worth it for hundreds of games on
        idle cores; the learner's own threads compete for them).

    Attributes
    ----------
    env : BatchedParallelEnv
        The games.
    game_spec : GameSpec
    options : EnvOptions

    Notes
    -----
    A finished game is reset inside the step (SB3's convention): its last
    observation is in ``info["terminal_observation"]``, its last info in the step's
    info and ``info["TimeLimit.truncated"]`` marks a spent budget; :attr:`reset_infos`
    holds the new game's first info. Every info holds the game's keys (``t``, ``J``,
    ... as :func:`vformation_env.parallel_env` gives them). The start states come from
    the batched env's one generator, seeded by ``seed()`` (its first seed).
    """

    def __init__(
        self,
        n_envs: int,
        game: str,
        learner: str,
        opponent: Any,
        env_kwargs: Mapping[str, Any] | None = None,
        opponent_scale: float = 1.0,
        *,
        parallel: bool = False,
    ) -> None:
        if game not in SELFPLAY_GAMES:
            raise ValueError(f"game must be one of {SELFPLAY_GAMES}, got {game!r}")
        if learner not in OTHER_SIDE:
            raise ValueError(f"learner must be 'controller' or 'attacker', got {learner!r}")
        kwargs = {**dict(env_kwargs or {}), **LEARNING_VIEW}
        self.env = BatchedParallelEnv(n_envs, game, parallel=parallel, **kwargs)
        self.game_spec: GameSpec = self.env.game_spec
        self.options = self.env.options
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
        n_birds = self.game_spec.flock.n_birds
        self._view = relative_observation_size(n_birds)  # the learner's entries
        super().__init__(
            n_envs, relative_observation_space(n_birds), self.env.action_space(learner)
        )
        self._other_shape = (n_envs, *self.env.action_space(self.other).shape)
        self._obs = np.zeros((n_envs, self._view), dtype=np.float32)
        self._actions: np.ndarray | None = None

    # the opponent's move for every game, in the environment's normalized units
    def _opponent_actions(self) -> np.ndarray:
        if self._players is not None:  # players: world units from the full observation
            out = np.zeros(self._other_shape, dtype=np.float32)
            spec = self.game_spec
            for i, player in enumerate(self._players):
                full = self.env.full_observation(i)
                move, _ = player.act(full)
                _, frame = learning_view(full, spec.max_steps)
                if self.other == CONTROLLER:
                    alive = np.asarray(full["alive"], dtype=bool)
                    out[i] = encode_acceleration(move, full["vel"], alive, frame, spec.flock.rho)
                else:
                    out[i] = encode_displacement(move, frame, spec.displacement_bound)
            return out
        if self.opponent is None:
            return np.zeros(self._other_shape, dtype=np.float32)
        actions, _ = self.opponent.predict(self._obs, deterministic=True)
        return np.asarray(actions, dtype=np.float32) * self.opponent_scale

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]
        obs, infos = self.env.reset(seed=seed)
        self._obs = obs[self.learner][:, : self._view]
        self.reset_infos = _game_infos(infos[self.learner])
        if self._players is not None:
            for i, player in enumerate(self._players):
                player.reset(seed=None if self._seeds[i] is None else self._seeds[i] + 1)
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        moves = {self.learner: self._actions, self.other: self._opponent_actions()}
        obs, rewards, terms, truncs, infos = self.env.step(moves)
        me = self.learner
        info = infos[me]
        terminated, truncated = terms[me], truncs[me]
        dones = terminated | truncated
        out = _game_infos(info)
        if dones.any():
            done_idx = np.flatnonzero(dones).tolist()
            finals = _game_infos(info["final_info"], done_idx)
            last_obs = info["final_obs"][:, : self._view]
            for i, final in zip(done_idx, finals, strict=True):
                self.reset_infos[i] = out[i]  # the new game's first info
                out[i] = {**final, "terminal_observation": last_obs[i].copy()}
                if self._players is not None:
                    self._players[i].reset()
        for item, cut in zip(out, (truncated & ~terminated).tolist(), strict=True):
            item["TimeLimit.truncated"] = cut
        self._obs = obs[me][:, : self._view]
        return self._obs.copy(), rewards[me].astype(np.float32), dones, out

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The attribute of the batched env (the games share it), once per index."""
        return [getattr(self.env, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise AttributeError(
            "TwoPlayerVecEnv's games are one BatchedParallelEnv: set its attributes on .env"
        )

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        raise AttributeError(
            "TwoPlayerVecEnv's games are one BatchedParallelEnv: call its methods on .env"
        )

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> list[np.ndarray]:
        """The frame of every game, ``(480, 640, 3)`` uint8 each."""
        return [self.env.render_game(i) for i in range(self.num_envs)]


#: The info keys of one game (what :func:`vformation_env.parallel_env` gives).
_GAME_INFO_KEYS = (
    "t", "J", "vm", "cv", "ub", "collisions", "total_collisions", "outcome",
    "convergence_step", "phase",
)  # fmt: skip


def _game_infos(
    info: Mapping[str, Any], games: Sequence[int] | None = None
) -> list[dict[str, Any]]:
    """The info dicts of ``games`` (default all; fresh dicts of Python scalars) from a
    batched info of :class:`~vformation_env.batched_parallel_env.BatchedParallelEnv`
    (its game keys, one ``tolist`` per key)."""
    rows = slice(None) if games is None else list(games)
    columns = [info[key][rows].tolist() for key in _GAME_INFO_KEYS]
    return [dict(zip(_GAME_INFO_KEYS, row, strict=True)) for row in zip(*columns, strict=True)]
