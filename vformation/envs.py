"""Entry points of the Gymnasium ids: the environments of :mod:`vformation_env` with
scripted opponents built by name.

This is the composition layer: :mod:`vformation_env` holds the environments (which
take their opponent as an argument) and :mod:`agents` the players;
:func:`vformation.registry.make_player` joins them. Each factory takes the opponent
as ``opponent`` (a registry name, ``"sb3:PATH"`` for a saved model, or a ready
:class:`~vformation_env.players.Player`) with ``opponent_options`` passed to its
constructor, and the environment's own keyword arguments (game parameters, flock
constants, ``obs_mode``, ``action_mode``, ``reward``, ``outcome_bonus``,
``render_mode``; the defaults are the learning defaults of
:mod:`vformation_env.engine.options`). The opponent is built with the game's spec, and
only when the game gives it a move (a remove-birds game with named birds needs no
attacker player); it always acts on the full observation. Its randomness is seeded
from the environment's ``reset(seed=...)``. The id factories warn when the game's
budget is longer than the id's ``max_episode_steps`` (see
:mod:`vformation_env.registration`).

================================  ====================================  ======================
factory                           id                                    default opponent
================================  ====================================  ======================
:func:`make_reach`                ``vformation/Reach-v0``               none
:func:`make_remove_birds`         ``vformation/RemoveBirds-v0``         ``"remove"``
:func:`make_random_displacement`  ``vformation/RandomDisplacement-v0``  ``"random"``
:func:`make_ampc_attack`          ``vformation/AMPCAttack-v0``          ``"ampc"`` (attacker)
:func:`make_attack_ampc`          ``vformation/AttackAMPC-v0``          ``"ampc"`` (controller)
:func:`make_energy`               ``vformation/Energy-v0``              ``"random"``
:func:`make_attack_energy`        ``vformation/AttackEnergy-v0``        ``"ampc"`` (controller)
:func:`make_heading`              ``vformation/Heading-v0``             ``"random"``
:func:`make_attack_heading`       ``vformation/AttackHeading-v0``       ``"ampc"`` (controller)
:func:`make_collision`            ``vformation/Collision-v0``           ``"random"``
:func:`make_attack_collision`     ``vformation/AttackCollision-v0``     ``"ampc"`` (controller)
================================  ====================================  ======================

Training an attacker against the default AMPC controller runs at a few steps per
second (about 4.5 measured on one loaded core, AMPC game). ``fast=True``
(``gymnasium.make("vformation/AttackAMPC-v0", fast=True)``) plays a cheaper, weaker
AMPC controller instead, :data:`FAST_CONTROLLER_OPTIONS` (about 27 steps per second in
the same measurement); any other choice goes through ``opponent`` (e.g. ``"mpc"``,
fixed-horizon MPC) and ``opponent_options`` (see :mod:`agents.ampc` for the search
presets ``"paper"``, ``"default"``, ``"reference"``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from vformation.registry import batched_controller_name, make_player
from vformation_env.attacker_vector_env import AttackerVectorEnv
from vformation_env.engine import build_game
from vformation_env.games import GameSpec
from vformation_env.gym_envs import AttackerEnv, ControllerEnv
from vformation_env.registration import (
    ID_GAMES,
    check_max_episode_steps,
    fit_episode_limit,
    warn_time_limit,
)
from vformation_env.spaces import attacker_action_space

__all__ = [
    "ATTACKER_VECTOR_IDS",
    "FAST_CONTROLLER_OPTIONS",
    "has_vector_env",
    "make_ampc_attack",
    "make_attack_ampc",
    "make_attack_ampc_vector",
    "make_attack_collision",
    "make_attack_collision_vector",
    "make_attack_energy",
    "make_attack_energy_vector",
    "make_attack_heading",
    "make_attack_heading_vector",
    "make_attacker_env",
    "make_attacker_vector_env",
    "make_collision",
    "make_controller_env",
    "make_energy",
    "make_heading",
    "make_random_displacement",
    "make_reach",
    "make_remove_birds",
]


_Env = TypeVar("_Env", ControllerEnv, AttackerEnv)

#: The cheaper AMPC controller of ``make_attack_ampc(fast=True)``: the ``"paper"``
#: search (one polar swarm per horizon), ``beta = 2`` (``p = 4 B h`` particles) and
#: ``h_max = 2``.
FAST_CONTROLLER_OPTIONS: dict[str, Any] = {"preset": "paper", "beta": 2, "h_max": 2}


def _opponent(
    role: str, opponent: Any, opponent_options: Mapping[str, Any] | None, spec: GameSpec
) -> Any:
    if isinstance(opponent, str):
        return make_player(role, opponent, spec, **dict(opponent_options or {}))
    if opponent_options:
        raise ValueError("opponent_options apply only to an opponent given by name")
    return opponent


def _env_kwargs(options: Any, render_mode: str | None) -> dict[str, Any]:
    return {
        "render_mode": render_mode,
        "obs_mode": options.obs_mode,
        "action_mode": options.action_mode,
        "reward": options.reward,
        "outcome_bonus": options.outcome_bonus,
    }


def _for_id(env_id: str, env: _Env) -> _Env:
    """``env``, after the warning of :func:`~vformation_env.registration.warn_time_limit`
    if its episodes may outlast the id's ``max_episode_steps``."""
    warn_time_limit(env_id, env.episode_steps)
    return env


