"""The fitness ``J`` of a flock: clear view, velocity matching and upwash benefit.

This module is the paper's Section 2 (``docs/model.md``, "Fitness") in one place:

``J(s) = VM(s)**2 + CV(s)**2 + (UB(s) - 1)**2``, and ``s`` is a V-formation iff
``J(s) < phi``.

For an ordered pair of birds ``(i, j)`` with ``u_i = v_i / ||v_i||`` and
``r = x_j - x_i``, ``ahead = u_i . r`` is how far ``j`` is in front of ``i`` and
``lat = |u_i_perp . r|`` how far it is from ``i``'s line of flight.

* **VM** sums ``(||v_i - v_j|| / (||v_i|| + ||v_j||))**2`` over unordered pairs.
* **CV** sums, over the pairs where ``j`` blocks ``i`` (``ahead >= 0`` and
  ``lat < w`` or ``(lat - w) / ahead < tan(theta)``), the part of ``i``'s view cone
  ``[pi/2 - theta, pi/2 + theta]`` covered by the interval
  ``[atan(ahead / (lat + w)), atan2(ahead, lat - w)]``, divided by ``theta``.
* **UB** sums ``1 - um_i`` with ``um_i = min(sum_j up_ij, 1)``: a Gaussian upwash
  bump at ``(ahead, lat) = (d0, 2w - lambda)`` when ``ahead > 0`` and
  ``lat >= w - lambda``, a (negative) downwash bump right behind a bird when
  ``ahead >= 0`` and ``lat < w - lambda``, both smoothed by
  ``erf(8 sqrt(2) (lat - (w - lambda)))``. That term and its constants are defined
  once, in :func:`vformation_env.wash.wash`, which the renderer's field uses too.

Only birds whose ``alive`` flag is set take part. A signed zero ``ahead = -0.0``
(a bird exactly abreast) is read as ``+0.0``, so the result does not depend on the
sign of a zero.

The public :func:`fitness` validates its input: finite coordinates of magnitude at
most :data:`MAX_MAGNITUDE` (``1e100``; ``J`` squares distances and speeds, which
overflow from about ``1.3e154``) and speeds of the birds in the flock that are zero
(an error) or at least :data:`MIN_SPEED` (about ``1.5e-154``). The compiled kernels
below it (:func:`state_fitness` for one flock, :func:`fitness_unchecked` for a batch
and :func:`lane_fitness` for a chunk of flocks stored one per SIMD lane) assume clean
float64 input in that range and do no checks: they are what the planners and the
environments call on their hot paths, on states reached from a validated start by
accelerations within ``rho ||v||`` (a speed grows at most by ``1 + rho`` per step).
Batches go through the lane kernel of :mod:`vformation_env.lanes` (about 1.6-2x faster
than flock by flock) wherever a chunk of flocks shares one mask and ``theta <= pi/6``;
the rest goes flock by flock through :func:`state_fitness`. Both agree to about
``1e-15``. They skip work that cannot change the result beyond double precision:
Gaussian factors ``exp(-q)`` with ``q > 40`` (below ``5e-18``), ``erf(z)`` for
``z >= 6`` (exactly 1.0 in double precision) and the view angles of pairs that do not
block (the lane kernel skips a pair of birds when it can matter in none of the
chunk's flocks).
"""

from __future__ import annotations

import math
import sys
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env import lanes
from vformation_env.config import FlockConfig
from vformation_env.wash import wash

__all__ = [
    "MAX_MAGNITUDE",
    "MIN_SPEED",
    "FitnessTerms",
    "as_flock_arrays",
    "fitness",
    "fitness_unchecked",
    "lane_fitness",
    "lane_work",
    "state_fitness",
]

#: Largest coordinate magnitude ``|x|``, ``|v|`` of a bird in the flock that
#: :func:`fitness` accepts: ``J`` squares distances and speeds, which overflow from
#: about ``1.3e154``; below ``1e100`` every square and product is far from it.
MAX_MAGNITUDE = 1e100
#: Smallest non-zero speed :func:`fitness` accepts: below it the squared speed is
#: subnormal (or zero) and the heading ``v / ||v||`` loses its precision.
MIN_SPEED = math.sqrt(sys.float_info.min)


