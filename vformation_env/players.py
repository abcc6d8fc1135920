"""The policy API every player implements, scripted or learned.

A player is the controller (it returns accelerations) or the attacker (it returns
displacements, or in RBG a one-shot removal). The environments, the match loop and
the SMC runner only ever call this interface:

* ``reset(seed=None)`` before a game; all randomness of the player comes from it;
* ``act(observation) -> (action, info)``, ``info`` a dict (e.g. ``horizon``,
  ``predicted_J``, ``pso_iterations``);
* ``predict(observation, state=None, episode_start=None, deterministic=False) ->
  (action, state)``, the Stable-Baselines3 contract, so a scripted player and a
  trained model can be swapped in user code.

The observation is the environment's *full* observation (see :func:`observation`):
a dict with ``pos`` ``(B, 2)``, ``vel`` ``(B, 2)``, ``alive`` ``(B,)`` (0/1),
``step`` (the time index ``t``) and ``phase`` (0: the RBG removal move is due,
1: attack window, 2: no attack). Everything a scripted player needs is in it.

Actions: the controller returns accelerations ``(B, 2)``; the attacker returns
displacements ``(B, 2)`` in the displacement games and a removal mask ``(B,)`` of 0/1
when ``phase == 0``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Player",
    "ScriptedPlayer",
    "observation",
    "unpack_batched_observation",
    "PHASE_REMOVE",
    "PHASE_ATTACK",
    "PHASE_FREE",
]

Role = Literal["controller", "attacker"]
Observation = Mapping[str, Any]

PHASE_REMOVE = 0
PHASE_ATTACK = 1
PHASE_FREE = 2


@runtime_checkable
class Player(Protocol):
    """What the envs, the match loop and the SMC runner call on a player."""

    role: Role

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> None:
        """Prepare for a new game; seed all of the player's randomness."""

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        """Return the action for this observation and an info dict."""


class ScriptedPlayer:
    """Base class of scripted players: gives them the SB3 ``predict`` contract.

    Subclasses set ``role`` and implement :meth:`act` (and :meth:`reset` if they have
    randomness or state).
    """

    role: Role = "controller"

    def __init__(self) -> None:
        self.np_random = np.random.default_rng()

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> None:
        """Reseed the player's generator (``seed=None`` keeps the current one)."""
        if seed is not None:
            self.np_random = np.random.default_rng(seed)

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        raise NotImplementedError

    def predict(
        self,
        observation: Observation,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[NDArray[Any], Any]:
        """SB3-style ``predict``: the action of :meth:`act`; ``state`` is passed through."""
        action, _ = self.act(observation)
        return action, state

    def __repr__(self) -> str:
        return f"{type(self).__name__}(role={self.role!r})"


def observation(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    alive: NDArray[np.bool_],
    step: int,
    phase: int,
) -> dict[str, Any]:
    """Build the full observation dict (copies of the arrays).

    Parameters
    ----------
    pos, vel : ndarray, shape ``(B, 2)``
    alive : bool ndarray, shape ``(B,)``
    step : int
        Time index ``t``.
    phase : int
        ``PHASE_REMOVE``, ``PHASE_ATTACK`` or ``PHASE_FREE``.
    """
    return {
        "pos": np.array(pos, dtype=np.float64),
        "vel": np.array(vel, dtype=np.float64),
        "alive": np.asarray(alive, dtype=np.int8).copy(),
        "step": int(step),
        "phase": int(phase),
    }


def unpack_observation(obs: Observation) -> tuple[NDArray, NDArray, NDArray[np.bool_], int, int]:
    """``(pos, vel, alive, step, phase)`` from a full observation, with a clear error if
    it is not one (for instance a flattened learning observation)."""
    try:
        pos = np.asarray(obs["pos"], dtype=np.float64)
        vel = np.asarray(obs["vel"], dtype=np.float64)
        alive = np.asarray(obs["alive"]).astype(bool)
        step = int(np.asarray(obs["step"]).reshape(-1)[0])
        phase = int(np.asarray(obs.get("phase", PHASE_FREE)).reshape(-1)[0])
    except (KeyError, TypeError, IndexError):
        raise ValueError(
            "a scripted player needs the full observation dict with keys "
            "'pos', 'vel', 'alive', 'step' (and 'phase'); got "
            f"{type(obs).__name__}"
        ) from None
    return pos, vel, alive, step, phase


def unpack_batched_observation(
    obs: Observation, n_birds: int | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray, NDArray]:
    """``(pos, vel, alive, step, phase)`` of the batched full observations of ``K``
    flocks (what a batched controller's ``act_batch`` is given): C-contiguous ``pos``,
    ``vel`` ``(K, B, 2)`` float64, ``alive`` ``(K, B)`` bool, ``step`` ``(K,)`` float64
    and ``phase`` ``(K,)`` int64.

    Raises
    ------
    ValueError
        Missing keys or shapes that do not fit (``B`` must be ``n_birds`` when given).
    """
    try:
        pos = np.ascontiguousarray(obs["pos"], dtype=np.float64)
        vel = np.ascontiguousarray(obs["vel"], dtype=np.float64)
        alive = np.ascontiguousarray(obs["alive"], dtype=bool)
        step = np.asarray(obs["step"], dtype=np.float64).reshape(-1)
        phase = np.ascontiguousarray(obs["phase"], dtype=np.int64).reshape(-1)
    except (KeyError, TypeError, ValueError):
        raise ValueError(
            "a batched observation is a dict of arrays 'pos', 'vel', 'alive', 'step', "
            f"'phase'; got {type(obs).__name__}"
        ) from None
    k, b = pos.shape[:2] if pos.ndim == 3 else (-1, -1)
    want_b = b if n_birds is None else n_birds
    if (
        pos.shape != (k, want_b, 2)
        or vel.shape != pos.shape
        or alive.shape != (k, b)
        or step.shape != (k,)
        or phase.shape != (k,)
    ):
        birds = "B" if n_birds is None else str(n_birds)
        raise ValueError(
            f"a batched observation of {birds} birds needs pos, vel (K, {birds}, 2), alive "
            f"(K, {birds}) and step, phase (K,); got pos {pos.shape}, vel {vel.shape}, "
            f"alive {alive.shape}, step {step.shape}, phase {phase.shape}"
        )
    return pos, vel, alive, step, phase