def make_controller_env(
    game: str | GameSpec,
    opponent: Any = None,
    opponent_options: Mapping[str, Any] | None = None,
    *,
    render_mode: str | None = None,
    **config: Any,
) -> ControllerEnv:
    """The controller's side of ``game`` against the attacker ``opponent``.

    Parameters
    ----------
    game : str or GameSpec
    opponent : str, Player or None
        An attacker name of :data:`vformation.registry.ATTACKERS`, ``"sb3:PATH"`` or a
        player; built only if the game gives the attacker a move.
    opponent_options : dict, optional
        Keyword arguments of the opponent's constructor.
    render_mode : {None, "rgb_array", "human"}
    **config
        Game parameters, flock constants and environment options.
    """
    spec, options = build_game(game, **config)
    needs = attacker_action_space(spec, "raw") is not None
    attacker = _opponent("attacker", opponent, opponent_options, spec) if needs else None
    if not needs and not isinstance(opponent, str | None):
        attacker = opponent  # a given player is harmless; the env never calls it
    return ControllerEnv(spec, attacker, **_env_kwargs(options, render_mode))


def make_attacker_env(
    game: str | GameSpec,
    opponent: Any = "ampc",
    opponent_options: Mapping[str, Any] | None = None,
    *,
    render_mode: str | None = None,
    **config: Any,
) -> AttackerEnv:
    """The attacker's side of ``game`` against the controller ``opponent``.

    Parameters
    ----------
    game : str or GameSpec
        A game in which the attacker has a move.
    opponent : str or Player, default "ampc"
        A controller name of :data:`vformation.registry.CONTROLLERS`, ``"sb3:PATH"``
        or a player.
    opponent_options : dict, optional
    render_mode : {None, "rgb_array", "human"}
    **config
        Game parameters, flock constants and environment options.
    """
    spec, options = build_game(game, **config)
    if opponent is None:
        raise ValueError("the attacker's environment needs a controller opponent")
    controller = _opponent("controller", opponent, opponent_options, spec)
    return AttackerEnv(spec, controller, **_env_kwargs(options, render_mode))


def make_attacker_vector_env(
    env_id: str,
    num_envs: int = 1,
    opponent: Any = "ampc",
    opponent_options: Mapping[str, Any] | None = None,
    *,
    max_episode_steps: int | None = None,
    **config: Any,
) -> AttackerVectorEnv:
    """The vector environment of the attacker id ``env_id``: ``num_envs`` flocks against
    one batched controller (:class:`~vformation_env.attacker_vector_env.AttackerVectorEnv`).

    Parameters
    ----------
    env_id : str
        ``vformation/AttackAMPC-v0``, ``AttackEnergy-v0``, ``AttackHeading-v0`` or
        ``AttackCollision-v0``.
    num_envs : int
    opponent : str or batched controller, default "ampc"
        ``"distilled"``, ``"nn:PATH"``, ``"sb3:PATH"`` (a saved controller, played
        deterministically; :func:`vformation.registry.batched_controller_name`) or an
        object with ``act_batch``. The default is the id's (as for
        ``gymnasium.make``), and like any planning controller (``"ampc"``, ``"mpc"``)
        it searches per flock: it is refused here, with the way to play it.
    opponent_options : dict, optional
        Keyword arguments of the opponent's constructor.
    max_episode_steps : int, optional
        As for :func:`vformation_env.registration.make_vector_env`.
    **config
        As for :class:`~vformation_env.attacker_vector_env.AttackerVectorEnv`.
    """
    check_max_episode_steps(max_episode_steps)
    if config.get("fast"):
        raise ValueError(
            f"fast=True chooses the AMPC controller, which plans per flock: the vector "
            f"environment of {env_id} plays a batched controller (opponent='distilled', "
            "'nn:PATH' or 'sb3:PATH')"
        )
    config.pop("fast", None)
    if isinstance(opponent, str) and not batched_controller_name(opponent):
        raise ValueError(
            f"the vector environment of {env_id} plays a batched controller "
            f"(opponent='distilled', 'nn:PATH' or 'sb3:PATH'), not {opponent!r}, which plans per "
            "flock: use gymnasium.make_vec(..., vectorization_mode='sync') for it"
        )
    vector_options = {k: config.pop(k) for k in ("autoreset_mode", "parallel") if k in config}
    render_mode = config.pop("render_mode", None)
    spec, options = build_game(ID_GAMES[env_id], **config)
    controller = _opponent("controller", opponent, opponent_options, spec)
    env = AttackerVectorEnv(
        num_envs, spec, controller, **_env_kwargs(options, render_mode), **vector_options
    )
    return fit_episode_limit(env_id, env, max_episode_steps)