class FitnessTerms(NamedTuple):
    """The fitness of one or many flocks and its three parts.

    Each field has the batch shape of the input (``()`` for a single flock).

    Attributes
    ----------
    J : ndarray
        ``vm**2 + cv**2 + (ub - 1)**2``.
    vm : ndarray
        Velocity matching ``VM`` (0 when all velocities are equal).
    cv : ndarray
        Clear view ``CV`` (0 when no bird's view is blocked).
    ub : ndarray
        Upwash benefit ``UB`` (1 in a perfect V).
    """

    J: NDArray[np.float64]
    vm: NDArray[np.float64]
    cv: NDArray[np.float64]
    ub: NDArray[np.float64]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def state_fitness(pos, vel, alive, w, d0, lam, theta, scratch):
    """Fitness terms of one flock (compiled; no validation).

    Parameters
    ----------
    pos, vel : float64 arrays, shape ``(B, 2)``
    alive : bool array, shape ``(B,)``
    w, d0, lam, theta : float
        Model constants (see :class:`~vformation_env.config.FlockConfig`).
    scratch : float64 array, shape ``(3, B)``
        Work space, overwritten.

    Returns
    -------
    (J, vm, cv, ub) : tuple of float
        ``J = inf`` (and the parts NaN) if a bird in the flock has zero speed.
    """
    n_birds = pos.shape[0]
    spd = scratch[0]
    ux = scratch[1]
    uy = scratch[2]
    n_alive = 0
    for i in range(n_birds):
        if alive[i]:
            n_alive += 1
            s = math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1])
            if s == 0.0:
                return math.inf, math.nan, math.nan, math.nan
            spd[i] = s
            ux[i] = vel[i, 0] / s
            uy[i] = vel[i, 1] / s

    vm = 0.0
    for i in range(n_birds):
        if not alive[i]:
            continue
        for j in range(i + 1, n_birds):
            if not alive[j]:
                continue
            dx = vel[i, 0] - vel[j, 0]
            dy = vel[i, 1] - vel[j, 1]
            den = spd[i] + spd[j]
            vm += (dx * dx + dy * dy) / (den * den)

    tan_theta = math.tan(theta)
    cone_lo = 0.5 * math.pi - theta
    cone_hi = 0.5 * math.pi + theta
    lat_up = 2.0 * w - lam
    lat_down = w - lam
    cv = 0.0
    um_total = 0.0
    for i in range(n_birds):
        if not alive[i]:
            continue
        uxi = ux[i]
        uyi = uy[i]
        up_sum = 0.0
        for j in range(n_birds):
            if j == i or not alive[j]:
                continue
            rx = pos[j, 0] - pos[i, 0]
            ry = pos[j, 1] - pos[i, 1]
            ahead = uxi * rx + uyi * ry + 0.0  # + 0.0 turns -0.0 into +0.0
            if ahead < 0.0:
                continue  # behind i: neither blocks nor gives up/downwash
            lat = abs(uxi * ry - uyi * rx)

            # j blocks i iff (lat - w) / ahead < tan(theta), written without the
            # division; it also holds for every lat < w. An edge of the blocked
            # interval that falls outside the cone is clipped without computing it.
            t_ah = tan_theta * ahead
            if (lat - w) < t_ah:
                lo = cone_lo if t_ah <= lat + w else math.atan(ahead / (lat + w))
                hi = cone_hi if (w - lat) >= t_ah else max(math.atan2(ahead, lat - w), cone_lo)
                cv += (hi - lo) / theta

            # up- or downwash (vformation_env.wash; 0.0 where there is none)
            up_sum += wash(ahead, lat, uxi * ux[j] + uyi * uy[j], lat_up, lat_down, d0)
        um_total += min(up_sum, 1.0)

    ub = n_alive - um_total
    j_val = vm * vm + cv * cv + (ub - 1.0) * (ub - 1.0)
    return j_val, vm, cv, ub


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _states_fitness(pos, vel, alive, k0, k1, w, d0, lam, theta, scratch, out):
    """``out[k] = state_fitness(...)`` for the flocks ``k0 <= k < k1``, one by one."""
    for k in range(k0, k1):
        j_val, vm, cv, ub = state_fitness(pos[k], vel[k], alive[k], w, d0, lam, theta, scratch)
        out[k, 0] = j_val
        out[k, 1] = vm
        out[k, 2] = cv
        out[k, 3] = ub


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fitness_kernel(pos, vel, alive, w, d0, lam, theta, out):
    n_states, n_birds = pos.shape[0], pos.shape[1]
    scratch = np.empty((3, n_birds))
    if n_states < 2 or theta > lanes.THETA_LIMIT:  # no lanes to fill, or a wide cone
        _states_fitness(pos, vel, alive, 0, n_states, w, d0, lam, theta, scratch, out)
        return
    lane_scratch, lane_acc = lane_work(n_birds)[:2]
    lane = np.empty((4, n_birds, lanes.LANES))  # px, py, vx, vy
    lane_out = np.empty((4, lanes.LANES))
    members = np.empty(n_birds, dtype=np.int64)
    for c0 in range(0, n_states, lanes.LANES):
        n = min(lanes.LANES, n_states - c0)
        same_mask = n > 1
        for k in range(c0 + 1, c0 + n):
            for i in range(n_birds):
                if alive[k, i] != alive[c0, i]:
                    same_mask = False
        if not same_mask:  # one flock or mixed masks: flock by flock
            _states_fitness(pos, vel, alive, c0, c0 + n, w, d0, lam, theta, scratch, out)
            continue
        n_alive = 0
        for i in range(n_birds):
            if alive[c0, i]:
                members[n_alive] = i
                n_alive += 1
        for i in range(n_birds):
            for k in range(n):
                lane[0, i, k] = pos[c0 + k, i, 0]
                lane[1, i, k] = pos[c0 + k, i, 1]
                lane[2, i, k] = vel[c0 + k, i, 0]
                lane[3, i, k] = vel[c0 + k, i, 1]
        lanes.chunk_fitness(
            lane[0], lane[1], lane[2], lane[3], n, members[:n_alive], w, d0, lam, theta,
            lane_scratch, lane_acc, lane_out,
        )  # fmt: skip
        for k in range(n):
            for c in range(4):
                out[c0 + k, c] = lane_out[c, k]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def lane_fitness(px, py, vx, vy, n, members, alive, w, d0, lam, theta, work, out):
    """Fitness terms of ``n`` flocks stored one per lane, for any cone half-angle.

    :func:`~vformation_env.lanes.chunk_fitness` where its ``atan`` covers the cone
    (``theta <= pi/6``), else :func:`state_fitness` flock by flock. Arguments as
    ``chunk_fitness``; ``alive`` is the ``(B,)`` mask of which ``members`` are the
    indices and ``work`` a :func:`lane_work` tuple. Writes ``out[0..3, :n]``.
    """
    lane_scratch, lane_acc, p_tmp, v_tmp, scratch = work
    if theta <= lanes.THETA_LIMIT:
        lanes.chunk_fitness(
            px, py, vx, vy, n, members, w, d0, lam, theta, lane_scratch, lane_acc, out
        )
        return
    for k in range(n):
        for i in range(px.shape[0]):
            p_tmp[i, 0] = px[i, k]
            p_tmp[i, 1] = py[i, k]
            v_tmp[i, 0] = vx[i, k]
            v_tmp[i, 1] = vy[i, k]
        j_val, vm, cv, ub = state_fitness(p_tmp, v_tmp, alive, w, d0, lam, theta, scratch)
        out[0, k] = j_val
        out[1, k] = vm
        out[2, k] = cv
        out[3, k] = ub


