"""Collisions: the closest approach of two birds during one step (``docs/model.md``, "Collisions").

During a step both birds move along straight segments from their current to their
next positions with the same parameter ``s in [0, 1]`` (synchronous motion). The
closest approach of a pair is ``min_s ||(x_j - x_i) + s (dx_j - dx_i)||``. A pair
*collides* when it comes strictly closer than ``d_min``; a pair that already starts
closer than ``d_min`` (an attacker pushed it there) collides only if the step brings
it closer still (by more than 1e-9, so that rounding in a parallel move does not
count), so that a controller can always separate it.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.config import check_real
from vformation_env.fitness import as_flock_arrays

#: A pair already closer than d_min collides only if it gets closer by more than this:
#: rounding alone (two birds moving in parallel) must not make a plan infeasible.
CLOSER_TOL = 1e-9

__all__ = [
    "closest_approach",
    "closest_sq",
    "collides_at",
    "count_flock_collisions",
    "collision_pairs",
    "count_collisions",
    "pair_collides",
    "state_collides",
]


def closest_approach(pos: ArrayLike, next_pos: ArrayLike) -> NDArray[np.float64]:
    """Pairwise closest approach during one step.

    Parameters
    ----------
    pos, next_pos : array_like, shape ``(..., B, 2)``
        Positions at the start and at the end of the step.

    Returns
    -------
    ndarray, shape ``(..., B, B)``
        Symmetric; entry ``[i, j]`` is the smallest distance of birds ``i`` and
        ``j`` during the step (the diagonal is 0).
    """
    p0, p1, _ = as_flock_arrays(pos, next_pos, None, min_birds=1)
    r0 = p0[..., None, :, :] - p0[..., :, None, :]
    dr = (p1 - p0)[..., None, :, :] - (p1 - p0)[..., :, None, :]
    dd = np.sum(dr * dr, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(dd > 0.0, -np.sum(r0 * dr, axis=-1) / dd, 0.0)
    s = np.clip(s, 0.0, 1.0)[..., None]
    return np.linalg.norm(r0 + s * dr, axis=-1)


def collision_pairs(
    pos: ArrayLike, next_pos: ArrayLike, alive: ArrayLike | None = None, d_min: float = 1.0
) -> NDArray[np.bool_]:
    """Pairs of birds in the flock that collide during the step.

    Parameters
    ----------
    pos, next_pos : array_like, shape ``(..., B, 2)``
    alive : array_like of bool, shape ``(..., B)``, optional
        Birds in the flock (default: all); removed birds never collide.
    d_min : float
        Collision distance, ``d_min >= 0``.

    Returns
    -------
    ndarray of bool, shape ``(..., B, B)``
        Symmetric, ``False`` on the diagonal. ``True`` where the closest approach is
        ``< d_min`` and, for a pair that starts closer than ``d_min``, also smaller
        than its starting distance.
    """
    d_min = check_real("d_min", d_min, low=0.0)
    p0, p1, alive_a = as_flock_arrays(pos, next_pos, alive, min_birds=1)
    closest = closest_approach(p0, p1)
    start = np.linalg.norm(p0[..., None, :, :] - p0[..., :, None, :], axis=-1)
    hit = (closest < d_min) & ((start >= d_min) | (closest < start - CLOSER_TOL))
    hit &= alive_a[..., None, :] & alive_a[..., :, None]
    n_birds = p0.shape[-2]
    hit &= ~np.eye(n_birds, dtype=bool)
    return hit


def count_collisions(
    pos: ArrayLike, next_pos: ArrayLike, alive: ArrayLike | None = None, d_min: float = 1.0
) -> NDArray[np.int64]:
    """Number of colliding pairs (unordered) during the step, shape ``(...)``."""
    return np.sum(np.triu(collision_pairs(pos, next_pos, alive, d_min)), axis=(-2, -1))


@numba.njit(cache=True, nogil=True, inline="always")
def closest_sq(rx, ry, drx, dry):
    """Compiled: the squared closest approach of two birds during one step.

    ``(rx, ry)`` is the second bird's position relative to the first at the start of the
    step, ``(drx, dry)`` the change of that offset over the step (a select, no branch).
    """
    dd = drx * drx + dry * dry
    moving = dd > 0.0
    s = min(max(-(rx * drx + ry * dry) / (dd if moving else 1.0), 0.0), 1.0)
    s = s if moving else 0.0
    cx = rx + s * drx
    cy = ry + s * dry
    return cx * cx + cy * cy


@numba.njit(cache=True, nogil=True, inline="always")
def collides_at(q, rx, ry, d_min):
    """Compiled: the collision rule given the squared closest approach ``q`` and the
    starting offset ``(rx, ry)``."""
    closest = math.sqrt(q)
    start = math.sqrt(rx * rx + ry * ry)
    return (closest < d_min) & ((start >= d_min) | (closest < start - CLOSER_TOL))


@numba.njit(cache=True, nogil=True, inline="always")
def pair_collides(rx, ry, drx, dry, d_min):
    """Compiled: whether two birds collide during one step (the rule of
    :func:`collision_pairs`).

    ``(rx, ry)`` is the second bird's position relative to the first at the start of the
    step, ``(drx, dry)`` the change of that offset over the step. Written with selects,
    no branches, so that a loop of it over many flocks vectorises.
    """
    return collides_at(closest_sq(rx, ry, drx, dry), rx, ry, d_min)


@numba.njit(cache=True, nogil=True, inline="always")
def count_flock_collisions(pos, next_pos, alive, d_min):
    """Compiled: the colliding pairs of one flock during a step (no validation).

    ``pos``, ``next_pos`` are float64 ``(B, 2)``, ``alive`` bool ``(B,)``; the rule of
    :func:`pair_collides`. A pair whose squared closest approach is safely above
    ``d_min ** 2`` is rejected without a square root.
    """
    n_birds = pos.shape[0]
    d2_safe = d_min * d_min * (1.0 + 1e-9)  # q >= d2_safe: sqrt(q) >= d_min for sure
    hits = 0
    for i in range(n_birds):
        if not alive[i]:
            continue
        for j in range(i + 1, n_birds):
            if not alive[j]:
                continue
            rx = pos[j, 0] - pos[i, 0]
            ry = pos[j, 1] - pos[i, 1]
            drx = (next_pos[j, 0] - pos[j, 0]) - (next_pos[i, 0] - pos[i, 0])
            dry = (next_pos[j, 1] - pos[j, 1]) - (next_pos[i, 1] - pos[i, 1])
            q = closest_sq(rx, ry, drx, dry)
            if q < d2_safe and collides_at(q, rx, ry, d_min):
                hits += 1
    return hits


@numba.njit(cache=True, nogil=True)
def state_collides(pos, next_pos, alive, d_min):
    """Compiled: whether any pair of one flock collides (no validation).

    ``pos``, ``next_pos`` are float64 ``(B, 2)``, ``alive`` bool ``(B,)``; the same
    rule as :func:`collision_pairs`.
    """
    n_birds = pos.shape[0]
    for i in range(n_birds):
        if not alive[i]:
            continue
        for j in range(i + 1, n_birds):
            if not alive[j]:
                continue
            rx = pos[j, 0] - pos[i, 0]
            ry = pos[j, 1] - pos[i, 1]
            drx = (next_pos[j, 0] - pos[j, 0]) - (next_pos[i, 0] - pos[i, 0])
            dry = (next_pos[j, 1] - pos[j, 1]) - (next_pos[i, 1] - pos[i, 1])
            if pair_collides(rx, ry, drx, dry, d_min):
                return True
    return False
