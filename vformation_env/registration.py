"""Gymnasium ids of the V-formation games, registered on ``import vformation_env``.

====================================  ==========  ==================================  ======
id                                    agent       scripted opponent (``opponent=``)   vector
====================================  ==========  ==================================  ======
``vformation/Reach-v0``               controller  none (from a random flock to a V)   yes
``vformation/RemoveBirds-v0``         controller  ``"remove"`` (only if it chooses)   yes
``vformation/RandomDisplacement-v0``  controller  ``"random"``                        yes
``vformation/AMPCAttack-v0``          controller  ``"ampc"`` attacker                 sync
``vformation/AttackAMPC-v0``          attacker    ``"ampc"`` controller               yes (batched)
``vformation/Energy-v0``              controller  ``"random"``                        yes
``vformation/AttackEnergy-v0``        attacker    ``"ampc"`` controller               yes (batched)
``vformation/Heading-v0``             controller  ``"random"``                        yes
``vformation/AttackHeading-v0``       attacker    ``"ampc"`` controller               yes (batched)
``vformation/Collision-v0``           controller  ``"random"``                        yes
``vformation/AttackCollision-v0``     attacker    ``"ampc"`` controller               yes (batched)
====================================  ==========  ==================================  ======

``vformation/Energy-v0`` and ``vformation/AttackEnergy-v0`` play the energy game
(:class:`~vformation_env.games.EnergyGame`, ``docs/games.md``): every game lasts its 40
steps and ends truncated, ``info["outcome"]`` telling who won.
``vformation/Heading-v0`` and ``vformation/AttackHeading-v0`` play the heading game
(:class:`~vformation_env.games.HeadingGame`): won at the first counted V, lost
(terminated) as soon as the heading leaves its bound.
``vformation/Collision-v0`` and ``vformation/AttackCollision-v0`` play the collision
game (:class:`~vformation_env.games.CollisionGame`): won at the first counted V, lost
(terminated) at the first state with two birds closer than ``d_danger``; ``channel=``
(``"spoof"``, the default, or ``"bird"``) chooses the attack, and the ``"random"`` and
``"ampc"`` opponents are that channel's attackers.

The entry points are strings into the composition layer :mod:`vformation.envs`, which
builds the opponent by name with :func:`vformation.registry.make_player`, so importing
:mod:`vformation_env` imports no player. ``gymnasium.make(id, opponent=...,
opponent_options={...}, **config)`` chooses the opponent (a registry name, a saved
model ``"sb3:PATH"`` or a :class:`~vformation_env.players.Player`); ``config`` is the
environment's (game parameters, flock constants, ``obs_mode``, ``action_mode``,
``reward``, ``outcome_bonus``). The defaults are the learning defaults of
:mod:`vformation_env.engine.options`: a flat float32 ``Box(-10, 10, (5 B + 4,))``
observation, float32 actions in ``[-1, 1]`` and rewards whose episode returns are of
order one, so ``PPO("MlpPolicy", gymnasium.make(id))`` learns on every id;
``obs_mode="full"`` gives the players' observation dict. The ids marked *yes* have a
``vector_entry_point`` (:func:`make_vector_env`, the
:class:`~vformation_env.vector_env.FlockVectorEnv` with its built-in attackers):
``gymnasium.make_vec(id, num_envs=K)`` steps ``K`` flocks in one compiled call.
The attacker ids marked *yes (batched)* have one too,
:func:`vformation.envs.make_attacker_vector_env` (the
:class:`~vformation_env.attacker_vector_env.AttackerVectorEnv`), which plays a
*batched* controller: ``gymnasium.make_vec("vformation/AttackAMPC-v0", num_envs=K,
opponent="distilled")`` (or ``"nn:PATH"``, ``"sb3:PATH"``); their default opponent,
AMPC, plans per flock and is refused there with the way to play it
(``vectorization_mode="sync"``).
``vformation/AttackAMPC-v0``, ``vformation/AttackEnergy-v0``,
``vformation/AttackHeading-v0`` and ``vformation/AttackCollision-v0`` also take
``fast=True``: a cheaper AMPC controller for training
(:data:`vformation.envs.FAST_CONTROLLER_OPTIONS`).

Episode length. Every spec has ``max_episode_steps`` (:data:`MAX_EPISODE_STEPS`): the
budget ``T`` of the id's game with its default parameters (40 for every id: ``m = 40``,
or ``attack_steps + recovery_steps = 20 + 20``). The games end themselves at their
budget (``docs/model.md``), so the ``TimeLimit`` that ``gymnasium.make`` adds never
cuts a game short: at step ``T`` the game has already ended, truncated when the budget
is spent (the flags the game set, unchanged) or terminated by a win at ``t = T`` (then
``TimeLimit`` also sets ``truncated``: both flags are True, which Gymnasium allows;
``terminated`` says the state is terminal, so nothing bootstraps from it). A game with
a longer budget (e.g. ``m=100``) needs ``gymnasium.make(id, m=100,
max_episode_steps=100)`` (or ``max_episode_steps=-1``, no ``TimeLimit``); without it
the entry point warns that the id's ``TimeLimit`` would end the episode at step 40.
``gymnasium.make_vec`` passes ``max_episode_steps`` to the vector entry point, whose
environment plays every game to its own end: see :func:`make_vector_env`.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any, TypeVar

import gymnasium
import numpy as np

from vformation_env.games import make_game_spec

if TYPE_CHECKING:
    from vformation_env.vector_env import FlockVectorEnv

_VecEnv = TypeVar("_VecEnv", bound="FlockVectorEnv")

__all__ = [
    "ENV_IDS",
    "ID_GAMES",
    "MAX_EPISODE_STEPS",
    "check_max_episode_steps",
    "fit_episode_limit",
    "make_collision_vector",
    "make_energy_vector",
    "make_heading_vector",
    "make_random_displacement_vector",
    "make_reach_vector",
    "make_remove_birds_vector",
    "make_vector_env",
    "register_envs",
    "warn_time_limit",
]

#: id -> (entry point, vector entry point or None)
ENV_IDS: dict[str, tuple[str, str | None]] = {
    "vformation/Reach-v0": (
        "vformation.envs:make_reach",
        "vformation_env.registration:make_reach_vector",
    ),
    "vformation/RemoveBirds-v0": (
        "vformation.envs:make_remove_birds",
        "vformation_env.registration:make_remove_birds_vector",
    ),
    "vformation/RandomDisplacement-v0": (
        "vformation.envs:make_random_displacement",
        "vformation_env.registration:make_random_displacement_vector",
    ),
    "vformation/AMPCAttack-v0": ("vformation.envs:make_ampc_attack", None),
    "vformation/AttackAMPC-v0": (
        "vformation.envs:make_attack_ampc",
        "vformation.envs:make_attack_ampc_vector",
    ),
    "vformation/Energy-v0": (
        "vformation.envs:make_energy",
        "vformation_env.registration:make_energy_vector",
    ),
    "vformation/AttackEnergy-v0": (
        "vformation.envs:make_attack_energy",
        "vformation.envs:make_attack_energy_vector",
    ),
    "vformation/Heading-v0": (
        "vformation.envs:make_heading",
        "vformation_env.registration:make_heading_vector",
    ),
    "vformation/AttackHeading-v0": (
        "vformation.envs:make_attack_heading",
        "vformation.envs:make_attack_heading_vector",
    ),
    "vformation/Collision-v0": (
        "vformation.envs:make_collision",
        "vformation_env.registration:make_collision_vector",
    ),
    "vformation/AttackCollision-v0": (
        "vformation.envs:make_attack_collision",
        "vformation.envs:make_attack_collision_vector",
    ),
}

#: id -> the game its entry point plays.
ID_GAMES: dict[str, str] = {
    "vformation/Reach-v0": "reach",
    "vformation/RemoveBirds-v0": "remove_birds",
    "vformation/RandomDisplacement-v0": "random_displacement",
    "vformation/AMPCAttack-v0": "ampc_attack",
    "vformation/AttackAMPC-v0": "ampc_attack",
    "vformation/Energy-v0": "energy",
    "vformation/AttackEnergy-v0": "energy",
    "vformation/Heading-v0": "heading",
    "vformation/AttackHeading-v0": "heading",
    "vformation/Collision-v0": "collision",
    "vformation/AttackCollision-v0": "collision",
}

#: id -> ``max_episode_steps`` of its spec: the budget ``T`` of its default game.
MAX_EPISODE_STEPS: dict[str, int] = {
    env_id: make_game_spec(game).max_steps for env_id, game in ID_GAMES.items()
}


def register_envs() -> None:
    """Register the ids of :data:`ENV_IDS` with Gymnasium (ids already there are kept)."""
    for env_id, (entry_point, vector_entry_point) in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point=entry_point,
            vector_entry_point=vector_entry_point,
            max_episode_steps=MAX_EPISODE_STEPS[env_id],
        )


def warn_time_limit(env_id: str, episode_steps: int) -> None:
    """Warn when an episode of ``env_id`` may last longer than its spec's
    ``max_episode_steps`` (a game built with a longer budget than the default).

    ``gymnasium.make`` does not tell its entry point whether it was given
    ``max_episode_steps``, so the warning names both ways out.
    """
    limit = MAX_EPISODE_STEPS[env_id]
    if episode_steps > limit:
        warnings.warn(
            f"{env_id} with these parameters lasts up to {episode_steps} steps, but the "
            f"id's max_episode_steps is {limit}: unless gymnasium.make was given "
            f"max_episode_steps={episode_steps} (or -1 for no TimeLimit), its TimeLimit "
            f"ends every episode at step {limit}",
            stacklevel=3,
        )


def make_vector_env(
    env_id: str, num_envs: int = 1, max_episode_steps: int | None = None, **config: Any
) -> FlockVectorEnv:
    """The vector environment of ``env_id`` (:class:`~vformation_env.vector_env.FlockVectorEnv`).

    Parameters
    ----------
    env_id : str
        An id of :data:`ENV_IDS` with a vector entry point.
    num_envs : int
    max_episode_steps : int, optional
        What ``gymnasium.make_vec`` passes (the spec's value unless given). The vector
        environment plays every game to its own end: ``-1`` (no limit) or a value of at
        least the game's budget ``T`` changes nothing; the spec's own value with a game of a longer
        budget is not applied (with a warning); any other value below ``T`` is an
        error (choose a shorter game instead: ``m``, ``attack_steps``,
        ``recovery_steps``).
    **config
        As for :class:`~vformation_env.vector_env.FlockVectorEnv`.

    Raises
    ------
    ValueError
        An invalid ``max_episode_steps``.
    """
    from vformation_env import vector_env

    check_max_episode_steps(max_episode_steps)
    env = vector_env.FlockVectorEnv(num_envs, ID_GAMES[env_id], **config)
    return fit_episode_limit(env_id, env, max_episode_steps)


def check_max_episode_steps(limit: Any) -> None:
    """Refuse a ``max_episode_steps`` that is not None, -1 or an integer >= 1."""
    if limit is not None and (
        isinstance(limit, bool)
        or not isinstance(limit, int | np.integer)
        or not (limit == -1 or limit >= 1)
    ):
        raise ValueError(
            f"max_episode_steps must be None, -1 (no limit) or an integer >= 1, got {limit!r}"
        )


def fit_episode_limit(env_id: str, env: _VecEnv, max_episode_steps: int | None) -> _VecEnv:
    """``env``, a vector environment of ``env_id`` that plays every game to its own end,
    if ``max_episode_steps`` allows that (see :func:`make_vector_env`); else it is
    closed and ValueError raised."""
    limit = max_episode_steps
    budget = env.game_spec.max_steps
    if limit is None or limit == -1 or limit >= budget:
        return env
    if limit == MAX_EPISODE_STEPS[env_id]:
        warn_time_limit(env_id, budget)
        return env
    env.close()
    raise ValueError(
        f"max_episode_steps={limit} is shorter than the game's budget T = "
        f"{budget}: the vector environment plays every game to its own end; choose a "
        "game with a shorter budget instead (m, or attack_steps and recovery_steps)"
    )


def make_reach_vector(num_envs: int = 1, **config: Any) -> FlockVectorEnv:
    """Vector entry point of ``vformation/Reach-v0`` (:func:`make_vector_env`)."""
    return make_vector_env("vformation/Reach-v0", num_envs, **config)


def make_remove_birds_vector(num_envs: int = 1, **config: Any) -> FlockVectorEnv:
    """Vector entry point of ``vformation/RemoveBirds-v0`` (:func:`make_vector_env`)."""
    return make_vector_env("vformation/RemoveBirds-v0", num_envs, **config)


def make_random_displacement_vector(num_envs: int = 1, **config: Any) -> FlockVectorEnv:
    """Vector entry point of ``vformation/RandomDisplacement-v0`` (:func:`make_vector_env`)."""
    return make_vector_env("vformation/RandomDisplacement-v0", num_envs, **config)


def make_energy_vector(num_envs: int = 1, **config: Any) -> FlockVectorEnv:
    """Vector entry point of ``vformation/Energy-v0`` (:func:`make_vector_env`)."""
    return make_vector_env("vformation/Energy-v0", num_envs, **config)


def make_heading_vector(num_envs: int = 1, **config: Any) -> FlockVectorEnv:
    """Vector entry point of ``vformation/Heading-v0`` (:func:`make_vector_env`)."""
    return make_vector_env("vformation/Heading-v0", num_envs, **config)


def make_collision_vector(num_envs: int = 1, **config: Any) -> FlockVectorEnv:
    """Vector entry point of ``vformation/Collision-v0`` (:func:`make_vector_env`)."""
    return make_vector_env("vformation/Collision-v0", num_envs, **config)
