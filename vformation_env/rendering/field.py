"""The upwash field of a flock: the background of every frame, rastered by a compiled kernel.

:func:`upwash_field` is the wash term of :mod:`vformation_env.wash` (the one that
:func:`~vformation_env.fitness.state_fitness` sums) felt by a virtual bird at each
point, flying with the flock's mean heading (:func:`flock_heading`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.config import FlockConfig
from vformation_env.fitness import as_flock_arrays
from vformation_env.wash import wash

__all__ = ["flock_heading", "upwash_field"]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _field_kernel(pt_ahead, pt_lat, bird_ahead, bird_lat, bird_cos, w, d0, lam, out):
    """``out[p] = min(sum_j up_pj, 1)`` for points and birds given in heading coordinates.

    ``up_pj`` is :func:`vformation_env.wash.wash`, the term of ``state_fitness``.
    """
    lat_up = 2.0 * w - lam
    lat_down = w - lam
    for p in range(pt_ahead.shape[0]):
        total = 0.0
        for j in range(bird_ahead.shape[0]):
            ahead = bird_ahead[j] - pt_ahead[p] + 0.0  # + 0.0 turns -0.0 into +0.0
            if ahead < 0.0:
                continue  # the bird is behind the point: no up/downwash there
            lat = abs(bird_lat[j] - pt_lat[p])
            total += wash(ahead, lat, bird_cos[j], lat_up, lat_down, d0)
        out[p] = min(total, 1.0)


def flock_heading(vel: ArrayLike, alive: ArrayLike | None = None) -> NDArray[np.float64]:
    """The flock's mean heading: the normalised mean of the unit velocities in the flock.

    Parameters
    ----------
    vel : array_like, shape ``(B, 2)``
    alive : array_like of bool, shape ``(B,)``, optional

    Returns
    -------
    ndarray, shape ``(2,)``
        A unit vector; ``(1, 0)`` when the headings cancel out or no bird moves.
    """
    v = np.asarray(vel, dtype=np.float64).reshape(-1, 2)
    m = np.ones(len(v), bool) if alive is None else np.asarray(alive, bool).reshape(-1)
    spd = np.hypot(v[:, 0], v[:, 1])
    ok = m & (spd > 0)
    if not np.any(ok):
        return np.array([1.0, 0.0])
    mean = (v[ok] / spd[ok, None]).mean(axis=0)
    norm = math.hypot(mean[0], mean[1])
    if norm < 1e-9:
        return np.array([1.0, 0.0])
    return mean / norm


def upwash_field(
    xy: ArrayLike,
    pos: ArrayLike,
    vel: ArrayLike,
    alive: ArrayLike | None = None,
    config: FlockConfig | None = None,
    heading: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Upwash felt by a virtual bird at each point, flying with the flock's heading.

    For a virtual bird ``i`` at point ``g`` with unit heading ``u`` this is
    ``min(sum_j up_ij, 1)`` over the birds ``j`` in the flock, with ``up_ij`` the term
    of ``docs/model.md``, "Fitness" (the formulas of :mod:`vformation_env.fitness`):
    ``ahead = u . (x_j - g)``, ``lat = |u_perp . (x_j - g)|``, a positive upwash
    bump ``cos(u, v_j) erf(8 sqrt2 (lat - (w - lambda))) exp(...)`` when
    ``ahead > 0`` and ``lat >= w - lambda``, a negative downwash bump when
    ``ahead >= 0`` and ``lat < w - lambda``. Values lie in ``[-B, 1]``; a value below
    ``-1`` needs overlapping downwash. Birds with zero speed (no heading) add nothing.

    In a frame this shows each bird's wake as a dark streak right behind it and its
    two upwash slots (``d0`` behind, ``2w - lambda`` to either side) as bright spots;
    a follower sitting in a slot hides the spot's rear half with its own wake.

    Parameters
    ----------
    xy : array_like, shape ``(..., 2)``
        Points (world units).
    pos, vel : array_like, shape ``(B, 2)``
        The flock.
    alive : array_like of bool, shape ``(B,)``, optional
        Birds in the flock (default: all); the others add nothing.
    config : FlockConfig, optional
        Supplies ``w``, ``d0`` and ``lam``.
    heading : array_like, shape ``(2,)``, optional
        Heading of the virtual bird (normalised here); default :func:`flock_heading`.

    Returns
    -------
    ndarray, shape ``xy.shape[:-1]``
    """
    c = config or FlockConfig()
    pos_a, vel_a, alive_a = as_flock_arrays(pos, vel, alive, min_birds=1)
    if pos_a.ndim != 2:
        raise ValueError(f"pos must have shape (B, 2), got {pos_a.shape}")
    pts = np.asarray(xy, dtype=np.float64)
    if pts.shape[-1:] != (2,):
        raise ValueError(f"xy must have shape (..., 2), got {pts.shape}")
    if heading is None:
        u = flock_heading(vel_a, alive_a)
    else:
        u = np.asarray(heading, dtype=np.float64).reshape(-1)
        norm = math.hypot(u[0], u[1]) if u.shape == (2,) else 0.0
        if not math.isfinite(norm) or norm == 0.0:
            raise ValueError(f"heading must be a finite non-zero vector, got {heading!r}")
        u = u / norm
    spd = np.hypot(vel_a[:, 0], vel_a[:, 1])
    birds = alive_a & (spd > 0)
    out_shape = pts.shape[:-1]
    if not np.any(birds):
        return np.zeros(out_shape)
    # coordinates along (ahead) and across (lat) the common heading: the ahead and
    # lat of a pair are differences of the bird's and the point's coordinates
    u_perp = np.array([-u[1], u[0]])
    g = pts.reshape(-1, 2)
    out = np.empty(g.shape[0])
    _field_kernel(
        np.ascontiguousarray(g @ u),
        np.ascontiguousarray(g @ u_perp),
        np.ascontiguousarray(pos_a[birds] @ u),
        np.ascontiguousarray(pos_a[birds] @ u_perp),
        np.ascontiguousarray((vel_a[birds] @ u) / spd[birds]),
        c.w,
        c.d0,
        c.lam,
        out,
    )
    return out.reshape(out_shape)
