"""The V-formation games of the paper's Section 5 (``SPEC.md`` section 6).

A game is configuration: one frozen, validated dataclass per game
(:class:`ReachGame`, :class:`RemoveBirdsGame`, :class:`RandomDisplacementGame`,
:class:`AMPCAttackGame`), and a single engine, :class:`Game`, that runs any of them.
Players are passed in (see :mod:`vformation_env.players`); nothing here knows how a
player decides.

Timing. At step ``t`` the controller chooses accelerations ``a(t)`` and, inside the
attack window ``t < attack_steps``, the attacker chooses displacements ``d(t)``;
then ``s(t+1) = step(s(t), a(t), d(t))``. ``J`` is checked at the *counted* steps
``t = counted_from .. max_steps``; the controller wins iff ``J(s_t) < phi`` at one of
them, and the game ends there. Otherwise it is truncated after ``max_steps`` actions.

=========================  =============  ===========  ============  ==============
game                       attacker       attack_steps max_steps     counted steps
=========================  =============  ===========  ============  ==============
``reach``                  none           0            ``m`` (40)    ``0..m``
``remove_birds`` (RBG)     removes R at 0 0            ``m`` (40)    ``0..m``
``random_displacement``    R random birds 20           20 + 20       ``20..40``
``ampc_attack``            AMPC attacker  20           20 + 20       ``20..40``
=========================  =============  ===========  ============  ==============

Displacements are projected onto the attacker's budget by :func:`project_displacement`:
at most ``R`` birds in the flock (those with the largest displacements) and magnitude
at most ``M`` each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.config import FlockConfig, check_int, check_real
from vformation_env.formations import Seed, as_generator, random_flock, sample_ideal_v
from vformation_env.state import FlockState

__all__ = [
    "AMPCAttackGame",
    "Game",
    "GameSpec",
    "RandomDisplacementGame",
    "ReachGame",
    "RemoveBirdsGame",
    "StepOutcome",
    "make_game_spec",
    "project_displacement",
    "random_displacement",
    "GAMES",
]

Start = Literal["ideal_v", "random_flock"]


@dataclass(frozen=True)
class GameSpec:
    """Fields shared by every game.

    Parameters
    ----------
    flock : FlockConfig
        Model constants (``B``, ``phi``, ``rho``, ...), the paper's defaults.
    start : {"ideal_v", "random_flock"}
        Start state: a random ideal V (heading, speed, position drawn) or the authors'
        random flock.
    """

    name: ClassVar[str] = ""
    flock: FlockConfig = field(default_factory=FlockConfig)
    start: Start = "ideal_v"

    def __post_init__(self) -> None:
        if not isinstance(self.flock, FlockConfig):
            raise ValueError(f"flock must be a FlockConfig, got {type(self.flock).__name__}")
        if self.start not in ("ideal_v", "random_flock"):
            raise ValueError(f"start must be 'ideal_v' or 'random_flock', got {self.start!r}")

    # --- timing (overridden per game) ---------------------------------------------
    @property
    def max_steps(self) -> int:
        """Most controller actions in a game."""
        raise NotImplementedError

    @property
    def attack_window(self) -> int:
        """The attacker displaces birds at the steps ``t < attack_window``."""
        return 0

    @property
    def counted_from(self) -> int:
        """First step whose ``J`` counts for the outcome."""
        return 0

    @property
    def displaced_per_step(self) -> int:
        """``R``: birds the attacker may displace per step (0: no displacement)."""
        return 0

    @property
    def displacement_bound(self) -> float:
        """``M``: largest displacement magnitude."""
        return 0.0

    @property
    def removes_birds(self) -> bool:
        """Whether the attacker's move is a removal at ``t = 0``."""
        return False

    def initial_state(self, rng: Seed = None) -> FlockState:
        """Draw the start state (before any removal)."""
        gen = as_generator(rng)
        if self.start == "ideal_v":
            pos, vel = sample_ideal_v(self.flock.n_birds, gen, config=self.flock)
        else:
            pos, vel = random_flock(self.flock.n_birds, gen, d_min=self.flock.d_min)
        return FlockState.from_arrays(pos, vel)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description (``game`` plus every field)."""
        out: dict[str, Any] = {"game": self.name}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if isinstance(value, FlockConfig) else value
            if isinstance(value, tuple):
                out[f.name] = list(value)
        return out


@dataclass(frozen=True)
class ReachGame(GameSpec):
    """Reach a V from a random flock, no attacker (the authors' ARES set-up).

    Parameters
    ----------
    m : int, default 40
        Step budget of the controller.
    """

    name: ClassVar[str] = "reach"
    start: Start = "random_flock"
    m: int = 40

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "m", check_int("m", self.m, low=1))

    @property
    def max_steps(self) -> int:
        return self.m


@dataclass(frozen=True)
class RemoveBirdsGame(GameSpec):
    """RBG: the attacker removes ``R`` birds at ``t = 0``; the controller has ``m`` steps.

    Parameters
    ----------
    removed : tuple of int, optional
        Birds removed, numbered ``1..B`` as in the paper (bird 1 = left tip). When
        omitted the attacker player chooses ``n_remove`` birds at ``t = 0``.
    n_remove : int, default 1
        ``R``; must equal ``len(removed)`` when ``removed`` is given.
    m : int, default 40
        Step budget (Table 1: 40, Table 2: 30).
    """

    name: ClassVar[str] = "remove_birds"
    removed: tuple[int, ...] | None = (2,)
    n_remove: int | None = None
    m: int = 40

    def __post_init__(self) -> None:
        super().__post_init__()
        n_birds = self.flock.n_birds
        object.__setattr__(self, "m", check_int("m", self.m, low=1))
        if self.removed is not None:
            removed = tuple(
                check_int("removed", b, low=1, high=n_birds) for b in np.atleast_1d(self.removed)
            )
            if len(set(removed)) != len(removed):
                raise ValueError(f"removed must name distinct birds, got {self.removed!r}")
            object.__setattr__(self, "removed", tuple(sorted(removed)))
            n = len(removed) if self.n_remove is None else self.n_remove
            if n != len(removed):
                raise ValueError(
                    f"n_remove={self.n_remove} disagrees with removed={self.removed!r}"
                )
            object.__setattr__(self, "n_remove", n)
        else:
            n = 1 if self.n_remove is None else self.n_remove
            object.__setattr__(self, "n_remove", n)
        check_int("n_remove", self.n_remove, low=1, high=n_birds - 2)

    @property
    def max_steps(self) -> int:
        return self.m

    @property
    def removes_birds(self) -> bool:
        return True


@dataclass(frozen=True)
class _DisplacementGame(GameSpec):
    """Shared fields of the two displacement games.

    Parameters
    ----------
    M : float, default 0.5
        Largest displacement magnitude, ``M >= 0``.
    R : int, default 1
        Birds displaced per attack step, ``1 <= R <= B`` (the paper does not say; 1
        fits its success rates best, SPEC section 6).
    attack_steps : int, default 20
        Length of the attack window ``t = 0 .. attack_steps - 1``.
    recovery_steps : int, default 20
        Steps after the attack; ``J`` counts at ``t = attack_steps .. attack_steps +
        recovery_steps``.
    """

    M: float = 0.5
    R: int = 1
    attack_steps: int = 20
    recovery_steps: int = 20

    def __post_init__(self) -> None:
        super().__post_init__()
        set_ = object.__setattr__
        set_(self, "M", check_real("M", self.M, low=0.0))
        set_(self, "R", check_int("R", self.R, low=1, high=self.flock.n_birds))
        set_(self, "attack_steps", check_int("attack_steps", self.attack_steps, low=0))
        set_(self, "recovery_steps", check_int("recovery_steps", self.recovery_steps, low=0))
        if self.attack_steps + self.recovery_steps < 1:
            raise ValueError("attack_steps + recovery_steps must be >= 1")

    @property
    def max_steps(self) -> int:
        return self.attack_steps + self.recovery_steps

    @property
    def attack_window(self) -> int:
        return self.attack_steps

    @property
    def counted_from(self) -> int:
        return self.attack_steps

    @property
    def displaced_per_step(self) -> int:
        return self.R

    @property
    def displacement_bound(self) -> float:
        return self.M


@dataclass(frozen=True)
class RandomDisplacementGame(_DisplacementGame):
    """RDG: each attack step ``R`` random birds are displaced by ``U[0, M]`` at ``U[0, 2 pi]``."""

    name: ClassVar[str] = "random_displacement"


@dataclass(frozen=True)
class AMPCAttackGame(_DisplacementGame):
    """The AMPC game: an attacker that plans (maximising ``J``) which ``R`` birds to
    displace and how (magnitude ``<= M``) for ``attack_steps``; then the controller
    recovers."""

    name: ClassVar[str] = "ampc_attack"


GAMES: dict[str, type[GameSpec]] = {
    "reach": ReachGame,
    "remove_birds": RemoveBirdsGame,
    "random_displacement": RandomDisplacementGame,
    "ampc_attack": AMPCAttackGame,
}
_ALIASES = {"rbg": "remove_birds", "rdg": "random_displacement", "ampc": "ampc_attack"}


def make_game_spec(game: str, flock: FlockConfig | None = None, **params: Any) -> GameSpec:
    """Build a game from its name and the paper's parameter names.

    Parameters
    ----------
    game : str
        ``"reach"``, ``"remove_birds"`` (``"rbg"``), ``"random_displacement"``
        (``"rdg"``) or ``"ampc_attack"`` (``"ampc"``).
    flock : FlockConfig, optional
    **params
        ``m``, ``removed``, ``n_remove`` (RBG); ``M``, ``R``, ``attack_steps``,
        ``recovery_steps`` (displacement games); ``start``.
    """
    key = _ALIASES.get(game, game)
    if key not in GAMES:
        raise ValueError(f"game must be one of {sorted(GAMES) + sorted(_ALIASES)}, got {game!r}")
    cls = GAMES[key]
    common: dict[str, Any] = {"flock": flock or FlockConfig()}
    if "start" in params:
        common["start"] = params.pop("start")
    if issubclass(cls, _DisplacementGame):
        allowed = {"M", "R", "attack_steps", "recovery_steps"}
    elif cls is RemoveBirdsGame:
        allowed = {"m", "removed", "n_remove"}
    else:
        allowed = {"m"}
    unknown = set(params) - allowed
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {sorted(unknown)} for game {key!r}; allowed: {sorted(allowed)}"
        )
    if cls is RemoveBirdsGame and "removed" in params and params["removed"] is not None:
        params["removed"] = tuple(np.atleast_1d(params["removed"]).tolist())
    return cls(**params, **common)


def project_displacement(
    disp: ArrayLike, alive: NDArray[np.bool_], n_displaced: int, max_displacement: float
) -> NDArray[np.float64]:
    """Project displacements onto the attacker's budget.

    Parameters
    ----------
    disp : array_like, shape ``(B, 2)``
    alive : bool array, shape ``(B,)``
    n_displaced : int
        ``R``: keep the ``R`` birds in the flock with the largest displacement norms
        (ties: lower index first), zero the others and the removed birds.
    max_displacement : float
        ``M``: a displacement longer than ``M`` is scaled onto ``M``.

    Returns
    -------
    ndarray, shape ``(B, 2)``
    """
    d = np.asarray(disp, dtype=np.float64)
    if d.shape != alive.shape + (2,):
        raise ValueError(f"disp must have shape {alive.shape + (2,)}, got {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError("disp contains NaN or infinite values")
    d = np.where(alive[:, None], d, 0.0)
    norm = np.linalg.norm(d, axis=1)
    keep = np.zeros(alive.shape, dtype=bool)
    order = np.argsort(-norm, kind="stable")[:n_displaced]
    keep[order] = norm[order] > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(norm > max_displacement, max_displacement / norm, 1.0)
    return np.where(keep[:, None], d * scale[:, None], 0.0)


@dataclass(frozen=True)
class StepOutcome:
    """What one step of a game produced.

    Attributes
    ----------
    state : FlockState
        The state reached, ``s(t+1)``.
    t : int
        Its time index ``t + 1``.
    J, vm, cv, ub : float
        Fitness of the state reached and its parts.
    collisions : int
        Pairs closer than ``d_min`` during the step.
    displacement : ndarray, shape ``(B, 2)``
        The displacement actually applied (after projection).
    terminated : bool
        The controller won at this step.
    truncated : bool
        The step budget is spent without a win.
    """

    state: FlockState
    t: int
    J: float
    vm: float
    cv: float
    ub: float
    collisions: int
    displacement: NDArray[np.float64]
    terminated: bool
    truncated: bool


class Game:
    """Runs one game of a :class:`GameSpec`: state, clock, outcome.

    Parameters
    ----------
    spec : GameSpec

    Notes
    -----
    Call :meth:`reset`, apply :meth:`remove` once at ``t = 0`` for RBG (done by
    :meth:`reset` when the spec names the birds), then :meth:`step` until
    ``terminated`` or ``truncated``.
    """

    def __init__(self, spec: GameSpec) -> None:
        if not isinstance(spec, GameSpec):
            raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
        self.spec = spec
        self.state: FlockState | None = None
        self.t = 0
        self.won = False
        self.convergence_step: int | None = None
        self.collisions = 0
        self.J_history: list[float] = []
        self.removal_pending = False

    # ------------------------------------------------------------------ lifecycle
    def reset(self, rng: Seed = None, state: FlockState | None = None) -> FlockState:
        """Start a game from a drawn (or given) state; applies a named removal."""
        self.state = state if state is not None else self.spec.initial_state(rng)
        self.t = 0
        self.won = False
        self.convergence_step = None
        self.collisions = 0
        self.J_history = []
        self.removal_pending = False
        if self.spec.removes_birds:
            removed = getattr(self.spec, "removed", None)
            if removed is None:
                self.removal_pending = True
                return self.state
            self.state = self.state.remove(np.asarray(removed) - 1)
        self._record_j()
        return self.state

    def remove(self, birds: ArrayLike) -> FlockState:
        """The attacker's one-shot removal in RBG (0-based indices), at ``t = 0`` only."""
        if not self.removal_pending:
            raise RuntimeError(
                "remove() is only allowed once, at t = 0 of an RBG without named birds"
            )
        idx = np.unique(np.asarray(birds, dtype=np.int64).reshape(-1))
        n_remove = self.spec.n_remove  # type: ignore[attr-defined]
        if idx.size != n_remove:
            raise ValueError(
                f"the removal must name exactly R = {n_remove} distinct birds, got {birds!r}"
            )
        assert self.state is not None
        self.state = self.state.remove(idx)
        self.removal_pending = False
        self._record_j()
        return self.state

    @property
    def done(self) -> bool:
        """Whether the game is over (won, or budget spent)."""
        return self.won or self.t >= self.spec.max_steps

    @property
    def attacking(self) -> bool:
        """Whether the attacker displaces birds at the current step."""
        return self.t < self.spec.attack_window

    def counted(self, t: int) -> bool:
        """Whether ``J(s_t)`` counts for the outcome."""
        return self.spec.counted_from <= t <= self.spec.max_steps

    def _record_j(self) -> float:
        assert self.state is not None
        j_val = float(self.state.fitness(self.spec.flock).J)
        self.J_history.append(j_val)
        if not self.won and self.counted(self.t) and j_val < self.spec.flock.phi:
            self.won = True
            self.convergence_step = self.t - self.spec.counted_from
        return j_val

    def step(self, acc: ArrayLike | None, disp: ArrayLike | None = None) -> StepOutcome:
        """Apply the controller's accelerations and (in the window) the attacker's displacements.

        Parameters
        ----------
        acc : array_like, shape ``(B, 2)``, or None
            Accelerations; clipped onto ``rho * ||v||``; ignored for removed birds.
        disp : array_like, shape ``(B, 2)``, or None
            Displacements; ignored outside the attack window, otherwise projected by
            :func:`project_displacement`.
        """
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if self.removal_pending:
            raise RuntimeError(
                "the attacker must remove its birds (remove()) before the first step"
            )
        if self.done:
            raise RuntimeError("the game is over; call reset()")
        n_birds = self.state.n_birds
        if acc is not None:
            acc = _finite_action("acc", acc, (n_birds, 2))
        applied = np.zeros((n_birds, 2))
        if self.attacking and disp is not None and self.spec.displaced_per_step > 0:
            disp = _finite_action("disp", disp, (n_birds, 2))
            applied = project_displacement(
                disp, self.state.alive, self.spec.displaced_per_step, self.spec.displacement_bound
            )
        self.state, hits = self.state.step(acc, applied, self.spec.flock)
        self.collisions += hits
        self.t += 1
        j_val = self._record_j()
        terms = self.state.fitness(self.spec.flock)
        return StepOutcome(
            state=self.state,
            t=self.t,
            J=j_val,
            vm=float(terms.vm),
            cv=float(terms.cv),
            ub=float(terms.ub),
            collisions=hits,
            displacement=applied,
            terminated=self.won,
            truncated=not self.won and self.t >= self.spec.max_steps,
        )


def _finite_action(name: str, value: ArrayLike, shape: tuple[int, int]) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape {shape}") from None
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def random_displacement(
    alive: NDArray[np.bool_], n_displaced: int, max_displacement: float, rng: Seed
) -> NDArray[np.float64]:
    """The RDG attacker's move: ``R`` random birds of the flock, magnitude ``U[0, M]``,
    angle ``U[0, 2 pi]``. Returns ``(B, 2)``."""
    gen = as_generator(rng)
    idx = np.flatnonzero(alive)
    chosen = gen.choice(idx, size=min(n_displaced, idx.size), replace=False)
    mag = gen.uniform(0.0, max_displacement, size=chosen.size)
    ang = gen.uniform(0.0, 2.0 * math.pi, size=chosen.size)
    disp = np.zeros((alive.size, 2))
    disp[chosen, 0] = mag * np.cos(ang)
    disp[chosen, 1] = mag * np.sin(ang)
    return disp
