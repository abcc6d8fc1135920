"""A plain NumPy implementation of J written straight from docs/model.md, "Fitness".

The test oracle for the compiled kernel (and the baseline of benchmarks/fitness.py).
No shortcuts: every pair, every exp and erf is computed.
"""

from __future__ import annotations

import math

import numpy as np

W = 1.0
D0 = 1.0
LAM = 0.5 - math.pi / 8
THETA = math.pi / 6
_erf = np.vectorize(math.erf, otypes=[float])


def oracle_fitness(pos, vel, alive=None, w=W, d0=D0, lam=LAM, theta=THETA):
    """Return ``(J, vm, cv, ub)`` arrays of batch shape for pos, vel ``(..., B, 2)``."""
    pos = np.asarray(pos, dtype=float)
    vel = np.asarray(vel, dtype=float)
    n_birds = pos.shape[-2]
    if alive is None:
        alive = np.ones(pos.shape[:-1], dtype=bool)
    alive = np.broadcast_to(alive, pos.shape[:-1])
    pair = alive[..., :, None] & alive[..., None, :] & ~np.eye(n_birds, dtype=bool)

    speed = np.linalg.norm(vel, axis=-1)  # (..., B)
    u = vel / speed[..., None]
    # ordered pairs: i = axis -2 (observer), j = axis -1 (other)
    r = pos[..., None, :, :] - pos[..., :, None, :]  # r[i, j] = x_j - x_i
    ahead = np.einsum("...ik,...ijk->...ij", u, r) + 0.0
    perp = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    lat = np.abs(np.einsum("...ik,...ijk->...ij", perp, r))

    dv = vel[..., :, None, :] - vel[..., None, :, :]
    ratio = np.linalg.norm(dv, axis=-1) / (speed[..., :, None] + speed[..., None, :])
    upper = np.triu(np.ones((n_birds, n_birds), dtype=bool), 1)
    vm = np.sum(np.where(pair & upper, ratio**2, 0.0), axis=(-2, -1))

    with np.errstate(divide="ignore", invalid="ignore"):
        blocks = (ahead >= 0) & ((lat < w) | ((ahead > 0) & ((lat - w) / ahead < math.tan(theta))))
        lo = np.arctan(ahead / (lat + w))
        hi = np.arctan2(ahead, lat - w)
    lo = np.clip(lo, math.pi / 2 - theta, math.pi / 2 + theta)
    hi = np.clip(hi, math.pi / 2 - theta, math.pi / 2 + theta)
    cv = np.sum(np.where(pair & blocks, (hi - lo) / theta, 0.0), axis=(-2, -1))

    sm = _erf(8 * math.sqrt(2) * (lat - (w - lam)))
    cos_ij = np.einsum("...ik,...jk->...ij", u, u)
    up_region = (ahead > 0) & (lat >= w - lam)
    down_region = (ahead >= 0) & (lat < w - lam)
    up_val = cos_ij * sm * np.exp(-0.5 * (5 * (lat - (2 * w - lam)) ** 2 + 5 * (ahead - d0) ** 2))
    down_val = sm * np.exp(-0.5 * ((1 / 0.3) * lat**2 + (1 / 0.7) * ahead**2))
    up = np.where(up_region, up_val, np.where(down_region, down_val, 0.0))
    up = np.where(pair, up, 0.0)
    um = np.minimum(np.sum(up, axis=-1), 1.0)
    ub = np.sum(np.where(alive, 1.0 - um, 0.0), axis=-1)
    J = vm**2 + cv**2 + (ub - 1.0) ** 2
    return J, vm, cv, ub
