"""The V-formation games as a PettingZoo environment: the controller and, where it has a
move, the attacker.

=====================  ==============================================================
Creation               ``vformation_env.parallel_env(game="remove_birds")``,
                       ``vformation_env.env(...)`` (AEC)
Actions                continuous
Parallel API           yes
Agents                 ``["controller", "attacker"]`` in ``random_displacement``,
                       ``ampc_attack`` and ``remove_birds`` with ``removed=None``;
                       ``["controller"]`` alone where the attacker has no move:
                       ``reach``, ``remove_birds`` with named birds (the default
                       ``removed=(2,)``) and a displacement game with
                       ``attack_steps=0`` (``possible_agents`` lists them)
Action shape           controller ``(2 B,)``; attacker ``(2 B,)`` (displacements) or
                       ``(B,)`` (RBG removal scores); ``B = 7``
Action values          ``[-1, 1]`` (``action_mode="raw"``: accelerations ``(B, 2)``,
                       displacements ``(B, 2)`` in ``[-M, M]``)
Observation shape      Dict ``pos (B, 2)``, ``vel (B, 2)``, ``alive (B,)``, ``step``,
                       ``phase``; ``obs_mode="relative"``: ``(5 B + 4,)``
Observation values     positions and velocities unbounded; relative view in
                       ``[-10, 10]``
State shape            not provided (the game is of full information: the
                       observation is the state)
=====================  ==============================================================

A controller steers a flock of ``B`` birds into a V-formation (``J < phi``); an
attacker tries to stop it, by removing ``R`` birds at the start (``"remove_birds"``,
RBG, with ``removed=None``: the attacker agent chooses them) or by displacing ``R``
birds by up to ``M`` at each step of an attack window of 20 steps
(``"random_displacement"`` and ``"ampc_attack"``: the env does not care who attacks,
an RL agent or a scripted player driving the ``"attacker"`` agent). In ``"reach"``
the flock starts as a random flock and there is no attacker; in ``"remove_birds"``
with named birds (``removed=(2,)``, the default) the removal is part of the game
and applied at ``reset``: both have the ``"controller"`` agent alone. The model,
the games and their timing are those of ``docs/model.md``.

Observations
------------
Every agent receives the same observation (full information). ``obs_mode="full"``
(default) gives the players' full observation dict (what scripted players act on):
positions, velocities, the mask of the birds in the flock, the time index and the
phase (0: the RBG removal is due, 1: attack window, 2: no attack). A removed bird's
entries keep its true (inert) trajectory and ``alive`` is 0. ``obs_mode="relative"``
gives a flat float32 vector for learning: per bird, position relative to the centroid
and velocity, rotated into the mean-heading frame (positions / 3), the alive flag
(removed birds all zeros), then the step fraction ``t / T`` and the one-hot phase. The
formulas are in :mod:`vformation_env.spaces`.

Actions
-------
The live agents act simultaneously at every step. The controller's action (normalized)
gives each bird the acceleration ``rho * ||v_i|| * u_i``, scaled back onto the control
bound. The attacker's displacement action gives ``d_i = M * u_i``, projected onto the
``R`` birds with the largest displacements and magnitude ``M``; it is ignored outside
the attack window ``t < 20``. In RBG the attacker's action at the first step is a
score per bird and removes the ``R`` highest-scored birds: that step is the removal
only (the controller's action is ignored, ``t`` stays 0, as in
:class:`~vformation_env.games.Game`); the attacker's later actions are ignored. With
the relative view, actions are read in its heading frame. ``step`` takes a dict
``{agent: action}`` holding exactly the live agents (another type raises
:class:`TypeError`; a missing or an unknown key :class:`ValueError`). Finite values
of any size are valid (a huge request is scaled onto the bound, without overflow);
NaN, infinite values, None and a wrong shape raise :class:`ValueError`, even for an
action that is then ignored. The AEC form checks each action at its own turn: an
invalid one is refused before it is stored, and the same agent may act again.

Rewards
-------
Zero-sum. The controller receives the decrease of the cost, ``J(s_t) - J(s_{t+1})``
(for the removal step, ``J`` before minus ``J`` after), plus ``outcome_bonus``
(default 1) when it wins and minus it when its budget is spent; the attacker receives
the negative.

The game ends (both agents terminated) when the controller wins, ``J < phi`` at a
counted step (``t >= 0``; ``t >= 20`` in the displacement games), and is truncated
when the budget is spent (``t = m = 40``, or ``t = 20 + 20``). A start state that is
already a V ends at the first step, which applies no action. ``infos``: ``t``, ``J``,
``vm``, ``cv``, ``ub``, ``collisions`` (this step), ``total_collisions``, ``outcome``
(``"running"``, ``"controller"``, ``"attacker"``), ``convergence_step`` (-1 until
won) and ``phase``.

Arguments
---------
.. code-block:: python

    parallel_env(game="reach", render_mode=None, obs_mode="full",
                 action_mode="normalized", outcome_bonus=1.0,
                 # the game's parameters, paper's defaults, e.g.
                 m=40,                                    # reach, remove_birds
                 removed=(2,), n_remove=None,             # remove_birds
                 M=0.5, R=1, attack_steps=20, recovery_steps=20,  # displacement games
                 start=...,                               # "ideal_v" / "random_flock"
                 # flock constants (FlockConfig), e.g.
                 n_birds=7, phi=1e-3, rho=1.0, v_max=None, d_min=1.0)

``game`` may also be a ready :class:`~vformation_env.games.GameSpec`.

Rendering
---------
``render_mode="rgb_array"``: ``render()`` returns a ``(480, 640, 3)`` uint8 frame of
the current state: the birds (removed ones faded), the attacker's displacements of the
last step as orange arrows, and a heads-up line with ``t``, ``J`` and its parts.
``render_mode="human"``: every ``reset`` and ``step`` shows that frame in a matplotlib
window (without a display: one warning, nothing shown), and ``render()`` returns None.
The renderer (:class:`~vformation_env.rendering.FlockRenderer`) is built on the first
frame: without a render mode nothing is drawn.

Version History
---------------
* v0: initial version.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from vformation_env.engine import (
    FIRST,
    FlockBatch,
    as_action,
    build_game,
    child_seed,
    draw_start_states,
)
from vformation_env.games import GameSpec
from vformation_env.gym_envs import FlockFrames, check_render_mode
from vformation_env.rendering import RENDER_FPS, RENDER_MODES, FlockRenderer
from vformation_env.spaces import (
    attacker_action_space,
    controller_action_space,
    full_observation_space,
    relative_observation_space,
)
from vformation_env.state import FlockState

__all__ = ["VFormationParallelEnv", "env", "parallel_env"]

CONTROLLER = "controller"
ATTACKER = "attacker"


class VFormationParallelEnv(ParallelEnv):
    """A V-formation game, controller against attacker (see the module docstring; the
    attacker is an agent only where it has a move: :attr:`possible_agents`).

    Parameters
    ----------
    game : str or GameSpec, default "reach"
    render_mode : {None, "rgb_array", "human"}
    **config
        ``obs_mode``, ``action_mode``, ``outcome_bonus``, game parameters and flock
        constants (see :func:`vformation_env.engine.build_game`).
    """

    metadata = {
        "name": "vformation_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(
        self, game: str | GameSpec = "reach", *, render_mode: str | None = None, **config: Any
    ) -> None:
        self.render_mode = check_render_mode(render_mode)
        self.game_spec, self.options = build_game(game, **config)
        spec = self.game_spec
        n_birds = spec.flock.n_birds
        self.n_birds = n_birds
        attacker_space = attacker_action_space(spec, self.options.action_mode)
        self.possible_agents = [CONTROLLER] + ([ATTACKER] if attacker_space is not None else [])
        self.agents: list[str] = []
        self.observation_spaces = {a: self._make_obs_space() for a in self.possible_agents}
        self.action_spaces = {
            CONTROLLER: controller_action_space(n_birds, self.options.action_mode)
        }
        if attacker_space is not None:
            self.action_spaces[ATTACKER] = attacker_space
        self._batch = FlockBatch(spec, self.options, 1, controller_agent=True, attacker_agent=True)
        self._acc_shape = (1, n_birds, 2)
        self._displaces = spec.attack_window > 0 and spec.displaced_per_step > 0
        self._seeds: np.random.SeedSequence | None = None
        self._episode = 0
        self.np_random = np.random.default_rng()
        self._frames = FlockFrames(render_mode, spec)

    def _make_obs_space(self):
        if self.options.obs_mode == "full":
            return full_observation_space(self.n_birds, self.game_spec.max_steps)
        return relative_observation_space(self.n_birds)

    def observation_space(self, agent: str):
        """The observation space of ``agent`` (the same object at every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str):
        """The action space of ``agent`` (the same object at every call)."""
        return self.action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Start a game.

        Parameters
        ----------
        seed : int, optional
            Seeds this episode and the ones after it (with ``seed=None``); the start
            state with seed ``s`` is the one of ``play_match(spec, ..., seed=s)``.
        options : dict, optional
            ``{"state": FlockState}`` starts from that state (a named RBG removal is
            applied to it); other keys are ignored.
        """
        if seed is not None:
            is_int = isinstance(seed, int | np.integer) and not isinstance(seed, bool)
            if not is_int or seed < 0:
                error = ValueError if is_int else TypeError
                raise error(f"seed must be a non-negative int or None, got {seed!r}")
        if seed is not None or self._seeds is None:
            self._seeds = np.random.SeedSequence(seed)
            self._episode = 0
        # the start-state stream of match_seeds for the episode e after the seed
        self.np_random = np.random.default_rng(child_seed(self._seeds, 3 * self._episode))
        self._episode += 1
        state = (options or {}).get("state")
        if state is None:
            pos, vel = draw_start_states(self.game_spec, self.np_random, 1, exact=True)
            self._batch.start(FIRST, pos, vel)
        else:
            self._batch.start_from(state)
        self.agents = list(self.possible_agents)
        self._frames.reset()
        if self.render_mode == "human":
            self.render()
        return self._observe(self.agents)

    def step(self, actions: dict[str, Any]):
        """Advance the game by the agents' simultaneous actions.

        Parameters
        ----------
        actions : dict
            One action per live agent (see the module docstring).

        Returns
        -------
        observations, rewards, terminations, truncations, infos : dict
            Keyed by agent.
        """
        if not self.agents:
            raise RuntimeError("the game is over (or was never started): call reset()")
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise TypeError(
                f"actions must be a dict {{agent: action}} with one action per live agent "
                f"{self.agents}, got {type(actions).__name__}"
            )
        missing = [a for a in self.agents if a not in actions]
        if missing or len(actions) > len(self.agents):
            unknown = [a for a in actions if a not in self.agents]
            raise ValueError(
                f"actions must hold one action per live agent {self.agents} and nothing "
                f"else (the agents of game {self.game_spec.name!r}); missing {missing}, "
                f"unknown key(s) {unknown}"
            )
        b = self._batch
        acc = as_action(
            "the controller's action", actions[CONTROLLER], self.action_spaces[CONTROLLER].shape
        ).reshape(self._acc_shape)
        move = None
        if ATTACKER in self.agents:
            move = as_action(
                "the attacker's action", actions[ATTACKER], self.action_spaces[ATTACKER].shape
            )
        if b.pending[0]:
            for agent, arr in ((CONTROLLER, acc), (ATTACKER, move)):
                if not np.all(np.isfinite(arr)):
                    raise ValueError(f"the {agent}'s action contains NaN or infinite values")
            reward = b.remove(0, b.removal_from_scores(0, move))
            terminated, truncated = b.won(0), False
        else:
            disp = None
            if self._displaces:
                disp = move.reshape(self._acc_shape)
            elif move is not None and not np.all(np.isfinite(move)):
                raise ValueError("the attacker's action contains NaN or infinite values")
            b.advance(acc, disp)
            reward, terminated, truncated = b.step_result(0)
        agents = self.agents
        rewards = {CONTROLLER: reward, ATTACKER: -reward}
        observations, infos = self._observe(agents)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        rewards = {a: rewards[a] for a in agents}
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def check_action(self, agent: str, action: Any) -> np.ndarray:
        """``action`` of ``agent`` as the float64 array :meth:`step` reads, checked.

        What :meth:`step` checks of one agent's action, on its own: the AEC form
        (:func:`env`) calls it at the agent's turn, so that an invalid action is
        refused before it is stored.

        Raises
        ------
        ValueError
            ``agent`` is not an agent of this game, or ``action`` is None, not
            real-valued, not of the shape of ``action_space(agent)``, or holds NaN or
            infinite values.
        """
        space = self.action_spaces.get(agent)
        if space is None:
            raise ValueError(
                f"unknown agent {agent!r}; the agents of game {self.game_spec.name!r} are "
                f"{self.possible_agents}"
            )
        arr = as_action(f"the {agent}'s action", action, space.shape)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"the {agent}'s action contains NaN or infinite values")
        return arr

    def _observe(self, agents: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
        """Observations and infos of ``agents`` (fresh objects for each)."""
        observations, infos = {}, {}
        for agent in agents:
            observations[agent], infos[agent] = self._batch.observe(0)
        return observations, infos

    def render(self) -> np.ndarray | None:
        """Draw the current state: an ``(H, W, 3)`` uint8 frame with
        ``render_mode="rgb_array"``; None with ``"human"`` (shown in a window) or
        without a render mode (with a warning). See the module docstring."""
        return self._frames.render(self._batch, 0)

    def close(self) -> None:
        """Close the window of ``render_mode="human"``, if one is open."""
        self._frames.close()

    @property
    def renderer(self) -> FlockRenderer | None:
        """The :class:`~vformation_env.rendering.FlockRenderer` of :meth:`render`, built
        on the first frame (None before; always None without a render mode)."""
        return self._frames.renderer(0)

    @property
    def flock_state(self) -> FlockState:
        """The current state of the flock (an immutable copy)."""
        b = self._batch
        return FlockState(b.pos[0], b.vel[0], b.alive[0])

    @property
    def full_observation(self) -> dict[str, Any]:
        """The players' full observation of the current state, whatever ``obs_mode``."""
        return self._batch.full_observation(0)


