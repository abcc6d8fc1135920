"""The fitness ``J`` of a flock: clear view, velocity matching and upwash benefit.

This module is the paper's Section 2 (``SPEC.md`` section 2) in one place:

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
  ``erf(8 sqrt(2) (lat - (w - lambda)))``.

Only birds whose ``alive`` flag is set take part. A signed zero ``ahead = -0.0``
(a bird exactly abreast) is read as ``+0.0``, so the result does not depend on the
sign of a zero.

The public :func:`fitness` validates its input. The compiled kernels below it
(:func:`state_fitness` for one flock, :func:`fitness_unchecked` for a batch and
:func:`lane_fitness` for a chunk of flocks stored one per SIMD lane) assume clean
float64 input and are what the planners call on their hot paths. Batches go through
the lane kernel of :mod:`vformation_env.lanes` (about 1.6-2x faster than flock by
flock) wherever a chunk of flocks shares one mask and ``theta <= pi/6``; the rest goes
flock by flock through :func:`state_fitness`. Both agree to about ``1e-15``. They
skip work that cannot change the result beyond double precision: Gaussian factors
``exp(-q)`` with ``q > 40`` (below ``5e-18``), ``erf(z)`` for ``z >= 6`` (exactly 1.0 in
double precision) and the view angles of pairs that do not block (the lane kernel
skips a pair of birds when it can matter in none of the chunk's flocks).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env import lanes
from vformation_env.config import FlockConfig

__all__ = [
    "FitnessTerms",
    "as_flock_arrays",
    "fitness",
    "fitness_unchecked",
    "lane_fitness",
    "lane_work",
    "state_fitness",
]

_SQRT2_8 = 8.0 * math.sqrt(2.0)
#: exp(-q) for q above this is below 5e-18: such a term cannot change any result
#: beyond 1e-12 (it is added to sums of order one that are then squared).
_EXP_CUTOFF = 40.0
#: erf(z) is exactly 1.0 in double precision for z >= 6 (erfc(6) ~ 2e-17).
_ERF_SATURATED = 6.0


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

            if lat >= lat_down:
                if ahead > 0.0:
                    dl = lat - lat_up
                    da = ahead - d0
                    q = 2.5 * (dl * dl + da * da)
                    if q < _EXP_CUTOFF:
                        z = _SQRT2_8 * (lat - lat_down)
                        sm = 1.0 if z >= _ERF_SATURATED else math.erf(z)
                        cos_ij = uxi * ux[j] + uyi * uy[j]
                        up_sum += cos_ij * sm * math.exp(-q)
            else:
                q = 0.5 * (lat * lat / 0.3 + ahead * ahead / 0.7)
                if q < _EXP_CUTOFF:
                    up_sum += math.erf(_SQRT2_8 * (lat - lat_down)) * math.exp(-q)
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
        Wrong shapes, NaN or inf, ``B < 2``, or a bird in the flock with zero speed.

    Examples
    --------
    >>> import vformation_env as vf
    >>> pos, vel = vf.ideal_v(7, heading=0.3, speed=0.8)
    >>> float(vf.fitness(pos, vel).J) < 1e-12
    True
    """
    pos_a, vel_a, alive_a = as_flock_arrays(pos, vel, alive)
    batch = pos_a.shape[:-2]
    n_birds = pos_a.shape[-2]
    # the kernel's own test: a squared speed that underflows to 0 has no heading
    speed_zero = (np.einsum("...i,...i->...", vel_a, vel_a) == 0.0) & alive_a
    if np.any(speed_zero):
        idx = np.argwhere(speed_zero)[0]
        raise ValueError(
            f"vel: bird {int(idx[-1])} of the flock has zero speed (at batch index "
            f"{tuple(int(i) for i in idx[:-1])}); J needs a heading for every bird in the flock"
        )
    flat_pos = np.ascontiguousarray(pos_a.reshape(-1, n_birds, 2))
    flat_vel = np.ascontiguousarray(vel_a.reshape(-1, n_birds, 2))
    flat_alive = np.ascontiguousarray(alive_a.reshape(-1, n_birds))
    out = fitness_unchecked(flat_pos, flat_vel, flat_alive, config)
    out = out.reshape(batch + (4,))
    return FitnessTerms(out[..., 0], out[..., 1], out[..., 2], out[..., 3])
