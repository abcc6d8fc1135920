"""Single-agent Gymnasium environments: one side of a V-formation game against a player.

:class:`ControllerEnv` lets an agent steer the flock (accelerations) against a
scripted attacker; :class:`AttackerEnv` lets an agent attack (removal or
displacements) against a scripted controller. The opponent is any
:class:`~vformation_env.players.Player`, passed in: this module imports no player.
The registered ids (``vformation/Reach-v0`` ...) build their opponents by name in
:mod:`vformation.envs`; see :mod:`vformation_env.registration`.

Both are thin layers over the game's :class:`~vformation_env.games.GameSpec` and the
compiled step of :class:`~vformation_env.engine.FlockBatch`; spaces and the learning
view are described in :mod:`vformation_env.spaces`, the rewards in
:mod:`vformation_env.engine.options`. The defaults are the learning defaults: the flat
float32 learning view, float32 actions in ``[-1, 1]`` and rewards whose episode
returns are of order one; a scripted opponent always acts on the full observation.

Rendering (``render_mode="rgb_array"`` or ``"human"``) draws the flock with
:class:`~vformation_env.rendering.FlockRenderer`: the birds (removed ones faded), the
attacker's displacements of the last step as arrows and a heads-up line with ``t``,
``J`` and its parts (and the scripted controller's horizon in :class:`AttackerEnv`).
The renderer is built on the first frame, so an environment without ``render_mode``
does no drawing work and never imports Pillow or matplotlib. :class:`FlockFrames` is
that machinery, shared with the PettingZoo and the vector environments.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from vformation_env import rendering
from vformation_env.engine import (
    FIRST,
    FlockBatch,
    as_action,
    build_game,
    child_seed,
    draw_start_states,
)
from vformation_env.games import GameSpec
from vformation_env.rendering import RENDER_FPS, RENDER_MODES
from vformation_env.spaces import (
    attacker_action_space,
    controller_action_space,
    full_observation_space,
    relative_observation_space,
)
from vformation_env.state import FlockState

__all__ = ["AttackerEnv", "ControllerEnv", "FlockFrames", "check_render_mode"]


# ----------------------------------------------------------------------------- rendering
def check_render_mode(render_mode: str | None) -> str | None:
    """``render_mode`` if it is None or one of :data:`~vformation_env.rendering.RENDER_MODES`.

    Raises
    ------
    ValueError
        Naming the allowed modes.
    """
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}"
        )
    return render_mode


def game_title(spec: GameSpec) -> str:
    """A short name of the game for the heads-up line, e.g. ``"RBG bird 2"``."""
    if spec.removes_birds:
        removed = spec.removed
        if removed is None:
            return f"RBG R={spec.removal_count}"
        return ("RBG bird " if len(removed) == 1 else "RBG birds ") + ",".join(map(str, removed))
    if spec.attack_window > 0:
        short = {
            "random_displacement": "RDG",
            "ampc_attack": "AMPC game",
            "energy": "Energy",
            "heading": "Heading",
        }.get(spec.name, spec.name)
        if spec.attack_channel == "bird":
            return f"Collision bird {spec.adversary_index + 1}"
        if spec.attack_channel == "spoof":
            short = "Collision spoof"
        return f"{short} M={spec.displacement_bound:g} R={spec.displaced_per_step}"
    return spec.name


class FlockFrames:
    """Frames of the flocks of a :class:`~vformation_env.engine.FlockBatch`, for the
    environments' ``render()``.

    One :class:`~vformation_env.rendering.FlockRenderer` per flock drawn (each keeps
    its own camera), built on the first frame of that flock: an environment whose
    ``render_mode`` is None never builds one, so it imports no drawing library.

    Parameters
    ----------
    render_mode : {None, "rgb_array", "human"}
    spec : GameSpec
        Supplies the model constants (wings, cones, ``phi``) and the title. The frame's
        heads-up line also shows the game's own figure as the engine keeps it
        (:meth:`FlockBatch.game_figures`: steps out of V and energy, ``dheading``, the
        closest pair), the figures :class:`~vformation_env.rendering.GameHud` gives the
        recorded animations.
    """

    def __init__(self, render_mode: str | None, spec: GameSpec) -> None:
        self.render_mode = check_render_mode(render_mode)
        self.config = spec.flock
        self.title = game_title(spec)
        self._renderers: dict[int, rendering.FlockRenderer] = {}

    def frame(self, batch: FlockBatch, k: int = 0, horizon: int | None = None) -> NDArray[np.uint8]:
        """Draw flock ``k`` of ``batch`` as it is now.

        Parameters
        ----------
        batch : FlockBatch
        k : int
            The flock.
        horizon : int, optional
            The horizon the controller used in the step that reached this state.

        Returns
        -------
        ndarray of uint8, shape ``(480, 640, 3)``
        """
        renderer = self._renderers.get(k)
        if renderer is None:
            # looked up on the module at call time, so that tests can replace it
            renderer = self._renderers[k] = rendering.FlockRenderer()
        t = int(batch.t[k])
        j_val, vm, cv, ub = batch.fit[k].tolist()
        info: dict[str, Any] = {"t": t, "J": j_val, "vm": vm, "cv": cv, "ub": ub}
        if horizon is not None:
            info["horizon"] = int(horizon)
        info.update(batch.game_figures(k))  # the energy, heading or collision figure
        info["title"] = self.title
        # spoofing: the offsets are drawn as ghost birds where seen, not as displacements
        moves = {"ghost": batch.seen_positions(k)} if batch.spoofs else {"disp": batch.disp[k]}
        return renderer.draw(
            batch.pos[k], batch.vel[k], batch.alive[k], info=info, config=self.config, **moves
        )

    def render(
        self, batch: FlockBatch, k: int = 0, horizon: int | None = None
    ) -> NDArray[np.uint8] | None:
        """What ``env.render()`` returns for flock ``k``: the frame (``"rgb_array"``),
        or None after showing it in a window (``"human"``; without a display the
        renderer warns once and shows nothing) or when there is no render mode (with
        Gymnasium's warning)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                "Pass render_mode='rgb_array' or 'human' when creating the environment, "
                "e.g. gymnasium.make(..., render_mode='rgb_array')."
            )
            return None
        frame = self.frame(batch, k, horizon)
        if self.render_mode == "human":
            self._renderers[k].show(frame)
            return None
        return frame

    def reset(self, flocks: Any = None) -> None:
        """A new episode of the flocks ``flocks`` (default all): their next frame
        chooses its scale afresh."""
        keys = list(self._renderers) if flocks is None else np.asarray(flocks).reshape(-1)
        for k in keys:
            renderer = self._renderers.get(int(k))
            if renderer is not None:
                renderer.reset()

    def close(self) -> None:
        """Close the windows of ``"human"`` mode."""
        for renderer in self._renderers.values():
            renderer.close()

    def renderer(self, k: int = 0) -> rendering.FlockRenderer | None:
        """The renderer of flock ``k`` (None before its first frame); its
        :attr:`~vformation_env.rendering.FlockRenderer.view` tells where the last frame
        drew each bird."""
        return self._renderers.get(k)

    @property
    def built(self) -> bool:
        """Whether a renderer has been built (only after a first frame)."""
        return bool(self._renderers)


