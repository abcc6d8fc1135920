"""Compiled start states: the samplers of :meth:`~vformation_env.games.GameSpec.initial_state`.

A random flock costs about a millisecond in Python, which would dominate an episode of
40 steps of a few microseconds each. The kernels here are compiled replicas of
:func:`~vformation_env.formations.sample_ideal_v` and
:func:`~vformation_env.formations.random_flock` that consume the generator the same way,
so :func:`draw_start_states` with ``exact=True`` gives the very state
``spec.initial_state(rng)`` gives.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
from numpy.typing import NDArray

from vformation_env.formations import leader_index

if TYPE_CHECKING:
    from vformation_env.games import GameSpec

__all__ = ["draw_start_states"]

# Same defaults as GameSpec.initial_state -> sample_ideal_v / random_flock.
_IDEAL_SPEED = (0.5, 1.0)
_IDEAL_ORIGIN = (-10.0, 10.0)
_FLOCK_POS = (0.0, 3.0)
_FLOCK_VEL = (0.25, 0.75)
_FLOCK_MAX_TRIES = 10_000
_FLOCK_RESTART = 200
_POOL = 160  # uniforms per flock and round of the random-flock sampler (even)


@numba.njit(cache=True, nogil=True)
def _ideal_v_kernel(u, lead, d0, ul, speed_lo, speed_hi, box_lo, box_hi, pos, vel):
    """Ideal Vs from 4 uniforms per flock (heading, speed, origin x, origin y).

    The arithmetic of ``sample_ideal_v`` -> ``ideal_v``, term by term.
    """
    n_birds = pos.shape[1]
    two_pi = 2.0 * math.pi
    for k in range(pos.shape[0]):
        heading = 0.0 + (two_pi - 0.0) * u[k, 0]
        speed = speed_lo + (speed_hi - speed_lo) * u[k, 1]
        ox = box_lo + (box_hi - box_lo) * u[k, 2]
        oy = box_lo + (box_hi - box_lo) * u[k, 3]
        fx = math.cos(heading)
        fy = math.sin(heading)
        lx = -fy
        ly = fx
        for j in range(n_birds):
            offset = j - lead
            places = abs(offset)
            side = -1 if offset > 0 else (1 if offset < 0 else 0)
            back = places * d0
            lateral = (side * places) * ul
            pos[k, j, 0] = (ox - back * fx) + lateral * lx
            pos[k, j, 1] = (oy - back * fy) + lateral * ly
            vel[k, j, 0] = speed * fx
            vel[k, j, 1] = speed * fy


@numba.njit(cache=True, nogil=True)
def _random_flock_kernel(u, used, placed, tries, status, pos, lo, hi, d_min, restart, max_tries):
    """Resumable compiled ``random_flock`` position sampler for several flocks.

    Flock ``k`` consumes the uniforms ``u[k]`` two per candidate from ``used[k]`` on,
    with the rules of :func:`~vformation_env.formations.random_flock`. ``status[k]``:
    0 running, 1 done, 2 out of tries. A flock whose pool runs out stays at 0 with
    ``used[k] = len(u[k])``; call again with a fresh pool and ``used[k] = 0``.
    """
    n_birds = pos.shape[1]
    pool = u.shape[1]
    span = hi - lo
    d2_safe = d_min * d_min * (1.0 + 1e-9)  # q >= d2_safe: sqrt(q) >= d_min for sure
    for k in range(pos.shape[0]):
        if status[k] != 0:
            continue
        while placed[k] < n_birds:
            if used[k] + 2 > pool:
                break
            cx = lo + span * u[k, used[k]]
            cy = lo + span * u[k, used[k] + 1]
            used[k] += 2
            tries[k] += 1
            ok = True
            for j in range(placed[k]):
                dx = pos[k, j, 0] - cx
                dy = pos[k, j, 1] - cy
                q = dx * dx + dy * dy
                if q < d2_safe and not math.sqrt(q) >= d_min:
                    ok = False
                    break
            if ok:
                pos[k, placed[k], 0] = cx
                pos[k, placed[k], 1] = cy
                placed[k] += 1
                continue
            if tries[k] % restart == 0:
                placed[k] = 0
            if tries[k] >= max_tries:
                status[k] = 2
                break
        if placed[k] == n_birds:
            status[k] = 1


def draw_start_states(
    spec: GameSpec, rng: np.random.Generator, n: int, *, exact: bool = False
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Draw ``n`` start states of ``spec`` (before any removal).

    Parameters
    ----------
    spec : GameSpec
    rng : numpy Generator
    n : int
        Number of flocks.
    exact : bool
        With ``n = 1``: consume ``rng`` exactly as ``spec.initial_state(rng)`` does, so
        the state is the same one (the environments use this to reproduce
        :func:`~vformation_env.match.play_match`). Otherwise only the distribution is
        the same.

    Returns
    -------
    pos, vel : ndarray, shape ``(n, B, 2)``
    """
    n_birds = spec.flock.n_birds
    pos = np.empty((n, n_birds, 2))
    vel = np.empty((n, n_birds, 2))
    if spec.start == "ideal_v":
        u = rng.random((n, 4))
        _ideal_v_kernel(
            u,
            leader_index(n_birds),
            spec.flock.d0,
            spec.flock.upwash_lateral,
            *_IDEAL_SPEED,
            *_IDEAL_ORIGIN,
            pos,
            vel,
        )
        return pos, vel
    if spec.start != "random_flock":  # a start this module does not know: slow path
        for k in range(n):
            state = spec.initial_state(rng)
            pos[k], vel[k] = state.pos, state.vel
        return pos, vel
    used = np.zeros(n, dtype=np.int64)
    placed = np.zeros(n, dtype=np.int64)
    tries = np.zeros(n, dtype=np.int64)
    status = np.zeros(n, dtype=np.int8)
    rules = (*_FLOCK_POS, spec.flock.d_min, _FLOCK_RESTART, _FLOCK_MAX_TRIES)
    u = rng.random((n, _POOL))
    _random_flock_kernel(u, used, placed, tries, status, pos, *rules)
    pending = np.flatnonzero(status == 0)
    while pending.size:  # the flocks whose pool ran out go on with a fresh one
        u = rng.random((pending.size, _POOL))
        sub = [np.zeros(pending.size, np.int64), placed[pending], tries[pending], status[pending]]
        sub_pos = pos[pending]
        _random_flock_kernel(u, *sub, sub_pos, *rules)
        used[pending], placed[pending], tries[pending], status[pending] = sub
        pos[pending] = sub_pos
        pending = pending[status[pending] == 0]
    if np.any(status == 2):
        raise ValueError(
            f"random_flock: could not place {n_birds} birds at distance >= "
            f"d_min={spec.flock.d_min} in the box {_FLOCK_POS!r} after "
            f"{_FLOCK_MAX_TRIES} draws; enlarge pos_range"
        )
    lo, hi = _FLOCK_VEL
    if exact and n == 1:
        # the velocities are the uniforms right after the last position candidate
        rest = u[0, used[0] :]
        need = 2 * n_birds
        if rest.size < need:
            rest = np.concatenate([rest, rng.random(need - rest.size)])
        vel[0] = (lo + (hi - lo) * rest[:need]).reshape(n_birds, 2)
    else:
        vel[:] = lo + (hi - lo) * rng.random((n, n_birds, 2))
    return pos, vel
