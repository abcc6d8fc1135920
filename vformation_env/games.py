"""The V-formation games of the paper's Section 5 (``docs/model.md``, "The games").

A game is configuration: one frozen, validated dataclass per game
(:class:`ReachGame`, :class:`RemoveBirdsGame`, :class:`RandomDisplacementGame`,
:class:`AMPCAttackGame`, :class:`EnergyGame`, :class:`HeadingGame`,
:class:`CollisionGame`; ``docs/games.md`` has the last three's choices). The dataclass
is the game's declaration, which the one engine
(:mod:`vformation_env.engine`) reads: the removal at ``t = 0`` and who chooses it
(:attr:`GameSpec.removal_by_attacker`), the attack window and its budget ``R, M``, the
counted window and the step budget. :class:`Game` runs any of them on that engine.
Adding a game is adding a declaration (and its attacker player). Players are passed in
(see :mod:`vformation_env.players`); nothing here knows how a player decides.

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
``energy``                 R birds        20           20 + 20       ``0..40``
``heading``                R birds        20           20 + 20       ``20..40``
``collision`` (spoof)      R birds' seen  20           20 + 20       ``20..40``
``collision`` (bird)       one bird       40 (all)     20 + 20       ``20..40``
=========================  =============  ===========  ============  ==============

The energy game is decided differently (:attr:`GameSpec.outcome_rule` ``"budget"``):
it is played to its step budget, and the controller wins iff at most
``max_out_of_v`` counted steps had ``J >= phi`` and the counted ``sum(UB - 1)`` is at
most ``max_energy``. The heading game (``"heading"``) is the reach rule with a bound:
it is lost as soon as the flock's heading is more than ``theta_max`` degrees from the
heading at ``t = 0``, and otherwise won at the first counted V. The collision game
(``"collision"``) is the reach rule with a distance bound: it is lost at the first
state with two birds closer than ``d_danger``; its attacker either offsets the
positions the controller observes (``channel="spoof"``) or flies one bird of the
flock (``channel="bird"``).

Displacements are projected onto the attacker's budget by :func:`project_displacement`:
at most ``R`` birds in the flock (those with the largest displacements) and magnitude
at most ``M`` each (the rule of :mod:`vformation_env.attack_budget`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.attack_budget import project_requests
from vformation_env.config import FlockConfig, check_int, check_real
from vformation_env.formations import Seed, as_generator, random_flock, sample_ideal_v
from vformation_env.state import FlockState

__all__ = [
    "AMPCAttackGame",
    "CollisionGame",
    "EnergyGame",
    "Game",
    "GameSpec",
    "HeadingGame",
    "RandomDisplacementGame",
    "ReachGame",
    "RemoveBirdsGame",
    "StepOutcome",
    "make_game_spec",
    "project_displacement",
    "random_displacement",
    "GAMES",
    "GAME_ALIASES",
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
        """Whether the game removes birds at ``t = 0`` (named ones, or the attacker's)."""
        return False

    @property
    def removed(self) -> tuple[int, ...] | None:
        """The birds the game removes at ``t = 0``, numbered ``1..B``; None when none
        are named (no removal, or the attacker chooses them)."""
        return None

    @property
    def removal_count(self) -> int:
        """``R`` of the removal at ``t = 0`` (0: no removal)."""
        return 0

    @property
    def removal_by_attacker(self) -> bool:
        """Whether the attacker's move at ``t = 0`` is a removal it chooses: the one
        place every consumer (match loop, environments, spaces, experiments) asks."""
        return self.removes_birds and self.removed is None

    @property
    def outcome_rule(self) -> Literal["reach", "budget", "heading", "collision"]:
        """How the game is decided: ``"reach"``, won at the first counted step with
        ``J < phi`` (the paper's games); ``"budget"``, decided at the step budget by
        :attr:`out_of_v_budget` and :attr:`energy_budget` (the energy game);
        ``"heading"``, the reach rule, but lost at the first step whose heading is
        more than :attr:`heading_bound` degrees from the heading at ``t = 0`` (the
        heading game); ``"collision"``, the reach rule, but lost at the first state
        with two birds closer than :attr:`danger_distance` (the collision game)."""
        return "reach"

    @property
    def attack_channel(self) -> Literal["none", "spoof", "bird"]:
        """What the attacker's move acts on: ``"none"``, displacements of the flock
        (every game but the collision game); ``"spoof"``, offsets of the positions the
        controller observes; ``"bird"``, the acceleration of bird
        :attr:`adversary_index`."""
        return "none"

    @property
    def adversary_index(self) -> int:
        """The bird the attacker flies (0-based) in the bird channel; -1 otherwise."""
        return -1

    @property
    def danger_distance(self) -> float:
        """Collision rule: a state with two birds closer than this is lost (0 otherwise)."""
        return 0.0

    @property
    def heading_bound(self) -> float:
        """Heading rule: the largest ``|dheading|`` of a game still running, in degrees
        (0 otherwise)."""
        return 0.0

    @property
    def heading_penalty(self) -> float:
        """Weight ``w`` of the heading term the AMPC players add to ``J`` in this game:
        ``J + w * dev^2``, ``dev`` in radians from the heading at ``t = 0`` (0: none,
        the paper's objective)."""
        return 0.0

    @property
    def out_of_v_budget(self) -> int:
        """Budget rule: the most counted steps with ``J >= phi`` in a win (0 otherwise)."""
        return 0

    @property
    def energy_budget(self) -> float:
        """Budget rule: the largest counted ``sum(UB - 1)`` in a win (0 otherwise)."""
        return 0.0

    @property
    def default_property(self) -> str:
        """The game's outcome as a bounded temporal property of its trace.

        ``F[counted_from, max_steps] J < phi``: the paper's reachability, "``J < phi``
        at some counted step". Evaluated on a played game's trace
        (:mod:`vformation_env.trace`) with :mod:`vformation.smc.properties` it gives the
        game's ``won``; ``vformation smc --property`` replaces it by another formula.
        """
        return f"F[{self.counted_from},{self.max_steps}] J < {self.flock.phi!r}"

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
        Birds removed, numbered ``1..B`` as in the paper (bird 1 = left tip): ``1 ..
        B - 2`` distinct birds (at least 2 stay in the flock). When omitted the
        attacker player chooses ``n_remove`` birds at ``t = 0``.
    n_remove : int, default 1
        ``R``, in ``[1, B - 2]``; must equal ``len(removed)`` when ``removed`` is
        given. The game needs ``B >= 3``.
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
        if n_birds < 3:
            raise ValueError(
                f"n_birds must be >= 3 for the remove-birds game (R = 1 .. B - 2 birds are "
                f"removed, at least 2 stay in the flock), got {n_birds}"
            )
        most = n_birds - 2
        if self.removed is not None:
            listing = (
                f"removed must list 1..{most} distinct birds in 1..{n_birds}, got {self.removed!r}"
            )
            try:
                birds = np.atleast_1d(np.asarray(self.removed))
            except ValueError:  # a ragged nesting
                raise ValueError(listing) from None
            if birds.ndim != 1:
                raise ValueError(listing)
            removed = tuple(check_int("removed", b, low=1, high=n_birds) for b in birds.tolist())
            if not 1 <= len(set(removed)) == len(removed) <= most:
                raise ValueError(listing)
            object.__setattr__(self, "removed", tuple(sorted(removed)))
            n = len(removed) if self.n_remove is None else self.n_remove
            if n != len(removed):
                raise ValueError(
                    f"n_remove={self.n_remove} disagrees with removed={self.removed!r}"
                )
            object.__setattr__(self, "n_remove", n)
        else:
            n = 1 if self.n_remove is None else self.n_remove
            object.__setattr__(self, "n_remove", check_int("n_remove", n, low=1, high=most))

    @property
    def max_steps(self) -> int:
        return self.m

    @property
    def removes_birds(self) -> bool:
        return True

    @property
    def removal_count(self) -> int:
        return int(self.n_remove or 0)


@dataclass(frozen=True)
class _DisplacementGame(GameSpec):
    """Shared fields of the two displacement games.

    Parameters
    ----------
    M : float, default 0.5
        Largest displacement magnitude, ``M >= 0``.
    R : int, default 1
        Birds displaced per attack step, ``1 <= R <= B`` (the paper does not say; 1
        fits its success rates best: docs/model.md, "Readings where the paper is
        ambiguous").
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
            raise ValueError(
                "attack_steps + recovery_steps must be >= 1, got "
                f"{self.attack_steps} + {self.recovery_steps}"
            )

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


@dataclass(frozen=True)
class EnergyGame(_DisplacementGame):
    """The energy game: the attacker displaces birds to keep the flock out of a V, and
    so flying without upwash, for as long as it can (``docs/games.md``).

    A displacement game (``R`` birds, magnitude ``<= M`` per step, attack and recovery
    windows as in RDG) whose every step counts, from ``t = 0``. It is decided at the
    step budget, not at the first V: the controller wins iff

    * at most ``max_out_of_v`` counted steps have ``J >= phi`` (out of a V), and
    * the flock's energy, ``E = sum over the counted steps of (UB - 1)``, is at most
      ``max_energy``.

    ``UB - 1`` is the flock's upwash shortfall beyond the leader's (``UB = sum_i (1 -
    um_i)``, 1 in an ideal V): in birds without upwash, so ``E`` is in bird-steps of
    flight without upwash, 0 for a flock that holds an ideal V.

    Parameters
    ----------
    M, R
        As in RDG (default ``M = 0.5``, ``R = 1``).
    attack_steps : int, default 20
        The attack window ``t = 0 .. attack_steps - 1``.
    recovery_steps : int, default 20
        Steps after the attack; the game lasts ``attack_steps + recovery_steps``, all
        counted (``t = 0 .. attack_steps + recovery_steps``).
    max_out_of_v : int, default 30
        ``K``, ``>= 0`` (at least the ``T + 1`` counted rows: only the energy decides).
    max_energy : float, default 15.0
        ``E_max``, in bird-steps, ``>= 0``.
    """

    name: ClassVar[str] = "energy"
    max_out_of_v: int = 30
    max_energy: float = 15.0

    def __post_init__(self) -> None:
        super().__post_init__()
        set_ = object.__setattr__
        # no upper bound: K >= the counted rows leaves the decision to the energy
        set_(self, "max_out_of_v", check_int("max_out_of_v", self.max_out_of_v, low=0))
        set_(self, "max_energy", check_real("max_energy", self.max_energy, low=0.0))

    @property
    def counted_from(self) -> int:
        return 0

    @property
    def outcome_rule(self) -> Literal["reach", "budget"]:
        return "budget"

    @property
    def out_of_v_budget(self) -> int:
        return self.max_out_of_v

    @property
    def energy_budget(self) -> float:
        return self.max_energy

    @property
    def default_property(self) -> str:
        """``count[0,T](J >= phi) <= K and sum[0,T](UB - 1) <= E_max``: the game's
        outcome (the engine's budget rule) as a property of its trace."""
        a, b = self.counted_from, self.max_steps
        return (
            f"count[{a},{b}](J >= {self.flock.phi!r}) <= {self.max_out_of_v} and "
            f"sum[{a},{b}](UB - 1) <= {self.max_energy!r}"
        )


#: The heading game's default weight of the controller's heading term (docs/games.md).
HEADING_WEIGHT = 1.0


@dataclass(frozen=True)
class HeadingGame(_DisplacementGame):
    """The heading game: the attacker displaces birds to turn the flock away from its
    mission heading, the heading of the start V (``docs/games.md``).

    A displacement game (``R`` birds, magnitude ``<= M`` per step, attack and recovery
    windows as in RDG). Displacements move positions only, so the heading (the
    direction of the mean velocity) turns only through the controller's response. The
    controller wins at the first counted step with ``J < phi``, as in RDG, unless the
    heading has left the bound before: the game is lost at the first step ``t`` (any
    ``t``, from 0) with ``|dheading(t)| > theta_max``, ``dheading`` as the trace keeps
    it (:mod:`vformation_env.trace`: degrees from the heading at ``t = 0``, wrapped to
    ``(-180, 180]``, rounded to float32).

    Parameters
    ----------
    M, R, attack_steps, recovery_steps
        As in RDG (default ``M = 0.5``, ``R = 1``, 20 + 20).
    theta_max : float, default 15.0
        The heading bound in degrees, ``0 < theta_max < 180``.
    heading_weight : float, default :data:`HEADING_WEIGHT`
        ``w >= 0``: the AMPC players' objective in this game is ``J + w * dev^2`` with
        ``dev`` the predicted flock's heading deviation in radians (0: the paper's
        ``J``; the controller then ignores the heading).
    """

    name: ClassVar[str] = "heading"
    theta_max: float = 15.0
    heading_weight: float = HEADING_WEIGHT

    def __post_init__(self) -> None:
        super().__post_init__()
        set_ = object.__setattr__
        theta = check_real(
            "theta_max", self.theta_max, low=0.0, high=180.0, low_open=True, high_open=True
        )
        set_(self, "theta_max", theta)
        set_(self, "heading_weight", check_real("heading_weight", self.heading_weight, low=0.0))

    @property
    def outcome_rule(self) -> Literal["reach", "budget", "heading"]:
        return "heading"

    @property
    def heading_bound(self) -> float:
        return self.theta_max

    @property
    def heading_penalty(self) -> float:
        return self.heading_weight

    @property
    def default_property(self) -> str:
        """``G[0,T] abs(dheading) <= theta_max and F[counted_from,T] J < phi``: the
        game's outcome (the engine's heading rule) as a property of its trace."""
        b = self.max_steps
        return (
            f"G[0,{b}] abs(dheading) <= {self.theta_max!r} and "
            f"F[{self.counted_from},{b}] J < {self.flock.phi!r}"
        )


#: The collision game's channels (``docs/games.md``).
COLLISION_CHANNELS = ("spoof", "bird")
#: The collision game's default dangerous distance by channel (``docs/games.md``: the
#: channels' attacks reach different distances, and each default is where its planning
#: attacker contests the game).
COLLISION_D_DANGER: dict[str, float] = {"spoof": 1.6, "bird": 0.25}


@dataclass(frozen=True)
class CollisionGame(_DisplacementGame):
    """The collision game: the attacker tries to bring two birds closer than
    ``d_danger`` (``docs/games.md``), through one of two channels.

    * ``channel="spoof"``: at each attack step ``t < attack_steps`` the attacker's
      requests (``R`` birds, magnitude ``<= M``, projected as RDG's displacements)
      are *offsets of the positions the controller observes* at ``t + 1``; the flock
      moves as it truly is (no displacement), and ``J``, the trace and the outcome are
      of the true state. The attacker observes the true state.
    * ``channel="bird"``: bird ``adversary`` obeys the attacker at every step: its
      acceleration is the attacker's action for it, bounded by ``rho ||v||`` and
      decoded like a controller's; the controller's acceleration for it is ignored.
      ``J`` (so the V, the reward and the trace's ``J``) is that of the other birds;
      the distances include the adversary.

    Outcome: lost at the first state ``s_t`` (any ``t``, from 0) whose smallest pair
    distance, rounded to float32 as a trace stores ``mindist``, is below ``d_danger``
    (terminated); otherwise won at the first counted V (``t = attack_steps ..
    attack_steps + recovery_steps``), lost when the budget is spent.

    Parameters
    ----------
    channel : {"spoof", "bird"}, default "spoof"
    M, R : default 0.5, 1
        Spoofing: the offsets' budget (as RDG's). The bird channel has no use for them
        (``M`` is stored as 0 there).
    attack_steps, recovery_steps : default 20, 20
        Spoofing: the attack window and the steps after it. Bird channel: the bird
        obeys the attacker at every step; a V counts from ``t = attack_steps``.
    d_danger : float, optional
        The dangerous distance, ``> 0``; the channel's :data:`COLLISION_D_DANGER`
        when omitted (stored resolved).
    adversary : int, default 1
        Bird channel: the bird the attacker flies, numbered ``1..B`` as in the paper
        (bird 1 = the left tip: the other birds start in a V).
    """

    name: ClassVar[str] = "collision"
    channel: Literal["spoof", "bird"] = "spoof"
    d_danger: float | None = None
    adversary: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        set_ = object.__setattr__
        if self.channel not in COLLISION_CHANNELS:
            raise ValueError(f"channel must be 'spoof' or 'bird', got {self.channel!r}")
        if self.flock.n_birds < 3:
            raise ValueError(
                f"n_birds must be >= 3 for the collision game (a V of the others), got "
                f"{self.flock.n_birds}"
            )
        d = COLLISION_D_DANGER[self.channel] if self.d_danger is None else self.d_danger
        set_(self, "d_danger", check_real("d_danger", d, low=0.0, low_open=True))
        adv = check_int("adversary", self.adversary, low=1, high=self.flock.n_birds)
        set_(self, "adversary", adv)
        if self.channel == "bird":
            set_(self, "M", 0.0)  # no offsets: one key per bird game

    @property
    def attack_window(self) -> int:
        return self.max_steps if self.channel == "bird" else self.attack_steps

    @property
    def outcome_rule(self) -> Literal["reach", "budget", "heading", "collision"]:
        return "collision"

    @property
    def attack_channel(self) -> Literal["none", "spoof", "bird"]:
        return self.channel

    @property
    def adversary_index(self) -> int:
        return self.adversary - 1 if self.channel == "bird" else -1

    @property
    def danger_distance(self) -> float:
        return float(self.d_danger or 0.0)

    @property
    def default_property(self) -> str:
        """``G[0,T] mindist >= d_danger and F[counted_from,T] J < phi``: the game's
        outcome (the engine's collision rule) as a property of its trace."""
        b = self.max_steps
        return (
            f"G[0,{b}] mindist >= {self.d_danger!r} and "
            f"F[{self.counted_from},{b}] J < {self.flock.phi!r}"
        )


GAMES: dict[str, type[GameSpec]] = {
    "reach": ReachGame,
    "remove_birds": RemoveBirdsGame,
    "random_displacement": RandomDisplacementGame,
    "ampc_attack": AMPCAttackGame,
    "energy": EnergyGame,
    "heading": HeadingGame,
    "collision": CollisionGame,
}
_ALIASES = {"rbg": "remove_birds", "rdg": "random_displacement", "ampc": "ampc_attack"}
#: The short names of the games (``"rbg"``, ...) and the canonical name each stands for.
GAME_ALIASES = _ALIASES


def make_game_spec(game: str, flock: FlockConfig | None = None, **params: Any) -> GameSpec:
    """Build a game from its name and the paper's parameter names.

    Parameters
    ----------
    game : str
        ``"reach"``, ``"remove_birds"`` (``"rbg"``), ``"random_displacement"``
        (``"rdg"``), ``"ampc_attack"`` (``"ampc"``), ``"energy"``, ``"heading"`` or
        ``"collision"``.
    flock : FlockConfig, optional
    **params
        ``m``, ``removed``, ``n_remove`` (RBG); ``M``, ``R``, ``attack_steps``,
        ``recovery_steps`` (displacement games); ``max_out_of_v``, ``max_energy``
        (energy); ``theta_max``, ``heading_weight`` (heading); ``channel``,
        ``d_danger``, ``adversary`` (collision); ``start``.
    """
    key = _ALIASES.get(game, game)
    if key not in GAMES:
        raise ValueError(f"game must be one of {sorted(GAMES) + sorted(_ALIASES)}, got {game!r}")
    cls = GAMES[key]
    common: dict[str, Any] = {"flock": flock or FlockConfig()}
    if "start" in params:
        common["start"] = params.pop("start")
    if cls is EnergyGame:
        allowed = {"M", "R", "attack_steps", "recovery_steps", "max_out_of_v", "max_energy"}
    elif cls is HeadingGame:
        allowed = {"M", "R", "attack_steps", "recovery_steps", "theta_max", "heading_weight"}
    elif cls is CollisionGame:
        allowed = {"M", "R", "attack_steps", "recovery_steps", "channel", "d_danger", "adversary"}
    elif issubclass(cls, _DisplacementGame):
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
    d = np.ascontiguousarray(np.where(alive[:, None], d, 0.0))
    out = np.empty_like(d)
    project_requests(d, int(n_displaced), float(max_displacement), out)
    return out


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

    A thin front of the engine: it holds a one-flock
    :class:`~vformation_env.engine.FlockBatch` (scripted players: raw world-frame
    accelerations and displacements) and steps it with the compiled step every
    environment uses, so a game played here and one played through an environment
    are one computation.

    Parameters
    ----------
    spec : GameSpec

    Notes
    -----
    Call :meth:`reset`, apply :meth:`remove` once at ``t = 0`` when the attacker
    chooses the removal (:attr:`GameSpec.removal_by_attacker`; named birds are removed
    by :meth:`reset`), then :meth:`step` until ``terminated`` or ``truncated``.
    """

    def __init__(self, spec: GameSpec) -> None:
        if not isinstance(spec, GameSpec):
            raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
        from vformation_env.engine import EnvOptions, FlockBatch  # the engine imports us

        self.spec = spec
        # No agent reads a view or a reward here: the cheapest options.
        self._batch = FlockBatch(
            spec,
            EnvOptions(obs_mode="full", reward="j"),
            1,
            controller_agent=False,
            attacker_agent=False,
        )
        self.state: FlockState | None = None
        self.J_history: list[float] = []

    # ------------------------------------------------------------------ lifecycle
    def reset(self, rng: Seed = None, state: FlockState | None = None) -> FlockState:
        """Start a game from a drawn (or given) state; applies a named removal."""
        from vformation_env.engine import FIRST

        start = state if state is not None else self.spec.initial_state(rng)
        b = self._batch
        b.start(FIRST, start.pos[None], start.vel[None], start.alive[None])
        self.J_history = []
        self.state = self._snapshot()
        if not self.removal_pending:
            self.J_history.append(float(b.J[0]))
        return self.state

    def remove(self, birds: ArrayLike) -> FlockState:
        """The attacker's one-shot removal in RBG (0-based indices), at ``t = 0`` only."""
        if self.state is None or not self.removal_pending:
            raise RuntimeError(
                "remove() is only allowed once, at t = 0 of an RBG without named birds"
            )
        self._batch.remove(0, np.asarray(birds))
        self.state = self._snapshot()
        self.J_history.append(float(self._batch.J[0]))
        return self.state

    def _snapshot(self) -> FlockState:
        b = self._batch
        return FlockState(b.pos[0], b.vel[0], b.alive[0])

    @property
    def seen_state(self) -> FlockState:
        """The state the controller observes: :attr:`state`, its positions offset by the
        last step's spoofing in the collision game's ``"spoof"`` channel."""
        if self.state is None:
            raise RuntimeError("call reset() first")
        b = self._batch
        if not b.spoofs:
            return self.state
        return FlockState(b.seen_positions(0), b.vel[0], b.alive[0])

    @property
    def fitness(self) -> tuple[float, float, float, float]:
        """``(J, vm, cv, ub)`` of the current state, as the engine scores it (in the
        collision game's bird channel, of the birds other than the adversary)."""
        j_val, vm, cv, ub = self._batch.fit[0].tolist()
        return j_val, vm, cv, ub

    # ------------------------------------------------------------------ the clock
    @property
    def t(self) -> int:
        """The time index of the current state."""
        return int(self._batch.t[0])

    @property
    def won(self) -> bool:
        """Whether the controller has won."""
        return self._batch.won(0)

    @property
    def convergence_step(self) -> int | None:
        """The winning step, counted from the start of the counted window (None until won)."""
        return self._batch.convergence_step(0)

    @property
    def collisions(self) -> int:
        """Colliding pairs so far, summed over the steps."""
        return int(self._batch.total_collisions[0])

    @property
    def removal_pending(self) -> bool:
        """Whether the attacker's removal is due (before the first step)."""
        return bool(self._batch.pending[0])

    @property
    def done(self) -> bool:
        """Whether the game is over (won, budget spent, or a bird stopped dead)."""
        return self.won or self.t >= self.spec.max_steps or self._batch.outcome(0) != "running"

    @property
    def attacking(self) -> bool:
        """Whether the attacker displaces birds at the current step."""
        return self.t < self.spec.attack_window

    def counted(self, t: int) -> bool:
        """Whether ``J(s_t)`` counts for the outcome."""
        return self.spec.counted_from <= t <= self.spec.max_steps

    def step(self, acc: ArrayLike | None, disp: ArrayLike | None = None) -> StepOutcome:
        """Apply the controller's accelerations and (in the window) the attacker's displacements.

        Parameters
        ----------
        acc : array_like, shape ``(B, 2)``, or None
            Accelerations; clipped onto ``rho * ||v||``; ignored for removed birds.
        disp : array_like, shape ``(B, 2)``, or None
            Displacements; ignored outside the attack window, otherwise projected onto
            the budget (:func:`project_displacement`'s rule).
        """
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if self.removal_pending:
            raise RuntimeError(
                "the attacker must remove its birds (remove()) before the first step"
            )
        if self.done:
            raise RuntimeError("the game is over; call reset()")
        b = self._batch
        shape = (self.state.n_birds, 2)
        acc_a = np.zeros(shape) if acc is None else _finite_action("acc", acc, shape)
        disp_a = None
        if self.attacking and disp is not None and self.spec.displaced_per_step > 0:
            disp_a = np.ascontiguousarray(_finite_action("disp", disp, shape)[None])
        b.advance(np.ascontiguousarray(acc_a[None]), disp_a)
        self.state = self._snapshot()
        j_val = float(b.J[0])
        self.J_history.append(j_val)
        _, vm, cv, ub = b.fit[0].tolist()
        return StepOutcome(
            state=self.state,
            t=self.t,
            J=j_val,
            vm=vm,
            cv=cv,
            ub=ub,
            collisions=int(b.hits[0]),
            displacement=b.disp[0].copy(),
            terminated=bool(b.terminated[0]),
            truncated=bool(b.truncated[0]),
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
