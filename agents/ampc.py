"""The AMPC controller (the paper's Algorithm 1) and fixed-horizon MPC.

Adaptive-horizon MPC (``docs/model.md``, "AMPC"). At step ``i`` (time ``t = i - 1``) the
controller observes the real state ``s_t`` and sets its level ``l_{i-1} = J(s_t)`` and
threshold ``Delta_i`` (``Delta_1 = (l_0 - phi) / m``, ``Delta_{i+1} = l_i / (m - i)``).
It then plans with PSO for ``h = 1, 2, ...``: the plan's value ``J_hat`` is the lowest
``J`` the plan reaches within ``h`` steps (:mod:`agents.objectives`). As soon as
``l_{i-1} - J_hat > Delta_i`` or ``h = h_max`` it applies the plan's first acceleration
and records ``h`` as the step's horizon; otherwise it plans again with ``h + 1``. The
PSO objective limit is ``phi`` (a swarm stops once it finds a V). The controller stops
(zero acceleration, horizon 0) once ``l < phi`` or the budget of ``m`` actions is spent;
in a displacement game, while the flock is already a V inside the attack window, it
plans with ``h = 1`` and applies that plan without a level test.

Fixed-horizon MPC (:class:`MPCController`) is the same loop with one horizon and no
level test.

Search presets (:data:`agents.planning.PRESETS`; docs/ampc.md has the measurements):

=============  =====================================================================
``paper``      ``p = 20 B h``, MATLAB stopping rules (``200 nvars`` iterations, stall
               window 20, tolerance 1e-6), objective limit ``phi``, polar encoding,
               one swarm: the literal search.
``reference``  the authors' C budget: ``p = max(300, 20 nvars)``, always
               ``100 nvars`` iterations (no stall rule), best of 5 swarms, stop at
               ``J <= 1e-4``, polar encoding. Very slow; for fidelity and benchmarks.
``default``    ``paper``'s budget per swarm, but the better of one polar and one
               Cartesian swarm per horizon (docs/model.md, "Readings where the
               paper is ambiguous": the PSO encoding; measured in docs/ampc.md).
=============  =====================================================================

In the heading game (``docs/games.md``) the controller's objective is ``J + w *
dev^2`` (``w = spec.heading_penalty``, ``dev`` the flock's heading deviation in
radians from the mission heading, the heading it observes at ``t = 0``): the plans'
``J_hat`` and the level ``l`` both use it, so Algorithm 1's test compares like with
like. With ``w = 0`` (every paper game) nothing changes. In the collision game
(``docs/games.md``) the controller plans on what it observes (spoofed positions in the
spoofing channel) and, in the bird channel, every bird, the adversary included (its
plan for it is ignored; ``plan_adversary=False`` plans the others only): every other
game takes neither path.

All three adapt the PSO inertia after every iteration (``adapt_inertia_on_stall``,
measured in docs/ampc.md). Any preset field can be overridden by keyword.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.planning import ControlPlanner, Plan, SearchPreset, get_preset
from vformation_env.config import check_int, check_real
from vformation_env.fitness import fitness_unchecked
from vformation_env.games import GameSpec
from vformation_env.players import (
    PHASE_ATTACK,
    PHASE_REMOVE,
    Observation,
    ScriptedPlayer,
    unpack_observation,
)

__all__ = ["AMPCController", "LevelSchedule", "MPCController", "heading_deviation"]


class LevelSchedule:
    """The level bookkeeping of Algorithm 1.

    Parameters
    ----------
    phi : float
        Target: a state with ``J < phi`` is a V.
    m : int
        Step budget.

    Attributes
    ----------
    i : int or None
        Index of the action about to be chosen (``t + 1``); ``None`` before a game.
    level : float
        ``l_{i-1}``, the real ``J`` of the state the controller plans from.
    delta : float
        ``Delta_i``.
    history : list of (int, float, float)
        ``(t, level, delta)`` at every observed step.

    Notes
    -----
    ``observe(t, J)`` is called with each real state ``s_t``: at ``t = 0`` it sets
    ``l_0`` and ``Delta_1 = (l_0 - phi) / m``; at ``t >= 1`` it sets ``l_t`` and
    ``Delta_{t+1} = l_t / (m - t)`` (``/ 1`` once ``t >= m``, past the budget). Because
    the level is the real ``J`` of the state reached (not the predicted one), a level
    can rise.
    """

    def __init__(self, phi: float, m: int) -> None:
        self.phi = check_real("phi", phi, low=0.0, low_open=True)
        self.m = check_int("m", m, low=1)
        self.reset()

    def reset(self) -> None:
        """Forget the game."""
        self.i: int | None = None
        self.level = math.inf
        self.delta = math.inf
        self.history: list[tuple[int, float, float]] = []

    def observe(self, t: int, j_value: float) -> None:
        """Record the real state ``s_t`` (its ``J``) the next action is planned from."""
        if t == 0:
            self.delta = (j_value - self.phi) / self.m
        else:
            self.delta = j_value / max(self.m - t, 1)
        self.level = j_value
        self.i = t + 1
        self.history.append((t, self.level, self.delta))

    def improved(self, j_hat: float) -> bool:
        """The level test ``l_{i-1} - J_hat > Delta_i``."""
        return self.level - j_hat > self.delta

    @property
    def reached(self) -> bool:
        """``l_{i-1} < phi``: the flock is a V."""
        return self.level < self.phi

    @property
    def spent(self) -> bool:
        """The budget of ``m`` actions is spent."""
        return self.i is not None and self.i > self.m


class AMPCController(ScriptedPlayer):
    """Adaptive-horizon MPC controller (the paper's Algorithm 1).

    Parameters
    ----------
    spec : GameSpec
        The game; supplies the flock model (``spec.flock``) and the default budget.
    preset : str or SearchPreset, default "default"
        ``"paper"``, ``"reference"`` or ``"default"`` (see the module docstring).
    h_max : int, default 5
        Largest horizon, ``>= 1``.
    beta : float, optional
        Particles ``p = 2 beta B_alive h`` (with the preset's minimum); the preset's
        value (10 for ``paper``/``default``, 20 for ``reference``) when omitted.
    m : int, optional
        Step budget of Algorithm 1; ``spec.max_steps`` when omitted.
    phi : float, optional
        V threshold and PSO objective limit; ``spec.flock.phi`` when omitted.
    heading_weight : float, optional
        ``w >= 0`` of the heading term (see the module docstring);
        ``spec.heading_penalty`` (0 except in the heading game) when omitted.
    plan_adversary : bool, default True
        In the collision game's bird channel (``spec.adversary_index >= 0``): True
        plans the adversary as a bird of the flock (the game ignores the plan's
        acceleration for it; docs/games.md has why this is the default); False plans
        the other birds only, the adversary observed as a bird out of the flock. No
        effect in the other games.
    **search
        Overrides of :class:`~agents.planning.SearchPreset` fields, e.g.
        ``encodings=("cartesian",)``, ``warm_start=True``,
        ``adapt_inertia_on_stall=False``, ``n_swarms=2``.

    Raises
    ------
    ValueError
        On an invalid option (the message names it).

    Notes
    -----
    ``act`` returns accelerations ``(B, 2)`` and an info dict with ``horizon`` (the
    horizon of the applied plan; 0 when stopped), ``predicted_J`` (its ``J_hat``),
    ``pso_iterations`` and ``evaluations`` (summed over the horizons tried),
    ``horizons_tried``, ``level`` (``l_{i-1}``), ``delta`` (``Delta_i``), ``encoding``
    (of the winning swarm) and ``mode`` (``"level"``, ``"fixed"``, ``"hold_v"`` or
    ``"stopped"``).

    Examples
    --------
    >>> from vformation_env.games import RemoveBirdsGame
    >>> from vformation_env.match import play_match
    >>> spec = RemoveBirdsGame(removed=(1,))
    >>> play_match(spec, AMPCController(spec), seed=0).convergence_step  # a tip: a V
    0
    """

    role = "controller"

    def __init__(
        self,
        spec: GameSpec,
        preset: str | SearchPreset = "default",
        h_max: int = 5,
        beta: float | None = None,
        m: int | None = None,
        phi: float | None = None,
        heading_weight: float | None = None,
        plan_adversary: bool = True,
        **search: Any,
    ) -> None:
        super().__init__()
        if not isinstance(spec, GameSpec):
            raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
        if not isinstance(plan_adversary, bool):
            raise ValueError(f"plan_adversary must be a bool, got {plan_adversary!r}")
        #: the bird left out of the plans (the collision game's adversary; -1: none)
        self.skip = -1 if plan_adversary else spec.adversary_index
        self.spec = spec
        self.config = spec.flock
        self.h_max = check_int("h_max", h_max, low=1)
        self.m = check_int("m", spec.max_steps if m is None else m, low=1)
        self.phi = check_real("phi", spec.flock.phi if phi is None else phi, low=0.0, low_open=True)
        weight = spec.heading_penalty if heading_weight is None else heading_weight
        self.heading_weight = check_real("heading_weight", weight, low=0.0)
        self.preset = get_preset(preset, beta=beta, **search)
        self.planner = ControlPlanner(self.config, self.preset, self.phi, self.heading_weight)
        self.levels = LevelSchedule(self.phi, self.m)
        self._previous: NDArray[np.float64] | None = None
        self._last_t: int | None = None

    # ------------------------------------------------------------------ horizons
    def _horizons(self) -> range:
        return range(1, self.h_max + 1)

    def _accept(self, plan: Plan) -> bool:
        return plan.horizon >= self.h_max or self.levels.improved(plan.value)

    @property
    def _mode(self) -> str:
        return "level"

    # ------------------------------------------------------------------ policy API
    def reset(self, seed: int | np.random.SeedSequence | None = None) -> None:
        """Start a new game: clear the levels and the warm-start plan; reseed."""
        super().reset(seed)
        self.levels.reset()
        self._previous = None
        self._last_t = None

    def act(self, observation: Observation) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """Accelerations ``(B, 2)`` for the observed state, and the step's info."""
        pos, vel, alive, t, phase = unpack_observation(observation)
        if self.skip >= 0:
            alive = alive.copy()
            alive[self.skip] = False  # plan a V of the others
        if t == 0 or (self._last_t is not None and t <= self._last_t):
            # a new game without reset(): start the levels and the warm start afresh
            self.levels.reset()
            self._previous = None
        new_game = t == 0 or self._last_t is None or t <= self._last_t
        if self.heading_weight > 0.0 and np.any(alive) and new_game:
            # the mission heading: the flock's heading when the controller first sees it
            self.planner.mission = tuple(vel[alive].sum(axis=0).tolist())
        self._last_t = t
        j_now = float(_fitness(pos, vel, alive, self.config))
        if self.heading_weight > 0.0 and np.any(alive):
            j_now += self.heading_weight * heading_deviation(vel, alive, self.planner.mission) ** 2
        self.levels.observe(t, j_now)
        info: dict[str, Any] = {
            "horizon": 0,
            "predicted_J": j_now,
            "pso_iterations": 0,
            "evaluations": 0,
            "horizons_tried": [],
            "level": self.levels.level,
            "delta": self.levels.delta,
            "encoding": None,
            "mode": "stopped",
        }
        zero = np.zeros_like(pos)
        if phase == PHASE_REMOVE or not np.any(alive):
            return zero, info
        if self.levels.reached:
            if phase != PHASE_ATTACK:
                return zero, info
            horizons: range | tuple[int, ...] = (1,)
            mode = "hold_v"
        elif self.levels.spent:
            return zero, info
        else:
            horizons = self._horizons()
            mode = self._mode
        plan = None
        for h in horizons:
            plan_h = self.planner.plan(pos, vel, alive, h, self.np_random, self._previous)
            info["pso_iterations"] += plan_h.iterations
            info["evaluations"] += plan_h.evaluations
            info["horizons_tried"].append(h)
            plan = plan_h
            if mode == "hold_v" or self._accept(plan_h):
                break
        assert plan is not None
        self._previous = plan.vectors
        info.update(horizon=plan.horizon, predicted_J=plan.value, encoding=plan.encoding, mode=mode)
        return plan.vectors[0].copy(), info

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(preset={self.preset.name!r}, h_max={self.h_max}, "
            f"m={self.m}, phi={self.phi}"
            + (f", heading_weight={self.heading_weight}" if self.heading_weight else "")
            + ")"
        )


class MPCController(AMPCController):
    """Fixed-horizon MPC: Algorithm 1's loop with one horizon and no level test.

    Parameters
    ----------
    spec : GameSpec
    horizon : int, default 1
        The horizon of every planning call, ``>= 1``.
    preset, beta, m, phi, heading_weight, plan_adversary, **search
        As for :class:`AMPCController`.
    """

    def __init__(
        self,
        spec: GameSpec,
        horizon: int = 1,
        preset: str | SearchPreset = "default",
        beta: float | None = None,
        m: int | None = None,
        phi: float | None = None,
        heading_weight: float | None = None,
        plan_adversary: bool = True,
        **search: Any,
    ) -> None:
        horizon = check_int("horizon", horizon, low=1)
        super().__init__(
            spec, preset=preset, h_max=horizon, beta=beta, m=m, phi=phi,
            heading_weight=heading_weight, plan_adversary=plan_adversary, **search,
        )  # fmt: skip
        self.horizon = horizon

    def _horizons(self) -> range:
        return range(self.horizon, self.horizon + 1)

    def _accept(self, plan: Plan) -> bool:
        return True

    @property
    def _mode(self) -> str:
        return "fixed"

    def __repr__(self) -> str:
        return (
            f"MPCController(horizon={self.horizon}, preset={self.preset.name!r}, m={self.m}, "
            f"phi={self.phi})"
        )


def heading_deviation(
    vel: NDArray[np.float64], alive: NDArray[np.bool_], mission: tuple[float, float]
) -> float:
    """Angle in radians, in ``(-pi, pi]``, from the direction ``mission`` to the mean
    velocity of the birds ``alive`` (``vel`` ``(B, 2)``)."""
    sx, sy = vel[alive].sum(axis=0).tolist()
    mc, ms = mission
    return math.atan2(mc * sy - ms * sx, mc * sx + ms * sy)


def _fitness(pos: NDArray, vel: NDArray, alive: NDArray[np.bool_], config) -> float:
    """``J`` of one observed state (``inf`` if a bird in the flock has zero speed)."""
    out = fitness_unchecked(
        np.ascontiguousarray(pos[None], dtype=np.float64),
        np.ascontiguousarray(vel[None], dtype=np.float64),
        np.ascontiguousarray(alive[None], dtype=np.bool_),
        config,
    )
    return float(out[0, 0])
