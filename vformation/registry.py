"""Players by name: the one place that maps a name to a player class.

This is the composition layer between :mod:`vformation_env` (the model, the games and
the environments, which take their players as arguments) and :mod:`agents` (the
players). The CLI, the SMC runner and the Gymnasium ids with a scripted opponent build
their players here.

Each entry is ``"module:Class"`` and is imported on first use; a player class is built
as ``Class(spec, **options)`` with the game's :class:`~vformation_env.games.GameSpec`.
A name ``"sb3:PATH"`` loads a saved Stable-Baselines3 model as a player; ``"nn:PATH"``
a neural controller saved by ``vformation distill`` (:class:`agents.neural.NeuralController`;
``"sb3:PATH"`` naming such a model directory loads it too), and ``"distilled"`` the one
committed at :data:`DISTILLED_MODEL` (docs/distill.md); the attacker ``"learned"`` the
SB3 model committed at :data:`LEARNED_ATTACKER` (docs/rl.md).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from vformation_env.games import GameSpec
from vformation_env.players import Player

__all__ = [
    "ATTACKERS",
    "COLLISION_ATTACKERS",
    "CONTROLLERS",
    "DISTILLED_MODEL",
    "LEARNED_ATTACKER",
    "LEARNED_ATTACKER_OPTIONS",
    "NN_PREFIX",
    "PLAYER_PREFIXES",
    "SB3_PREFIX",
    "batched_controller_name",
    "make_attacker",
    "make_controller",
    "make_player",
]

CONTROLLERS: dict[str, str] = {
    "ampc": "agents.ampc:AMPCController",
    "mpc": "agents.ampc:MPCController",
    "zero": "agents.simple:ZeroController",
    # built by make_player from DISTILLED_MODEL
    "distilled": "agents.neural:NeuralController",
}
ATTACKERS: dict[str, str] = {
    "remove": "agents.attackers:RemoveBirdsAttacker",
    "random": "agents.attackers:RandomDisplacementAttacker",
    "ampc": "agents.attackers:AMPCAttacker",
    "none": "agents.simple:NoAttacker",
    # built by make_player from LEARNED_ATTACKER
    "learned": "agents.sb3:SB3Player",
}
#: The collision game's attackers (its channel picks the class: ``docs/games.md``); they
#: replace :data:`ATTACKERS` there.
COLLISION_ATTACKERS: dict[str, str] = {
    "random": "agents.collision_attack:random_attacker",
    "ampc": "agents.collision_attack:planning_attacker",
    "none": "agents.simple:NoAttacker",
}
SB3_PREFIX = "sb3:"
NN_PREFIX = "nn:"
#: The prefixes of a name that loads a saved model: ``PREFIX + PATH``.
PLAYER_PREFIXES = (SB3_PREFIX, NN_PREFIX)
#: The neural controller ``"distilled"`` loads (a model directory in the checkout).
DISTILLED_MODEL = Path(__file__).resolve().parents[1] / "results" / "distilled" / "model"
#: The attacker ``"learned"`` loads: the strongest committed learned attacker
#: (docs/rl.md, "Learned attackers"), a displacement attacker of B = 7 birds.
LEARNED_ATTACKER = DISTILLED_MODEL.parents[1] / "learned_attacker" / "model.zip"
#: How ``"learned"`` plays unless told otherwise: sampling its policy (seeded by the
#: game's attacker stream), which is what it trained with and stronger than its mean.
LEARNED_ATTACKER_OPTIONS: dict[str, Any] = {"deterministic": False}
_NEURAL = "agents.neural:NeuralController"
_NEURAL_HEADER = "model.json"


def _load(target: str) -> type:
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def make_player(role: str, name: str, spec: GameSpec, **options: Any) -> Player:
    """Build the player ``name`` for ``role`` in the game ``spec``.

    Parameters
    ----------
    role : {"controller", "attacker"}
    name : str
        A key of :data:`CONTROLLERS` / :data:`ATTACKERS`, ``"sb3:path/to/model.zip"``, or
        (controllers) ``"nn:path/to/model_dir"``.
    spec : GameSpec
        The game the player will play.
    **options
        Passed to the player's constructor (e.g. ``preset="paper"``, ``h_max=5``).
    """
    if role not in ("controller", "attacker"):
        raise ValueError(f"role must be 'controller' or 'attacker', got {role!r}")
    if name.startswith(NN_PREFIX) or (name == "distilled" and role == "controller"):
        return _neural(role, name, spec, options)
    if role == "attacker" and name == "learned":
        if not LEARNED_ATTACKER.is_file():
            raise ValueError(
                f"attacker 'learned' loads the committed model at {LEARNED_ATTACKER}, which "
                "is not there; name another one with --attacker sb3:PATH"
            )
        return _load(ATTACKERS[name])(
            LEARNED_ATTACKER, spec, role=role, **{**LEARNED_ATTACKER_OPTIONS, **options}
        )
    if name.startswith(SB3_PREFIX):
        path = Path(name[len(SB3_PREFIX) :])
        if (
            path.is_dir()
            and (path / _NEURAL_HEADER).is_file()
            and not (path / "model.zip").exists()
        ):
            return _neural(role, NN_PREFIX + str(path), spec, options)
        cls = _load("agents.sb3:SB3Player")
        return cls(name[len(SB3_PREFIX) :], spec, role=role, **options)
    table = CONTROLLERS if role == "controller" else ATTACKERS
    if role == "attacker" and spec.outcome_rule == "collision":
        table = COLLISION_ATTACKERS
    if name not in table:
        raise ValueError(
            f"unknown {role} {name!r}; choose one of {sorted(table)}, 'sb3:PATH' for a "
            "saved Stable-Baselines3 model"
            + (" or 'nn:PATH' for a neural controller" if role == "controller" else "")
        )
    return _load(table[name])(spec, **options)


def _neural(role: str, name: str, spec: GameSpec, options: dict[str, Any]) -> Player:
    """A :class:`agents.neural.NeuralController` from ``nn:PATH`` or ``distilled``."""
    if role != "controller":
        raise ValueError(f"{name!r} is a neural controller; it cannot play the {role}")
    if name == "distilled":
        path = DISTILLED_MODEL
        if not (path / _NEURAL_HEADER).is_file():
            raise ValueError(
                f"controller 'distilled' loads the committed model at {path}, which is not "
                "there yet: make it with `vformation distill --game rbg --remove 2 --out "
                "results/distilled/model` (docs/distill.md), or name another one with "
                "--controller nn:PATH"
            )
    else:
        path = Path(name[len(NN_PREFIX) :])
    return _load(_NEURAL)(path, spec, **options)


def batched_controller_name(name: Any) -> bool:
    """Whether the controller ``name`` plays many flocks in one call (``act_batch``):
    the neural controllers, ``"distilled"`` and ``"nn:PATH"``, and saved models
    ``"sb3:PATH"`` (played deterministically). What the attacker ids' vector
    environments (:func:`vformation.envs.make_attacker_vector_env`) need."""
    return isinstance(name, str) and (name == "distilled" or name.startswith(PLAYER_PREFIXES))


def make_controller(name: str, spec: GameSpec, **options: Any) -> Player:
    """Shorthand for ``make_player("controller", name, spec, **options)``."""
    return make_player("controller", name, spec, **options)


def make_attacker(name: str, spec: GameSpec, **options: Any) -> Player:
    """Shorthand for ``make_player("attacker", name, spec, **options)``."""
    return make_player("attacker", name, spec, **options)
