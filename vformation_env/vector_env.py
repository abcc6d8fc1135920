"""A Gymnasium vector environment of the controller's side: ``K`` flocks in one call.

:class:`FlockVectorEnv` advances ``K`` independent games with one compiled call (the
step of :class:`~vformation_env.engine.FlockBatch`, on all of numba's threads), so
that ``gymnasium.make_vec("vformation/Reach-v0", num_envs=1024)`` costs about a
microsecond per flock and step. Spaces, rewards, the episode end and ``info`` are
those of :class:`~vformation_env.gym_envs.ControllerEnv` with the same options.

Opponents. A scripted player per flock would put a Python loop on the hot path, so
the vector environment plays only games whose attacker it can batch itself:

* ``"reach"``: no attacker;
* ``"remove_birds"``: named birds (``removed=(2,)``, the default), or with
  ``removed=None`` ``R`` birds drawn uniformly at random in each flock at ``t = 0``;
* ``"random_displacement"``: the RDG attacker (``docs/model.md``, "The games"), batched: at
  each step of the attack window ``R`` birds drawn at random in each flock, each
  displaced by a magnitude ``~U[0, M]`` at an angle ``~U[0, 2 pi]``;
* ``"energy"`` and ``"heading"``: the same batched random attacker (``docs/games.md``);
* ``"collision"``: in the spoofing channel the same draw, as offsets of what the
  controller observes; in the bird channel the adversarial bird's acceleration drawn
  with magnitude ``~U[0, rho ||v||]`` at an angle ``~U[0, 2 pi]`` (``docs/games.md``).

``"ampc_attack"`` needs a planning attacker per flock: use
``gymnasium.make_vec(id, num_envs, vectorization_mode="sync")`` (one
:class:`~vformation_env.gym_envs.ControllerEnv` per flock) for it, or for any
attacker given by name. The built-in attackers draw from the vector environment's
generator, so a flock's episodes are reproducible from the seed of ``reset`` (for a
given ``num_envs``), but not the same as the single environment's with a scripted
``"random"`` attacker.

Autoreset (``autoreset_mode=``, reflected in the instance's
``metadata["autoreset_mode"]``; see https://farama.org/Vector-Autoreset-Mode):

* ``AutoresetMode.NEXT_STEP`` (the default, as for Gymnasium's own vector
  environments and ``gymnasium.make_vec``): after a flock's episode ends, the next
  ``step`` resets it and ignores its action; that step returns the first observation
  of the new episode, reward 0 and both flags False.
* ``AutoresetMode.SAME_STEP`` (what Stable-Baselines3 and most training loops
  expect; ``gymnasium.make_vec(id, num_envs=K, autoreset_mode=AutoresetMode.SAME_STEP)``):
  a flock whose episode ends in a ``step`` is reset inside that step. The step returns
  its reward and flags, the *new* episode's first observation and info, and, as
  Gymnasium's ``SyncVectorEnv(..., autoreset_mode=SAME_STEP)`` does,
  ``info["final_obs"]`` (an object array of ``K`` entries: the last observation of
  each flock that finished, None elsewhere) and ``info["final_info"]`` (the batched
  info of the finished episodes' last step), with the masks ``info["_final_obs"]``
  and ``info["_final_info"]`` (True for the flocks that finished).

Rendering: as Gymnasium's own vector environments (``SyncVectorEnv``,
``CartPoleVectorEnv``), ``render_mode="rgb_array"`` makes ``render()`` return one
frame per flock, a tuple of ``K`` arrays ``(480, 640, 3)`` uint8 (the frames of
:class:`~vformation_env.gym_envs.ControllerEnv`). A frame takes about 20-25 ms to
draw, so for a large batch draw the flocks you watch with :meth:`FlockVectorEnv.render_flock`.
``render_mode="human"`` shows flock 0 in one window after every ``reset`` and
``step`` (one window per flock, as ``SyncVectorEnv`` would open, is no use for
hundreds of flocks), and ``render()`` returns None. Each flock drawn gets its own
renderer, built on its first frame: without a render mode nothing is drawn.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from vformation_env.engine import OUTCOMES, FlockBatch, as_action, build_game, draw_start_states
from vformation_env.games import GameSpec
from vformation_env.gym_envs import FlockFrames, check_render_mode
from vformation_env.rendering import RENDER_FPS, RENDER_MODES
from vformation_env.spaces import (
    controller_action_space,
    full_observation_space,
    relative_observation_space,
)
from vformation_env.state import FlockState

__all__ = [
    "AUTORESET_MODES",
    "FlockVectorEnv",
    "make_random_displacement_vector_env",
    "make_reach_vector_env",
    "make_remove_birds_vector_env",
]

SUPPORTED_GAMES = (
    "reach",
    "remove_birds",
    "random_displacement",
    "energy",
    "heading",
    "collision",
)
#: The autoreset modes :class:`FlockVectorEnv` offers.
AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
_OUTCOMES = np.array(OUTCOMES)


def _check_autoreset_mode(mode: Any) -> AutoresetMode:
    """``mode`` as an :class:`AutoresetMode` of :data:`AUTORESET_MODES` (or ValueError)."""
    allowed = [m.value for m in AUTORESET_MODES]
    if isinstance(mode, str):
        try:
            mode = AutoresetMode(mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {allowed} (or an AutoresetMode), got {mode!r}"
            ) from None
    if mode not in AUTORESET_MODES:
        raise ValueError(
            f"autoreset_mode must be AutoresetMode.NEXT_STEP or SAME_STEP ({allowed}), got {mode!r}"
        )
    return mode


class FlockVectorEnv(VectorEnv):
    """``K`` games of the controller's side, stepped together (see the module docstring).

    Parameters
    ----------
    num_envs : int
        ``K >= 1``.
    game : str or GameSpec, default "reach"
        ``"reach"``, ``"remove_birds"``, ``"random_displacement"``, ``"energy"`` or
        ``"heading"``.
    render_mode : {None, "rgb_array", "human"}
        See the module docstring: ``render()`` returns a tuple of ``K`` frames
        (``"rgb_array"``), or shows flock 0 (``"human"``).
    autoreset_mode : AutoresetMode or str, default AutoresetMode.NEXT_STEP
        ``NEXT_STEP`` or ``SAME_STEP`` (or their values ``"NextStep"``, ``"SameStep"``):
        see the module docstring.
    parallel : bool, default True
        Step the flocks on all of numba's threads (``numba.set_num_threads`` sets
        how many). On a machine whose cores are already busy (other processes, a
        learner's own threads) the threads wait on each other: with numba's OpenMP
        layer one step was measured 5 times slower than ``parallel=False`` on 2
        loaded cores; use ``parallel=False`` there, or ``OMP_WAIT_POLICY=passive``.
    **config
        ``obs_mode``, ``action_mode``, ``outcome_bonus``, game parameters and flock
        constants, as for :class:`~vformation_env.gym_envs.ControllerEnv`.

    Notes
    -----
    Observations are batched along a first axis: ``(K, 5 B + 4)`` in the relative
    mode, a dict of ``(K, ...)`` arrays in the full mode. ``info`` holds ``(K,)``
    arrays ``t``, ``J``, ``vm``, ``cv``, ``ub``, ``collisions``,
    ``total_collisions``, ``convergence_step``, ``phase`` and ``outcome``, each with
    its ``_key`` mask (all True); in ``SAME_STEP`` mode also ``final_obs`` and
    ``final_info`` where flocks finished.
    """

    metadata = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
    }

    def __init__(
        self,
        num_envs: int,
        game: str | GameSpec = "reach",
        *,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        parallel: bool = True,
        **config: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.autoreset_mode = _check_autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        check_render_mode(render_mode)
        if "opponent" in config or "opponent_options" in config:
            raise ValueError(
                "the vector environment plays its built-in attacker; opponent= is for "
                "gymnasium.make or gymnasium.make_vec(..., vectorization_mode='sync')"
            )
        self.render_mode = render_mode
        self.game_spec, self.options = build_game(game, **config)
        spec = self.game_spec
        self._check_game(spec)
        self.num_envs = int(num_envs)
        n_birds = spec.flock.n_birds
        self.n_birds = n_birds
        if self.options.obs_mode == "full":
            self.single_observation_space = full_observation_space(n_birds, spec.max_steps)
        else:
            self.single_observation_space = relative_observation_space(n_birds)
        self.single_action_space = self._single_action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        controller_side = self.agent_side == "controller"
        self._batch = FlockBatch(
            spec,
            self.options,
            self.num_envs,
            controller_agent=controller_side,
            attacker_agent=not controller_side,
            parallel=parallel,
        )
        #: the agent's relative views: the controller's (what it is shown) or the true ones
        self._views = self._batch.rel if controller_side else self._batch.true_rel
        self._act_shape = (self.num_envs, *self.single_action_space.shape)
        self._acc_shape = (self.num_envs, n_birds, 2)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._all = np.ones(self.num_envs, dtype=bool)
        self._random_removal = spec.removal_by_attacker
        self._displaces = spec.attack_window > 0 and spec.displaced_per_step > 0
        self._attack_window = spec.attack_window
        self._started = False
        self._frames = FlockFrames(render_mode, spec)

    #: The side the agent plays (:class:`~vformation_env.attacker_vector_env.AttackerVectorEnv`
    #: plays the other).
    agent_side = "controller"

    def _check_game(self, spec: GameSpec) -> None:
        """Refuse a game whose attacker this environment cannot batch."""
        if spec.name not in SUPPORTED_GAMES:
            raise ValueError(
                f"the vector environment supports the games {SUPPORTED_GAMES}, not "
                f"{spec.name!r} (its attacker plans per flock): use "
                "gymnasium.make_vec(..., vectorization_mode='sync')"
            )

    def _single_action_space(self) -> Any:
        return controller_action_space(self.n_birds, self.options.action_mode)

    def _advance(self, actions: np.ndarray, active: np.ndarray | None) -> np.ndarray:
        """Play one step of the flocks ``active`` (None: all) with the agent's
        ``actions`` ``(K, B, 2)``; returns the agent's rewards ``(K,)``."""
        disp = None
        if self._displaces:
            disp = self._displacements(self._all if active is None else active)
        self._batch.advance(actions, disp, active)
        return self._batch.reward.copy()

    # ------------------------------------------------------------------ episodes
    def _start(self, idx: np.ndarray) -> None:
        spec = self.game_spec
        pos, vel = draw_start_states(spec, self.np_random, idx.size)
        b = self._batch
        b.start(idx, pos, vel)
        self._frames.reset(idx)
        if self._random_removal:
            keys = self.np_random.random((idx.size, self.n_birds))
            birds = np.argsort(keys, axis=1)[:, : spec.removal_count]
            b.remove_many(idx, birds)

    def _displacements(self, active: np.ndarray) -> np.ndarray | None:
        """The batched RDG attacker's move for the flocks in their attack window."""
        b = self._batch
        spec = self.game_spec
        idx = np.flatnonzero(active & (b.t < spec.attack_window))
        if idx.size == 0:
            return None
        rng = self.np_random
        if spec.attack_channel == "bird":
            adv = spec.adversary_index
            v = b.vel[idx, adv]
            mag = rng.uniform(0.0, 1.0, idx.size) * spec.flock.rho * np.hypot(v[:, 0], v[:, 1])
            ang = rng.uniform(0.0, 2.0 * math.pi, idx.size)
            disp = np.zeros(self._acc_shape)
            disp[idx, adv, 0] = mag * np.cos(ang)
            disp[idx, adv, 1] = mag * np.sin(ang)
            return disp
        n_disp = min(spec.displaced_per_step, self.n_birds)
        keys = rng.random((idx.size, self.n_birds))
        keys[~b.alive[idx]] = 2.0  # removed birds last (none in the RDG)
        chosen = np.argsort(keys, axis=1)[:, :n_disp]
        mag = rng.uniform(0.0, spec.displacement_bound, (idx.size, n_disp))
        ang = rng.uniform(0.0, 2.0 * math.pi, (idx.size, n_disp))
        disp = np.zeros(self._acc_shape)
        rows = idx[:, None]
        disp[rows, chosen, 0] = mag * np.cos(ang)
        disp[rows, chosen, 1] = mag * np.sin(ang)
        return disp

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start every flock; ``seed`` seeds the batch's one generator (start states and
        built-in attackers). ``options`` are ignored."""
        super().reset(seed=seed)
        self._start(np.arange(self.num_envs))
        self._autoreset[:] = False
        self._started = True
        phases = self._phases()
        if self.render_mode == "human":
            self.render()
        return self._observations(phases), self._infos(phases)

    def step(self, actions: Any):
        """Advance every flock and reset the finished ones (see "Autoreset" in the
        module docstring: at the next step with ``NEXT_STEP``, inside this one with
        ``SAME_STEP``).

        Parameters
        ----------
        actions : array_like
            Shape ``(K, 2 B)`` (normalized) or ``(K, B, 2)`` (raw).

        Returns
        -------
        observations, rewards, terminations, truncations, infos
            Rewards ``(K,)`` float64, flags ``(K,)`` bool.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        acc = as_action("actions", actions, self._act_shape).reshape(self._acc_shape)
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            return self._step_same(acc)
        return self._step_next(acc)

    def _step_next(self, acc: np.ndarray):
        """NEXT_STEP: reset the flocks that ended at the last step, step the others."""
        b = self._batch
        restart = np.flatnonzero(self._autoreset)
        active = None
        if restart.size:
            active = ~self._autoreset
            self._start(restart)
        rewards = self._advance(acc, active)
        terminated = b.terminated
        truncated = b.truncated
        self._autoreset = terminated | truncated
        phases = self._phases()
        if self.render_mode == "human":
            self.render()
        return (
            self._observations(phases),
            rewards,
            terminated,
            truncated,
            self._infos(phases),
        )

    def _step_same(self, acc: np.ndarray):
        """SAME_STEP: step every flock, then reset the ones that ended."""
        b = self._batch
        rewards = self._advance(acc, None)
        terminated = b.terminated
        truncated = b.truncated
        done = terminated | truncated
        phases = self._phases()
        finals = None
        if done.any():
            idx = np.flatnonzero(done)
            finals = (self._final_obs(phases, idx), self._infos(phases, done))
            self._start(idx)
            phases = self._phases()
        if self.render_mode == "human":
            self.render()
        infos = self._infos(phases)
        if finals is not None:
            infos["final_obs"], infos["final_info"] = finals
            infos["_final_obs"] = done
            infos["_final_info"] = done.copy()
        return self._observations(phases), rewards, terminated, truncated, infos

    def _final_obs(self, phases: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Object array ``(K,)``: the observations of the flocks ``idx``, None elsewhere
        (Gymnasium's layout of ``info["final_obs"]``)."""
        out = np.full(self.num_envs, None, dtype=object)
        b = self._batch
        if b.relative:
            rows = self._views[idx]  # a fresh (n, 5 B + 4) array: the entries are its rows
            for j, k in enumerate(idx.tolist()):  # the finished flocks only
                out[k] = rows[j]
            return out
        full = self._observations(phases)
        for k in idx.tolist():
            out[k] = {key: value[k] for key, value in full.items()}
        return out

    def _phases(self) -> np.ndarray:
        return self._batch.phases()

    def _observations(self, phases: np.ndarray) -> Any:
        b = self._batch
        if b.relative:
            return self._views.copy()
        return b.full_observations(phases, seen=self.agent_side == "controller")

    def _infos(self, phases: np.ndarray, mask: np.ndarray | None = None) -> dict[str, Any]:
        """The batched info, with ``mask`` (default all True) as every ``_key``."""
        b = self._batch
        info: dict[str, Any] = b.infos(phases)
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        for key in list(info):
            info["_" + key] = mask
        return info

    def flock_state(self, k: int) -> FlockState:
        """The current state of flock ``k`` (an immutable copy), as
        :attr:`~vformation_env.gym_envs.ControllerEnv.flock_state`: after a reset it
        is the start state, which ``ControllerEnv.reset(options={"state": ...})``
        replays."""
        self._check_flock(k, "flock_state")
        b = self._batch
        return FlockState(b.pos[k], b.vel[k], b.alive[k])

    def _check_flock(self, k: Any, method: str) -> None:
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 0 <= k < self.num_envs:
            raise ValueError(f"k must be a flock index in [0, {self.num_envs - 1}], got {k!r}")
        if not self._started:
            raise RuntimeError(f"call reset() before {method}()")

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Draw the flocks as they are now.

        Returns
        -------
        tuple of ndarray, or None
            ``render_mode="rgb_array"``: ``K`` frames ``(480, 640, 3)`` uint8, flock
            ``k`` at index ``k``. ``"human"``: None, after showing flock 0 in a window.
            No render mode: None, with a warning.
        """
        if not self._started:
            raise RuntimeError("call reset() before render()")
        if self.render_mode != "rgb_array":
            self._frames.render(self._batch, 0)
            return None
        return tuple(self._frames.frame(self._batch, k) for k in range(self.num_envs))

    def render_flock(self, k: int) -> np.ndarray:
        """The frame of flock ``k`` alone, ``(480, 640, 3)`` uint8, whatever ``render_mode``."""
        self._check_flock(k, "render_flock")
        return self._frames.frame(self._batch, int(k))

    def close_extras(self, **kwargs: Any) -> None:
        """Close the window of ``render_mode="human"``, if one is open."""
        # Gymnasium < 1.3 closes from ``__del__``, also after a refused ``__init__``.
        frames = getattr(self, "_frames", None)
        if frames is not None:
            frames.close()


def make_reach_vector_env(num_envs: int = 1, **config: Any) -> FlockVectorEnv:
    """Vector entry point of ``vformation/Reach-v0``."""
    return FlockVectorEnv(num_envs, "reach", **config)


def make_remove_birds_vector_env(num_envs: int = 1, **config: Any) -> FlockVectorEnv:
    """Vector entry point of ``vformation/RemoveBirds-v0``."""
    return FlockVectorEnv(num_envs, "remove_birds", **config)


def make_random_displacement_vector_env(num_envs: int = 1, **config: Any) -> FlockVectorEnv:
    """Vector entry point of ``vformation/RandomDisplacement-v0``."""
    return FlockVectorEnv(num_envs, "random_displacement", **config)