#: The attacker ids whose vector environment plays a batched controller.
ATTACKER_VECTOR_IDS = (
    "vformation/AttackAMPC-v0",
    "vformation/AttackEnergy-v0",
    "vformation/AttackHeading-v0",
    "vformation/AttackCollision-v0",
)


def has_vector_env(env_id: str, config: Mapping[str, Any] | None = None) -> bool:
    """Whether ``gymnasium.make_vec(env_id, vectorization_mode="vector_entry_point",
    **config)`` plays: the id has a vector entry point and, for an attacker id, its
    ``opponent`` (default the id's, ``"ampc"``) is a batched controller."""
    import gymnasium

    if gymnasium.spec(env_id).vector_entry_point is None:
        return False
    if env_id not in ATTACKER_VECTOR_IDS:
        return True
    config = dict(config) if isinstance(config, Mapping) else {}
    opponent = config.get("opponent", "ampc")
    batched = batched_controller_name(opponent) or callable(getattr(opponent, "act_batch", None))
    return batched and not config.get("fast")


def make_attack_ampc_vector(num_envs: int = 1, **config: Any) -> AttackerVectorEnv:
    """Vector entry point of ``vformation/AttackAMPC-v0`` (:func:`make_attacker_vector_env`)."""
    return make_attacker_vector_env("vformation/AttackAMPC-v0", num_envs, **config)


def make_attack_energy_vector(num_envs: int = 1, **config: Any) -> AttackerVectorEnv:
    """Vector entry point of ``vformation/AttackEnergy-v0`` (:func:`make_attacker_vector_env`)."""
    return make_attacker_vector_env("vformation/AttackEnergy-v0", num_envs, **config)


def make_attack_heading_vector(num_envs: int = 1, **config: Any) -> AttackerVectorEnv:
    """Vector entry point of ``vformation/AttackHeading-v0`` (:func:`make_attacker_vector_env`)."""
    return make_attacker_vector_env("vformation/AttackHeading-v0", num_envs, **config)


def make_attack_collision_vector(num_envs: int = 1, **config: Any) -> AttackerVectorEnv:
    """Vector entry point of ``vformation/AttackCollision-v0``
    (:func:`make_attacker_vector_env`)."""
    return make_attacker_vector_env("vformation/AttackCollision-v0", num_envs, **config)


def make_reach(**config: Any) -> ControllerEnv:
    """``vformation/Reach-v0``: from a random flock to a V, no attacker."""
    if config.get("opponent") is not None:
        raise ValueError("the reach game has no attacker: opponent must be None")
    config.pop("opponent", None)
    return _for_id("vformation/Reach-v0", make_controller_env("reach", None, **config))


def make_remove_birds(
    opponent: Any = "remove", opponent_options: Mapping[str, Any] | None = None, **config: Any
) -> ControllerEnv:
    """``vformation/RemoveBirds-v0``: RBG against a removing attacker (used only with
    ``removed=None``; the default game removes bird 2)."""
    env = make_controller_env("remove_birds", opponent, opponent_options, **config)
    return _for_id("vformation/RemoveBirds-v0", env)


def make_random_displacement(
    opponent: Any = "random", opponent_options: Mapping[str, Any] | None = None, **config: Any
) -> ControllerEnv:
    """``vformation/RandomDisplacement-v0``: RDG (``M = 0.5``, ``R = 1`` by default)."""
    env = make_controller_env("random_displacement", opponent, opponent_options, **config)
    return _for_id("vformation/RandomDisplacement-v0", env)


def make_ampc_attack(
    opponent: Any = "ampc", opponent_options: Mapping[str, Any] | None = None, **config: Any
) -> ControllerEnv:
    """``vformation/AMPCAttack-v0``: the AMPC game against the AMPC attacker."""
    env = make_controller_env("ampc_attack", opponent, opponent_options, **config)
    return _for_id("vformation/AMPCAttack-v0", env)