@numba.njit(cache=True, nogil=True)
def lane_work(n_birds):
    """Work arrays of :func:`lane_fitness` for flocks of ``n_birds`` birds."""
    return (
        np.empty((3, n_birds, lanes.LANES)),
        np.empty((13, lanes.LANES)),
        np.empty((n_birds, 2)),
        np.empty((n_birds, 2)),
        np.empty((3, n_birds)),
    )


def fitness_unchecked(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    alive: NDArray[np.bool_],
    config: FlockConfig | None = None,
) -> NDArray[np.float64]:
    """Fitness of a batch of flocks without any validation (the fast path).

    Parameters
    ----------
    pos, vel : C-contiguous float64 arrays, shape ``(N, B, 2)``
    alive : C-contiguous bool array, shape ``(N, B)``
    config : FlockConfig, optional
        Model constants; the paper's defaults when omitted.

    Returns
    -------
    ndarray, shape ``(N, 4)``
        Columns ``J, vm, cv, ub``. ``J = inf`` for a flock with a bird at zero speed.
    """
    c = config or _DEFAULT_CONFIG
    out = np.empty((pos.shape[0], 4))
    _fitness_kernel(pos, vel, alive, c.w, c.d0, c.lam, c.theta, out)
    return out


_DEFAULT_CONFIG = FlockConfig()


