"""Settling into the V: a one-step search over the length of a learned controller's step.

A distilled network learns where each bird should go but not how to stop there: at
``B = 11`` its lost games come within ``J`` of about 0.0014 of a V (``phi = 0.001``)
and then overshoot (docs/distill.md, "Why B = 11 is lost"). Once the flock is near a
V, :func:`settle` shortens the network's step: of the accelerations ``alpha a`` for
``alpha`` in :data:`SETTLE_SCALES`, the flock flies the one whose predicted next state
has the lowest ``J`` (the controller's model of the step: ``d = 0``, eq. (6) of
docs/model.md). Every bird keeps the direction its network chose; ``alpha`` is one
number for the flock, so the controller stays symmetric in the birds and plays any
``B``. Far from a V the search is off: there the way to a V can pass through states of
higher ``J``, and a greedy search everywhere loses every game (docs/distill.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vformation_env.config import FlockConfig
from vformation_env.dynamics import step
from vformation_env.fitness import fitness_unchecked

__all__ = ["SETTLE_BELOW", "SETTLE_SCALES", "settle"]

#: The threshold measured in docs/distill.md ("Settling into the V"): the search runs
#: while ``J(s) < 0.005``, five times ``phi``.
SETTLE_BELOW = 0.005

#: The step lengths tried, as fractions of the network's acceleration; ties go to the
#: first, the network's own step.
SETTLE_SCALES = (1.0, 0.75, 0.5, 0.25, 0.0)


def settle(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    alive: NDArray[np.bool_],
    acc: NDArray[np.float64],
    flock: FlockConfig,
    below: float,
) -> NDArray[np.float64]:
    """The accelerations of ``K`` flocks with each step shortened where that helps.

    Parameters
    ----------
    pos, vel, acc : ndarray, shape ``(K, B, 2)``
        The states and the controller's accelerations (inside the control bound).
    alive : ndarray, shape ``(K, B)``
    flock : FlockConfig
        The model constants of ``J`` and of the step (``rho``, ``v_max``).
    below : float
        Flocks with ``J(s) < below`` get the search; the others keep ``acc``.

    Returns
    -------
    ndarray, shape ``(K, B, 2)``
        ``alpha_k acc_k`` with ``alpha_k`` the scale of :data:`SETTLE_SCALES` whose
        predicted next state has the lowest ``J`` (the first on ties), for flocks
        below the threshold; ``acc_k`` for the others.
    """
    out = np.array(acc, dtype=np.float64)
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    vel = np.ascontiguousarray(vel, dtype=np.float64)
    alive = np.ascontiguousarray(alive, dtype=bool)
    near = np.flatnonzero(fitness_unchecked(pos, vel, alive, flock)[:, 0] < below)
    if near.size == 0:
        return out
    scales = np.asarray(SETTLE_SCALES)
    n, m = near.size, scales.size
    shape = (n, m) + pos.shape[1:]
    p = np.broadcast_to(pos[near][:, None], shape).reshape((n * m,) + pos.shape[1:])
    v = np.broadcast_to(vel[near][:, None], shape).reshape(p.shape)
    a = (scales[None, :, None, None] * out[near][:, None]).reshape(p.shape)
    p_next, v_next = step(p, v, a, rho=flock.rho, v_max=flock.v_max)
    al = np.ascontiguousarray(np.repeat(alive[near], m, axis=0))
    j_next = fitness_unchecked(
        np.ascontiguousarray(p_next), np.ascontiguousarray(v_next), al, flock
    )[:, 0].reshape(n, m)
    # a flock with a bird at zero speed has J = inf for every scale: keep its step
    best = np.where(np.isfinite(j_next).any(axis=1), np.argmin(j_next, axis=1), 0)
    out[near] *= scales[best][:, None, None]
    return out
