"""The fitness of many flocks at once, one flock per SIMD lane.

:func:`~vformation_env.fitness.state_fitness` walks the ordered pairs of one flock
and branches on each pair (in front or behind, blocking or not, upwash or downwash).
On a batch of different flocks those branches are unpredictable. Here the loop order
is turned around: for each ordered pair of birds ``(i, j)`` an inner loop runs over a
*chunk* of up to :data:`LANES` flocks stored structure-of-arrays (``px[bird, lane]``),
every branch becomes a select, and LLVM vectorises the inner loop. A cheap first pass
over the chunk tells whether ``j`` can block ``i`` or wash it in any lane; the
clear-view and the wash passes run only where it can, and when few lanes need them,
on those lanes only, packed together (the same operations per lane, so the same bits).
:func:`chunk_fitness` is :func:`chunk_motion` (speeds, headings and the
velocity-matching term, from the velocities alone) followed by
:func:`chunk_view_wash` (clear view, wash and ``J``), so that a caller can look at
``VM`` first and score only the flocks it needs, gathered into one chunk
(:mod:`agents.objectives` does, to skip planned states that cannot lower a plan's value).

That needs ``exp``, ``atan`` and ``erf`` as plain arithmetic (:func:`exp_neg`,
:func:`atan_small`, :func:`erf_small`; :func:`cos_sin` serves the planners' polar
decoding). ``erf`` is needed only where it has not saturated (``|z| < 6``): the wash
pass takes ``erf(z)`` as ``sign(z)``, and the lanes that need more are packed together
and corrected by a vector pass over them. The wash term is the vectorised twin of
:func:`vformation_env.wash.wash` (the rule and its constants are defined there, once;
the scalar kernel and the renderer call it). The geometry (``ahead``, ``lat``) and the
view-cone tests use the same operations as ``state_fitness``, so the decisions that make ``J`` jump
(in front or behind, blocking or not) are the scalar kernel's, bit for bit; the values
agree to a few units in the last place (``tests/test_lanes.py``).

Every flock of a chunk must have the same birds in the flock (the planners' case:
one mask for a whole swarm); :func:`~vformation_env.fitness.fitness_unchecked`
sends chunks with mixed masks to the scalar kernel.
"""

from __future__ import annotations

import math

import numba
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from vformation_env.wash import (
    DOWNWASH_AHEAD_VAR,
    DOWNWASH_LAT_VAR,
    ERF_SATURATED,
    ERF_SLOPE,
    EXP_CUTOFF,
    upwash_exponent,
)

__all__ = [
    "LANES",
    "THETA_LIMIT",
    "atan_small",
    "chunk_fitness",
    "chunk_motion",
    "chunk_view_wash",
    "cos_sin",
    "erf_small",
    "exp_neg",
]

#: Flocks per chunk: enough for the vector loops to pay off, small enough that a
#: chunk's arrays stay in the L1 cache.
LANES = 64

# the downwash exponent's divisions as multiplications (the constants: vformation_env.wash)
_HALF_INV_03 = 0.5 / DOWNWASH_LAT_VAR
_HALF_INV_07 = 0.5 / DOWNWASH_AHEAD_VAR

