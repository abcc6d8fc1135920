"""The attackers of the V-formation games (``docs/model.md``, "The attackers").

* :class:`RemoveBirdsAttacker` — RBG: one move at ``t = 0`` that removes ``R`` birds;
* :class:`RandomDisplacementAttacker` — RDG: ``R`` random birds per attack step,
  magnitude ``U[0, M]``, angle ``U[0, 2 pi]``;
* :class:`AMPCAttacker` — the AMPC game: the AMPC machinery maximising ``J`` (or, in
  the energy game, the predicted energy and steps out of a V).

Every attacker answers every phase of the observation: a removal mask ``(B,)`` of
0/1 when ``phase == 0`` (the RBG removal move), displacements ``(B, 2)`` otherwise
(zeros outside the attack window).

Choices the paper leaves open, made here for :class:`AMPCAttacker` (documented in
docs/ampc.md and tested):

* **Objective.** Plans are scored ``-min over tau of J(s_tau)`` with ``a = 0``: the
  attacker maximises the *lowest* ``J`` its plan reaches, i.e. it looks for
  displacements that keep the flock out of a V at every planned step (the controller
  wins with one V at one counted step).
* **Bird choice.** Every bird in the flock gets a planned displacement in the disc of
  radius ``M``; each planned step is projected onto the budget by the game's own rule
  (:func:`~vformation_env.games.project_displacement`: the ``R`` largest norms, ties to
  the lower index). The norms are the bird-choice scores, so PSO picks the birds and
  their displacements in one continuous search over ``2 B h`` variables, and every
  ``R``-sparse displacement with magnitudes ``<= M`` is reachable.
* **The heading game.** There (``spec.outcome_rule == "heading"``, ``docs/games.md``)
  the attacker plans with the heading attack of :mod:`agents.objectives`
  (``turn=True``): it maximises the controller's predicted incentive to turn the flock
  further from the mission heading (the heading at ``t = 0``), assuming the game's
  controller weight ``spec.heading_penalty``. Its level rule: horizons grow until a
  plan's predicted gain is positive (the controller is predicted to turn), or
  ``h = h_max``.
* **Levels.** The mirror of Algorithm 1 on a rising ``J``: at attack step ``t`` the
  level is ``l = J(s_t)`` of the observed state and the threshold is
  ``Delta = max(l, phi) / (W - t)`` with ``W`` the attack window; horizons
  ``h = 1..h_max`` are tried until the plan's predicted value ``J_hat = min_tau J``
  exceeds ``l + Delta`` (or ``h = h_max``), and its first displacement is applied.
* **The energy game.** There (``spec.outcome_rule == "budget"``) the attacker plans
  with the energy objective of :mod:`agents.objectives` by default: a plan's value is
  its predicted cost ``sum over tau of (UB(s_tau) - 1 + c [J(s_tau) >= phi])`` with
  ``c = E_max / K`` (``spec.max_energy / spec.max_out_of_v``): one planned state out
  of a V uses as large a share of the count budget ``K`` as ``c`` of energy uses of
  ``E_max``. Its level rule is the one above on the cost per step: the level is the
  observed state's cost ``l = UB(s_t) - 1 + c [J(s_t) >= phi]``, and horizons are
  tried until the plan's mean cost per planned step (its value over ``h``, so that
  horizons compare) exceeds ``l + Delta``, ``Delta = max(l, phi) / (W - t)``.
  ``objective="j"`` keeps the ``J``-maximising attack there.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.objectives import ATTACK_OBJECTIVES
from agents.planning import AttackPlanner, SearchPreset, get_preset
from vformation_env.config import check_int, check_real
from vformation_env.fitness import fitness_unchecked
from vformation_env.games import GameSpec, random_displacement
from vformation_env.players import (
    PHASE_ATTACK,
    PHASE_REMOVE,
    Observation,
    ScriptedPlayer,
    unpack_observation,
)

__all__ = [
    "AMPCAttacker",
    "RandomDisplacementAttacker",
    "RemoveBirdsAttacker",
    "removal_candidates",
    "removal_fitness",
    "worst_removal",
]

_STRATEGIES = ("worst", "random")


def _n_remove(spec: GameSpec) -> int:
    return spec.removal_count or 1


#: Removals whose ``J`` differ by less than this (relative to ``max(1, |J|)``) tie and
#: the first in lexicographic order (lowest bird numbers) wins. From an ideal V every
#: interior bird leaves ``J = 1`` up to ``2e-5`` (erf tails that depend on the heading),
#: far below the V threshold ``phi = 1e-3``: without a tolerance the choice would be
#: that noise.
TIE_TOLERANCE = 1e-4


def _first_max(scores: NDArray[np.float64]) -> int:
    top = float(np.max(scores))
    tol = TIE_TOLERANCE * max(1.0, abs(top)) if math.isfinite(top) else 0.0
    return int(np.flatnonzero(scores >= top - tol)[0])


def removal_candidates(alive: NDArray[np.bool_], n_remove: int) -> NDArray[np.int64]:
    """Every subset of ``n_remove`` birds of the flock, ``(C(B_alive, R), R)`` 0-based
    indices in lexicographic order."""
    idx = np.flatnonzero(alive)
    n_remove = check_int("n_remove", n_remove, low=1, high=max(1, idx.size - 2))
    return np.array(list(itertools.combinations(idx, n_remove)), dtype=np.int64)


def removal_fitness(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    alive: NDArray[np.bool_],
    candidates: NDArray[np.int64],
    config=None,
) -> NDArray[np.float64]:
    """``J`` of the flock after each candidate removal (one batched fitness call).

    Parameters
    ----------
    pos, vel : ndarray, shape ``(B, 2)``
    alive : bool ndarray, shape ``(B,)``
    candidates : int ndarray, shape ``(n, R)``
        0-based birds removed by each candidate.

    Returns
    -------
    ndarray, shape ``(n,)``
    """
    n = candidates.shape[0]
    masks = np.repeat(alive[None, :], n, axis=0)
    masks[np.arange(n)[:, None], candidates] = False
    out = fitness_unchecked(
        np.ascontiguousarray(np.broadcast_to(pos, (n,) + pos.shape), dtype=np.float64),
        np.ascontiguousarray(np.broadcast_to(vel, (n,) + vel.shape), dtype=np.float64),
        np.ascontiguousarray(masks),
        config,
    )
    return np.where(np.isnan(out[:, 0]), -np.inf, out[:, 0])


def worst_removal(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    alive: NDArray[np.bool_],
    n_remove: int,
    config=None,
) -> tuple[NDArray[np.int64], float]:
    """The removal of ``n_remove`` birds that leaves the highest ``J``.

    All ``C(B_alive, R)`` removals are scored by ``J`` of the flock without them;
    scores within :data:`TIE_TOLERANCE` of the best tie and the lowest bird numbers win.

    Parameters
    ----------
    pos, vel : ndarray, shape ``(B, 2)``
    alive : bool ndarray, shape ``(B,)``
    n_remove : int
        ``R``, ``1 <= R <= B_alive - 2``.
    config : FlockConfig, optional

    Returns
    -------
    birds : ndarray of int64, shape ``(R,)``
        0-based indices of the birds to remove.
    J : float
        ``J`` of the flock after that removal.
    """
    candidates = removal_candidates(alive, n_remove)
    j = removal_fitness(pos, vel, alive, candidates, config)
    best = _first_max(j)
    return candidates[best], float(j[best])


def _mask(birds: NDArray[np.int64], n_birds: int) -> NDArray[np.int8]:
    out = np.zeros(n_birds, dtype=np.int8)
    out[birds] = 1
    return out


class RemoveBirdsAttacker(ScriptedPlayer):
    """RBG attacker: removes ``R`` birds at ``t = 0``, then does nothing.

    Parameters
    ----------
    spec : GameSpec
        ``R`` is ``spec.n_remove`` (1 for games without it).
    birds : sequence of int, optional
        The birds to remove, numbered ``1..B`` as in the paper (bird 1 = left tip);
        exactly ``R`` distinct birds. When omitted, ``strategy`` chooses.
    strategy : {"worst", "random"}, default "worst"
        ``"worst"``: the ``R`` birds whose removal leaves the highest ``J``
        (:func:`worst_removal`: all ``C(B_alive, R)`` removals scored in one batched
        fitness call; near-equal scores tie and the lowest bird numbers win);
        ``"random"``: ``R`` birds of the flock drawn uniformly.

    Notes
    -----
    ``act`` returns the 0/1 removal mask ``(B,)`` when ``phase == 0``, zero
    displacements ``(B, 2)`` otherwise; ``info["removed"]`` lists the 0-based indices
    and ``info["J_after"]`` the ``J`` after the removal. Immediate ``J`` is a weak
    guide to how hard a removal is to repair: from an ideal V every interior bird
    leaves ``J = 1`` within :data:`TIE_TOLERANCE` (one follower loses its upwash), so
    ``"worst"`` removes bird 2 for ``R = 1``; for ``R = 2`` it removes birds 2 and 4
    (``J = 4``: two followers lose their upwash), which the paper's controller repairs
    in 83% of the games, while birds 2 and 3 (``J = 1``) stop it in 99%.
    """

    role = "attacker"

    def __init__(
        self,
        spec: GameSpec,
        birds: Any = None,
        strategy: str = "worst",
    ) -> None:
        super().__init__()
        if not isinstance(spec, GameSpec):
            raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
        if strategy not in _STRATEGIES:
            raise ValueError(f"strategy must be one of {_STRATEGIES}, got {strategy!r}")
        self.spec = spec
        self.strategy = strategy
        self.n_remove = _n_remove(spec)
        n_birds = spec.flock.n_birds
        self.birds: tuple[int, ...] | None = None
        if birds is not None:
            chosen = tuple(check_int("birds", b, low=1, high=n_birds) for b in np.atleast_1d(birds))
            if len(set(chosen)) != len(chosen) or len(chosen) != self.n_remove:
                raise ValueError(
                    f"birds must name exactly R = {self.n_remove} distinct birds in "
                    f"1..{n_birds}, got {birds!r}"
                )
            self.birds = tuple(sorted(chosen))

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        pos, vel, alive, _, phase = unpack_observation(observation)
        if phase != PHASE_REMOVE:
            return np.zeros_like(pos), {}
        info: dict[str, Any] = {}
        if self.birds is not None:
            chosen = np.asarray(self.birds, dtype=np.int64) - 1
            if not np.all(alive[chosen]):
                raise ValueError(f"birds {self.birds} are not all in the flock")
        elif self.strategy == "random":
            chosen = np.sort(
                self.np_random.choice(np.flatnonzero(alive), size=self.n_remove, replace=False)
            )
        else:
            chosen, _ = worst_removal(pos, vel, alive, self.n_remove, self.spec.flock)
        j_after = removal_fitness(pos, vel, alive, chosen[None, :], self.spec.flock)[0]
        info.update(removed=chosen.tolist(), J_after=float(j_after))
        return _mask(chosen, alive.size), info

    def __repr__(self) -> str:
        return f"RemoveBirdsAttacker(birds={self.birds}, strategy={self.strategy!r})"


class RandomDisplacementAttacker(ScriptedPlayer):
    """RDG attacker: each attack step displaces ``R`` birds drawn uniformly from the
    flock, each by magnitude ``U[0, M]`` at angle ``U[0, 2 pi]``
    (:func:`vformation_env.games.random_displacement`).

    Parameters
    ----------
    spec : GameSpec
        ``R = spec.displaced_per_step`` and ``M = spec.displacement_bound``.
    R : int, optional
        Override of ``R`` (``1 <= R <= B``).
    M : float, optional
        Override of ``M`` (``>= 0``).

    Notes
    -----
    Outside the attack window it returns zeros; in an RBG removal move it removes
    ``spec.n_remove`` random birds (a random remover).
    """

    role = "attacker"

    def __init__(self, spec: GameSpec, R: int | None = None, M: float | None = None) -> None:
        super().__init__()
        if not isinstance(spec, GameSpec):
            raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
        self.spec = spec
        n_birds = spec.flock.n_birds
        self.R = check_int("R", spec.displaced_per_step if R is None else R, low=0, high=n_birds)
        self.M = check_real("M", spec.displacement_bound if M is None else M, low=0.0)

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        pos, _, alive, _, phase = unpack_observation(observation)
        if phase == PHASE_REMOVE:
            chosen = self.np_random.choice(
                np.flatnonzero(alive), size=_n_remove(self.spec), replace=False
            )
            return _mask(np.sort(chosen), alive.size), {"removed": sorted(chosen.tolist())}
        if phase != PHASE_ATTACK or self.R == 0:
            return np.zeros_like(pos), {}
        disp = random_displacement(alive, self.R, self.M, self.np_random)
        return disp, {"birds": np.flatnonzero(np.any(disp != 0.0, axis=1)).tolist()}

    def __repr__(self) -> str:
        return f"RandomDisplacementAttacker(R={self.R}, M={self.M})"


#: The AMPC attacker's default search: the controller's default variant (one polar and
#: one Cartesian swarm per horizon) with the paper's budget.
ATTACK_PRESET = "default"


class AMPCAttacker(ScriptedPlayer):
    """The AMPC attacker: plans which ``R`` birds to displace and how (``<= M``),
    maximising ``J`` under the model ``a = 0`` (see the module docstring for the
    objective, the bird-choice encoding and the level rule).

    Parameters
    ----------
    spec : GameSpec
        ``R``, ``M`` and the attack window come from the displacement game.
    preset : str or SearchPreset, default "default"
        PSO budget and search variant (:data:`agents.planning.PRESETS`); the objective
        limit of the presets is ignored unless set explicitly (no limit).
    h_max : int, default 5
        Largest horizon, ``>= 1``.
    beta : float, optional
        Particles ``p = 2 beta B_alive h``; the preset's value when omitted.
    m : int, optional
        Length ``W`` of the attack window used by the level rule;
        ``spec.attack_window`` (or ``spec.max_steps`` if 0) when omitted.
    phi : float, optional
        Floor of the level threshold (``spec.flock.phi``).
    R, M : optional
        Overrides of ``spec.displaced_per_step`` and ``spec.displacement_bound``.
    turn : bool, optional
        Plan the heading attack (maximise the controller's incentive to turn) instead
        of maximising ``J``; the game's choice (``spec.outcome_rule == "heading"``)
        when omitted.
    objective : {"j", "energy"}, optional
        ``"energy"``: maximise the energy game's predicted cost (the energy game's
        default, ``spec.outcome_rule == "budget"``; it needs that game's budgets);
        ``"j"``: maximise the lowest planned ``J`` (every other game's, and the only
        one with ``turn``).
    **search
        Overrides of :class:`~agents.planning.SearchPreset` fields.

    Notes
    -----
    ``act`` returns displacements ``(B, 2)`` with at most ``R`` non-zero rows, each of
    norm ``<= M``; ``info`` has ``horizon``, ``predicted_J`` (the plan's
    ``min_tau J``), ``pso_iterations``, ``evaluations``, ``horizons_tried``,
    ``level``, ``delta`` and ``birds`` (0-based indices displaced); with the energy
    objective ``predicted_J`` is NaN and ``predicted_cost`` is the plan's mean cost
    per planned step (``level`` is then a cost). In an RBG removal
    move it removes the worst birds (:func:`worst_removal`).
    """

    role = "attacker"

    def __init__(
        self,
        spec: GameSpec,
        preset: str | SearchPreset = ATTACK_PRESET,
        h_max: int = 5,
        beta: float | None = None,
        m: int | None = None,
        phi: float | None = None,
        R: int | None = None,
        M: float | None = None,
        turn: bool | None = None,
        objective: str | None = None,
        **search: Any,
    ) -> None:
        super().__init__()
        if not isinstance(spec, GameSpec):
            raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
        if turn is not None and not isinstance(turn, bool):
            raise ValueError(f"turn must be a bool or None, got {turn!r}")
        self.spec = spec
        n_birds = spec.flock.n_birds
        self.h_max = check_int("h_max", h_max, low=1)
        window = spec.attack_window or spec.max_steps
        self.m = check_int("m", window if m is None else m, low=1)
        self.phi = check_real("phi", spec.flock.phi if phi is None else phi, low=0.0, low_open=True)
        self.R = check_int("R", spec.displaced_per_step if R is None else R, low=0, high=n_birds)
        self.M = check_real("M", spec.displacement_bound if M is None else M, low=0.0)
        base = get_preset(preset, beta=beta, **search)
        if search.get("objective_limit") is None:
            # the controller presets' limits are J targets; the attacker has none
            base = base.replace(objective_limit=None)
        self.preset = base
        #: the heading attack (the heading game): the controller's incentive to turn
        self.turn = spec.outcome_rule == "heading" if turn is None else turn
        budget = spec.outcome_rule == "budget"
        if objective is None:
            objective = "energy" if budget and not self.turn else "j"
        if objective not in ATTACK_OBJECTIVES:
            raise ValueError(f"objective must be one of {ATTACK_OBJECTIVES}, got {objective!r}")
        if objective == "energy" and not budget:
            raise ValueError(
                f"objective='energy' needs the energy game (its budgets), got {spec.name!r}"
            )
        if objective == "energy" and self.turn:
            raise ValueError("objective='energy' cannot be combined with turn=True")
        self.objective = objective
        #: c: the cost of a planned state out of a V, in UB - 1 units (E_max / K)
        self.out_weight = (
            spec.max_energy / max(spec.max_out_of_v, 1) if objective == "energy" else 0.0
        )
        self.planner = AttackPlanner(
            spec.flock, self.preset, max(self.R, 1), self.M, self.turn, spec.heading_penalty,
            self.objective, self.out_weight,
        )  # fmt: skip
        self._previous: NDArray[np.float64] | None = None
        self._last_t: int | None = None

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> None:
        """New game: forget the warm-start plan and the mission heading; reseed."""
        super().reset(seed)
        self._previous = None
        self._last_t = None

    def threshold(self, t: int, level: float) -> float:
        """``Delta = max(level, phi) / (m - t)`` (``/ 1`` past the window)."""
        return max(level, self.phi) / max(self.m - t, 1)

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        pos, vel, alive, t, phase = unpack_observation(observation)
        if phase == PHASE_REMOVE:
            chosen, j_after = worst_removal(pos, vel, alive, _n_remove(self.spec), self.spec.flock)
            return _mask(chosen, alive.size), {"removed": chosen.tolist(), "J_after": j_after}
        zero = np.zeros_like(pos)
        if phase != PHASE_ATTACK or self.R == 0 or self.M == 0.0 or not np.any(alive):
            return zero, {"horizon": 0, "birds": []}
        new_game = self._last_t is None or t <= self._last_t
        if self._last_t is not None and t <= self._last_t:
            self._previous = None  # a new game without reset()
        if self.turn and new_game:
            # the mission heading: the flock's when the attacker first sees it (t = 0)
            self.planner.mission = tuple(vel[alive].sum(axis=0).tolist())
        self._last_t = t
        terms = fitness_unchecked(
            np.ascontiguousarray(pos[None]), np.ascontiguousarray(vel[None]),
            np.ascontiguousarray(alive[None]), self.spec.flock,
        )[0]  # fmt: skip
        energy = self.objective == "energy"
        level = float(terms[0])
        if energy:  # the observed state's cost, on the plan value's scale
            out_of_v = self.out_weight if terms[0] >= self.spec.flock.phi else 0.0
            level = float(terms[3] - 1.0) + out_of_v
        delta = self.threshold(t, level)
        info: dict[str, Any] = {
            "pso_iterations": 0,
            "evaluations": 0,
            "horizons_tried": [],
            "level": level,
            "delta": delta,
        }
        plan = None
        for h in range(1, self.h_max + 1):
            plan = self.planner.plan(pos, vel, alive, h, self.np_random, self._previous)
            info["pso_iterations"] += plan.iterations
            info["evaluations"] += plan.evaluations
            info["horizons_tried"].append(h)
            if self.turn:
                reached = plan.value < 0.0
            elif energy:
                reached = -plan.value / h - level > delta
            else:
                reached = -plan.value - level > delta
            if reached:
                break
        assert plan is not None
        self._previous = plan.vectors
        disp = plan.vectors[0].copy()
        if self.turn:
            info["predicted_gain"] = -plan.value
        if energy:
            info["predicted_cost"] = -plan.value / plan.horizon
        info.update(
            horizon=plan.horizon,
            predicted_J=math.nan if (self.turn or energy) else -plan.value,
            encoding=plan.encoding,
            birds=np.flatnonzero(np.any(disp != 0.0, axis=1)).tolist(),
        )
        return disp, info

    def __repr__(self) -> str:
        return (
            f"AMPCAttacker(preset={self.preset.name!r}, h_max={self.h_max}, R={self.R}, "
            f"M={self.M}, m={self.m}"
            + (", turn=True" if self.turn else "")
            + (", objective='energy'" if self.objective == "energy" else "")
            + ")"
        )
