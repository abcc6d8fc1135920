"""Players by name: the one place that maps a name to a player class.

This is the composition layer between :mod:`vformation_env` (the model, the games and
the environments, which take their players as arguments) and :mod:`agents` (the
players). The CLI, the SMC runner and the Gymnasium ids with a scripted opponent build
their players here.

Each entry is ``"module:Class"`` and is imported on first use; a player class is built
as ``Class(spec, **options)`` with the game's :class:`~vformation_env.games.GameSpec`.
A name ``"sb3:PATH"`` loads a saved Stable-Baselines3 model as a player.
"""

from __future__ import annotations

import importlib
from typing import Any

from vformation_env.games import GameSpec
from vformation_env.players import Player

__all__ = ["CONTROLLERS", "ATTACKERS", "make_player", "make_controller", "make_attacker"]

CONTROLLERS: dict[str, str] = {
    "ampc": "agents.ampc:AMPCController",
    "mpc": "agents.ampc:MPCController",
    "zero": "agents.simple:ZeroController",
}
ATTACKERS: dict[str, str] = {
    "remove": "agents.attackers:RemoveBirdsAttacker",
    "random": "agents.attackers:RandomDisplacementAttacker",
    "ampc": "agents.attackers:AMPCAttacker",
    "none": "agents.simple:NoAttacker",
}
SB3_PREFIX = "sb3:"


def _load(target: str) -> type:
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def make_player(role: str, name: str, spec: GameSpec, **options: Any) -> Player:
    """Build the player ``name`` for ``role`` in the game ``spec``.

    Parameters
    ----------
    role : {"controller", "attacker"}
    name : str
        A key of :data:`CONTROLLERS` / :data:`ATTACKERS`, or ``"sb3:path/to/model.zip"``.
    spec : GameSpec
        The game the player will play.
    **options
        Passed to the player's constructor (e.g. ``preset="paper"``, ``h_max=5``).
    """
    if role not in ("controller", "attacker"):
        raise ValueError(f"role must be 'controller' or 'attacker', got {role!r}")
    if name.startswith(SB3_PREFIX):
        cls = _load("agents.sb3:SB3Player")
        return cls(name[len(SB3_PREFIX) :], spec, role=role, **options)
    table = CONTROLLERS if role == "controller" else ATTACKERS
    if name not in table:
        raise ValueError(
            f"unknown {role} {name!r}; choose one of {sorted(table)} or 'sb3:PATH' for a "
            "saved Stable-Baselines3 model"
        )
    return _load(table[name])(spec, **options)


def make_controller(name: str, spec: GameSpec, **options: Any) -> Player:
    """Shorthand for ``make_player("controller", name, spec, **options)``."""
    return make_player("controller", name, spec, **options)


def make_attacker(name: str, spec: GameSpec, **options: Any) -> Player:
    """Shorthand for ``make_player("attacker", name, spec, **options)``."""
    return make_player("attacker", name, spec, **options)
