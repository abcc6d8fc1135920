"""The state of the flock MDP: positions, velocities and the mask of birds in the flock."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.collisions import count_collisions
from vformation_env.config import FlockConfig
from vformation_env.dynamics import step
from vformation_env.fitness import FitnessTerms, as_flock_arrays, fitness

__all__ = ["FlockState"]


@dataclass(frozen=True)
class FlockState:
    """One state of the flock MDP (immutable; arrays are read-only copies).

    Attributes
    ----------
    pos : ndarray, shape ``(B, 2)``
        Positions.
    vel : ndarray, shape ``(B, 2)``
        Velocities (length per step).
    alive : ndarray of bool, shape ``(B,)``
        Birds still in the flock; removed birds take no part in ``J`` or collisions.
    """

    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    alive: NDArray[np.bool_]

    def __post_init__(self) -> None:
        pos, vel, alive = as_flock_arrays(self.pos, self.vel, self.alive)
        if pos.ndim != 2:
            raise ValueError(f"FlockState holds one flock: pos must be (B, 2), got {pos.shape}")
        for name, arr in (("pos", pos), ("vel", vel), ("alive", alive)):
            arr = np.array(arr, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def from_arrays(
        cls, pos: ArrayLike, vel: ArrayLike, alive: ArrayLike | None = None
    ) -> FlockState:
        """Build a state; ``alive`` defaults to all birds."""
        pos_a = np.asarray(pos, dtype=np.float64)
        alive_a = np.ones(pos_a.shape[0], dtype=bool) if alive is None else np.asarray(alive)
        return cls(pos_a, np.asarray(vel, dtype=np.float64), alive_a)

    @property
    def n_birds(self) -> int:
        """Number of birds ``B`` (alive or not)."""
        return self.pos.shape[0]

    def as_array(self) -> NDArray[np.float64]:
        """The ``(B, 4)`` array ``[x, y, vx, vy]`` of every bird."""
        return np.concatenate([self.pos, self.vel], axis=1)

    def fitness(self, config: FlockConfig | None = None) -> FitnessTerms:
        """``J`` and its parts for the birds in the flock."""
        return fitness(self.pos, self.vel, self.alive, config)

    def remove(self, birds: ArrayLike) -> FlockState:
        """A copy with the given 0-based bird indices removed from the flock."""
        idx = np.asarray(birds, dtype=np.int64).reshape(-1)
        if np.any((idx < 0) | (idx >= self.n_birds)):
            raise ValueError(f"birds must be indices in [0, {self.n_birds - 1}], got {birds!r}")
        alive = self.alive.copy()
        alive[idx] = False
        return FlockState(self.pos, self.vel, alive)

    def step(
        self,
        acc: ArrayLike | None = None,
        disp: ArrayLike | None = None,
        config: FlockConfig | None = None,
    ) -> tuple[FlockState, int]:
        """Apply one transition; removed birds get no acceleration and no displacement.

        Returns
        -------
        next_state : FlockState
        collisions : int
            Pairs in the flock that came closer than ``d_min`` during the step.
        """
        c = config or FlockConfig()
        keep = self.alive[:, None]
        acc_a = None if acc is None else np.where(keep, np.asarray(acc, dtype=np.float64), 0.0)
        disp_a = None if disp is None else np.where(keep, np.asarray(disp, dtype=np.float64), 0.0)
        if acc_a is not None and acc_a.shape != self.pos.shape:
            raise ValueError(f"acc must have shape {self.pos.shape}, got {np.shape(acc)}")
        if disp_a is not None and disp_a.shape != self.pos.shape:
            raise ValueError(f"disp must have shape {self.pos.shape}, got {np.shape(disp)}")
        pos, vel = step(self.pos, self.vel, acc_a, disp_a, rho=c.rho, v_max=c.v_max)
        hits = int(count_collisions(self.pos, pos, self.alive, c.d_min))
        return FlockState(pos, vel, self.alive), hits
