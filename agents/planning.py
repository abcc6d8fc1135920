"""Search presets and the PSO planners shared by the AMPC controller and attacker.

A :class:`SearchPreset` is the PSO budget and the search variant (encodings, warm
start, inertia rule) of one planning call; :class:`ControlPlanner` and
:class:`AttackPlanner` turn a state and a horizon into the best plan found
(:class:`Plan`). The level logic of Algorithm 1 lives in :mod:`agents.ampc`.

One planning call at horizon ``h`` runs, for each encoding of the preset in order, one
:func:`agents.pso.particleswarm` call (``n_swarms`` independent swarms inside it, the
authors' best-of-k) on the compiled objective of :mod:`agents.objectives`, and keeps
the best plan (strictly better; ties go to the earlier encoding). With ``warm_start``
each swarm's initial particles include the previous step's plan shifted by one step
(its first action dropped, a zero action appended, truncated or zero-padded to ``h``)
and the zero plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.objectives import ENCODINGS, AttackProblem, ControlProblem
from agents.pso import PSOOptions, particleswarm
from vformation_env.config import FlockConfig

__all__ = ["AttackPlanner", "ControlPlanner", "Plan", "SearchPreset", "PRESETS", "get_preset"]


@dataclass(frozen=True)
class SearchPreset:
    """PSO budget and search variant of a planner (validated; ValueError names the field).

    For horizon ``h`` and ``B_alive`` birds in the flock there are
    ``nvars = 2 * B_alive * h`` decision variables.

    Parameters
    ----------
    name : str
        Label (reported in the players' ``info``).
    beta : float, default 10
        Particles ``p = max(min_particles, ceil(2 * beta * B_alive * h))`` (the paper's
        ``p = 2 beta B h``), ``beta > 0``.
    min_particles : int, default 2
        Smallest swarm, ``>= 2`` (the authors' C code: 300).
    iters_per_var : int, default 200
        ``max_iter = iters_per_var * nvars`` (MATLAB: 200, the authors' C code: 100),
        ``>= 1``.
    stall_iters : int or None, default 20
        MATLAB's stall window; ``None`` disables the stall rule (the C code).
    func_tol : float, default 1e-6
        Tolerance of the stall rule, ``>= 0``.
    objective_limit : float or None, default None
        A swarm stops once its best value is ``<= objective_limit``; ``None`` means the
        player's ``phi`` for the controller and no limit for the attacker.
    n_swarms : int, default 1
        Independent swarms per encoding and horizon; the best is kept, ``>= 1``.
    encodings : tuple of {"polar", "cartesian"}, default ("polar",)
        One PSO call per encoding (distinct, non-empty); the better plan wins.
    warm_start : bool, default False
        Seed the swarms with the previous plan shifted by one step and the zero plan.
    adapt_inertia_on_stall : bool, default True
        :class:`~agents.pso.PSOOptions` inertia rule: ``True`` adapts the inertia after
        every iteration (the authors' C port, MATLAB's shipped ``pswcore``), ``False``
        only after improving ones (MATLAB's documentation).
    initial_velocity_scale : float, default 1.0
        Initial particle velocities uniform in ``+-scale * (ub - lb)``, ``>= 0``.
    zero_velocity_at_bounds : bool, default True
        MATLAB's bound handling (a clipped component's velocity is set to 0).
    """

    name: str = "custom"
    beta: float = 10.0
    min_particles: int = 2
    iters_per_var: int = 200
    stall_iters: int | None = 20
    func_tol: float = 1e-6
    objective_limit: float | None = None
    n_swarms: int = 1
    encodings: tuple[str, ...] = ("polar",)
    warm_start: bool = False
    adapt_inertia_on_stall: bool = True
    initial_velocity_scale: float = 1.0
    zero_velocity_at_bounds: bool = True

    def __post_init__(self) -> None:
        set_ = object.__setattr__

        def fail(name: str, allowed: str) -> None:
            raise ValueError(f"{name} must be {allowed}, got {getattr(self, name)!r}")

        def as_int(name: str, low: int, optional: bool = False) -> None:
            value = getattr(self, name)
            if value is None and optional:
                return
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < low:
                fail(name, f"an integer >= {low}" + (" or None" if optional else ""))
            set_(self, name, int(value))

        def as_real(name: str, low: float, open_low: bool, optional: bool = False) -> None:
            value = getattr(self, name)
            if value is None and optional:
                return
            ok = isinstance(value, int | float | np.floating | np.integer) and not isinstance(
                value, bool
            )
            x = float(value) if ok else math.nan
            if not math.isfinite(x) or (x <= low if open_low else x < low):
                rel = ">" if open_low else ">="
                fail(name, f"a finite number {rel} {low}" + (" or None" if optional else ""))
            set_(self, name, x)

        if not isinstance(self.name, str):
            fail("name", "a string")
        as_real("beta", 0.0, True)
        as_int("min_particles", 2)
        as_int("iters_per_var", 1)
        as_int("stall_iters", 1, optional=True)
        as_real("func_tol", 0.0, False)
        if self.objective_limit is not None:
            lim = self.objective_limit
            if isinstance(lim, bool) or not isinstance(lim, int | float) or math.isnan(lim):
                fail("objective_limit", "a float (not NaN) or None")
            set_(self, "objective_limit", float(lim))
        as_int("n_swarms", 1)
        enc = self.encodings
        if isinstance(enc, str):
            enc = (enc,)
        try:
            enc = tuple(enc)
        except TypeError:
            fail("encodings", f"a non-empty tuple of distinct names from {ENCODINGS}")
        if not enc or len(set(enc)) != len(enc) or any(e not in ENCODINGS for e in enc):
            fail("encodings", f"a non-empty tuple of distinct names from {ENCODINGS}")
        set_(self, "encodings", enc)
        for name in ("warm_start", "adapt_inertia_on_stall", "zero_velocity_at_bounds"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                fail(name, "a bool")
            set_(self, name, bool(getattr(self, name)))
        as_real("initial_velocity_scale", 0.0, False)

    def replace(self, **changes: Any) -> SearchPreset:
        """A validated copy with some fields changed; unknown names raise ValueError."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown search option(s) {unknown}; known: {sorted(known)}")
        return replace(self, **changes)

    def swarm_size(self, n_fly: int, horizon: int) -> int:
        """Particles for ``n_fly`` birds in the flock and horizon ``h``."""
        return max(self.min_particles, math.ceil(2.0 * self.beta * n_fly * horizon))

    def pso_options(self, n_fly: int, horizon: int, limit: float) -> PSOOptions:
        """The :class:`~agents.pso.PSOOptions` of one PSO call."""
        nvars = 2 * n_fly * horizon
        return PSOOptions(
            n_particles=self.swarm_size(n_fly, horizon),
            max_iter=self.iters_per_var * nvars,
            stall_iters=self.stall_iters,
            func_tol=self.func_tol,
            objective_limit=limit,
            adapt_inertia_on_stall=self.adapt_inertia_on_stall,
            initial_velocity_scale=self.initial_velocity_scale,
            zero_velocity_at_bounds=self.zero_velocity_at_bounds,
            n_swarms=self.n_swarms,
            compare_zero=True,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["encodings"] = list(self.encodings)
        return out


#: The controller's presets. ``paper``: the paper's budget with MATLAB's stopping rules
#: and the literal polar search. ``reference``: the authors' C budget. ``default``: the
#: best faithful search variant measured (docs/ampc.md, benchmarks/ampc_variants.py).
PRESETS: dict[str, SearchPreset] = {
    "paper": SearchPreset(name="paper", encodings=("polar",), adapt_inertia_on_stall=True),
    "reference": SearchPreset(
        name="reference",
        beta=20.0,
        min_particles=300,
        iters_per_var=100,
        stall_iters=None,
        objective_limit=1e-4,
        n_swarms=5,
        encodings=("polar",),
        adapt_inertia_on_stall=True,
    ),
    "default": SearchPreset(
        name="default", encodings=("polar", "cartesian"), adapt_inertia_on_stall=True
    ),
}


def get_preset(preset: str | SearchPreset, **overrides: Any) -> SearchPreset:
    """A preset by name (or as given) with some fields overridden.

    Raises
    ------
    ValueError
        Unknown preset name or option, or an invalid value (the message names it).
    """
    if isinstance(preset, SearchPreset):
        base = preset
    elif isinstance(preset, str) and preset in PRESETS:
        base = PRESETS[preset]
    else:
        raise ValueError(
            f"preset must be one of {sorted(PRESETS)} or a SearchPreset, got {preset!r}"
        )
    changes = {k: v for k, v in overrides.items() if v is not None}
    return base.replace(**changes) if changes else base


@dataclass(frozen=True)
class Plan:
    """Best plan of one planning call.

    Attributes
    ----------
    vectors : ndarray, shape ``(h, B, 2)``
        Planned accelerations (controller) or projected displacements (attacker);
        zero rows for removed birds. ``vectors[0]`` is the action to apply.
    value : float
        Objective value of the plan (controller: ``min_tau J``; attacker: ``-min_tau J``).
    horizon : int
    encoding : str
        Encoding of the PSO call that found it.
    iterations : int
        PSO iterations of the winning swarm of each PSO call, summed over encodings.
    evaluations : int
        Objective evaluations (plans scored), all swarms and encodings.
    used_zero : bool
        Whether the returned plan is the zero plan (PSO's final check).
    """

    vectors: NDArray[np.float64]
    value: float
    horizon: int
    encoding: str
    iterations: int
    evaluations: int
    used_zero: bool


def _shifted(previous: NDArray[np.float64] | None, horizon: int, n_birds: int) -> NDArray | None:
    """The previous plan without its first step, zero-padded or truncated to ``horizon``."""
    if previous is None or previous.shape[0] < 2 or previous.shape[1] != n_birds:
        return None
    out = np.zeros((horizon, n_birds, 2))
    tail = previous[1 : 1 + horizon]
    out[: tail.shape[0]] = tail
    return out


class _Planner:
    """PSO over the encodings of a preset, with optional warm start.

    ``heading_weight`` and ``mission`` (the mission heading, a direction ``(x, y)``;
    the player sets it at the start of a game) are passed to the problems: the heading
    term of the heading game (:mod:`agents.objectives`; 0: none).
    """

    def __init__(
        self, config: FlockConfig, preset: SearchPreset, heading_weight: float = 0.0
    ) -> None:
        self.config = config
        self.preset = preset
        self.heading_weight = float(heading_weight)
        self.mission: tuple[float, float] = (1.0, 0.0)

    def _problem(self, pos, vel, alive, horizon: int, encoding: str):
        raise NotImplementedError

    def _vectors(self, problem, x: NDArray[np.float64]) -> NDArray[np.float64]:
        raise NotImplementedError

    def _limit(self) -> float:
        raise NotImplementedError

    def plan(
        self,
        pos: NDArray[np.float64],
        vel: NDArray[np.float64],
        alive: NDArray[np.bool_],
        horizon: int,
        rng: np.random.Generator,
        previous: NDArray[np.float64] | None = None,
    ) -> Plan:
        """Best plan for ``horizon`` steps from the state ``(pos, vel, alive)``.

        Parameters
        ----------
        pos, vel : ndarray, shape ``(B, 2)``
        alive : bool ndarray, shape ``(B,)``
        horizon : int
        rng : numpy Generator
            Source of all the swarm's randomness.
        previous : ndarray, shape ``(h', B, 2)``, optional
            The previous step's plan (its vectors), for the warm start.
        """
        preset = self.preset
        n_fly = int(np.count_nonzero(alive))
        warm = _shifted(previous, horizon, alive.size) if preset.warm_start else None
        best: Plan | None = None
        iterations = 0
        evaluations = 0
        for encoding in preset.encodings:
            problem = self._problem(pos, vel, alive, horizon, encoding)
            lb, ub = problem.bounds()
            options = preset.pso_options(n_fly, horizon, self._limit())
            init = None
            if preset.warm_start:
                rows = [np.zeros(lb.size)]
                if warm is not None:
                    rows.insert(0, problem.encode(warm))
                init = np.stack(rows)
            res = particleswarm(problem, lb, ub, rng, options, initial_swarm=init)
            iterations += res.n_iter
            evaluations += res.n_evals
            if best is None or res.fval < best.value:
                best = Plan(
                    vectors=self._vectors(problem, res.x),
                    value=res.fval,
                    horizon=horizon,
                    encoding=encoding,
                    iterations=0,
                    evaluations=0,
                    used_zero=res.used_zero,
                )
        assert best is not None
        return replace(best, iterations=iterations, evaluations=evaluations)


class ControlPlanner(_Planner):
    """Plans accelerations (``d = 0``) minimising ``min_tau J`` (:class:`ControlProblem`).

    Parameters
    ----------
    config : FlockConfig
    preset : SearchPreset
    phi : float
        Objective limit of the swarms when ``preset.objective_limit`` is None.
    heading_weight : float, default 0.0
        ``w`` of the heading term ``w * dev^2`` (the heading game).
    """

    def __init__(
        self, config: FlockConfig, preset: SearchPreset, phi: float, heading_weight: float = 0.0
    ) -> None:
        super().__init__(config, preset, heading_weight)
        self.phi = phi

    def _problem(self, pos, vel, alive, horizon, encoding):
        if self.heading_weight > 0.0:
            return ControlProblem(
                pos, vel, alive, horizon, encoding, self.config, self.heading_weight,
                self.mission,
            )  # fmt: skip
        return ControlProblem(pos, vel, alive, horizon, encoding, self.config)

    def _vectors(self, problem, x):
        return problem.accelerations(x)

    def _limit(self) -> float:
        lim = self.preset.objective_limit
        return self.phi if lim is None else lim


class AttackPlanner(_Planner):
    """Plans displacements (``a = 0``, ``R`` birds, magnitude ``<= M``) maximising
    ``min_tau J``, with ``turn`` the controller's incentive to turn, or with
    ``objective="energy"`` the energy game's predicted cost (:class:`AttackProblem`).

    Parameters
    ----------
    config : FlockConfig
    preset : SearchPreset
    n_displaced : int
        ``R``.
    max_displacement : float
        ``M``.
    turn : bool, default False
        The heading attack: maximise the controller's incentive to turn the flock away
        from :attr:`mission` (:class:`AttackProblem` ``turn``) instead of ``min_tau J``.
    heading_weight : float, default 0.0
        The controller's heading weight the heading attack assumes.
    objective : {"j", "energy"}, default "j"
        ``"energy"``: maximise the energy game's predicted cost (:class:`AttackProblem`
        ``objective``; not with ``turn``).
    out_weight : float, default 0.0
        The energy objective's cost of a planned state out of a V, in ``UB - 1`` units.
    """

    def __init__(
        self,
        config: FlockConfig,
        preset: SearchPreset,
        n_displaced: int,
        max_displacement: float,
        turn: bool = False,
        heading_weight: float = 0.0,
        objective: str = "j",
        out_weight: float = 0.0,
    ) -> None:
        super().__init__(config, preset, heading_weight)
        self.n_displaced = n_displaced
        self.max_displacement = max_displacement
        self.turn = bool(turn)
        self.objective = objective
        self.out_weight = out_weight

    def _problem(self, pos, vel, alive, horizon, encoding):
        if self.turn:
            return AttackProblem(
                pos, vel, alive, horizon, encoding, self.n_displaced, self.max_displacement,
                self.config, self.heading_weight, self.mission, True,
            )  # fmt: skip
        if self.objective != "j":
            return AttackProblem(
                pos, vel, alive, horizon, encoding, self.n_displaced, self.max_displacement,
                self.config, objective=self.objective, out_weight=self.out_weight,
            )  # fmt: skip
        return AttackProblem(
            pos, vel, alive, horizon, encoding, self.n_displaced, self.max_displacement,
            self.config,
        )  # fmt: skip

    def _vectors(self, problem, x):
        return problem.displacements(x)

    def _limit(self) -> float:
        lim = self.preset.objective_limit
        return -math.inf if lim is None else lim
