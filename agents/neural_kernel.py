"""Compiled inference of the per-bird policy: the player's hot path.

For the single flock a player decides on, NumPy spends most of a decision in the
overhead of its sixty-odd small array operations, and the time grows when other
processes share the core. :func:`per_bird_forward` does the arithmetic of
:meth:`agents.neural.PerBirdPolicy.forward` in one compiled call, flock by flock, bird
by bird and pair by pair, so a flock gets the same numbers alone or in a batch: the
features, the frame maps and the output map in float64, the MLPs in float32, as the
policy does; only the order of the float32 sums differs from a BLAS product, so the
two agree to float32 rounding (``tests/test_distill.py``).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numpy.typing import NDArray

__all__ = ["NEIGHBOUR_TIE", "WEIGHT_NAMES", "per_bird_forward"]

#: The arrays of a per-bird policy, in the order the kernel unpacks them.
WEIGHT_NAMES = (
    "pair_mean",
    "pair_std",
    "own_mean",
    "own_std",
    "e_w0",
    "e_b0",
    "e_w1",
    "e_b1",
    "e_w2",
    "e_b2",
    "h_w0",
    "h_b0",
    "h_w1",
    "h_b1",
    "h_w2",
    "h_b2",
)

_F32 = np.float32
#: Distances closer than this (world units) count as equal when a bird's nearest
#: neighbours are chosen (:func:`agents.neural.neighbour_mask`).
NEIGHBOUR_TIE = 1e-9


@nb.njit(cache=True, nogil=True)
def _dense(x, w, b, out, silu):  # pragma: no cover - compiled
    """``out = act(x @ w + b)`` for one vector ``x`` ``(n_in,)``, ``w`` ``(n_in, n_out)``."""
    n_in, n_out = w.shape
    for j in range(n_out):
        out[j] = b[j]
    for i in range(n_in):
        xi = x[i]
        for j in range(n_out):
            out[j] += xi * w[i, j]
    if silu:
        for j in range(n_out):
            # exp(-v) overflows to inf for v < -88: v / inf = -0 is SiLU's limit there
            out[j] = out[j] / (_F32(1.0) + np.exp(-out[j]))


@nb.njit(cache=True, nogil=True)
def _neighbours(pos, alive, i, n_near, tie, near):  # pragma: no cover - compiled
    """``near[j]``: ``j`` is one of bird ``i``'s ``n_near`` nearest others (``n_near = 0``:
    every other bird of the flock), by the rule of :func:`agents.neural.neighbour_mask`."""
    b = pos.shape[0]
    d = np.full(b, np.inf)
    for j in range(b):
        near[j] = False
        if j != i and alive[j]:
            rx = pos[j, 0] - pos[i, 0]
            ry = pos[j, 1] - pos[i, 1]
            d[j] = np.sqrt(rx * rx + ry * ry)
    for j in range(b):
        if j == i or not alive[j]:
            continue
        if n_near == 0:
            near[j] = True
            continue
        ahead = 0
        for m in range(b):
            if m == i or not alive[m]:
                continue
            if d[m] < d[j] - tie or (abs(d[m] - d[j]) <= tie and m < j):
                ahead += 1
        near[j] = ahead < n_near


@nb.njit(cache=True, nogil=True)
def _flock(
    pos, vel, alive, t_frac, attacking, rho, weights, centred, n_near, tie
):  # pragma: no cover - compiled
    (
        pair_mean,
        pair_std,
        own_mean,
        own_std,
        e_w0,
        e_b0,
        e_w1,
        e_b1,
        e_w2,
        e_b2,
        h_w0,
        h_b0,
        h_w1,
        h_b1,
        h_w2,
        h_b2,
    ) = weights
    b = pos.shape[0]
    hidden = e_w2.shape[1]
    out = np.zeros((b, 2))
    ux = np.zeros(b)
    uy = np.zeros(b)
    speed = np.zeros(b)
    for i in range(b):
        s = np.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1])
        speed[i] = s
        if s > 0:
            ux[i] = vel[i, 0] / s
            uy[i] = vel[i, 1] / s
        else:
            ux[i] = 1.0
    feat = np.empty(5, dtype=_F32)
    l0 = np.empty(e_w0.shape[1], dtype=_F32)
    l1 = np.empty(e_w1.shape[1], dtype=_F32)
    emb = np.empty(hidden, dtype=_F32)
    head_in = np.empty(2 * hidden + 3, dtype=_F32)
    m0 = np.empty(h_w0.shape[1], dtype=_F32)
    m1 = np.empty(h_w1.shape[1], dtype=_F32)
    z = np.empty(2, dtype=_F32)
    near = np.zeros(b, dtype=np.bool_)
    n_alive = 0
    for i in range(b):
        if not alive[i]:
            continue
        n_alive += 1
        _neighbours(pos, alive, i, n_near, tie, near)
        mean = np.zeros(hidden, dtype=_F32)
        top = np.full(hidden, -np.inf, dtype=_F32)
        count = 0
        for j in range(b):
            if not near[j]:
                continue
            rx = pos[j, 0] - pos[i, 0]
            ry = pos[j, 1] - pos[i, 1]
            dx = vel[j, 0] - vel[i, 0]
            dy = vel[j, 1] - vel[i, 1]
            ahead = ux[i] * rx + uy[i] * ry
            left = ux[i] * ry - uy[i] * rx
            raw = (
                ahead,
                left,
                ux[i] * dx + uy[i] * dy,
                ux[i] * dy - uy[i] * dx,
                np.sqrt(ahead * ahead + left * left),
            )
            for f in range(5):
                feat[f] = (_F32(raw[f]) - pair_mean[f]) / pair_std[f]
            _dense(feat, e_w0, e_b0, l0, True)
            _dense(l0, e_w1, e_b1, l1, True)
            _dense(l1, e_w2, e_b2, emb, False)
            for h in range(hidden):
                mean[h] += emb[h]
                if emb[h] > top[h]:
                    top[h] = emb[h]
            count += 1
        for h in range(hidden):
            head_in[h] = mean[h] / _F32(max(count, 1))
            head_in[hidden + h] = top[h] if count > 0 else _F32(0.0)
        own = (speed[i], t_frac, attacking)
        for f in range(3):
            head_in[2 * hidden + f] = (_F32(own[f]) - own_mean[f]) / own_std[f]
        _dense(head_in, h_w0, h_b0, m0, True)
        _dense(m0, h_w1, h_b1, m1, True)
        _dense(m1, h_w2, h_b2, z, False)
        zx = np.float64(z[0])
        zy = np.float64(z[1])
        r = np.sqrt(zx * zx + zy * zy)
        k = np.tanh(r) / r if r > 1e-12 else 1.0
        ax = k * zx
        ay = k * zy
        bound = rho * speed[i]
        out[i, 0] = (ax * ux[i] - ay * uy[i]) * bound
        out[i, 1] = (ax * uy[i] + ay * ux[i]) * bound
    if centred and n_alive > 0:
        cx = 0.0
        cy = 0.0
        for i in range(b):
            cx += out[i, 0]
            cy += out[i, 1]
        cx /= n_alive
        cy /= n_alive
        for i in range(b):
            if not alive[i]:
                continue
            ax = out[i, 0] - cx
            ay = out[i, 1] - cy
            norm = np.sqrt(ax * ax + ay * ay)
            bound = rho * speed[i]
            scale = bound / norm if norm > bound else 1.0
            out[i, 0] = ax * scale
            out[i, 1] = ay * scale
    return out


@nb.njit(cache=True, nogil=True)
def _kernel(
    pos, vel, alive, t_frac, attacking, rho, weights, centred, n_near, tie
):  # pragma: no cover - compiled
    out = np.zeros(pos.shape)
    for n in range(pos.shape[0]):
        out[n] = _flock(
            pos[n], vel[n], alive[n], t_frac[n], attacking[n], rho, weights, centred, n_near, tie
        )
    return out


def per_bird_forward(
    weights: dict[str, NDArray],
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    alive: NDArray[np.bool_],
    t_frac: NDArray[np.float64],
    attacking: NDArray[np.float64],
    rho: float,
    centred: bool,
    neighbours: int | None = None,
) -> NDArray[np.float64]:
    """Accelerations ``(N, B, 2)`` of the per-bird policy for ``N`` flocks, flock by flock.

    Parameters
    ----------
    weights : dict
        The arrays :class:`agents.neural_numpy.PolicyInference` holds for a per-bird
        policy (``pair_mean``, ``pair_std``, ``own_mean``, ``own_std``, float32
        ``(5,)`` / ``(3,)``; ``e_w0`` ... ``h_b2``, the encoder's and the head's
        three layers as ``(n_in, n_out)`` weights and ``(n_out,)`` biases).
    pos, vel : ndarray, shape ``(N, B, 2)``
        Positions and velocities (world units), float64.
    alive : ndarray of bool, shape ``(N, B)``
    t_frac : ndarray, shape ``(N,)``
        ``t / T``.
    attacking : ndarray, shape ``(N,)``
        1 inside the attack window, else 0.
    rho : float
        The control bound's factor: ``||a_i|| <= rho ||v_i||``.
    centred : bool
        Subtract the flock's mean acceleration (the policy's ``centred``).
    neighbours : int, optional
        Each bird pools only its ``neighbours`` nearest others (the policy's
        ``neighbours``; :func:`agents.neural.neighbour_mask`); ``None``: all of them.

    Returns
    -------
    ndarray, shape ``(N, B, 2)``
        float64, zero for removed birds.
    """
    return _kernel(
        np.ascontiguousarray(pos, dtype=np.float64),
        np.ascontiguousarray(vel, dtype=np.float64),
        np.ascontiguousarray(alive, dtype=np.bool_),
        np.ascontiguousarray(t_frac, dtype=np.float64),
        np.ascontiguousarray(attacking, dtype=np.float64),
        float(rho),
        tuple(weights[name] for name in WEIGHT_NAMES),
        bool(centred),
        0 if neighbours is None else int(neighbours),
        NEIGHBOUR_TIE,
    )
