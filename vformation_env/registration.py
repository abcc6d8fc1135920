"""Gymnasium ids of the V-formation games, registered on ``import vformation_env``.

====================================  ==========  ==================================  ======
id                                    agent       scripted opponent (``opponent=``)   vector
====================================  ==========  ==================================  ======
``vformation/Reach-v0``               controller  none (from a random flock to a V)   yes
``vformation/RemoveBirds-v0``         controller  ``"remove"`` (only if it chooses)   yes
``vformation/RandomDisplacement-v0``  controller  ``"random"``                        yes
``vformation/AMPCAttack-v0``          controller  ``"ampc"`` attacker                 sync
``vformation/AttackAMPC-v0``          attacker    ``"ampc"`` controller               sync
====================================  ==========  ==================================  ======

The entry points are strings into the composition layer :mod:`vformation.envs`, which
builds the opponent by name with :func:`vformation.registry.make_player`, so importing
:mod:`vformation_env` imports no player. ``gymnasium.make(id, opponent=...,
opponent_options={...}, **config)`` chooses the opponent (a registry name, a saved
model ``"sb3:PATH"`` or a :class:`~vformation_env.players.Player`); ``config`` is the
environment's (game parameters, flock constants, ``obs_mode``, ``action_mode``,
``outcome_bonus``). The ids marked *yes* have a ``vector_entry_point``
(:mod:`vformation_env.vector_env`, with its built-in attackers):
``gymnasium.make_vec(id, num_envs=K)`` steps ``K`` flocks in one compiled call. No
``max_episode_steps``: the games end themselves at their budget.
``vformation/AttackAMPC-v0`` also takes ``fast=True``: a cheaper AMPC controller for
training (:data:`vformation.envs.FAST_CONTROLLER_OPTIONS`).
"""

from __future__ import annotations

import gymnasium

__all__ = ["ENV_IDS", "register_envs"]

#: id -> (entry point, vector entry point or None)
ENV_IDS: dict[str, tuple[str, str | None]] = {
    "vformation/Reach-v0": (
        "vformation.envs:make_reach",
        "vformation_env.vector_env:make_reach_vector_env",
    ),
    "vformation/RemoveBirds-v0": (
        "vformation.envs:make_remove_birds",
        "vformation_env.vector_env:make_remove_birds_vector_env",
    ),
    "vformation/RandomDisplacement-v0": (
        "vformation.envs:make_random_displacement",
        "vformation_env.vector_env:make_random_displacement_vector_env",
    ),
    "vformation/AMPCAttack-v0": ("vformation.envs:make_ampc_attack", None),
    "vformation/AttackAMPC-v0": ("vformation.envs:make_attack_ampc", None),
}


def register_envs() -> None:
    """Register the ids of :data:`ENV_IDS` with Gymnasium (ids already there are kept)."""
    for env_id, (entry_point, vector_entry_point) in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point
        )
