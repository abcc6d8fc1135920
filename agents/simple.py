"""Trivial players: a controller that does nothing and an attacker that does nothing.

Useful as baselines and as opponents in tests and in the ``vformation/Reach-v0`` game.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from vformation_env.games import GameSpec
from vformation_env.players import PHASE_REMOVE, Observation, ScriptedPlayer, unpack_observation

__all__ = ["NoAttacker", "ZeroController"]


class ZeroController(ScriptedPlayer):
    """Applies zero acceleration to every bird (``horizon`` reported as 0)."""

    role = "controller"

    def __init__(self, spec: GameSpec | None = None) -> None:
        super().__init__()
        self.spec = spec

    def act(self, observation: Observation) -> tuple[NDArray[np.float64], dict[str, Any]]:
        pos, _, _, _, _ = unpack_observation(observation)
        return np.zeros_like(pos), {"horizon": 0}


class NoAttacker(ScriptedPlayer):
    """Displaces nothing; in an RBG without named birds it removes the last ``R`` birds."""

    role = "attacker"

    def __init__(self, spec: GameSpec | None = None) -> None:
        super().__init__()
        self.spec = spec

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        pos, _, alive, _, phase = unpack_observation(observation)
        if phase == PHASE_REMOVE:
            n_remove = self.spec.removal_count or 1 if self.spec is not None else 1
            mask = np.zeros(alive.size, dtype=np.int8)
            mask[np.flatnonzero(alive)[-n_remove:]] = 1
            return mask, {}
        return np.zeros_like(pos), {}
