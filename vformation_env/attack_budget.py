"""The attacker's budget: at most ``R`` birds displaced per step, each by at most ``M``.

The rule (``docs/model.md``, "The games"): of the requested displacements of the birds
in the flock, keep the ``R`` longest (ties: the lower index first; a zero request is
never kept) and scale a kept one longer than ``M`` back onto ``M``, direction kept.

Every caller uses the compiled functions of this module:

* :func:`keep_largest` — which ``R`` birds are kept (the engine's step, through
  :func:`project_onto_budget`, and :func:`vformation_env.games.project_displacement`);
* :func:`keep_largest_lanes` — the same choice in every lane of a SIMD chunk of plans
  (the AMPC attacker's objective, :mod:`agents.objectives`);
* :func:`project_onto_budget` — the whole projection of one flock's decoded requests
  (the engine's step); :func:`project_requests` the same from raw world-frame requests
  (:func:`vformation_env.games.project_displacement`).

A request whose norm overflows (entries from about ``1.3e154``) is passed as its unit
direction with ``size = inf`` and a finite ``key`` (its log-norm,
:func:`vformation_env.spaces.decode_displacement`) that orders two such requests.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from vformation_env.spaces import decode_displacement

__all__ = ["keep_largest", "keep_largest_lanes", "project_onto_budget", "project_requests"]


@numba.njit(cache=True, nogil=True, inline="always")
def keep_largest(size, key, n_keep, kept):
    """Compiled: mark in ``kept`` (float ``(B,)``, 1.0 kept) the ``n_keep`` entries of
    ``size`` (``(B,)``) with the largest values; ties go to the lower index, two
    infinite sizes are ordered by ``key``."""
    n = size.shape[0]
    for i in range(n):
        kept[i] = 0.0
    for _ in range(min(n_keep, n)):
        best = -1
        for i in range(n):
            if kept[i] == 0.0 and (
                best < 0
                or size[i] > size[best]
                or (size[i] == math.inf == size[best] and key[i] > key[best])
            ):
                best = i
        if best >= 0:
            kept[best] = 1.0


@numba.njit(cache=True, nogil=True, inline="always")
def keep_largest_lanes(size, n, n_keep, taken, pick):
    """Compiled: :func:`keep_largest` in each of the ``n`` lanes of a SIMD chunk.

    ``size`` ``(Q, LANES)`` holds one value per bird and lane (finite: the planners'
    requests are bounded); ``taken`` ``(Q, LANES)`` receives 1.0 for the kept birds;
    ``pick`` ``(2, LANES)`` is work space. Written with selects, so that the lane loop
    vectorises.
    """
    n_birds = size.shape[0]
    for q in range(n_birds):
        for k in range(n):
            taken[q, k] = 0.0
    for _ in range(min(n_keep, n_birds)):
        for k in range(n):
            pick[0, k] = -1.0
            pick[1, k] = -1.0
        for q in range(n_birds):
            for k in range(n):
                cand = (taken[q, k] == 0.0) & ((pick[1, k] < 0.0) | (size[q, k] > pick[0, k]))
                pick[0, k] = size[q, k] if cand else pick[0, k]
                pick[1, k] = q if cand else pick[1, k]
        for q in range(n_birds):
            for k in range(n):
                taken[q, k] = 1.0 if pick[1, k] == q else taken[q, k]


@numba.njit(cache=True, nogil=True, inline="always")
def project_onto_budget(disp, size, key, n_keep, bound, kept, out):
    """Compiled: the projection of one flock's decoded requests onto ``R, M``.

    Parameters
    ----------
    disp : float64 ``(B, 2)``
        The requests (zero for birds out of the flock); for an entry with ``size =
        inf`` its unit direction.
    size, key : float64 ``(B,)``
        Their norms and, for ``size = inf``, the ordering key.
    n_keep : int
        ``R``.
    bound : float
        ``M``.
    kept : float64 ``(B,)``
        Work space (1.0 for the kept birds on return).
    out : float64 ``(B, 2)``
        The displacements applied (may be ``disp`` itself).
    """
    keep_largest(size, key, n_keep, kept)
    for i in range(disp.shape[0]):
        if kept[i] == 0.0 or not size[i] > 0.0:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
        elif size[i] > bound:
            f = bound / size[i] if size[i] < math.inf else bound  # inf: disp is a direction
            out[i, 0] = disp[i, 0] * f
            out[i, 1] = disp[i, 1] * f
        else:
            out[i, 0] = disp[i, 0]
            out[i, 1] = disp[i, 1]


@numba.njit(cache=True, nogil=True)
def project_requests(disp, n_keep, bound, out):
    """Compiled: :func:`project_onto_budget` of raw world-frame requests ``disp``
    ``(B, 2)`` (zero for birds out of the flock) into ``out``."""
    n_birds = disp.shape[0]
    work = np.empty((n_birds, 2))
    budget = np.empty((3, n_birds))
    for i in range(n_birds):
        dx, dy, nd, key = decode_displacement(disp[i, 0], disp[i, 1], 1.0, 0.0, False, False, bound)
        work[i, 0] = dx
        work[i, 1] = dy
        budget[0, i] = nd
        budget[1, i] = key
    project_onto_budget(work, budget[0], budget[1], n_keep, bound, budget[2], out)
