"""``K`` games of the two-player PettingZoo game, both sides batched, one compiled call.

:class:`BatchedParallelEnv` is :func:`vformation_env.parallel_env` for ``K`` games at
once, in the way of VMAS (Bettini et al., DARS 2022): every agent's observations,
actions, rewards and flags carry a leading batch axis of ``K`` games, and one call of
the compiled step of :class:`~vformation_env.engine.FlockBatch` advances all of them.
Both sides are learners: there is no scripted player inside (a scripted opponent
acting on the full observation, :meth:`BatchedParallelEnv.full_observation`, is the
caller's loop, as in :class:`train.vec_env.TwoPlayerVecEnv`). A game of the batch is
the single game with the same options, state for state: the same start state and the
same actions give the same positions, rewards, flags, observations and infos.

======================  ============================================================
Games                   those of :func:`~vformation_env.parallel_env` (the same
                        ``possible_agents``): the displacement games
                        ``"random_displacement"`` and ``"ampc_attack"`` (the attacker
                        agent displaces birds), ``"remove_birds"`` with
                        ``removed=None`` (the attacker agent chooses the removal),
                        and the controller alone in ``"reach"`` and ``"remove_birds"``
                        with named birds
Observations            ``obs[agent]``: ``(K, 5 B + 6)`` float32 (relative view and
                        side) or a dict of ``(K, ...)`` arrays (``obs_mode="full"``)
Actions                 ``actions[agent]``: ``(K, *action_space(agent).shape)``
Rewards                 ``rewards[agent]``: ``(K,)`` float64, zero-sum
Flags                   ``terminations[agent]``, ``truncations[agent]``: ``(K,)`` bool
                        (the same values for both agents)
Infos                   ``infos[agent]``: a dict of ``(K,)`` arrays with ``_key`` masks
                        (Gymnasium's vector convention), both agents the same arrays
State                   ``state()``: ``(K, 5 B + 4)`` (:attr:`state_space` per game)
Autoreset               ``AutoresetMode.SAME_STEP`` (default) or ``DISABLED``
======================  ============================================================

The interface for two learners
------------------------------
Each learner reads its own rows and writes its own actions; the env joins them (here
both learners are random policies)::

    import numpy as np
    from vformation_env import BatchedParallelEnv

    env = BatchedParallelEnv(256, "random_displacement", obs_mode="relative")
    rng = np.random.default_rng(0)
    policy = {a: lambda o: rng.uniform(-1, 1, (len(o), 14)) for a in env.possible_agents}
    obs, infos = env.reset(seed=0)
    for _ in range(100):
        actions = {agent: policy[agent](obs[agent]) for agent in env.agents}
        next_obs, rewards, terms, truncs, infos = env.step(actions)
        for agent in env.agents:
            done = terms[agent] | truncs[agent]
            # the next observation of an ended game is its last one, not the first
            # one of the new game that next_obs holds (SAME_STEP autoreset)
            target = next_obs[agent]
            if "final_obs" in infos[agent]:
                target = np.where(done[:, None], infos[agent]["final_obs"], target)
            # learner ``agent`` stores (obs[agent], actions[agent], rewards[agent],
            # target, terms[agent], truncs[agent]) for each of the K games
        obs = next_obs

A learner bootstraps from ``target`` where ``truncs`` (the budget or ``max_cycles``
cut the game) and not where ``terms`` (the game was decided). With one side frozen,
:class:`train.vec_env.TwoPlayerVecEnv` is this env as a Stable-Baselines3 ``VecEnv``
of the other side (what ``vformation train selfplay`` trains in).

Autoreset
---------
``AutoresetMode.SAME_STEP`` (Gymnasium's name; what SB3 expects): a game that ends at
a step is reset inside that step. The step returns the new game's first observation
and info in its rows; ``infos[agent]["final_obs"]`` holds the observations before the
reset (all rows; ``infos[agent]["_final_obs"]`` marks the ended games) and
``infos[agent]["final_info"]`` the infos of the step that ended them (with their
``_key`` masks the ended games); the rewards and flags are those of the step that
ended them. ``AutoresetMode.DISABLED``: an ended game stays as it ended: later steps
neither advance it nor reward it (reward 0, flags False; its actions are still
checked) until ``reset(options={"reset_mask": mask})`` restarts the games of ``mask``.
Start states are drawn from the env's one generator (:attr:`np_random`, seeded by
``reset(seed=...)``), all ``K`` at once: reproducible for a seed and ``K``, but not the
start states of ``K`` single games seeded one by one.

Rules
-----
Those of :func:`~vformation_env.parallel_env`, per game: spaces, the side entries,
``state()``, ``max_cycles`` (per game, counted from its start), ``same_action_spaces``,
the RBG removal step (the attacker's scores of the games whose removal is due, the
controller's actions of those games ignored) and the rewards of the engine. A step
checks every action before anything changes: a wrong shape, a non-numeric value,
NaN or infinite values raise :class:`ValueError` naming the agent (and the game),
and the games are as they were.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray

from vformation_env.engine import OUTCOMES, FlockBatch, as_action, build_game, draw_start_states
from vformation_env.games import GameSpec
from vformation_env.gym_envs import FlockFrames
from vformation_env.parallel_env import (
    ATTACKER,
    CONTROLLER,
    SIDES,
    agent_action_spaces,
    agent_observation_space,
    batch_phases,
    check_max_cycles,
    global_state_space,
    global_states,
    side_view,
)
from vformation_env.state import FlockState

__all__ = ["BatchedParallelEnv"]

_OUTCOMES = np.array(OUTCOMES)
_AUTORESET_MODES = (AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)


class BatchedParallelEnv:
    """``K`` games of :func:`~vformation_env.parallel_env`, both sides batched (see the
    module docstring).

    Parameters
    ----------
    num_envs : int
        ``K >= 1``.
    game : str or GameSpec, default "reach"
        As for :func:`~vformation_env.parallel_env`.
    autoreset_mode : AutoresetMode or str, default ``AutoresetMode.SAME_STEP``
        ``SAME_STEP`` or ``DISABLED`` (or their values ``"SameStep"``, ``"Disabled"``).
    max_cycles : int, optional
        Truncate a game after this many steps since its start (``>= 1``) if it has
        not ended by itself; None: the game's own budget.
    same_action_spaces : bool, default False
        Give the RBG attacker the controller's action space (scores in its first
        ``B`` entries); normalized actions only.
    parallel : bool, default True
        Step the games on all of numba's threads (see
        :class:`~vformation_env.vector_env.FlockVectorEnv` for when not to).
    **config
        ``obs_mode``, ``action_mode``, ``reward``, ``outcome_bonus``, game parameters
        and flock constants, as for :func:`~vformation_env.parallel_env`.

    Attributes
    ----------
    num_envs : int
    possible_agents, agents : list of str
        The agents of the game (every game of the batch has them all, always).
    game_spec : GameSpec
    options : EnvOptions
    state_space : gymnasium.spaces.Box
        The space of one game's state (a row of :meth:`state`).
    np_random : numpy.random.Generator
        The start states' generator.
    render_mode : None
        The batch has no render mode; :meth:`render_game` draws one game's frame.
    """

    metadata = {"name": "vformation_batched_v0", "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        game: str | GameSpec = "reach",
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
        max_cycles: int | None = None,
        same_action_spaces: bool = False,
        parallel: bool = True,
        **config: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.autoreset_mode = _check_autoreset_mode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.max_cycles = check_max_cycles(max_cycles)
        self.game_spec, self.options = build_game(game, **config)
        spec = self.game_spec
        self.num_envs = n = int(num_envs)
        self.n_birds = spec.flock.n_birds
        self._action_spaces = agent_action_spaces(spec, self.options, same_action_spaces)
        self.possible_agents = list(self._action_spaces)
        self.agents: list[str] = []
        self._observation_spaces = {
            a: agent_observation_space(spec, self.options) for a in self.possible_agents
        }
        self.state_space = global_state_space(spec, self.options)
        self._batch = FlockBatch(
            spec, self.options, n, controller_agent=True, attacker_agent=True, parallel=parallel
        )
        self._act_shapes = {a: (n, *s.shape) for a, s in self._action_spaces.items()}
        self._acc_shape = (n, self.n_birds, 2)
        self._displaces = spec.attack_window > 0 and spec.displaced_per_step > 0
        self._cycles = np.zeros(n, dtype=np.int64)
        self._ended = np.zeros(n, dtype=bool)  # DISABLED: ended, not yet reset
        self._started = False
        self._frames = FlockFrames(None, spec)
        self.render_mode = None  # no window: render_game(k) draws a game's frame
        self.np_random, _ = seeding.np_random()

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Space:
        """One game's observation space of ``agent`` (the same object at every call);
        the batch's observations are ``(K, *shape)``."""
        return self._observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        """One game's action space of ``agent`` (the same object at every call); the
        batch's actions are ``(K, *shape)``."""
        return self._action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self._action_spaces:
            raise ValueError(
                f"unknown agent {agent!r}; the agents of game {self.game_spec.name!r} are "
                f"{self.possible_agents}"
            )
        return agent

    # ------------------------------------------------------------------ episodes
    def _start(self, idx: NDArray[np.int64]) -> None:
        """Start the games ``idx`` from fresh start states."""
        pos, vel = draw_start_states(self.game_spec, self.np_random, idx.size)
        self._batch.start(idx, pos, vel)
        self._cycles[idx] = 0
        self._ended[idx] = False
        self._frames.reset(idx)

    def reset(
        self, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Start every game, or the games of ``options["reset_mask"]``.

        Parameters
        ----------
        seed : int, optional
            Seeds the start states' generator (then drawn for all ``K`` games at
            once); None keeps the generator going.
        options : dict, optional
            ``{"reset_mask": bool array (K,)}``: restart only those games (the others
            go on); other keys are ignored.

        Returns
        -------
        observations, infos : dict
            Keyed by agent (see the module docstring).

        Raises
        ------
        ValueError
            A negative or non-integer ``seed``, or a ``reset_mask`` that is not a
            ``(K,)`` bool array (or is given before the first full reset).
        """
        if seed is not None:
            is_int = isinstance(seed, int | np.integer) and not isinstance(seed, bool)
            if not is_int or seed < 0:
                raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
            self.np_random, _ = seeding.np_random(int(seed))
        mask = None if options is None else options.get("reset_mask")
        if mask is None:
            idx = np.arange(self.num_envs)
        else:
            mask = np.asarray(mask)
            if mask.dtype != bool or mask.shape != (self.num_envs,):
                raise ValueError(
                    f"options['reset_mask'] must be a bool array of shape ({self.num_envs},), "
                    f"got {mask.dtype} {mask.shape}"
                )
            if not self._started:
                raise ValueError("options['reset_mask'] needs a first reset() of every game")
            idx = np.flatnonzero(mask)
        self._start(idx)
        self._started = True
        self.agents = list(self.possible_agents)
        phases = batch_phases(self._batch)
        info = self._info(phases)
        return self._observations(phases), {a: dict(info) for a in self.agents}

    # ------------------------------------------------------------------ stepping
    def _actions(self, actions: Any) -> dict[str, NDArray[np.float64]]:
        """The agents' actions as float64 ``(K, ...)`` arrays, checked (nothing changes
        before this returns)."""
        if not isinstance(actions, Mapping):
            raise TypeError(
                f"actions must be a dict {{agent: (K, ...) array}} with the agents "
                f"{self.agents}, got {type(actions).__name__}"
            )
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            raise ValueError(
                f"actions must hold one (K, ...) array per agent {self.agents} and nothing "
                f"else (the agents of game {self.game_spec.name!r}); missing {missing}, "
                f"unknown key(s) {unknown}"
            )
        out = {}
        for agent in self.agents:
            arr = as_action(f"the {agent}'s actions", actions[agent], self._act_shapes[agent])
            if not np.isfinite(arr).all():
                finite = np.isfinite(arr.reshape(self.num_envs, -1)).all(axis=1)
                k = int(np.flatnonzero(~finite)[0])
                raise ValueError(
                    f"the {agent}'s actions contain NaN or infinite values (game {k}); "
                    "actions must be finite (huge finite values are clipped onto the bound)"
                )
            out[agent] = arr
        return out

    def step(self, actions: Mapping[str, Any]):
        """Advance every game by both sides' actions (resetting, in ``SAME_STEP``
        mode, the games that end).

        Parameters
        ----------
        actions : dict
            ``{agent: array (K, *action_space(agent).shape)}`` for every agent.

        Returns
        -------
        observations, rewards, terminations, truncations, infos : dict
            Keyed by agent: ``(K, ...)`` observations, ``(K,)`` float64 rewards,
            ``(K,)`` bool flags, dicts of ``(K,)`` arrays (see the module docstring).

        Raises
        ------
        RuntimeError
            Before the first :meth:`reset`.
        TypeError
            ``actions`` is not a dict.
        ValueError
            A missing or unknown agent, an action of the wrong shape, not real-valued,
            NaN or infinite (nothing is changed then).
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        acts = self._actions(actions)
        b = self._batch
        live = ~self._ended
        removing = b.pending & live
        moving = live & ~removing
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        if moving.any():
            acc = acts[CONTROLLER].reshape(self._acc_shape)
            disp = acts[ATTACKER].reshape(self._acc_shape) if self._displaces else None
            b.advance(acc, disp, None if moving.all() else moving)
            np.copyto(rewards, b.reward, where=moving)
            terminated |= b.terminated & moving
            truncated |= b.truncated & moving
        if removing.any():
            scores = acts[ATTACKER].reshape(self.num_envs, -1)[:, : self.n_birds]
            for k in np.flatnonzero(removing).tolist():  # the removal step, once a game
                rewards[k] = b.remove(k, b.removal_from_scores(k, scores[k]))
                terminated[k] = b.won(k)
        self._cycles[live] += 1
        if self.max_cycles is not None:
            truncated |= live & ~terminated & (self._cycles >= self.max_cycles)
        phases = batch_phases(b)
        obs = self._observations(phases)
        info = self._info(phases)
        done = terminated | truncated
        final_obs = None
        if done.any() and self.autoreset_mode == AutoresetMode.SAME_STEP:
            final_info = {**info}
            for key in info:
                if not key.startswith("_"):
                    final_info["_" + key] = done  # the ended games' last infos
            final_obs = obs
            self._start(np.flatnonzero(done))
            phases = batch_phases(b)
            obs = self._observations(phases)
            info = self._info(phases)
            info["final_info"] = final_info
            info["_final_info"] = done
        elif done.any():  # DISABLED: the ended games wait for reset(reset_mask)
            self._ended |= done
        infos = {}
        for agent in self.agents:
            infos[agent] = dict(info)
            if final_obs is not None:
                infos[agent]["final_obs"] = final_obs[agent]
                infos[agent]["_final_obs"] = done
        signed = {CONTROLLER: rewards, ATTACKER: -rewards}
        return (
            obs,
            {a: signed[a] for a in self.agents},
            {a: terminated.copy() for a in self.agents},
            {a: truncated.copy() for a in self.agents},
            infos,
        )

    # ------------------------------------------------------------------ views
    def _observations(self, phases: NDArray[np.int64]) -> dict[str, Any]:
        """Every agent's observations of every game (fresh arrays)."""
        b = self._batch
        out: dict[str, Any] = {}
        for agent in self.possible_agents:
            side = SIDES.index(agent)
            if b.relative:
                # spoofing: the controller's view is of the offset positions
                out[agent] = side_view(b.rel if agent == "controller" else b.true_rel, side)
            else:
                spoofed = b.spoofs and agent == "controller"
                out[agent] = {
                    "pos": b.pos + b.disp if spoofed else b.pos.copy(),
                    "vel": b.vel.copy(),
                    "alive": b.alive.astype(np.int8),
                    "step": b.t.copy(),
                    "phase": phases.copy(),
                    "side": np.full(self.num_envs, side, dtype=np.int64),
                }
        return out

    def _info(self, phases: NDArray[np.int64]) -> dict[str, Any]:
        """The batched info of the games as they are (fresh arrays, ``_key`` masks)."""
        b = self._batch
        info: dict[str, Any] = b.infos(phases)
        mask = np.ones(self.num_envs, dtype=bool)
        for key in list(info):
            info["_" + key] = mask
        return info

    def state(self) -> NDArray[np.floating]:
        """The global state of every game, ``(K, *state_space.shape)`` (fresh; see
        :mod:`vformation_env.parallel_env`)."""
        b = self._batch
        return global_states(b, batch_phases(b))

    def _check_game(self, k: int) -> int:
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 0 <= k < self.num_envs:
            raise ValueError(f"k must be a game index in [0, {self.num_envs - 1}], got {k!r}")
        if not self._started:
            raise RuntimeError("call reset() first")
        return int(k)

    def flock_state(self, k: int) -> FlockState:
        """The current state of game ``k``'s flock (an immutable copy)."""
        k = self._check_game(k)
        b = self._batch
        return FlockState(b.pos[k], b.vel[k], b.alive[k])

    def full_observation(self, k: int) -> dict[str, Any]:
        """The players' full observation of game ``k`` (what a scripted player acts on,
        without the side), whatever ``obs_mode``."""
        return self._batch.full_observation(self._check_game(k))

    def render_game(self, k: int) -> NDArray[np.uint8]:
        """The frame of game ``k``, ``(480, 640, 3)`` uint8 (as the single env draws it)."""
        return self._frames.frame(self._batch, self._check_game(k))

    def close(self) -> None:
        """Release the renderers' figures, if any was drawn."""
        self._frames.close()


def _check_autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    """``mode`` as an :class:`AutoresetMode`, SAME_STEP or DISABLED.

    Raises
    ------
    ValueError
        Naming ``autoreset_mode`` and the allowed values.
    """
    try:
        checked = AutoresetMode(mode)
    except ValueError:
        checked = None
    if checked not in _AUTORESET_MODES:
        allowed = [m.value for m in _AUTORESET_MODES]
        raise ValueError(
            f"autoreset_mode must be AutoresetMode.SAME_STEP or DISABLED ({allowed}), got {mode!r}"
        )
    return checked
