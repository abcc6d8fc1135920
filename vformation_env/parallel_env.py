"""The V-formation games as a PettingZoo environment: the controller and, where it has a
move, the attacker.

=====================  ==============================================================
Creation               ``vformation_env.parallel_env(game="remove_birds")``,
                       ``vformation_env.env(...)`` (AEC)
Actions                continuous
Parallel API           yes
Agents                 ``["controller", "attacker"]`` in ``random_displacement``,
                       ``ampc_attack``, ``energy``, ``heading``,
                       ``collision`` and ``remove_birds`` with
                       ``removed=None``;
                       ``["controller"]`` alone where the attacker has no move:
                       ``reach``, ``remove_birds`` with named birds (the default
                       ``removed=(2,)``) and a displacement game with
                       ``attack_steps=0`` (``possible_agents`` lists them)
Action shape           controller ``(2 B,)``; attacker ``(2 B,)`` (displacements) or
                       ``(B,)`` (RBG removal scores; ``(2 B,)`` with
                       ``same_action_spaces=True``); ``B = 7``
Action values          ``[-1, 1]`` (``action_mode="raw"``: accelerations ``(B, 2)``,
                       displacements ``(B, 2)`` in ``[-M, M]``)
Observation shape      ``obs_mode="relative"``: ``(5 B + 6,)`` (the relative view and
                       the agent's side); ``"full"``: Dict ``pos (B, 2)``,
                       ``vel (B, 2)``, ``alive (B,)``, ``step``, ``phase``, ``side``
Observation values     relative view in ``[-10, 10]``; full positions and velocities
                       unbounded
State shape            ``(5 B + 4,)``: the relative view (``[-10, 10]``, float32) or,
                       with ``obs_mode="full"``, the world-frame flock (float64)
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
the games and their timing are those of ``docs/model.md``. ``K`` games stepped by one
compiled call, both sides batched, are :mod:`vformation_env.batched_parallel_env`.

Observations
------------
Both agents see the whole game (full information) and are told which side they play.
``obs_mode="relative"`` gives a flat float32 vector for learning: per bird, position
relative to the centroid and velocity, rotated into the mean-heading frame
(positions / 3), the alive flag (removed birds all zeros), then the step fraction
``t / T`` and the one-hot phase (the ``5 B + 4`` entries of
:mod:`vformation_env.spaces`), then the **side**, one-hot: ``(1, 0)`` for the
controller, ``(0, 1)`` for the attacker (:data:`SIDE_ENTRIES` entries). Both agents'
spaces are the same ``Box(-10, 10, (5 B + 6,))``. ``obs_mode="full"`` gives the players'
full observation dict (what scripted players act on): positions, velocities, the mask
of the birds in the flock, the time index, the phase (0: the RBG removal is due, 1:
attack window, 2: no attack) and ``side`` (``Discrete(2)``: 0 controller, 1 attacker;
scripted players ignore the key). A removed bird's entries keep its true (inert)
trajectory and ``alive`` is 0. The default ``obs_mode`` is
:class:`~vformation_env.engine.EnvOptions`'s.

State
-----
``state()`` is the global state of the game, for centralised critics, of
``state_space`` (the same object at every call): what both agents observe without the
side entries. With ``obs_mode="relative"`` it is the relative view, float32
``Box(-10, 10, (5 B + 4,))``; with ``obs_mode="full"`` the world-frame flock, float64
``Box(-inf, inf, (5 B + 4,))``:

===============  ================================================================
entries          meaning
===============  ================================================================
``0 .. 2B-1``    positions ``x_1, y_1, x_2, ...`` (world frame, unbounded)
``2B .. 4B-1``   velocities, the same order (length per step, unbounded)
``4B .. 5B-1``   1 for the birds still in the flock, 0 for removed ones
``5B``           the time index ``t`` (``0 .. T``)
``5B+1 .. 5B+3`` the one-hot phase (removal due, attack window, free)
===============  ================================================================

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

Equal action spaces. SuperSuit's ``pettingzoo_env_to_vec_env_v1`` (one policy, every
agent a slot) needs every agent to have the same spaces. The observation spaces are
always the same, the action spaces too in the displacement games (normalized mode);
in RBG with the attacker choosing, ``same_action_spaces=True`` gives the attacker the
controller's ``Box(-1, 1, (2 B,))`` and reads its scores from the first ``B`` entries
(the rest is ignored), which is what ``supersuit.pad_action_space_v0`` does with the
``(B,)`` scores padded by zeros. It needs ``action_mode="normalized"``.

Rewards
-------
Zero-sum: the controller receives the engine's reward
(:class:`~vformation_env.engine.FlockBatch`: the decrease of the cost per step, plus
``outcome_bonus`` when it wins and minus it when its budget is spent), the attacker
receives the negative.

The game ends (both agents terminated) when the controller wins, ``J < phi`` at a
counted step (``t >= 0``; ``t >= 20`` in the displacement games), and is truncated
when the budget is spent (``t = m = 40``, or ``t = 20 + 20``). The energy game
(``"energy"``, ``docs/games.md``) is decided at its budget instead: every game is
truncated at ``t = 20 + 20``, with the outcome bonus of its verdict (won iff the flock
stayed within its out-of-V and energy budgets). The heading game (``"heading"``) ends
like RDG, and also (both agents terminated, the attacker's win) at the first step
whose heading is more than ``theta_max`` degrees from the start's; the collision game
(``"collision"``) likewise at the first state with two birds closer than ``d_danger``.
In its spoofing channel the controller observes the offset positions and the attacker
the true ones (``docs/games.md``). A start state that is
already a V ends at the first step, which applies no action. ``max_cycles`` (PettingZoo's
step budget, default None: the game's own budget) truncates the game after
``max_cycles`` calls to ``step`` (the RBG removal step counts as one) if it has not
ended by then: that step's reward has no outcome bonus and ``info["outcome"]`` stays
``"running"`` (the game was cut, not decided). ``infos``: ``t``, ``J``, ``vm``,
``cv``, ``ub``, ``collisions`` (this step), ``total_collisions``, ``outcome``
(``"running"``, ``"controller"``, ``"attacker"``), ``convergence_step`` (-1 until
won) and ``phase``.

Arguments
---------
.. code-block:: python

    parallel_env(game="reach", render_mode=None, max_cycles=None,
                 same_action_spaces=False,
                 obs_mode=..., action_mode="normalized", outcome_bonus=1.0,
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
frame: without a render mode nothing is drawn. ``render`` also takes the mode as an
optional argument, as RLlib's ``ParallelPettingZooEnv.render()`` passes it
(``par_env.render(self.render_mode)``, usually None): None or the env's own mode
render as above, ``"rgb_array"`` returns a frame whatever the env's mode.

Version History
---------------
* v0: initial version (with the side entries, ``state()``, ``max_cycles``,
  ``same_action_spaces`` and ``render(mode)``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from vformation_env.engine import (
    FIRST,
    EnvOptions,
    FlockBatch,
    as_action,
    build_game,
    child_seed,
    draw_start_states,
)
from vformation_env.games import GameSpec
from vformation_env.gym_envs import FlockFrames, check_render_mode
from vformation_env.players import PHASE_ATTACK, PHASE_FREE, PHASE_REMOVE
from vformation_env.rendering import RENDER_FPS, RENDER_MODES, FlockRenderer
from vformation_env.spaces import (
    OBS_CLIP,
    attacker_action_space,
    controller_action_space,
    full_observation_space,
    relative_observation_size,
)
from vformation_env.state import FlockState

__all__ = [
    "ATTACKER",
    "CONTROLLER",
    "SIDE_ENTRIES",
    "VFormationParallelEnv",
    "env",
    "parallel_env",
]

CONTROLLER = "controller"
ATTACKER = "attacker"
#: The sides, in the order of the one-hot side entries (and of ``obs["side"]``).
SIDES = (CONTROLLER, ATTACKER)
#: Entries of the side at the end of the relative observation.
SIDE_ENTRIES = len(SIDES)


# ------------------------------------------------------------------ shared with the
# batched env (vformation_env.batched_parallel_env): spaces, state, options
def check_max_cycles(max_cycles: Any) -> int | None:
    """``max_cycles`` if it is None or an int ``>= 1``.

    Raises
    ------
    ValueError
        Naming ``max_cycles`` and the allowed values.
    """
    if max_cycles is None:
        return None
    if isinstance(max_cycles, bool) or not isinstance(max_cycles, int | np.integer):
        raise ValueError(f"max_cycles must be None or an integer >= 1, got {max_cycles!r}")
    if max_cycles < 1:
        raise ValueError(f"max_cycles must be None or an integer >= 1, got {max_cycles}")
    return int(max_cycles)


def agent_observation_space(spec: GameSpec, options: EnvOptions) -> spaces.Space:
    """One agent's observation space: the view of ``options.obs_mode`` with the side
    (a new object; see the module docstring)."""
    n_birds = spec.flock.n_birds
    if options.obs_mode == "full":
        space = full_observation_space(n_birds, spec.max_steps)
        return spaces.Dict({**space.spaces, "side": spaces.Discrete(SIDE_ENTRIES)})
    size = relative_observation_size(n_birds) + SIDE_ENTRIES
    return spaces.Box(-OBS_CLIP, OBS_CLIP, (size,), dtype=np.float32)


def global_state_space(spec: GameSpec, options: EnvOptions) -> spaces.Box:
    """The space of ``state()`` (a new object; see the module docstring)."""
    size = relative_observation_size(spec.flock.n_birds)
    if options.obs_mode == "full":
        return spaces.Box(-np.inf, np.inf, (size,), dtype=np.float64)
    return spaces.Box(-OBS_CLIP, OBS_CLIP, (size,), dtype=np.float32)


def agent_action_spaces(
    spec: GameSpec, options: EnvOptions, same_action_spaces: bool
) -> dict[str, spaces.Box]:
    """The agents' action spaces (new objects), the attacker's only where it has a move.

    Raises
    ------
    ValueError
        ``same_action_spaces`` is not a bool, or True with ``action_mode="raw"``.
    """
    if not isinstance(same_action_spaces, bool | np.bool_):
        raise ValueError(f"same_action_spaces must be a bool, got {same_action_spaces!r}")
    n_birds = spec.flock.n_birds
    out = {CONTROLLER: controller_action_space(n_birds, options.action_mode)}
    attacker = attacker_action_space(spec, options.action_mode)
    if attacker is None:
        return out
    if same_action_spaces:
        if options.action_mode != "normalized":
            raise ValueError(
                "same_action_spaces=True needs action_mode='normalized' (the raw "
                f"controller and attacker actions have different units), got "
                f"action_mode={options.action_mode!r}"
            )
        attacker = controller_action_space(n_birds, options.action_mode)
    out[ATTACKER] = attacker
    return out


def batch_phases(batch: FlockBatch) -> NDArray[np.int64]:
    """The phase of every flock of ``batch``, ``(K,)`` (``PHASE_REMOVE`` ...)."""
    phases = np.where(batch.t < batch.spec.attack_window, PHASE_ATTACK, PHASE_FREE)
    phases[batch.pending] = PHASE_REMOVE
    return phases


def global_states(batch: FlockBatch, phases: NDArray[np.int64]) -> NDArray[np.floating]:
    """``state()`` of every flock of ``batch``, ``(K, 5 B + 4)`` (fresh; see the module
    docstring): a copy of the relative views, or the world-frame flocks."""
    if batch.relative:
        return batch.true_rel.copy()  # the true state (not a spoofed controller's view)
    n_flocks = batch.n_flocks
    out = np.empty((n_flocks, relative_observation_size(batch.n_birds)))
    two_b = 2 * batch.n_birds
    out[:, :two_b] = batch.pos.reshape(n_flocks, -1)
    out[:, two_b : 2 * two_b] = batch.vel.reshape(n_flocks, -1)
    out[:, 2 * two_b : -4] = batch.alive
    out[:, -4] = batch.t
    out[:, -3:] = phases[:, None] == np.arange(3)
    return out


def side_view(view: NDArray[np.float32], side: int) -> NDArray[np.float32]:
    """Relative views ``(..., 5 B + 4)`` with the one-hot ``side`` appended (a new
    array ``(..., 5 B + 6)``)."""
    out = np.zeros((*view.shape[:-1], view.shape[-1] + SIDE_ENTRIES), dtype=np.float32)
    out[..., :-SIDE_ENTRIES] = view
    out[..., view.shape[-1] + side] = 1.0
    return out


class VFormationParallelEnv(ParallelEnv):
    """A V-formation game, controller against attacker (see the module docstring; the
    attacker is an agent only where it has a move: :attr:`possible_agents`).

    Parameters
    ----------
    game : str or GameSpec, default "reach"
    render_mode : {None, "rgb_array", "human"}
    max_cycles : int, optional
        Truncate the game after this many steps (``>= 1``) if it has not ended by
        itself; None: the game's own budget.
    same_action_spaces : bool, default False
        Give the RBG attacker the controller's action space (scores in its first
        ``B`` entries), for SuperSuit; normalized actions only.
    **config
        ``obs_mode``, ``action_mode``, ``outcome_bonus``, game parameters and flock
        constants (see :func:`vformation_env.engine.build_game`).

    Attributes
    ----------
    state_space : gymnasium.spaces.Box
        The space of :meth:`state`.
    max_cycles : int or None
    """

    metadata = {
        "name": "vformation_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        game: str | GameSpec = "reach",
        *,
        render_mode: str | None = None,
        max_cycles: int | None = None,
        same_action_spaces: bool = False,
        **config: Any,
    ) -> None:
        self.render_mode = check_render_mode(render_mode)
        self.max_cycles = check_max_cycles(max_cycles)
        self.game_spec, self.options = build_game(game, **config)
        spec = self.game_spec
        n_birds = spec.flock.n_birds
        self.n_birds = n_birds
        self.action_spaces = agent_action_spaces(spec, self.options, same_action_spaces)
        self.same_action_spaces = bool(same_action_spaces)
        self.possible_agents = list(self.action_spaces)
        self.agents: list[str] = []
        self.observation_spaces = {
            a: agent_observation_space(spec, self.options) for a in self.possible_agents
        }
        self.state_space = global_state_space(spec, self.options)
        self._batch = FlockBatch(spec, self.options, 1, controller_agent=True, attacker_agent=True)
        self._acc_shape = (1, n_birds, 2)
        self._displaces = spec.attack_window > 0 and spec.displaced_per_step > 0
        self._seeds: np.random.SeedSequence | None = None
        self._episode = 0
        self._cycles = 0
        self.np_random = np.random.default_rng()
        self._frames = FlockFrames(render_mode, spec)

    def observation_space(self, agent: str) -> spaces.Space:
        """The observation space of ``agent`` (the same object at every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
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
        self._cycles = 0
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
            scores = move.reshape(-1)[: self.n_birds]  # same_action_spaces: the first B
            reward = b.remove(0, b.removal_from_scores(0, scores))
            terminated, truncated = b.won(0), False
        else:
            disp = None
            if self._displaces:
                disp = move.reshape(self._acc_shape)
            elif move is not None and not np.all(np.isfinite(move)):
                raise ValueError("the attacker's action contains NaN or infinite values")
            b.advance(acc, disp)
            reward, terminated, truncated = b.step_result(0)
        self._cycles += 1
        if self.max_cycles is not None and self._cycles >= self.max_cycles:
            truncated = truncated or not terminated  # cut: no outcome bonus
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
        """Observations (with the side) and infos of ``agents`` (fresh objects for each)."""
        observations, infos = {}, {}
        for agent in agents:
            # a spoofed controller is shown offset positions; the attacker sees the truth
            obs, infos[agent] = self._batch.observe(0, seen=agent == "controller")
            side = SIDES.index(agent)
            if isinstance(obs, dict):
                obs["side"] = side
            else:
                obs = side_view(obs, side)
            observations[agent] = obs
        return observations, infos

    def state(self) -> NDArray[np.floating]:
        """The global state, an array of :attr:`state_space` (a fresh copy; see the
        module docstring)."""
        b = self._batch
        return global_states(b, batch_phases(b))[0]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Draw the current state (see the module docstring).

        Parameters
        ----------
        mode : {None, "rgb_array", "human"}, optional
            None (what RLlib's wrapper passes for an env built without a mode) or
            :attr:`render_mode`: the env's own mode, an ``(H, W, 3)`` uint8 frame with
            ``"rgb_array"``, None with ``"human"`` (shown in a window) or without a
            render mode (with a warning). ``"rgb_array"``: a frame whatever the
            env's mode.

        Raises
        ------
        ValueError
            ``mode`` is not one of those, or is ``"human"`` for an env built without
            ``render_mode="human"`` (the window is the env's).
        """
        if mode is None or mode == self.render_mode:
            return self._frames.render(self._batch, 0)
        if mode == "rgb_array":
            return self._frames.frame(self._batch, 0)
        raise ValueError(
            f"render(mode) takes None, 'rgb_array' or the env's render_mode "
            f"{self.render_mode!r}; got {mode!r} (a 'human' window needs "
            "render_mode='human' at construction)"
        )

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
        """The players' full observation of the current state, whatever ``obs_mode``
        (without the side)."""
        return self._batch.full_observation(0)


def parallel_env(game: str | GameSpec = "reach", **kwargs: Any) -> VFormationParallelEnv:
    """The game as a PettingZoo :class:`~pettingzoo.ParallelEnv` (agents: ``"controller"``,
    and ``"attacker"`` where it has a move; see the module docstring).

    Parameters
    ----------
    game : str or GameSpec, default "reach"
    **kwargs
        ``render_mode``, ``max_cycles``, ``same_action_spaces``, ``obs_mode``,
        ``action_mode``, ``outcome_bonus``, game parameters and flock constants (see
        the module docstring).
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
    it was, with the same agent to act. ``state()`` and ``state_space`` are the
    parallel env's; ``max_cycles`` counts cycles (every live agent acting once)."""
    return OrderEnforcingWrapper(_TurnCheckedAEC(parallel_env(game, **kwargs)))