def parallel_env(game: str | GameSpec = "reach", **kwargs: Any) -> VFormationParallelEnv:
    """The game as a PettingZoo :class:`~pettingzoo.ParallelEnv` (agents: ``"controller"``,
    and ``"attacker"`` where it has a move; see the module docstring).

    Parameters
    ----------
    game : str or GameSpec, default "reach"
    **kwargs
        ``render_mode``, ``obs_mode``, ``action_mode``, ``outcome_bonus``, game
        parameters and flock constants (see the module docstring).
    """
    return VFormationParallelEnv(game, **kwargs)


class _TurnCheckedAEC(parallel_to_aec_wrapper):
    """PettingZoo's ``parallel_to_aec_wrapper`` that checks each action at its own turn.

    The plain wrapper stores an action and hands all of them to the parallel
    :meth:`~VFormationParallelEnv.step` at the last agent's turn: an invalid
    controller action would be refused only at the attacker's turn, and every later
    step would fail until ``reset()``. Here an invalid action raises at its own turn
    and is not stored: the state is unchanged and the same agent may act again. A
    finished agent must be stepped with ``None`` (PettingZoo's dead step).
    """

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            if action is not None:
                raise ValueError(
                    f"agent {agent!r} is done (terminated or truncated): step it with "
                    f"None, got {type(action).__name__}"
                )
        else:
            self.env.check_action(agent, action)
        super().step(action)


def env(game: str | GameSpec = "reach", **kwargs: Any) -> AECEnv:
    """The game as a PettingZoo AEC environment (:func:`parallel_env` converted as
    ``parallel_to_aec`` does): the agents act in turn, the game advances once all live
    agents have acted. Each action is checked at its own turn (shape, real values,
    finite): an invalid one raises :class:`ValueError` and leaves the environment as
    it was, with the same agent to act."""
    return OrderEnforcingWrapper(_TurnCheckedAEC(parallel_env(game, **kwargs)))