def as_flock_arrays(
    pos: ArrayLike, vel: ArrayLike, alive: ArrayLike | None = None, *, min_birds: int = 2
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Validate and broadcast flock arrays.

    Parameters
    ----------
    pos, vel : array_like, shape ``(..., B, 2)``
        Positions and velocities; both must have the same shape, finite values.
    alive : array_like of bool, shape ``(..., B)`` or ``(B,)``, optional
        Mask of the birds in the flock (default: all). Broadcast to the batch.
    min_birds : int
        Smallest allowed ``B``.

    Returns
    -------
    pos, vel : float64 ndarray, shape ``(..., B, 2)``
    alive : bool ndarray, shape ``(..., B)``

    Raises
    ------
    ValueError
        On a wrong shape, a non-finite value, a non-boolean mask or ``B < min_birds``.
    """
    pos_a = _float_array("pos", pos)
    vel_a = _float_array("vel", vel)
    if pos_a.ndim < 2 or pos_a.shape[-1] != 2:
        raise ValueError(f"pos must have shape (..., B, 2), got {pos_a.shape}")
    if vel_a.shape != pos_a.shape:
        raise ValueError(f"vel must have the same shape as pos {pos_a.shape}, got {vel_a.shape}")
    n_birds = pos_a.shape[-2]
    if n_birds < min_birds:
        raise ValueError(f"the flock must have B >= {min_birds} birds, got B = {n_birds}")
    for name, arr in (("pos", pos_a), ("vel", vel_a)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contains NaN or infinite values")
    batch = pos_a.shape[:-2]
    if alive is None:
        alive_a = np.ones(batch + (n_birds,), dtype=bool)
    else:
        alive_raw = np.asarray(alive)
        if alive_raw.dtype != np.bool_:
            raise ValueError(f"alive must be a boolean mask, got dtype {alive_raw.dtype}")
        try:
            alive_a = np.broadcast_to(alive_raw, batch + (n_birds,))
        except ValueError:
            raise ValueError(
                f"alive must have shape {batch + (n_birds,)} (or broadcast to it), "
                f"got {alive_raw.shape}"
            ) from None
    return pos_a, vel_a, alive_a


def _float_array(name: str, value: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(value)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise ValueError(f"{name} must be a real-valued numeric array, got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def fitness(
    pos: ArrayLike,
    vel: ArrayLike,
    alive: ArrayLike | None = None,
    config: FlockConfig | None = None,
) -> FitnessTerms:
    """Fitness ``J`` of one flock or of a batch of flocks, with its parts.

    Parameters
    ----------
    pos : array_like, shape ``(..., B, 2)``
        Bird positions (length units). Any leading batch shape.
    vel : array_like, shape ``(..., B, 2)``
        Bird velocities (length units per step); every bird in the flock needs a
        non-zero speed.
    alive : array_like of bool, shape ``(..., B)``, optional
        Birds still in the flock; removed birds are ignored exactly. Default: all.
    config : FlockConfig, optional
        Constants ``w, d0, lam, theta``; the paper's defaults when omitted.

    Returns
    -------
    FitnessTerms
        Named tuple ``(J, vm, cv, ub)``, each an ndarray of the batch shape.

    Raises
    ------
    ValueError
        Wrong shapes, NaN or inf, ``B < 2``, a bird in the flock with zero speed or a
        speed below :data:`MIN_SPEED` (about ``1.5e-154``), or a coordinate of a bird
        in the flock beyond :data:`MAX_MAGNITUDE` (``1e100``) in magnitude.
    TypeError
        ``config`` is not a :class:`~vformation_env.config.FlockConfig`.

    Examples
    --------
    >>> import vformation_env as vf
    >>> pos, vel = vf.ideal_v(7, heading=0.3, speed=0.8)
    >>> float(vf.fitness(pos, vel).J) < 1e-12
    True
    """
    if config is not None and not isinstance(config, FlockConfig):
        raise TypeError(f"config must be a FlockConfig or None, got {type(config).__name__}")
    pos_a, vel_a, alive_a = as_flock_arrays(pos, vel, alive)
    batch = pos_a.shape[:-2]
    n_birds = pos_a.shape[-2]
    for name, arr in (("pos", pos_a), ("vel", vel_a)):
        if arr.size and np.abs(arr).max() > MAX_MAGNITUDE:  # one reduction when all is well
            huge = (np.abs(arr) > MAX_MAGNITUDE).any(axis=-1) & alive_a
            if np.any(huge):
                idx = np.argwhere(huge)[0]
                value = float(np.max(np.abs(arr[tuple(idx)])))
                raise ValueError(
                    f"{name}: bird {int(idx[-1])} of the flock has a coordinate of magnitude "
                    f"{value:.3g} (at batch index {tuple(int(i) for i in idx[:-1])}); "
                    f"fitness accepts |{name}| <= MAX_MAGNITUDE = {MAX_MAGNITUDE:g} per "
                    "coordinate (J squares them)"
                )
    # the kernel's test is a zero speed (no heading); below MIN_SPEED the squared speed
    # is subnormal and the heading inaccurate
    speed_sq = np.einsum("...i,...i->...", vel_a, vel_a)
    slow = (speed_sq < MIN_SPEED * MIN_SPEED) & alive_a
    if np.any(slow):
        idx = np.argwhere(slow)[0]
        where = f"(at batch index {tuple(int(i) for i in idx[:-1])})"
        speed = math.sqrt(float(speed_sq[tuple(idx)]))
        if speed == 0.0:
            raise ValueError(
                f"vel: bird {int(idx[-1])} of the flock has zero speed {where}; J needs a "
                "heading for every bird in the flock"
            )
        raise ValueError(
            f"vel: bird {int(idx[-1])} of the flock has speed {speed:.3g} {where}; fitness "
            f"accepts speeds >= MIN_SPEED = {MIN_SPEED:.3g} (below, the squared speed is "
            "subnormal and the heading inaccurate)"
        )
    flat_pos = np.ascontiguousarray(pos_a.reshape(-1, n_birds, 2))
    flat_vel = np.ascontiguousarray(vel_a.reshape(-1, n_birds, 2))
    flat_alive = np.ascontiguousarray(alive_a.reshape(-1, n_birds))
    out = fitness_unchecked(flat_pos, flat_vel, flat_alive, config)
    out = out.reshape(batch + (4,))
    return FitnessTerms(out[..., 0], out[..., 1], out[..., 2], out[..., 3])