# exp(-q) = 2**-m * exp(-r) with m = round(q / ln 2), |r| <= ln(2) / 2 (Cody-Waite
# split of ln 2), 2**-m by writing its exponent field (exact), exp(-r) by a degree-11
# polynomial. atan(x) = x * P(x**2) for |x| <= tan(pi/6) by a degree-12 polynomial
# in x**2. Both polynomials interpolate at Chebyshev nodes, solved in 40-digit
# arithmetic; measured worst errors 2.3e-16 (relative) and 1.2e-16 (absolute), see
# tests/test_lanes.py.
_LN2_HI = 0.6931471803691238  # 0x3FE62E42FEE00000: m * _LN2_HI is exact for m < 2**11
_LN2_LO = 1.9082149292705877e-10
_INV_LN2 = 1.0 / math.log(2.0)
#: exp(-r) ~ sum_k _EXP_COEF[k] r**k
_EXP_COEF = (
    1.0,
    -1.0,
    0.5000000000000019,
    -0.1666666666666668,
    0.04166666666648666,
    -0.00833333333331949,
    0.0013888888952696516,
    -0.00019841269890340666,
    2.4801485074105115e-05,
    -2.7557240604663896e-06,
    2.763279054211718e-07,
    -2.511015364692893e-08,
)
#: atan(x) ~ x * sum_k _ATAN_COEF[k] x**(2k)
_ATAN_COEF = (
    1.0,
    -0.3333333333332182,
    0.19999999998056223,
    -0.1428571415633257,
    0.1111110661726018,
    -0.0909081570446535,
    0.07691053271896826,
    -0.06655264173943586,
    0.05810357173432846,
    -0.04943556731012611,
    0.0376320095261553,
    -0.02163673098515392,
    0.006623519794136648,
)
# erf(z) for |z| < 6 (the lanes where it has not saturated): erf(a) = a * P(a**2) for
# a = |z| < 1, else erf(a) = 1 - exp(-a**2) * erfcx(a) with erfcx(a) = exp(a**2) erfc(a)
# by a polynomial in (a - c) / h on [1, 2.5] and on [2.5, 6] (degrees 11, 17 and 16,
# interpolating at Chebyshev nodes, solved in 40-digit arithmetic); measured worst
# error 2.2e-16 (absolute), see tests/test_lanes.py.
#: erf(a) / a ~ sum_k _ERF_SMALL[k] a**(2k), a in [0, 1]
_ERF_SMALL = (
    1.1283791670955126,
    -0.37612638903183543,
    0.11283791670945006,
    -0.02686617064323777,
    0.0052239776071164225,
    -0.0008548325975389692,
    0.00012055294904839707,
    -1.492473690741966e-05,
    1.6447424703317362e-06,
    -1.6208483801871705e-07,
    1.3720064546777686e-08,
    -7.795898827002142e-10,
)
#: erfcx(a) ~ sum_k _ERFCX_MID[k] s**k, s = (a - 1.75) / 0.75, a in [1, 2.5]
_ERFCX_MID = (
    0.2849722347374364,
    -0.0982322591358639,
    0.03136704192398451,
    -0.009390935492460326,
    0.002659179124249122,
    -0.0007168914456118457,
    0.0001849560777696111,
    -4.585616713646622e-05,
    1.0962896542159193e-05,
    -2.5345107841273393e-06,
    5.680082501519666e-07,
    -1.236603545911042e-07,
    2.6214568079487618e-08,
    -5.413557157390592e-09,
    1.0771290313630326e-09,
    -2.1245086396244978e-10,
    4.8546206397191835e-11,
    -9.112420747968596e-12,
)
#: erfcx(a) ~ sum_k _ERFCX_HIGH[k] s**k, s = (a - 4.25) / 1.75, a in [2.5, 6]
_ERFCX_HIGH = (
    0.12934527478598792,
    -0.05065257997505813,
    0.019391340463581565,
    -0.007266954342301149,
    0.002669003724448917,
    -0.0009617326341446026,
    0.0003403115108888953,
    -0.00011835634003887862,
    4.048691790079699e-05,
    -1.3624659296851946e-05,
    4.5184699008630915e-06,
    -1.490554096698809e-06,
    4.799778685654124e-07,
    -1.376136771444552e-07,
    4.340785233372781e-08,
    -2.2011655755558453e-08,
    6.672401239787541e-09,
)
_MID_C, _MID_S = 1.75, 1.0 / 0.75
_HIGH_C, _HIGH_S = 4.25, 1.0 / 1.75

#: the largest |x| atan_small is accurate for, and so the largest cone half-angle
#: theta the lane kernel serves (a larger theta goes to the scalar kernel)
ATAN_LIMIT = math.tan(math.pi / 6.0) * (1.0 + 1e-7)
THETA_LIMIT = math.pi / 6.0


@intrinsic
def fma(typingctx, a, b, c):  # pragma: no cover - compiled
    """``a * b + c`` rounded once (LLVM's ``llvm.fma.f64``; vectorisable)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@intrinsic
def _as_float64(typingctx, bits):  # pragma: no cover - compiled
    """The float64 whose IEEE-754 bit pattern is the int64 ``bits`` (a bit cast)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@numba.njit(cache=True, nogil=True, inline="always")
def horner(coef, x):  # pragma: no cover - compiled
    """``sum_k coef[k] * x**k`` by Horner's rule with fused multiply-adds."""
    p = coef[-1]
    for k in range(len(coef) - 2, -1, -1):
        p = fma(p, x, coef[k])
    return p


