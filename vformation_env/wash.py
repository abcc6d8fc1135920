"""The wake of one bird: the upwash or downwash it gives at ``(ahead, lat)``.

The one definition of the wash term of ``docs/model.md`` ("Upwash benefit") and of
its numerical shortcuts. For a bird ``i`` and a bird ``j`` with ``ahead = u_i . r``
and ``lat = |u_i x r|`` (``r = x_j - x_i``), :func:`wash` is

* *upwash* when ``ahead > 0`` and ``lat >= w - lambda``:
  ``cos(v_i, v_j) * erf(8 sqrt(2) (lat - (w - lambda))) * exp(-q_up)`` with
  ``q_up = 2.5 ((lat - (2w - lambda))^2 + (ahead - d0)^2)`` (:func:`upwash_exponent`);
* *downwash* when ``ahead >= 0`` and ``lat < w - lambda``:
  ``erf(8 sqrt(2) (lat - (w - lambda))) * exp(-q_down)`` with
  ``q_down = 0.5 (lat^2 / 0.3 + ahead^2 / 0.7)`` (:func:`downwash_exponent`);
* 0 otherwise (``j`` behind ``i``).

Who calls it: :func:`vformation_env.fitness.state_fitness` (the scalar kernel, once
per ordered pair) and the renderer's field raster
(:func:`vformation_env.rendering.field.upwash_field`, a virtual bird at every pixel).
The SIMD lane kernel (:func:`vformation_env.lanes.chunk_fitness`) cannot call
:func:`wash` (its branches and ``math.erf`` keep LLVM from vectorising the loop over
lanes): it computes the same term with selects and polynomial ``exp``/``erf``, from
the constants and :func:`upwash_exponent` defined here, and ``tests/test_lanes.py``
holds the two equal.

Shortcuts (exact to far below the ``1e-12`` any caller needs): ``exp(-q)`` with
``q >= EXP_CUTOFF`` is skipped (below ``5e-18``); ``erf(z)`` for ``z >= ERF_SATURATED``
is exactly 1.0 in double precision. The lane kernel makes the same decisions.
"""

from __future__ import annotations

import math

import numba

__all__ = [
    "DOWNWASH_AHEAD_VAR",
    "DOWNWASH_LAT_VAR",
    "ERF_SATURATED",
    "ERF_SLOPE",
    "EXP_CUTOFF",
    "UPWASH_DECAY",
    "downwash_exponent",
    "upwash_exponent",
    "wash",
]

#: Slope ``8 sqrt(2)`` of the ``erf`` edge at ``lat = w - lambda``.
ERF_SLOPE = 8.0 * math.sqrt(2.0)
#: ``q_up = UPWASH_DECAY * ((lat - (2w - lambda))^2 + (ahead - d0)^2)``.
UPWASH_DECAY = 2.5
#: ``q_down = 0.5 * (lat^2 / DOWNWASH_LAT_VAR + ahead^2 / DOWNWASH_AHEAD_VAR)``.
DOWNWASH_LAT_VAR = 0.3
DOWNWASH_AHEAD_VAR = 0.7
#: exp(-q) for q above this is below 5e-18: such a term cannot change any result
#: beyond 1e-12 (it is added to sums of order one that are then squared).
EXP_CUTOFF = 40.0
#: erf(z) is exactly 1.0 in double precision for z >= 6 (erfc(6) ~ 2e-17).
ERF_SATURATED = 6.0


@numba.njit(cache=True, nogil=True, inline="always")
def upwash_exponent(ahead, lat, lat_up, d0):  # pragma: no cover - compiled
    """``q_up`` of the upwash bump ``exp(-q_up)``; ``lat_up = 2w - lambda``."""
    dl = lat - lat_up
    da = ahead - d0
    return UPWASH_DECAY * (dl * dl + da * da)


@numba.njit(cache=True, nogil=True, inline="always")
def downwash_exponent(ahead, lat):  # pragma: no cover - compiled
    """``q_down`` of the downwash trough ``exp(-q_down)``."""
    return 0.5 * (lat * lat / DOWNWASH_LAT_VAR + ahead * ahead / DOWNWASH_AHEAD_VAR)


@numba.njit(cache=True, nogil=True, inline="always")
def wash(ahead, lat, cos_ij, lat_up, lat_down, d0):  # pragma: no cover - compiled
    """The up- (> 0) or downwash (< 0) that bird ``j`` gives bird ``i``.

    Parameters
    ----------
    ahead, lat : float
        ``j``'s position in ``i``'s frame: along ``i``'s heading and (``>= 0``)
        across it. ``ahead`` must not be ``-0.0`` (callers add ``0.0``).
    cos_ij : float
        ``cos(v_i, v_j)``, the upwash's factor (unused for downwash).
    lat_up, lat_down : float
        ``2w - lambda`` (the centre of the upwash bump) and ``w - lambda`` (its edge).
    d0 : float
        How far behind ``j`` the bump is centred.

    Returns
    -------
    float
        The term, or exactly ``0.0`` where there is none or it is skipped.
    """
    if lat >= lat_down:
        if ahead > 0.0:
            q = upwash_exponent(ahead, lat, lat_up, d0)
            if q < EXP_CUTOFF:
                z = ERF_SLOPE * (lat - lat_down)
                sm = 1.0 if z >= ERF_SATURATED else math.erf(z)
                return cos_ij * sm * math.exp(-q)
    elif ahead >= 0.0:
        q = downwash_exponent(ahead, lat)
        if q < EXP_CUTOFF:
            return math.erf(ERF_SLOPE * (lat - lat_down)) * math.exp(-q)
    return 0.0