def make_attack_ampc(
    opponent: Any = "ampc",
    opponent_options: Mapping[str, Any] | None = None,
    *,
    fast: bool = False,
    **config: Any,
) -> AttackerEnv:
    """``vformation/AttackAMPC-v0``: the attacker's side of the AMPC game against the
    AMPC controller.

    Parameters
    ----------
    opponent, opponent_options
        The controller (default: AMPC with its default search).
    fast : bool, default False
        Play the AMPC controller with :data:`FAST_CONTROLLER_OPTIONS` (cheaper and
        weaker, for training); not combined with ``opponent``/``opponent_options``.
    **config
        Game parameters, flock constants and environment options.
    """
    opponent_options = _fast_options(fast, opponent, opponent_options)
    env = make_attacker_env("ampc_attack", opponent, opponent_options, **config)
    return _for_id("vformation/AttackAMPC-v0", env)


def _fast_options(
    fast: bool, opponent: Any, opponent_options: Mapping[str, Any] | None
) -> Mapping[str, Any] | None:
    """The controller's options of an attacker id: :data:`FAST_CONTROLLER_OPTIONS` with
    ``fast=True`` (which leaves the AMPC controller's options to it)."""
    if not fast:
        return opponent_options
    if opponent != "ampc" or opponent_options:
        raise ValueError("fast=True chooses the controller: do not pass opponent options")
    return FAST_CONTROLLER_OPTIONS


def make_energy(
    opponent: Any = "random", opponent_options: Mapping[str, Any] | None = None, **config: Any
) -> ControllerEnv:
    """``vformation/Energy-v0``: the energy game (``docs/games.md``) against the random
    attacker (``opponent="ampc"``: its planning attacker)."""
    env = make_controller_env("energy", opponent, opponent_options, **config)
    return _for_id("vformation/Energy-v0", env)


def make_attack_energy(
    opponent: Any = "ampc",
    opponent_options: Mapping[str, Any] | None = None,
    *,
    fast: bool = False,
    **config: Any,
) -> AttackerEnv:
    """``vformation/AttackEnergy-v0``: the attacker's side of the energy game against
    the AMPC controller (``fast=True``: :data:`FAST_CONTROLLER_OPTIONS`, as for
    :func:`make_attack_ampc`)."""
    opponent_options = _fast_options(fast, opponent, opponent_options)
    env = make_attacker_env("energy", opponent, opponent_options, **config)
    return _for_id("vformation/AttackEnergy-v0", env)


def make_heading(
    opponent: Any = "random", opponent_options: Mapping[str, Any] | None = None, **config: Any
) -> ControllerEnv:
    """``vformation/Heading-v0``: the heading game (``docs/games.md``) against the random
    attacker (``opponent="ampc"``: its planning attacker, the heading attack)."""
    env = make_controller_env("heading", opponent, opponent_options, **config)
    return _for_id("vformation/Heading-v0", env)


def make_attack_heading(
    opponent: Any = "ampc",
    opponent_options: Mapping[str, Any] | None = None,
    *,
    fast: bool = False,
    **config: Any,
) -> AttackerEnv:
    """``vformation/AttackHeading-v0``: the attacker's side of the heading game against
    the AMPC controller with the game's heading term (``fast=True``:
    :data:`FAST_CONTROLLER_OPTIONS`, as for :func:`make_attack_ampc`)."""
    opponent_options = _fast_options(fast, opponent, opponent_options)
    env = make_attacker_env("heading", opponent, opponent_options, **config)
    return _for_id("vformation/AttackHeading-v0", env)


def make_collision(
    opponent: Any = "random", opponent_options: Mapping[str, Any] | None = None, **config: Any
) -> ControllerEnv:
    """``vformation/Collision-v0``: the collision game (``docs/games.md``) against the
    channel's random attacker (``channel="spoof"``, the default, or ``"bird"``;
    ``opponent="ampc"``: the channel's planning attacker)."""
    env = make_controller_env("collision", opponent, opponent_options, **config)
    return _for_id("vformation/Collision-v0", env)


def make_attack_collision(
    opponent: Any = "ampc",
    opponent_options: Mapping[str, Any] | None = None,
    *,
    fast: bool = False,
    **config: Any,
) -> AttackerEnv:
    """``vformation/AttackCollision-v0``: the attacker's side of the collision game
    against the AMPC controller (``fast=True``: :data:`FAST_CONTROLLER_OPTIONS`, as for
    :func:`make_attack_ampc`); ``channel="spoof"`` (the default) or ``"bird"``."""
    opponent_options = _fast_options(fast, opponent, opponent_options)
    env = make_attacker_env("collision", opponent, opponent_options, **config)
    return _for_id("vformation/AttackCollision-v0", env)