def _check_player(player: Any, role: str) -> None:
    if not (callable(getattr(player, "act", None)) and callable(getattr(player, "reset", None))):
        raise ValueError(
            f"the {role} must be a Player (with reset() and act()), got {type(player).__name__}"
        )
    declared = getattr(player, "role", role)
    if declared != role:
        raise ValueError(f"the {role} player has role {declared!r}")


class _OneSideEnv(gym.Env):
    """What the two single-agent environments share: game, spaces, seeding, views."""

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}
    _agent_side = "controller"

    def __init__(
        self,
        game: str | GameSpec,
        opponent: Any,
        render_mode: str | None,
        config: dict[str, Any],
    ) -> None:
        self.render_mode = check_render_mode(render_mode)
        self.game_spec, self.options = build_game(game, **config)
        spec = self.game_spec
        n_birds = spec.flock.n_birds
        self.n_birds = n_birds
        if self.options.obs_mode == "full":
            self.observation_space = full_observation_space(n_birds, spec.max_steps)
        else:
            self.observation_space = relative_observation_space(n_birds)
        self._batch = FlockBatch(
            spec,
            self.options,
            1,
            controller_agent=self._agent_side == "controller",
            attacker_agent=self._agent_side == "attacker",
        )
        self._opponent = opponent
        self._seeds: np.random.SeedSequence | None = None
        self._episode = 0
        self._done = True
        self._frames = FlockFrames(render_mode, self.game_spec)
        self._horizon: int | None = None  # the scripted controller's, for the frames
        #: The most steps an episode takes: the budget ``T``, plus the removal step of
        #: an attacker agent that chooses the birds (it keeps ``t = 0``).
        self.episode_steps = spec.max_steps + int(
            self._agent_side == "attacker" and spec.removal_by_attacker
        )

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start a game.

        Parameters
        ----------
        seed : int, optional
            Seeds the episode and the ones after it (with ``seed=None``). The episode
            with seed ``s`` is the game ``play_match(spec, ..., seed=s)`` plays: start
            state, controller and attacker get the three streams of
            :func:`~vformation_env.match.match_seeds`, the scripted opponent included.
        options : dict, optional
            ``{"state": FlockState}`` starts from that state instead of a drawn one (a
            named RBG removal is applied to it); other keys are ignored.
        """
        super().reset(seed=seed)
        if seed is not None or self._seeds is None:
            self._seeds = np.random.SeedSequence(seed)
            self._episode = 0
        # the streams of match_seeds: children 3e, 3e + 1, 3e + 2 of the seed for the
        # episode e after it (built one by one: only the ones used)
        base = 3 * self._episode
        self._episode += 1
        # np_random is the generator of this episode's start state
        self._np_random = np.random.default_rng(child_seed(self._seeds, base))
        if self._opponent is not None:
            side = 2 if self._agent_side == "controller" else 1
            self._opponent.reset(seed=child_seed(self._seeds, base + side))
        state = (options or {}).get("state")
        if state is None:
            pos, vel = draw_start_states(self.game_spec, self._np_random, 1, exact=True)
            self._batch.start(FIRST, pos, vel)
        else:
            self._batch.start_from(state)
        self._after_start()
        self._done = False
        self._horizon = None
        self._frames.reset()
        if self.render_mode == "human":
            self.render()
        return self._batch.observe(0)

    def _after_start(self) -> None:
        """Hook: the controller env lets its scripted attacker remove birds here."""

    def _finish(self, reward: float, terminated: bool, truncated: bool):
        self._done = terminated or truncated
        obs, info = self._batch.observe(0)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _check_running(self) -> None:
        if self._done:
            raise RuntimeError("the episode is over (or was never started): call reset()")

    def render(self) -> NDArray[np.uint8] | None:
        """Draw the current state.

        Returns
        -------
        ndarray of uint8, shape ``(480, 640, 3)``, or None
            ``render_mode="rgb_array"``: the frame (the birds, removed ones faded; the
            attacker's displacements of the last step as orange arrows; a heads-up line
            with ``t``, ``J`` and its parts ``VM``, ``CV``, ``UB`` and, when known, the
            controller's horizon). ``"human"``: None; the frame is shown in a
            matplotlib window, as after every ``reset`` and ``step`` (without a display
            the renderer warns once and shows nothing). No render mode: None, with a
            warning.
        """
        return self._frames.render(self._batch, 0, self._horizon)

    def close(self) -> None:
        """Close the window of ``render_mode="human"``, if one is open."""
        self._frames.close()
        super().close()

    @property
    def renderer(self) -> rendering.FlockRenderer | None:
        """The :class:`~vformation_env.rendering.FlockRenderer` of :meth:`render`, built
        on the first frame (None before; always None without a render mode)."""
        return self._frames.renderer(0)

    # ------------------------------------------------------------------ access
    @property
    def flock_state(self) -> FlockState:
        """The current state of the flock (an immutable copy)."""
        b = self._batch
        return FlockState(b.pos[0], b.vel[0], b.alive[0])

    @property
    def full_observation(self) -> dict[str, Any]:
        """The players' full observation of the current state, whatever ``obs_mode``."""
        return self._batch.full_observation(0)


class ControllerEnv(_OneSideEnv):
    """The controller's side of a V-formation game: steer the flock into a V.

    ## Description

    ``B`` birds (default 7) fly in the plane; each step the agent accelerates each bird
    (``v' = v + a``, ``x' = x + v' + d``) within the control bound
    ``||a_i|| <= rho * ||v_i||``, while a scripted attacker may remove birds at the
    start (RBG) or displace ``R`` birds by up to ``M`` during an attack window (RDG,
    AMPC game). The agent wins when ``J < phi`` at a counted step (``J``: the paper's
    fitness; see ``docs/model.md``). Games: ``"reach"`` (from a random
    flock, no attacker), ``"remove_birds"``, ``"random_displacement"``,
    ``"ampc_attack"``.

    ## Action Space

    ``action_mode="normalized"`` (default): ``Box(-1, 1, (2 B,), float32)``; bird
    ``i``'s pair ``(u_x, u_y)`` (entries ``2 i, 2 i + 1``) is the acceleration
    ``rho * ||v_i|| * (u_x, u_y)``, scaled back onto the bound when longer (in the
    heading frame of the observation with ``obs_mode="relative"``).
    ``action_mode="raw"``: accelerations ``Box(-inf, inf, (B, 2), float64)``, clipped
    onto the bound. A removed bird's action is ignored.

    ## Observation Space

    ``obs_mode="relative"`` (default, the learning view): ``Box(-10, 10, (5 B + 4,),
    float32)``, per bird ``[x, y, vx, vy, alive]`` relative to the centroid in the
    mean-heading frame (positions / 3), then ``t / T`` and the one-hot phase.
    ``obs_mode="full"``: ``Dict`` with ``pos`` ``(B, 2)``, ``vel`` ``(B, 2)``
    (float64, unbounded), ``alive`` ``MultiBinary(B)``, ``step`` ``Discrete(T + 1)``,
    ``phase`` ``Discrete(3)`` (0 removal due, 1 attack window, 2 free): the players'
    observation. Formulas: :mod:`vformation_env.spaces`.

    ## Rewards

    ``reward="log_j"`` (default): ``c * (log(J(s_t) + 1e-4) - log(J(s_{t+1}) + 1e-4))``
    each step with ``c = 1 / log(1e4)`` (each factor of 10 by which ``J`` falls is
    worth 0.25), so that an episode's return is of order one; ``reward="j"``: the raw
    decrease ``J(s_t) - J(s_{t+1})``. Either way plus ``outcome_bonus`` (default 1)
    at a win and minus it when the budget is spent (or a bird stops dead). The game is
    zero-sum: the attacker's reward is the negative. Formulas and measured returns:
    :mod:`vformation_env.engine.options`.

    ## Starting State

    ``"reach"``: the authors' random flock (positions uniform in ``[0, 3]^2``, velocity
    components in ``[0.25, 0.75]``, birds at least ``d_min`` apart). The other games: a
    random ideal V (heading uniform, speed in ``[0.5, 1]``, leader in
    ``[-10, 10]^2``). RBG then removes its birds before the first observation (named
    birds, or the attacker player's choice at ``t = 0``).

    ## Episode End

    * Termination: ``J < phi`` at a counted step (``t >= 0``; ``t >= 20`` in the
      displacement games). If the start state already is one (e.g. a wing tip
      removed), the first ``step`` ends the episode without moving the flock. Also
      terminated (a loss) if a bird stops dead.
    * Truncation: the budget is spent, ``t = m`` (40) or ``t = attack_steps +
      recovery_steps`` (20 + 20). The registered ids' ``max_episode_steps`` is that
      budget (:mod:`vformation_env.registration`); :attr:`episode_steps` is the most
      steps an episode of this environment takes.

    ``info``: ``t``, ``J``, ``vm``, ``cv``, ``ub``, ``collisions`` (this step),
    ``total_collisions``, ``outcome`` (``"running"``, ``"controller"`` or
    ``"attacker"``), ``convergence_step`` (steps from the start of the counted window
    to the win; -1 until won) and ``phase``.

    ## Arguments

    =====================  ===============  ================  ===================================
    parameter              type             default           description
    =====================  ===============  ================  ===================================
    ``game``               str or GameSpec  ``"reach"``       the game (a ``make_game_spec`` name)
    ``attacker``           Player or None   None              the scripted attacker (required
                                                              when the game gives it a move)
    ``render_mode``        str or None      None              ``"rgb_array"`` or ``"human"``
    ``obs_mode``           str              ``"relative"``    ``"relative"`` or ``"full"``
    ``action_mode``        str              ``"normalized"``  ``"normalized"`` or ``"raw"``
    ``reward``             str              ``"log_j"``       ``"log_j"`` or ``"j"``
    ``outcome_bonus``      float            1.0               reward at the outcome, ``>= 0``
    ``m``, ``removed``,    see the game     the paper's       game parameters
    ``M``, ``R``, ...                                         (:mod:`vformation_env.games`)
    ``n_birds``, ``phi``,  see FlockConfig  the paper's       flock constants
    ``rho``, ...                                              (:class:`~vformation_env.FlockConfig`)
    =====================  ===============  ================  ===================================

    ## Rendering

    ``render_mode="rgb_array"``: ``render()`` returns a ``(480, 640, 3)`` uint8 frame
    of the current state (the upwash field, the birds with wings, velocities and
    clear-view cones, removed birds faded, the attacker's displacements of the last
    step as orange arrows, and a heads-up line with ``t``, ``J``, ``VM``, ``CV``,
    ``UB``); ``"human"``: every ``reset`` and ``step`` shows it in a matplotlib
    window at ``metadata["render_fps"]`` (headless: one warning, nothing shown). See
    :mod:`vformation_env.rendering`; :mod:`vformation_env.animation` writes GIF/MP4.

    ## Vectorized environment

    :class:`~vformation_env.vector_env.FlockVectorEnv` steps ``K`` flocks in one
    compiled call (``gymnasium.make_vec("vformation/Reach-v0", num_envs=K)``).

    ## Version History

    * v0: initial version.

    Examples
    --------
    >>> import vformation_env
    >>> env = vformation_env.ControllerEnv("reach", m=10)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs.dtype
    ((39,), dtype('float32'))
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> info["t"]
    1
    >>> sorted(vformation_env.ControllerEnv("reach", obs_mode="full").reset(seed=0)[0])
    ['alive', 'phase', 'pos', 'step', 'vel']
    """

    _agent_side = "controller"

    def __init__(
        self,
        game: str | GameSpec = "reach",
        attacker: Any = None,
        *,
        render_mode: str | None = None,
        **config: Any,
    ) -> None:
        super().__init__(game, attacker, render_mode, config)
        spec = self.game_spec
        needs_attacker = attacker_action_space(spec, "raw") is not None
        if needs_attacker and attacker is None:
            raise ValueError(
                f"game {spec.name!r} gives the attacker a move: pass an attacker player"
            )
        if attacker is not None:
            _check_player(attacker, "attacker")
        self.attacker = attacker
        self.action_space = controller_action_space(self.n_birds, self.options.action_mode)
        self._act_shape = self.action_space.shape
        self._acc_shape = (1, self.n_birds, 2)
        self._disp_shape = (self.n_birds, 2)
        self._displaces = spec.attack_window > 0 and spec.displaced_per_step > 0

    def _after_start(self) -> None:
        b = self._batch
        if b.pending[0]:
            mask, _ = self.attacker.act(b.full_observation(0))
            birds = np.flatnonzero(np.asarray(mask).reshape(-1) > 0)
            b.remove(0, birds)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Apply the agent's accelerations (and the attacker's move); see the class doc."""
        self._check_running()
        acc = as_action("action", action, self._act_shape).reshape(self._acc_shape)
        b = self._batch
        disp = None
        if self._displaces and b.attacking(0):
            move, _ = self.attacker.act(b.full_observation(0))
            disp = as_action("the attacker player's displacement", move, self._disp_shape)
            disp = disp.reshape(self._acc_shape)
        b.advance(acc, disp)
        return self._finish(*b.step_result(0))


class AttackerEnv(_OneSideEnv):
    """The attacker's side of a V-formation game: keep a scripted controller out of a V.

    ## Description

    The same games as :class:`ControllerEnv` seen from the attacker, against a
    scripted controller (the registered ``vformation/AttackAMPC-v0`` plays against
    the AMPC controller). In the displacement games (``"random_displacement"``,
    ``"ampc_attack"``; the default is ``"ampc_attack"``) the agent displaces birds at
    every step of the attack window ``t < attack_steps``; afterwards the game goes on
    until the controller wins or its budget is spent, and the agent's actions are
    ignored. In ``"remove_birds"`` with ``removed=None`` the agent's first action
    chooses the ``R`` birds removed at ``t = 0`` (that step applies no acceleration and
    keeps ``t = 0``); its later actions are ignored.

    ## Action Space

    Displacement games, ``action_mode="normalized"`` (default): ``Box(-1, 1, (2 B,),
    float32)``, ``d_i = M * (u_x, u_y)``; ``"raw"``: ``Box(-M, M, (B, 2), float64)``.
    Either way the displacements are then projected onto the ``R`` birds with the
    largest displacements and magnitude ``M``. Remove-birds game: ``Box(-1, 1, (B,),
    float32)`` scores; the ``R`` birds in the flock with the highest scores are removed.

    ## Observation Space

    As :class:`ControllerEnv` (``obs_mode="full"`` or ``"relative"``).

    ## Rewards

    The negative of the controller's (in the ``reward`` mode, default ``"log_j"``):
    the increase of ``J`` per step, ``c * (log(J(s_{t+1}) + 1e-4) - log(J(s_t) +
    1e-4))`` or with ``reward="j"`` ``J(s_{t+1}) - J(s_t)`` (for the removal, from
    ``J`` before to ``J`` after it), ``+outcome_bonus`` when the controller's budget
    is spent without a V, ``-outcome_bonus`` when the controller wins.

    ## Starting State

    A random ideal V (heading uniform, speed in ``[0.5, 1]``, leader in
    ``[-10, 10]^2``).

    ## Episode End

    * Termination: the controller wins (``J < phi`` at a counted step).
    * Truncation: the controller's budget is spent (plus the removal step in the
      remove-birds game: :attr:`episode_steps`).

    ``info`` as :class:`ControllerEnv`.

    ## Rendering

    As :class:`ControllerEnv`; the heads-up line also shows the horizon the scripted
    controller reported for the last step (``"horizon"`` in its ``act`` info, e.g.
    AMPC's).

    ## Arguments

    ==================  ==================  ==================  ============================
    parameter           type                default             description
    ==================  ==================  ==================  ============================
    ``game``            str or GameSpec     ``"ampc_attack"``   a game with an attacker move
    ``controller``      Player              required            the scripted controller
    ``render_mode``     str or None         None                ``"rgb_array"`` or ``"human"``
    ``obs_mode``,                                               as :class:`ControllerEnv`
    ``action_mode``,
    ``reward``,
    ``outcome_bonus``,
    game and flock
    parameters
    ==================  ==================  ==================  ============================

    ## Version History

    * v0: initial version.
    """

    _agent_side = "attacker"

    def __init__(
        self,
        game: str | GameSpec = "ampc_attack",
        controller: Any = None,
        *,
        render_mode: str | None = None,
        **config: Any,
    ) -> None:
        super().__init__(game, controller, render_mode, config)
        if controller is None:
            raise ValueError("AttackerEnv needs a controller player")
        _check_player(controller, "controller")
        self.controller = controller
        space = attacker_action_space(self.game_spec, self.options.action_mode)
        if space is None:
            raise ValueError(
                f"the attacker has no move in game {self.game_spec.name!r} as configured "
                "(for remove_birds pass removed=None so that the attacker chooses)"
            )
        self.action_space = space
        self._act_shape = space.shape
        self._acc_shape = (1, self.n_birds, 2)
        self._removes = self.game_spec.removes_birds

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Apply the agent's move and the controller's accelerations; see the class doc."""
        self._check_running()
        move = as_action("action", action, self._act_shape)
        b = self._batch
        if self._removes:
            if not np.all(np.isfinite(move)):
                raise ValueError("the attacker's action contains NaN or infinite values")
            if b.pending[0]:
                reward = -b.remove(0, b.removal_from_scores(0, move))
                return self._finish(reward, b.won(0), False)
            disp = None
        else:
            disp = move.reshape(self._acc_shape)
        # the scripted controller is shown what a spoofed controller sees
        acc, c_info = self.controller.act(b.full_observation(0, seen=True))
        acc = as_action("the controller player's acceleration", acc, (self.n_birds, 2))
        b.advance(acc.reshape(self._acc_shape), disp)
        # the horizon AMPC used for this step, for the heads-up line of the frames
        h = c_info.get("horizon") if isinstance(c_info, dict) else None
        self._horizon = None if h is None else int(h)
        reward, terminated, truncated = b.step_result(0)
        return self._finish(-reward, terminated, truncated)
