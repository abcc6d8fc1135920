"""``K`` games of one spec, advanced together by one compiled call: :class:`FlockBatch`.

The engine of every consumer: the Python :class:`~vformation_env.games.Game` (and so
:func:`~vformation_env.match.play_match`, SMC and the CLI) holds one with ``K = 1``,
the single-agent and the PettingZoo environments too, the vector environment one with
``K = num_envs``. The step is :mod:`vformation_env.engine.kernel`; what it reads of the
game is the spec's declaration (:class:`~vformation_env.games.GameSpec`: the removal at
``t = 0`` and who makes it, the attack window and its budget ``R, M``, the counted
window and the step budget).

Rewards (controller; the attacker receives the negative), by the options' ``reward``
(:mod:`vformation_env.engine.options`): the change of ``J`` per step,
``LOG_J_SCALE * (log(J(s_t) + LOG_J_EPS) - log(J(s_{t+1}) + LOG_J_EPS))`` (``"log_j"``,
the default) or ``J(s_t) - J(s_{t+1})`` (``"j"``), plus ``outcome_bonus`` when the
controller wins and minus it when the budget is spent without a win. A bird that
stops dead can never move again (its control bound is 0) and ``J`` is undefined: the
game is then lost at once (``terminated``, reward ``-outcome_bonus``, outcome
``"attacker"``). The compiled step and :meth:`FlockBatch.remove` both compute it with
:func:`vformation_env.engine.reward.change_reward`, so every consumer of
:attr:`FlockBatch.reward` gets the options' reward.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from vformation_env.engine import layout as L
from vformation_env.engine.kernel import advance_parallel, advance_serial, refresh, true_views
from vformation_env.engine.options import EnvOptions
from vformation_env.engine.reward import j_reward, log_scale
from vformation_env.fitness import MAX_MAGNITUDE
from vformation_env.players import PHASE_ATTACK, PHASE_FREE, PHASE_REMOVE
from vformation_env.spaces import relative_observation_size
from vformation_env.state import FlockState

if TYPE_CHECKING:
    from vformation_env.games import GameSpec

__all__ = ["FIRST", "FlockBatch", "child_seed"]

_OUTCOME_NAMES = np.array(L.OUTCOMES)

OUTCOMES = L.OUTCOMES

#: ``FlockBatch.start(FIRST, ...)``: start flock 0 (the single-flock environments).
FIRST = slice(0, 1)
_FIRST_INDEX = np.array([0])
_START_INTS = np.array(L.START_INTS, dtype=np.int64)
#: ``GameSpec.outcome_rule`` -> the kernels' rule code.
_RULES = {
    "reach": L.RULE_REACH,
    "budget": L.RULE_BUDGET,
    "heading": L.RULE_HEADING,
    "collision": L.RULE_COLLISION,
}
#: ``GameSpec.attack_channel`` -> the kernels' channel code.
_CHANNELS = {"none": L.CHANNEL_NONE, "spoof": L.CHANNEL_SPOOF, "bird": L.CHANNEL_BIRD}


def child_seed(root: np.random.SeedSequence, i: int) -> np.random.SeedSequence:
    """The ``i``-th child of ``root``, as ``root.spawn`` makes it (without spawning)."""
    return np.random.SeedSequence(
        root.entropy, spawn_key=(*root.spawn_key, i), pool_size=root.pool_size
    )


class FlockBatch:
    """``K`` games of one spec, advanced together by one compiled call.

    Parameters
    ----------
    spec : GameSpec
    options : EnvOptions
    n_flocks : int
        ``K``.
    controller_agent, attacker_agent : bool
        Whether that side's actions come from an agent (read in ``options.action_mode``
        and, with the relative view, in the heading frame) or from a scripted player
        (raw world-frame accelerations / displacements).
    parallel : bool
        Step the flocks on all of numba's threads.

    Attributes
    ----------
    pos, vel : ndarray, shape ``(K, B, 2)``
    alive : bool ndarray, shape ``(K, B)``
    t, outcome_code, total_collisions : int64 ndarray, shape ``(K,)``
        The step ``t``, the outcome code (:data:`~vformation_env.engine.layout.RUNNING`
        ... ``STALLED``, an index into :data:`OUTCOMES`), the collisions so far.
    clock : int64 ndarray, shape ``(K, 4)``
        ``t``, outcome code, convergence step (-1 until won), collisions so far.
    J : ndarray, shape ``(K,)``
        ``J`` of the current states.
    fit : ndarray, shape ``(K, 4)``
        ``J, vm, cv, ub`` of the current states.
    frame : ndarray, shape ``(K, 2)``
        ``(cos, sin)`` of the mean heading of the last relative view (``(1, 0)`` in the
        full observation mode).
    rel : float32 ndarray, shape ``(K, 5 B + 4)``
        The relative views (relative mode only): the controller's, so in the
        collision game's spoofing channel those of the positions it is shown.
    true_rel : float32 ndarray, shape ``(K, 5 B + 4)``
        The relative views of the true states: the attacker's (:attr:`rel` itself
        except in the spoofing channel).
    pending : bool ndarray, shape ``(K,)``
        The attacker's removal is due (RBG without named birds).
    reward, hits : ndarray, shape ``(K,)``
        Controller reward (in the options' ``reward`` mode) and collisions of the last
        step.
    disp : ndarray, shape ``(K, B, 2)``
        The displacements the last step applied, after the projection onto ``R``
        birds and magnitude ``M`` (world frame; zeros outside the attack window and
        after a start or a removal): what a rendered frame draws as arrows. In the
        collision game's spoofing channel these are the offsets of the positions the
        controller observes now (:meth:`seen_positions`); the flock was not moved by
        them.
    terminated, truncated : bool ndarray, shape ``(K,)``
        The flags of the last step (fresh arrays).

    Notes
    -----
    The named arrays are views of two packed arrays, ``ints`` (int64 ``(K, 8)``) and
    ``floats`` (``(K, 11)``), which is what the compiled step reads and writes; their
    columns are named in :mod:`vformation_env.engine.layout`. Per flock,
    :meth:`step_result`, :meth:`won`, :meth:`outcome` and :meth:`observe` read them by
    name.
    """

    def __init__(
        self,
        spec: GameSpec,
        options: EnvOptions,
        n_flocks: int = 1,
        *,
        controller_agent: bool = True,
        attacker_agent: bool = False,
        parallel: bool = False,
    ) -> None:
        self.spec = spec
        self.options = options
        self.n_flocks = n_flocks
        n_birds = spec.flock.n_birds
        self.n_birds = n_birds
        self.pos = np.zeros((n_flocks, n_birds, 2))
        self.vel = np.zeros((n_flocks, n_birds, 2))
        self.alive = np.ones((n_flocks, n_birds), dtype=bool)
        # the compiled step reads and writes two packed arrays (fewer arguments to
        # dispatch; fields named in vformation_env.engine.layout); the named attributes
        # are views of them
        self.ints = np.zeros((n_flocks, L.N_INTS), dtype=np.int64)
        self.floats = np.zeros((n_flocks, L.N_FLOATS))
        self.clock = self.ints[:, L.STEP : L.TOTAL_COLLISIONS + 1]
        self.t = self.ints[:, L.STEP]
        self.outcome_code = self.ints[:, L.OUTCOME]
        self.total_collisions = self.ints[:, L.TOTAL_COLLISIONS]
        self.hits = self.ints[:, L.COLLISIONS]
        self.fit = self.floats[:, L.J : L.UB + 1]
        self.J = self.floats[:, L.J]
        self.reward = self.floats[:, L.REWARD]
        self.frame = self.floats[:, L.FRAME_COS : L.FRAME_SIN + 1]
        self.frame[:, 0] = 1.0
        self.rel = np.zeros((n_flocks, relative_observation_size(n_birds)), dtype=np.float32)
        self.pending = np.zeros(n_flocks, dtype=bool)
        self.disp = np.zeros((n_flocks, n_birds, 2))
        self._zero_disp = np.zeros((n_flocks, n_birds, 2))
        self._all = np.ones(n_flocks, dtype=bool)
        self._advance = advance_parallel if parallel else advance_serial
        relative = options.obs_mode == "relative"
        normalized = options.action_mode == "normalized"
        f = spec.flock
        self.fpar = np.zeros(L.N_FPAR)
        self.fpar[L.RHO] = f.rho
        self.fpar[L.V_MAX] = -1.0 if f.v_max is None else f.v_max
        self.fpar[L.D_MIN] = f.d_min
        self.fpar[L.W] = f.w
        self.fpar[L.D0] = f.d0
        self.fpar[L.LAM] = f.lam
        self.fpar[L.THETA] = f.theta
        self.fpar[L.BOUND_M] = spec.displacement_bound
        self.fpar[L.PHI] = f.phi
        self.fpar[L.BONUS] = options.outcome_bonus
        self.fpar[L.LOG_SCALE] = log_scale(options.reward)
        self.ipar = np.zeros(L.N_IPAR, dtype=np.int64)
        self.ipar[L.N_DISPLACED] = spec.displaced_per_step
        self.ipar[L.ATTACK_WINDOW] = spec.attack_window
        self.ipar[L.COUNTED_FROM] = spec.counted_from
        self.ipar[L.MAX_STEPS] = spec.max_steps
        self.ipar[L.CTRL_NORMALIZED] = controller_agent and normalized
        self.ipar[L.CTRL_ROTATED] = controller_agent and relative
        self.ipar[L.ATT_NORMALIZED] = attacker_agent and normalized
        self.ipar[L.ATT_ROTATED] = attacker_agent and relative
        self.ipar[L.RELATIVE] = relative
        self.ipar[L.OUTCOME_RULE] = _RULES[spec.outcome_rule]
        self.ipar[L.CHANNEL] = _CHANNELS[spec.attack_channel]
        self.ipar[L.ADVERSARY] = spec.adversary_index
        self.fpar[L.D_DANGER] = spec.danger_distance
        #: the controller is shown offset positions (the collision game's spoofing)
        self.spoofs = spec.attack_channel == "spoof"
        self._controller_view = controller_agent
        self.true_rel = self.rel.copy() if self.spoofs else self.rel
        self.fpar[L.MAX_DHEADING] = spec.heading_bound
        self.ipar[L.MAX_OUT_OF_V] = spec.out_of_v_budget
        self.fpar[L.MAX_ENERGY] = spec.energy_budget
        self.relative = relative
        self._attack_window = spec.attack_window
        self._n_disp = spec.displaced_per_step
        removed = spec.removed
        self._named_removal = None if removed is None else np.asarray(removed) - 1
        self._removal_due = spec.removal_by_attacker

    # ------------------------------------------------------------------ starting
    def start(
        self,
        idx: NDArray[np.int64],
        pos: NDArray[np.float64],
        vel: NDArray[np.float64],
        alive: NDArray[np.bool_] | None = None,
    ) -> None:
        """Start the flocks ``idx`` (int array, or :data:`FIRST` for flock 0) from the
        states ``pos, vel`` ``(n, B, 2)``.

        Applies a named RBG removal, or marks the attacker's removal as due.
        """
        rows = idx if isinstance(idx, slice) else idx[:, None]
        self.pos[idx] = pos
        self.vel[idx] = vel
        self.alive[idx] = True if alive is None else alive
        if self._named_removal is not None:
            self.alive[rows, self._named_removal] = False
        self.ints[idx] = _START_INTS
        self.reward[idx] = 0.0
        self.disp[idx] = 0.0
        self.pending[idx] = self._removal_due
        self._refresh(_FIRST_INDEX if isinstance(idx, slice) else idx)

    def start_from(self, state: Any) -> None:
        """Start flock 0 from ``state``, the ``options["state"]`` of an environment's
        ``reset`` (a named RBG removal is applied to it).

        Raises
        ------
        ValueError
            ``state`` is not a :class:`~vformation_env.state.FlockState` of ``B``
            birds, or a bird in its flock has a coordinate beyond
            :data:`~vformation_env.fitness.MAX_MAGNITUDE` (``J`` would overflow).
        """
        if not isinstance(state, FlockState) or state.n_birds != self.n_birds:
            raise ValueError(
                f"options['state'] must be a FlockState of {self.n_birds} birds, got {state!r}"
            )
        for name in ("pos", "vel"):
            if np.any(np.abs(getattr(state, name)[state.alive]) > MAX_MAGNITUDE):
                raise ValueError(
                    f"options['state'].{name} has a coordinate beyond MAX_MAGNITUDE = "
                    f"{MAX_MAGNITUDE:g} in magnitude (J squares them)"
                )
        self.start(FIRST, state.pos[None], state.vel[None], state.alive[None])

    def _refresh(self, idx: NDArray[np.int64]) -> None:
        """Recompute ``J``, the win at ``t = 0`` and the views of the flocks ``idx``
        (their clocks are at ``t = 0``)."""
        bad = refresh(
            self.pos,
            self.vel,
            self.alive,
            self.ints,
            self.floats,
            self.pending,
            np.asarray(idx, dtype=np.int64),
            self.fpar,
            self.ipar,
            self.rel,
        )
        if bad:
            raise ValueError("a start state has a bird in the flock at zero speed (J undefined)")
        self._true_views()

    def _true_views(self) -> None:
        """The attacker's relative views of the true states (spoofing channel only)."""
        if self.spoofs and self.relative:
            true_views(self.pos, self.vel, self.alive, self.ints, self.ipar, self.pending,
                       self.true_rel)  # fmt: skip

    def remove(self, k: int, birds: NDArray[np.int64]) -> float:
        """The attacker's one-shot removal in flock ``k`` (0-based bird indices).

        Returns the controller's reward of the removal in the options' ``reward`` mode:
        the change from ``J`` before to ``J`` after (plus the bonus if what is left is
        already a V).
        """
        if not self.pending[k]:
            raise RuntimeError(
                "a removal is only allowed once, at t = 0 of an RBG without named birds"
            )
        birds = np.unique(np.asarray(birds, dtype=np.int64).reshape(-1))
        n_remove = self.spec.removal_count
        if birds.size != n_remove or np.any((birds < 0) | (birds >= self.n_birds)):
            raise ValueError(
                f"the removal must name exactly R = {n_remove} distinct birds in "
                f"[0, {self.n_birds - 1}], got {birds.tolist()}"
            )
        j_before = self.J[k : k + 1].copy()
        self.alive[k, birds] = False
        self.disp[k] = 0.0
        self.pending[k] = False
        self._refresh(np.array([k]))
        reward = j_reward(self.options.reward, j_before, self.J[k : k + 1])[0]
        if self.ints[k, L.OUTCOME] == L.WON:
            reward += self.options.outcome_bonus
        return float(reward)

    def remove_many(self, idx: NDArray[np.int64], birds: NDArray[np.int64]) -> None:
        """Remove ``birds[n]`` (``R`` 0-based indices each) from flock ``idx[n]``, all
        flocks at ``t = 0`` with their removal due (no reward is computed)."""
        if not np.all(self.pending[idx]):
            raise RuntimeError(
                "a removal is only allowed once, at t = 0 of an RBG without named birds"
            )
        self.alive[idx[:, None], birds] = False
        self.pending[idx] = False
        self.disp[idx] = 0.0
        self._refresh(idx)

    def removal_from_scores(self, k: int, scores: NDArray[np.float64]) -> NDArray[np.int64]:
        """The ``R`` birds of flock ``k`` with the highest scores (ties: lower index)."""
        masked = np.where(self.alive[k], scores, -np.inf)
        return np.sort(np.argsort(-masked, kind="stable")[: self.spec.removal_count])

    # ------------------------------------------------------------------ stepping
    def advance(
        self,
        acc: NDArray[np.float64],
        disp: NDArray[np.float64] | None = None,
        active: NDArray[np.bool_] | None = None,
    ) -> None:
        """One step of the flocks ``active`` (default all).

        ``acc`` and ``disp`` are C-contiguous float64 ``(K, B, 2)`` in the units of
        their side (see the class parameters); ``disp=None``: no displacement.
        Results are in :attr:`reward`, :attr:`terminated`, :attr:`truncated`,
        :attr:`hits`, :attr:`disp` and the state arrays.

        Raises
        ------
        ValueError
            A NaN or infinite action (nothing is changed then).
        """
        self.ipar[L.HAS_DISP] = disp is not None
        status = self._advance(
            self.pos,
            self.vel,
            self.alive,
            self.ints,
            self.floats,
            acc,
            self._zero_disp if disp is None else disp,
            self._all if active is None else active,
            self.fpar,
            self.ipar,
            self.rel,
            self.disp,
        )
        self._true_views()
        if status:
            side = "controller" if status > 0 else "attacker"
            k = abs(status) - 1
            rejected = acc if status > 0 or disp is None else disp
            bad = np.argwhere(~np.isfinite(rejected[k]))[0]
            where = f"flock {k}, " if self.n_flocks > 1 else ""
            raise ValueError(
                f"the {side}'s action contains NaN or infinite values ({where}bird index "
                f"{int(bad[0])}); actions must be finite (huge finite values are "
                "clipped onto the bound)"
            )

    def infos(self, phases: NDArray[np.int64]) -> dict[str, NDArray]:
        """The flocks' info arrays as they are now, ``(K,)`` each and fresh: ``t``,
        ``J``, ``vm``, ``cv``, ``ub``, ``collisions`` (of the last step),
        ``total_collisions``, ``convergence_step``, ``phase`` (given) and ``outcome``
        (the outcome names)."""
        return {
            "t": self.t.copy(),
            "J": self.J.copy(),
            "vm": self.floats[:, L.VM].copy(),
            "cv": self.floats[:, L.CV].copy(),
            "ub": self.floats[:, L.UB].copy(),
            "collisions": self.hits.copy(),
            "total_collisions": self.total_collisions.copy(),
            "convergence_step": self.ints[:, L.CONVERGENCE].copy(),
            "phase": phases.copy(),
            "outcome": _OUTCOME_NAMES[self.outcome_code],
        }

    def game_figures(self, k: int) -> dict[str, Any]:
        """Flock ``k``'s running figure of its game, as the engine keeps it, under the
        keys :class:`~vformation_env.rendering.GameHud` gives the heads-up line: the
        energy game's ``out_of_v`` and ``energy`` (with ``max_out_of_v`` and
        ``max_energy``), the heading game's ``dheading`` (with ``theta_max``), the
        collision game's ``mindist`` (with ``d_danger``), and ``adversary`` (1-based)
        where one bird obeys the attacker; nothing for the other games."""
        spec = self.spec
        rule = spec.outcome_rule
        out: dict[str, Any] = {}
        if rule == "budget":
            out.update(
                out_of_v=int(self.ints[k, L.OUT_OF_V]),
                max_out_of_v=spec.out_of_v_budget,
                energy=float(self.floats[k, L.ENERGY]),
                max_energy=spec.energy_budget,
            )
        elif rule == "heading":
            out.update(dheading=float(self.floats[k, L.DHEADING]), theta_max=spec.heading_bound)
        elif rule == "collision":
            out.update(mindist=float(self.floats[k, L.MINDIST]), d_danger=spec.danger_distance)
        if spec.adversary_index >= 0:
            out["adversary"] = spec.adversary_index + 1
        return out

    @property
    def terminated(self) -> NDArray[np.bool_]:
        """Whether each flock's last step ended its game by termination (a new array)."""
        return self.ints[:, L.TERMINATED] != 0

    @property
    def truncated(self) -> NDArray[np.bool_]:
        """Whether each flock's last step spent its budget (a new array)."""
        return self.ints[:, L.TRUNCATED] != 0

    def step_result(self, k: int) -> tuple[float, bool, bool]:
        """``(reward, terminated, truncated)`` of flock ``k``'s last step (controller's
        reward)."""
        row = self.ints[k]
        return (
            float(self.floats[k, L.REWARD]),
            bool(row[L.TERMINATED]),
            bool(row[L.TRUNCATED]),
        )

    def won(self, k: int) -> bool:
        """Whether the controller has won flock ``k``'s game."""
        return bool(self.ints[k, L.OUTCOME] == L.WON)

    def outcome(self, k: int) -> str:
        """Flock ``k``'s ``info["outcome"]``: ``"running"``, ``"controller"`` or
        ``"attacker"``."""
        return OUTCOMES[self.ints[k, L.OUTCOME]]

    def convergence_step(self, k: int) -> int | None:
        """The step of the win in the counted window (None until won)."""
        return int(self.ints[k, L.CONVERGENCE]) if self.won(k) else None

    # ------------------------------------------------------------------ views
    def phase(self, k: int) -> int:
        """``PHASE_REMOVE``, ``PHASE_ATTACK`` or ``PHASE_FREE`` of flock ``k``."""
        if self.pending[k]:
            return PHASE_REMOVE
        return PHASE_ATTACK if self.t[k] < self._attack_window else PHASE_FREE

    def attacking(self, k: int) -> bool:
        """Whether the attacker's displacement applies at flock ``k``'s next step."""
        return bool(self.t[k] < self._attack_window) and self._n_disp > 0

    def seen_positions(self, k: int) -> NDArray[np.float64]:
        """The positions the controller observes in flock ``k`` ``(B, 2)`` (a fresh
        array): the true ones, plus in the spoofing channel the offsets the last step
        applied."""
        if self.spoofs:
            return self.pos[k] + self.disp[k]
        return self.pos[k].copy()

    def phases(self) -> NDArray[np.int64]:
        """:meth:`phase` of every flock, ``(K,)`` int64 (a fresh array)."""
        phases = np.where(self.t < self._attack_window, PHASE_ATTACK, PHASE_FREE)
        phases[self.pending] = PHASE_REMOVE
        return phases

    def full_observations(
        self, phases: NDArray[np.int64] | None = None, seen: bool = False
    ) -> dict[str, NDArray]:
        """The full observations of all flocks, batched (fresh arrays): ``pos``, ``vel``
        ``(K, B, 2)``, ``alive`` ``(K, B)`` int8, ``step`` and ``phase`` ``(K,)``.

        ``phases``: :meth:`phases`, if already computed; ``seen``: the controller's
        positions (:meth:`seen_positions`), else the true ones."""
        return {
            "pos": self.pos + self.disp if seen and self.spoofs else self.pos.copy(),
            "vel": self.vel.copy(),
            "alive": self.alive.astype(np.int8),
            "step": self.t.copy(),
            "phase": self.phases() if phases is None else phases,
        }

    def full_observation(self, k: int, seen: bool = False) -> dict[str, Any]:
        """The players' full observation of flock ``k`` (fresh copies); ``seen``: the
        controller's (:meth:`seen_positions`), else the true state."""
        return {
            "pos": self.seen_positions(k) if seen else self.pos[k].copy(),
            "vel": self.vel[k].copy(),
            "alive": self.alive[k].astype(np.int8),
            "step": int(self.t[k]),
            "phase": self.phase(k),
        }

    def observation(self, k: int) -> dict[str, Any] | NDArray[np.float32]:
        """Flock ``k``'s observation in the options' mode (fresh copies): the
        controller's when it is an agent, else the true state's."""
        if self.relative:
            return (self.rel if self._controller_view else self.true_rel)[k].copy()
        return self.full_observation(k, seen=self._controller_view)

    def observe(
        self, k: int, seen: bool | None = None
    ) -> tuple[dict[str, Any] | NDArray[np.float32], dict[str, Any]]:
        """``(observation, info)`` of flock ``k`` (fresh objects): what a step returns.

        ``seen``: the controller's observation (:meth:`seen_positions`, :attr:`rel`),
        else the true state's (:attr:`true_rel`); None: when the controller is an
        agent.
        """
        t, outcome, convergence, total, hits = self.ints[k, L.STEP : L.COLLISIONS + 1].tolist()
        j_val, vm, cv, ub = self.fit[k].tolist()
        if self.pending[k]:
            phase = PHASE_REMOVE
        else:
            phase = PHASE_ATTACK if t < self._attack_window else PHASE_FREE
        info = {
            "t": t,
            "J": j_val,
            "vm": vm,
            "cv": cv,
            "ub": ub,
            "collisions": hits,
            "total_collisions": total,
            "outcome": OUTCOMES[outcome],
            "convergence_step": convergence,
            "phase": phase,
        }
        shown = self._controller_view if seen is None else seen
        if self.relative:
            return (self.rel if shown else self.true_rel)[k].copy(), info
        obs = {
            "pos": self.seen_positions(k) if shown else self.pos[k].copy(),
            "vel": self.vel[k].copy(),
            "alive": self.alive[k].astype(np.int8),
            "step": t,
            "phase": phase,
        }
        return obs, info

    def info(self, k: int) -> dict[str, Any]:
        """The info dict of flock ``k`` after its last step or start."""
        t, outcome, convergence, total = self.clock[k].tolist()
        j_val, vm, cv, ub = self.fit[k].tolist()
        return {
            "t": t,
            "J": j_val,
            "vm": vm,
            "cv": cv,
            "ub": ub,
            "collisions": int(self.hits[k]),
            "total_collisions": total,
            "outcome": OUTCOMES[outcome],
            "convergence_step": convergence,
            "phase": self.phase(k),
        }