@numba.njit(cache=True, nogil=True, inline="always")
def exp_neg(q):  # pragma: no cover - compiled
    """``exp(-q)`` for ``0 <= q <= 700`` in plain arithmetic (vectorisable)."""
    m = int(q * _INV_LN2 + 0.5)
    r = (q - m * _LN2_HI) - m * _LN2_LO
    p = horner(_EXP_COEF, r)
    return p * _as_float64((1023 - m) << 52)  # 2**-m, exactly, for 0 <= m < 1023


@numba.njit(cache=True, nogil=True, inline="always")
def atan_small(x):  # pragma: no cover - compiled
    """``atan(x)`` for ``|x| <= tan(pi/6)`` in plain arithmetic (vectorisable)."""
    p = horner(_ATAN_COEF, x * x)
    return x * p


@numba.njit(cache=True, nogil=True, inline="always")
def erf_small(z):  # pragma: no cover - compiled
    """``erf(z)`` for ``|z| <= 6`` in plain arithmetic (vectorisable; finite for any
    finite ``z``, but only accurate up to 6)."""
    a = min(abs(z), ERF_SATURATED)
    t = a * a
    small = a * horner(_ERF_SMALL, t)
    g_mid = horner(_ERFCX_MID, (a - _MID_C) * _MID_S)
    g_high = horner(_ERFCX_HIGH, (a - _HIGH_C) * _HIGH_S)
    large = 1.0 - exp_neg(t) * (g_mid if a < 2.5 else g_high)
    r = small if a < 1.0 else large
    return r if z >= 0.0 else -r


# sin and cos: b = n * pi/2 + r, |r| <= pi/4 (Cody-Waite split of pi/2, exact for
# |n| < 2**20), Taylor polynomials of sin r and cos r (remainders below 1e-18).
_PIO2_HI = 1.5707963267341256
_PIO2_LO = 6.077100506506192e-11
_TWO_OVER_PI = 2.0 / math.pi
#: sin(r) ~ r * sum_k _SIN_COEF[k] r**(2k), cos(r) ~ sum_k _COS_COEF[k] r**(2k)
_SIN_COEF = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(9))
_COS_COEF = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(9))


@numba.njit(cache=True, nogil=True, inline="always")
def cos_sin(b):  # pragma: no cover - compiled
    """``(cos b, sin b)`` for ``|b| < 1e5`` in plain arithmetic (vectorisable)."""
    nf = math.floor(b * _TWO_OVER_PI + 0.5)
    r = (b - nf * _PIO2_HI) - nf * _PIO2_LO
    t = r * r
    s = r * horner(_SIN_COEF, t)
    c = horner(_COS_COEF, t)
    # quadrant nf mod 4 in floating point (exact): integer conversions and chains of
    # integer compares keep LLVM from vectorising a loop of this
    quadrant = nf - 4.0 * math.floor(nf * 0.25)
    odd = (quadrant == 1.0) | (quadrant == 3.0)
    cos_b = s if odd else c
    sin_b = c if odd else s
    cos_b = -cos_b if (quadrant == 1.0) | (quadrant == 2.0) else cos_b
    sin_b = -sin_b if quadrant >= 2.0 else sin_b
    return cos_b, sin_b


@numba.njit(cache=True, nogil=True, inline="always")
def _ahead_lateral(px, py, ux, uy, i, j, k):  # pragma: no cover - compiled
    """``(ahead_ij, lat_ij)`` in lane ``k``, with the operations of ``state_fitness``."""
    rx = px[j, k] - px[i, k]
    ry = py[j, k] - py[i, k]
    ahead = ux[i, k] * rx + uy[i, k] * ry + 0.0
    lat = abs(ux[i, k] * ry - uy[i, k] * rx)
    return ahead, lat


