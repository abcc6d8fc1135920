"""The flock's transition: ``v' = v + a`` and ``x' = x + v' + d`` (``docs/model.md``, "Dynamics").

The controller owns the accelerations ``a``, bounded by ``||a_i|| <= rho * ||v_i||``
(an acceleration beyond the bound is scaled back onto it, keeping its direction);
the attacker owns the displacements ``d``. An optional speed cap ``v_max`` scales a
new velocity back onto the cap. Every function is batched over leading axes.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.config import check_real
from vformation_env.fitness import as_flock_arrays

__all__ = [
    "bird_transition",
    "bird_velocity",
    "capped_velocity",
    "clip_acceleration",
    "onto_bound",
    "step",
    "step_inplace",
]


def clip_acceleration(acc: ArrayLike, vel: ArrayLike, rho: float = 1.0) -> NDArray[np.float64]:
    """Scale accelerations back onto the control bound ``rho * ||v||``.

    Parameters
    ----------
    acc, vel : array_like, shape ``(..., B, 2)``
    rho : float
        Bound factor, ``rho > 0``.

    Returns
    -------
    ndarray, shape ``(..., B, 2)``
        ``acc`` where ``||acc_i|| <= rho ||v_i||``, else ``acc_i`` scaled to norm
        ``rho ||v_i||``.
    """
    rho = check_real("rho", rho, low=0.0, low_open=True)
    acc = np.asarray(acc, dtype=np.float64)
    vel = np.asarray(vel, dtype=np.float64)
    with np.errstate(over="ignore"):
        norm = np.linalg.norm(acc, axis=-1, keepdims=True)
    bound = rho * np.linalg.norm(vel, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(norm > bound, bound / norm, 1.0)
    out = acc * scale
    huge = np.isinf(norm[..., 0]) & np.all(np.isfinite(acc), axis=-1)
    if np.any(huge):  # the norm overflowed (entries from about 1.3e154): onto the bound
        out[huge] = onto_norm(acc[huge], bound[huge])
    return out


def onto_norm(vec: NDArray[np.float64], bound: NDArray[np.float64]) -> NDArray[np.float64]:
    """Finite non-zero vectors ``(n, 2)`` scaled onto norm ``min(||vec||, bound)`` without
    overflow (``bound`` of shape ``(n, 1)``): each is first divided by its largest
    component, so a norm beyond the largest double still has a direction."""
    m = np.max(np.abs(vec), axis=-1, keepdims=True)
    unit = vec / m
    n = np.linalg.norm(unit, axis=-1, keepdims=True)
    with np.errstate(over="ignore"):
        length = np.minimum(m * n, bound)
    return unit / n * length


def _check_action(name: str, value: ArrayLike | None, shape: tuple[int, ...]) -> NDArray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=np.float64) if not isinstance(value, np.ndarray) else value
    if arr.dtype == object or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be a numeric array of shape {shape}")
    arr = arr.astype(np.float64, copy=False)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (like pos), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def step(
    pos: ArrayLike,
    vel: ArrayLike,
    acc: ArrayLike | None = None,
    disp: ArrayLike | None = None,
    *,
    rho: float = 1.0,
    v_max: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One transition of the flock MDP.

    Parameters
    ----------
    pos, vel : array_like, shape ``(..., B, 2)``
        Current positions and velocities.
    acc : array_like, shape ``(..., B, 2)``, optional
        Controller accelerations (default 0). Clipped onto ``rho * ||v||``.
    disp : array_like, shape ``(..., B, 2)``, optional
        Attacker displacements of the positions (default 0).
    rho : float
        Control bound factor, ``rho > 0``.
    v_max : float, optional
        Speed cap: a new velocity faster than ``v_max`` is scaled onto it.

    Returns
    -------
    pos_next, vel_next : ndarray, shape ``(..., B, 2)``
        ``vel_next = vel + clip(acc)``, ``pos_next = pos + vel_next + disp``.
    """
    pos_a, vel_a, _ = as_flock_arrays(pos, vel, None, min_birds=1)
    acc_a = _check_action("acc", acc, pos_a.shape)
    disp_a = _check_action("disp", disp, pos_a.shape)
    vel_next = vel_a.copy() if acc_a is None else vel_a + clip_acceleration(acc_a, vel_a, rho)
    if v_max is not None:
        v_max = check_real("v_max", v_max, low=0.0, low_open=True)
        speed = np.linalg.norm(vel_next, axis=-1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            vel_next = vel_next * np.where(speed > v_max, v_max / speed, 1.0)
    pos_next = pos_a + vel_next
    if disp_a is not None:
        pos_next = pos_next + disp_a
    return pos_next, vel_next


@numba.njit(cache=True, nogil=True, inline="always")
def bird_velocity(vx, vy, ax, ay, rho, v_max):
    """Compiled: one bird's next velocity ``(vx', vy')`` under acceleration ``(ax, ay)``.

    The acceleration is scaled back onto ``rho * ||v||``, then the speed onto ``v_max``
    (``v_max <= 0``: no cap). Written with selects, no branches, so that a loop of it
    over many flocks vectorises.
    """
    return bird_velocity_at(vx, vy, math.sqrt(vx * vx + vy * vy), ax, ay, rho, v_max)


@numba.njit(cache=True, nogil=True, inline="always")
def bird_velocity_at(vx, vy, speed, ax, ay, rho, v_max):
    """:func:`bird_velocity` given ``speed = sqrt(vx * vx + vy * vy)`` (computed so)."""
    # The rule of onto_bound then capped_velocity, written out: the planners' lane loops
    # call this per particle, and through the tuple-returning helpers numba stops
    # vectorising them (an AMPC control step took 25-35% longer). The test
    # test_bird_velocity_at_is_onto_bound_then_capped_velocity holds the two equal.
    na = math.sqrt(ax * ax + ay * ay)
    bound = rho * speed
    clip = na > bound
    s = bound / (na if clip else 1.0)
    nvx = vx + (ax * s if clip else ax)
    nvy = vy + (ay * s if clip else ay)
    if v_max > 0.0:
        sp = math.sqrt(nvx * nvx + nvy * nvy)
        cap = sp > v_max
        f = v_max / (sp if cap else 1.0)
        nvx = nvx * f if cap else nvx
        nvy = nvy * f if cap else nvy
    return nvx, nvy


@numba.njit(cache=True, nogil=True, inline="always")
def onto_bound(ax, ay, norm, bound):
    """Compiled: ``(ax, ay)`` of norm ``norm`` scaled back onto ``bound`` if longer
    (the control bound's rule; a select, no branch)."""
    clip = norm > bound
    s = bound / (norm if clip else 1.0)
    return (ax * s if clip else ax), (ay * s if clip else ay)


@numba.njit(cache=True, nogil=True, inline="always")
def capped_velocity(vx, vy, v_max):
    """Compiled: the velocity ``(vx, vy)`` scaled onto the speed cap ``v_max`` if faster
    (``v_max <= 0``: no cap)."""
    if v_max > 0.0:
        sp = math.sqrt(vx * vx + vy * vy)
        cap = sp > v_max
        f = v_max / (sp if cap else 1.0)
        vx = vx * f if cap else vx
        vy = vy * f if cap else vy
    return vx, vy


@numba.njit(cache=True, nogil=True, inline="always")
def bird_transition(px, py, vx, vy, ax, ay, dx, dy, v_max):
    """Compiled: one bird's transition ``v' = v + a`` (capped), ``x' = x + v' + d``, for
    an acceleration ``a`` already within the control bound. Returns ``(px', py', vx', vy')``."""
    nvx, nvy = capped_velocity(vx + ax, vy + ay, v_max)
    return (px + nvx) + dx, (py + nvy) + dy, nvx, nvy


@numba.njit(cache=True, nogil=True)
def step_inplace(pos, vel, acc, rho, v_max):
    """Compiled transition with ``d = 0`` for one flock, in place (no validation).

    ``pos``, ``vel``, ``acc`` are float64 ``(B, 2)``; ``acc`` is clipped onto
    ``rho * ||v||`` first; ``v_max <= 0`` means no speed cap.
    """
    for i in range(pos.shape[0]):
        vx, vy = bird_velocity(vel[i, 0], vel[i, 1], acc[i, 0], acc[i, 1], rho, v_max)
        vel[i, 0] = vx
        vel[i, 1] = vy
        pos[i, 0] += vx
        pos[i, 1] += vy