@numba.njit(cache=True, nogil=True, inline="always")
def _wash_exponent(ahead, lat, lat_up, lat_down, d0):  # pragma: no cover - compiled
    """``q`` of the upwash (``lat >= lat_down``) or downwash Gaussian ``exp(-q)``.

    Both computed and one selected (no branch, so the loop over lanes vectorises).
    ``q_up`` is :func:`vformation_env.wash.upwash_exponent` itself; ``q_down`` is
    :func:`~vformation_env.wash.downwash_exponent` with its two divisions turned into
    multiplications by constants (a vector division is several times slower), so it
    may differ from the scalar kernel's in the last place (``tests/test_lanes.py``).
    """
    q_up = upwash_exponent(ahead, lat, lat_up, d0)
    q_down = lat * lat * _HALF_INV_03 + ahead * ahead * _HALF_INV_07
    return q_up if lat >= lat_down else q_down


#: A pass over a pair's lanes (clear view, wash) runs on the lanes that need it, packed
#: together, when fewer than ``1 / _PACK_BELOW`` of the chunk's lanes do (measured on
#: swarms at B = 7 and 15: docs/ampc.md, "Larger flocks"). Which lanes are scored together
#: changes no value: every lane's operations are the same either way.
_PACK_BELOW = 3


@numba.njit(cache=True, nogil=True, inline="always")
def _blocked_share(ahead, lat, w, tan_theta, theta):  # pragma: no cover - compiled
    """The share of bird ``i``'s view cone that ``j`` blocks, for a pair where it
    blocks (``ahead >= 0``, ``lat - w < tan(theta) ahead``): ``(hi - lo) / theta``."""
    half_pi = 0.5 * math.pi
    cone_lo = half_pi - theta
    t_ah = tan_theta * ahead
    inv_ahead = 1.0 / (ahead if ahead > 0.0 else 1.0)
    lo_in = t_ah > lat + w
    hi_in = (w - lat) < t_ah
    x_lo = (lat + w) * inv_ahead if lo_in else 0.0
    x_hi = (lat - w) * inv_ahead if hi_in else 0.0
    lo = half_pi - atan_small(x_lo) if lo_in else cone_lo
    hi = max(half_pi - atan_small(x_hi), cone_lo) if hi_in else half_pi + theta
    return (hi - lo) * (1.0 / theta)


@numba.njit(cache=True, nogil=True, inline="always")
def _wash_weight(lat, q, cos_ij, lat_down):  # pragma: no cover - compiled
    """``(factor * exp(-q), z)`` of an active wash term: ``factor = cos_ij`` for upwash
    (``lat >= lat_down``), 1 for downwash; ``z`` the argument of its ``erf``."""
    factor = cos_ij if lat >= lat_down else 1.0
    return factor * exp_neg(q), ERF_SLOPE * (lat - lat_down)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def chunk_fitness(
    px, py, vx, vy, n, members, w, d0, lam, theta, scratch, acc, out
):  # pragma: no cover - compiled
    """Fitness terms of ``n`` flocks stored one per lane (compiled; no validation).

    Parameters
    ----------
    px, py, vx, vy : float64 arrays, shape ``(B, LANES)``
        Positions and velocities, lane ``k`` holding flock ``k``; lanes ``>= n`` are
        ignored.
    n : int
        Number of flocks, ``1 <= n <= LANES``.
    members : int64 array, shape ``(A,)``
        Indices of the birds in the flock (the same for every lane).
    w, d0, lam, theta : float
        Model constants.
    scratch : float64 array, shape ``(3, B, LANES)``; acc : ``(13, LANES)``
        Work space, overwritten.
    out : float64 array, shape ``(4, LANES)``
        Rows ``J, vm, cv, ub`` for lanes ``< n``. ``J = inf`` (parts NaN) for a flock
        with a bird at zero speed.
    """
    chunk_motion(vx, vy, n, members, scratch, acc)
    chunk_view_wash(px, py, n, members, w, d0, lam, theta, scratch, acc, out)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def chunk_motion(vx, vy, n, members, scratch, acc):  # pragma: no cover - compiled
    """The first part of :func:`chunk_fitness`: what depends on the velocities only.

    Writes the speeds and unit headings ``scratch[0..2]`` (``spd``, ``ux``, ``uy``, each
    ``(B, LANES)``), the velocity-matching term ``VM`` into ``acc[0]`` and the number of
    birds at zero speed into ``acc[4]``, for lanes ``< n``. ``VM**2`` is a lower bound of
    the lane's ``J`` as :func:`chunk_view_wash` rounds it (its other two terms are
    squares, added to it).
    """
    n_alive = members.shape[0]
    spd = scratch[0]
    ux = scratch[1]
    uy = scratch[2]
    vm = acc[0]
    stopped = acc[4]
    for k in range(n):
        vm[k] = 0.0
        stopped[k] = 0.0
    for a in range(n_alive):
        i = members[a]
        for k in range(n):
            s = math.sqrt(vx[i, k] * vx[i, k] + vy[i, k] * vy[i, k])
            stopped[k] += 1.0 if s == 0.0 else 0.0
            s_safe = s if s > 0.0 else 1.0
            spd[i, k] = s
            ux[i, k] = vx[i, k] / s_safe
            uy[i, k] = vy[i, k] / s_safe

    for a in range(n_alive):
        i = members[a]
        for b in range(a + 1, n_alive):
            j = members[b]
            for k in range(n):
                dx = vx[i, k] - vx[j, k]
                dy = vy[i, k] - vy[j, k]
                den = spd[i, k] + spd[j, k]
                vm[k] += (dx * dx + dy * dy) / (den * den)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def chunk_view_wash(
    px, py, n, members, w, d0, lam, theta, scratch, acc, out
):  # pragma: no cover - compiled
    """The second part of :func:`chunk_fitness`: clear view, wash and ``J``.

    Reads the unit headings ``scratch[1..2]``, ``VM`` ``acc[0]`` and the zero-speed
    counts ``acc[4]`` of :func:`chunk_motion` (which the caller may have gathered from
    other chunks: every lane's operations are its own) and writes ``out`` as
    :func:`chunk_fitness` does; ``J = (VM**2 + CV**2) + (UB - 1)**2`` in that order.
    """
    n_alive = members.shape[0]
    ux = scratch[1]
    uy = scratch[2]
    vm = acc[0]
    cv = acc[1]
    um = acc[2]
    up = acc[3]
    stopped = acc[4]
    erf_z = acc[5]
    erf_w = acc[6]
    ah = acc[7]  # this pair's ahead, lat and wash exponent in every lane
    lt = acc[8]
    qq = acc[9]
    lane_of = acc[10]  # the lanes where erf has not saturated, packed
    z_of = acc[11]
    erf_of = acc[12]
    for k in range(n):
        cv[k] = 0.0
        um[k] = 0.0

    tan_theta = math.tan(theta)
    lat_up = 2.0 * w - lam
    lat_down = w - lam
    for a in range(n_alive):
        i = members[a]
        for k in range(n):
            up[k] = 0.0
        for b in range(n_alive):
            if b == a:
                continue
            j = members[b]
            # A first, cheap pass: in a swarm's chunk the lanes are variations of one
            # flock, and for most pairs j blocks i's view in no lane, and often is
            # too far (or behind i) for up- or downwash in every lane.
            n_block = 0
            n_wash = 0
            for k in range(n):
                ahead, lat = _ahead_lateral(px, py, ux, uy, i, j, k)
                front = ahead >= 0.0
                q = _wash_exponent(ahead, lat, lat_up, lat_down, d0)
                ah[k] = ahead
                lt[k] = lat
                qq[k] = q
                n_block += 1 if front & ((lat - w) < tan_theta * ahead) else 0
                wash = front & (q < EXP_CUTOFF) & ((ahead > 0.0) | (lat < lat_down))
                n_wash += 1 if wash else 0
            if n_block > 0:
                # clear view: as state_fitness, with both edges of the blocked
                # interval written as pi/2 - atan(x / ahead), |x| < tan(theta)
                if n_block * _PACK_BELOW < n:
                    # few lanes blocked: packed (branch-free), scored in one vector
                    # loop, added back lane by lane
                    m = 0
                    for k in range(n):
                        ahead = ah[k]
                        lat = lt[k]
                        lane_of[m] = k
                        z_of[m] = ahead
                        erf_of[m] = lat
                        m += 1 if (ahead >= 0.0) & ((lat - w) < tan_theta * ahead) else 0
                    for t in range(m):
                        z_of[t] = _blocked_share(z_of[t], erf_of[t], w, tan_theta, theta)
                    for t in range(m):
                        cv[int(lane_of[t])] += z_of[t]
                else:
                    for k in range(n):
                        ahead = ah[k]
                        lat = lt[k]
                        blocks = (ahead >= 0.0) & ((lat - w) < tan_theta * ahead)
                        share = _blocked_share(ahead, lat, w, tan_theta, theta)
                        cv[k] += share if blocks else 0.0
            if n_wash == 0:
                continue
            # upwash (in front, lateral >= w - lambda) or downwash (behind it): the
            # vectorised twin of vformation_env.wash.wash, which cannot be called here
            # (its branches and math.erf/math.exp would stop LLVM vectorising the loop
            # over lanes). The same decisions (ahead, lat_down, EXP_CUTOFF,
            # ERF_SATURATED) as selects, exp and erf as polynomials; the values agree
            # to a few ulps (tests/test_lanes.py holds the two equal term by term).
            if n_wash * _PACK_BELOW < n:
                # few lanes washed: their terms packed as the blocked lanes above,
                # in place (m <= k: nothing not yet read is overwritten)
                m = 0
                for k in range(n):
                    ahead = ah[k]
                    lat = lt[k]
                    q = qq[k]
                    active = (ahead >= 0.0) & (q < EXP_CUTOFF) & ((ahead > 0.0) | (lat < lat_down))
                    lane_of[m] = k
                    ah[m] = ahead
                    lt[m] = lat
                    qq[m] = q
                    z_of[m] = ux[i, k] * ux[j, k] + uy[i, k] * uy[j, k]
                    m += 1 if active else 0
                n_erf = 0
                for t in range(m):
                    fe, z = _wash_weight(lt[t], qq[t], z_of[t], lat_down)
                    erf_of[t] = fe * (1.0 if z >= 0.0 else -1.0)
                    needs_erf = abs(z) < ERF_SATURATED
                    erf_z[t] = z
                    erf_w[t] = fe if needs_erf else 0.0
                    n_erf += 1 if needs_erf else 0
                for t in range(m):
                    up[int(lane_of[t])] += erf_of[t]
                if n_erf > 0:
                    m_erf = 0
                    for t in range(m):
                        z_of[m_erf] = t
                        ah[m_erf] = erf_z[t]
                        m_erf += 1 if erf_w[t] != 0.0 else 0
                    for s in range(m_erf):
                        lt[s] = erf_small(ah[s])
                    for s in range(m_erf):
                        t = int(z_of[s])
                        z = ah[s]
                        up[int(lane_of[t])] += erf_w[t] * (lt[s] - (1.0 if z >= 0.0 else -1.0))
                continue
            n_erf = 0
            for k in range(n):
                ahead = ah[k]
                lat = lt[k]
                q = qq[k]
                active = (ahead >= 0.0) & (q < EXP_CUTOFF) & ((ahead > 0.0) | (lat < lat_down))
                cos_ij = ux[i, k] * ux[j, k] + uy[i, k] * uy[j, k]
                fe, z = _wash_weight(lat, q if q < EXP_CUTOFF else 0.0, cos_ij, lat_down)
                fe = fe if active else 0.0
                up[k] += fe * (1.0 if z >= 0.0 else -1.0)  # erf(z) where it has saturated
                needs_erf = abs(z) < ERF_SATURATED
                erf_z[k] = z
                erf_w[k] = fe if needs_erf else 0.0
                n_erf += 1 if needs_erf & active else 0
            if n_erf > 0:
                # erf where it has not saturated: those lanes are packed together
                # (without branches), so that the vector erf runs on them only
                m = 0
                for k in range(n):
                    lane_of[m] = k
                    z_of[m] = erf_z[k]
                    m += 1 if erf_w[k] != 0.0 else 0
                for t in range(m):
                    erf_of[t] = erf_small(z_of[t])
                for t in range(m):
                    k = int(lane_of[t])
                    z = z_of[t]
                    up[k] += erf_w[k] * (erf_of[t] - (1.0 if z >= 0.0 else -1.0))
        for k in range(n):
            um[k] += min(up[k], 1.0)

    for k in range(n):
        ub = n_alive - um[k]
        j_val = vm[k] * vm[k] + cv[k] * cv[k] + (ub - 1.0) * (ub - 1.0)
        if stopped[k] > 0.0:
            out[0, k] = math.inf
            out[1, k] = math.nan
            out[2, k] = math.nan
            out[3, k] = math.nan
        else:
            out[0, k] = j_val
            out[1, k] = vm[k]
            out[2, k] = cv[k]
            out[3, k] = ub
