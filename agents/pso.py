"""Particle swarm optimisation with MATLAB ``particleswarm`` semantics.

This module is the PSO of docs/model.md ("PSO"): a bound-constrained particle swarm whose
update, adaptive neighbourhood, adaptive inertia and stopping rules follow MATLAB's
``particleswarm`` (Global Optimization Toolbox), plus the two additions of the
authors' code: the best of ``n_swarms`` independent swarms and a final comparison with
the all-zero action.

Algorithm (one swarm of ``p`` particles over ``nvars`` variables)
-----------------------------------------------------------------
1. Positions uniform in ``[lb, ub]``; velocities uniform in
   ``[-s * (ub - lb), s * (ub - lb)]`` with ``s = initial_velocity_scale``; the rows of
   ``initial_swarm`` (clipped into the box) replace the first particles. Personal
   bests are the initial positions. This is iteration 0.
2. ``min_nb = min(p - 1, max(2, floor(min_neighbors_fraction * p)))``, ``N = min_nb``,
   ``W = max(inertia_range)`` (``min`` for a negative range), stall counter ``c = 0``.
3. Each iteration, for every particle ``i``: draw ``N`` *other* particles without
   replacement; ``g`` is the best personal best among them and ``i`` itself;
   ``v = W v + y1 u1 (pbest_i - x) + y2 u2 (g - x)`` with fresh ``u1, u2 ~ U(0, 1)``
   per component; ``x += v``; components pushed out of the box are clipped to it and
   (``zero_velocity_at_bounds``) their velocity set to 0. The update is synchronous;
   then one batched objective call; personal bests improve on strict decrease.
4. If the swarm's best value decreased: ``c = max(0, c - 1)``, ``N = min_nb`` and the
   inertia is adapted (``W = 2 W`` if ``c < 2``, ``W = W / 2`` if ``c > 5``);
   otherwise ``c += 1``, ``N = min(p - 1, N + min_nb)`` and, only with
   ``adapt_inertia_on_stall``, the same inertia rule. ``W`` is then clipped to
   ``inertia_range``.
5. Stop (checked after every iteration, iteration 0 included; with ``best_k`` the best
   value after iteration ``k``), in MATLAB's order of precedence:

   * ``exitflag = 0`` when ``k == max_iter``;
   * ``exitflag = -3`` when ``best_k <= objective_limit``;
   * ``exitflag = 1`` at the first ``k >= stall_iters`` with
     ``(best_{k - stall_iters} - best_k) / max(1, |best_k|) < func_tol``
     (two equal values, ``+inf`` included, have change 0).

Where this differs from MATLAB's shipped code (docs/model.md is followed): ``N``
counts the *other* particles (MATLAB's neighbourhood size counts the particle itself);
the stopping rules are also checked after iteration 0 (MATLAB always runs one
iteration); the stall window compares with ``best_{k - stall_iters}`` and uses ``<``
(MATLAB: the oldest of the last ``stall_iters`` values, ``<=``); the objective limit
uses ``<=`` (MATLAB: ``<``). NaN objective values count as ``+inf``.

Neighbour sampling
------------------
Only the *best* of the ``N`` sampled neighbours matters, so it is drawn directly: with
the other ``M = p - 1`` particles ranked by personal best (ties broken by index), the
best of a uniform random ``N``-subset has rank ``R`` with
``P(R > r) = C(M - r, N) / C(M, N)``. One uniform number per particle and an inverse-CDF
search give exactly the distribution of "draw ``N`` others without replacement and take
the best", at ``O(p log p)`` cost per iteration instead of ``O(p N)``. When ``N = p - 1``
the rank is always 1 and ``g`` is the global best.

Randomness and reproducibility
------------------------------
All random numbers come from the ``numpy.random.Generator``, in a fixed order: initial
positions, initial velocities (each ``(p, nvars)``), then per iteration ``u1``, ``u2``
(each ``(p, nvars)``) and the neighbour uniforms ``(p,)``; they are the numbers
``gen.random`` would give in that order, and the generator is left where those calls
would leave it. Swarms run one after another on the same generator. The same seed
gives the same result, whichever loop runs the swarm.

Compiled swarms
---------------
The algorithm is written as compiled steps on a swarm state (``swarm_start``, then
``swarm_tell`` after each evaluation of the positions and ``swarm_move`` between
evaluations). :func:`particleswarm` runs them around a Python objective; an objective
with a ``compiled_swarm`` method (the planning problems of :mod:`agents.objectives`)
runs the same steps around its compiled objective in one call. With a PCG64 generator
the uniforms are drawn by :mod:`agents.pcg64` inside the compiled steps.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from agents.pcg64 import fill_uniform, skip_ahead

__all__ = ["PSOOptions", "PSOResult", "particleswarm"]

Objective = Callable[[np.ndarray], np.ndarray]


def _is_int(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass(frozen=True)
class PSOOptions:
    """Options of :func:`particleswarm` (MATLAB ``particleswarm`` names in brackets).

    Parameters
    ----------
    n_particles : int or None, default None
        Swarm size ``p >= 2`` [``SwarmSize``]; ``None`` means MATLAB's default
        ``min(100, 10 * nvars)`` (at least 2).
    max_iter : int or None, default None
        Iteration limit ``>= 0`` (iteration 0 is the initial swarm)
        [``MaxIterations``]; ``None`` means ``200 * nvars``.
    stall_iters : int or None, default 20
        Window ``>= 1`` of the stall rule [``MaxStallIterations``]; ``None`` disables
        the stall rule.
    func_tol : float, default 1e-6
        Tolerance ``>= 0`` of the stall rule [``FunctionTolerance``].
    objective_limit : float, default -inf
        Stop as soon as the best value is ``<= objective_limit`` [``ObjectiveLimit``];
        any value but NaN.
    inertia_range : tuple of float, default (0.1, 1.1)
        ``(low, high)``, finite, ``low <= high``, both ``>= 0`` or both ``<= 0``
        [``InertiaRange``].
    self_weight : float, default 1.49
        Finite ``>= 0`` [``SelfAdjustmentWeight``].
    social_weight : float, default 1.49
        Finite ``>= 0`` [``SocialAdjustmentWeight``].
    min_neighbors_fraction : float, default 0.25
        In ``[0, 1]`` [``MinNeighborsFraction``].
    adapt_inertia_on_stall : bool, default False
        ``False``: the inertia is adapted only after an improving iteration (MATLAB's
        documentation); ``True``: after every iteration (the authors' C port, and also
        what MATLAB's own ``pswcore`` code does). With ``False`` the inertia stays at
        ``max(inertia_range)`` almost always (it can only halve after six stalls in a
        row followed by an improvement), so with the default range the swarm keeps
        expanding: measured, 2-D Rastrigin reaches 0 in 5 of 10 seeds with ``False``
        and in 10 of 10 with ``True``; a 10-D sphere stalls at ``f`` of order 1.
    initial_velocity_scale : float, default 1.0
        Finite ``>= 0``; initial velocities are uniform in
        ``[-scale * (ub - lb), scale * (ub - lb)]``.
    zero_velocity_at_bounds : bool, default True
        Set the velocity of a component clipped to a bound to 0 (MATLAB).
    n_swarms : int, default 1
        Number ``>= 1`` of independent swarms; the best is returned (the authors' C
        budget uses 5).
    compare_zero : bool, default True
        Finally score the all-zero action (clipped into the bounds) and return it if it
        is strictly better than the swarms' best.

    Raises
    ------
    ValueError
        If a field is out of its range; the message names the field.
    """

    n_particles: int | None = None
    max_iter: int | None = None
    stall_iters: int | None = 20
    func_tol: float = 1e-6
    objective_limit: float = -math.inf
    inertia_range: tuple[float, float] = (0.1, 1.1)
    self_weight: float = 1.49
    social_weight: float = 1.49
    min_neighbors_fraction: float = 0.25
    adapt_inertia_on_stall: bool = False
    initial_velocity_scale: float = 1.0
    zero_velocity_at_bounds: bool = True
    n_swarms: int = 1
    compare_zero: bool = True

    def __post_init__(self) -> None:
        def fail(name: str, allowed: str) -> None:
            value = getattr(self, name)
            raise ValueError(f"PSOOptions.{name} must be {allowed}, got {value!r}")

        def check_int(name: str, minimum: int, optional: bool) -> None:
            value = getattr(self, name)
            if value is None and optional:
                return
            if not _is_int(value) or value < minimum:
                fail(name, f"an int >= {minimum}" + (" or None" if optional else ""))
            object.__setattr__(self, name, int(value))

        def check_real(name: str, allowed: str, ok: Callable[[float], bool]) -> None:
            value = getattr(self, name)
            if not _is_real(value) or not ok(float(value)):
                fail(name, allowed)
            object.__setattr__(self, name, float(value))

        def check_bool(name: str) -> None:
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                fail(name, "a bool")
            object.__setattr__(self, name, bool(getattr(self, name)))

        def finite_nonneg(x: float) -> bool:
            return math.isfinite(x) and x >= 0.0

        check_int("n_particles", 2, optional=True)
        check_int("max_iter", 0, optional=True)
        check_int("stall_iters", 1, optional=True)
        check_real("func_tol", "a finite float >= 0", finite_nonneg)
        check_real("objective_limit", "a float (not NaN)", lambda x: not math.isnan(x))
        check_real("self_weight", "a finite float >= 0", finite_nonneg)
        check_real("social_weight", "a finite float >= 0", finite_nonneg)
        check_real("min_neighbors_fraction", "a float in [0, 1]", lambda x: 0.0 <= x <= 1.0)
        check_real("initial_velocity_scale", "a finite float >= 0", finite_nonneg)
        check_int("n_swarms", 1, optional=False)
        for name in ("adapt_inertia_on_stall", "zero_velocity_at_bounds", "compare_zero"):
            check_bool(name)

        allowed = "(low, high), finite, low <= high, both >= 0 or both <= 0"
        try:
            low, high = self.inertia_range
        except (TypeError, ValueError):
            fail("inertia_range", allowed)
        if not (_is_real(low) and _is_real(high)):
            fail("inertia_range", allowed)
        low, high = float(low), float(high)
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            fail("inertia_range", allowed)
        if low < 0.0 < high:
            fail("inertia_range", allowed)
        object.__setattr__(self, "inertia_range", (low, high))

    def swarm_size(self, nvars: int) -> int:
        """Number of particles for ``nvars`` variables (resolves the default)."""
        if self.n_particles is not None:
            return self.n_particles
        return max(2, min(100, 10 * nvars))

    def iteration_limit(self, nvars: int) -> int:
        """Iteration limit for ``nvars`` variables (resolves the default)."""
        return 200 * nvars if self.max_iter is None else self.max_iter


@dataclass(frozen=True)
class PSOResult:
    """Result of :func:`particleswarm`.

    Attributes
    ----------
    x : ndarray, shape (nvars,)
        Best point found (the clipped zero action when ``used_zero``).
    fval : float
        Objective value at ``x``.
    n_iter : int
        Iterations run by the swarm that found the best swarm point (iteration 0, the
        initial swarm, not counted); per swarm, not summed over ``n_swarms``.
    n_evals : int
        Objective evaluations (rows) over all swarms, the zero action included.
    exitflag : int
        Why that swarm stopped (MATLAB meaning): 1 stall rule, 0 ``max_iter``,
        -3 ``objective_limit`` reached.
    used_zero : bool
        Whether the zero action was strictly better than every swarm and was returned.
    """

    x: np.ndarray
    fval: float
    n_iter: int
    n_evals: int
    exitflag: int
    used_zero: bool


# --------------------------------------------------------------------------- kernels


@numba.njit(cache=True)
def _best_neighbours(pbest_f, n_nb, u_nb):  # pragma: no cover - compiled
    """Index of the best of ``n_nb`` random others and self, for every particle.

    ``pbest_f`` (p,) personal best values (no NaN), ``1 <= n_nb <= p - 1``,
    ``u_nb`` (p,) uniforms in [0, 1). Returns int64 (p,).
    """
    order = np.argsort(pbest_f, kind="mergesort")  # stable: ties by index
    return _pick_neighbours(pbest_f, order, _survival(pbest_f.shape[0], n_nb), u_nb)


@numba.njit(cache=True, nogil=True)
def _survival(p, n_nb):  # pragma: no cover - compiled
    """``surv[r]`` = P(the best of ``n_nb`` others has 0-based rank >= r) =
    ``C(m - r, n_nb) / C(m, n_nb)`` with ``m = p - 1``, for ``r = 0 .. m - n_nb``."""
    m = p - 1
    last = m - n_nb
    surv = np.empty(last + 1)
    surv[0] = 1.0
    for r in range(1, last + 1):
        surv[r] = surv[r - 1] * (m - r + 1 - n_nb) / (m - r + 1)
    return surv


@numba.njit(cache=True, nogil=True)
def _pick_neighbours(pbest_f, order, surv, u_nb):  # pragma: no cover - compiled
    """:func:`_best_neighbours` given ``order`` (the stable argsort of ``pbest_f``) and
    ``surv`` (:func:`_survival`)."""
    p = pbest_f.shape[0]
    last = surv.shape[0] - 1
    pos = np.empty(p, dtype=np.int64)
    for k in range(p):
        pos[order[k]] = k
    g = np.empty(p, dtype=np.int64)
    for i in range(p):
        u = u_nb[i]
        # q = number of r in [1, last] with surv[r] > u (surv is decreasing); the
        # search is written with selects: its branches would be unpredictable
        lo = 0
        hi = last
        while lo < hi:
            mid = (lo + hi + 1) // 2
            above = surv[mid] > u
            lo = mid if above else lo
            hi = hi if above else mid - 1
        k = lo if lo < pos[i] else lo + 1
        c = order[k]
        g[i] = c if pbest_f[c] < pbest_f[i] else i
    return g


@numba.njit(cache=True, nogil=True)
def _resort(pbest_f, order, n_changed):  # pragma: no cover - compiled
    """Restore ``order`` to the stable argsort of ``pbest_f`` after ``n_changed`` values
    decreased: by insertion (ties by index) when few did, else from scratch."""
    p = pbest_f.shape[0]
    if n_changed > 16:
        order[:] = np.argsort(pbest_f, kind="mergesort")
        return
    for t in range(1, p):
        c = order[t]
        fc = pbest_f[c]
        s = t
        while s > 0:
            prev = order[s - 1]
            fp = pbest_f[prev]
            if fp > fc or (fp == fc and prev > c):
                order[s] = prev
                s -= 1
            else:
                break
        order[s] = c


@numba.njit(cache=True)
def _swarm_step(x, v, pbest_x, g, lb, ub, w, y1, y2, u1, u2, zero_vel):  # pragma: no cover
    """Move every particle once, in place (synchronous update and bound handling), with
    the neighbourhood bests ``g`` (p,)."""
    for i in range(x.shape[0]):
        _move_particle(x, v, pbest_x, i, g[i], lb, ub, w, y1, y2, u1[i], u2[i], zero_vel)


@numba.njit(cache=True, inline="always")
def _move_particle(
    x, v, pbest_x, i, gi, lb, ub, w, y1, y2, u1, u2, zero_vel
):  # pragma: no cover - compiled
    """Particle ``i``'s velocity and position update with neighbourhood best ``gi`` and
    the uniforms ``u1``, ``u2`` ``(nvars,)``, in place."""
    for j in range(x.shape[1]):
        xi = x[i, j]
        vel = w * v[i, j] + y1 * u1[j] * (pbest_x[i, j] - xi) + y2 * u2[j] * (pbest_x[gi, j] - xi)
        xn = xi + vel
        below = xn < lb[j]
        above = xn > ub[j]
        # selects, not branches, so that the loop vectorises
        x[i, j] = lb[j] if below else (ub[j] if above else xn)
        v[i, j] = 0.0 if (below | above) & zero_vel else vel


@numba.njit(cache=True)
def _update_bests(x, f, pbest_x, pbest_f):  # pragma: no cover - compiled
    """Personal bests improve on strict decrease, in place; returns the argmin of
    pbest_f and how many improved."""
    p, d = x.shape
    i_min = 0
    n_improved = 0
    for i in range(p):
        if f[i] < pbest_f[i]:
            pbest_f[i] = f[i]
            n_improved += 1
            for j in range(d):
                pbest_x[i, j] = x[i, j]
        if pbest_f[i] < pbest_f[i_min]:
            i_min = i
    return i_min, n_improved


# --------------------------------------------------------------------------- swarm state
#
# One swarm's state is the tuple ``(x, v, pbest_x, pbest_f, f, history, st, u, order,
# surv)``: positions and velocities ``(p, nvars)``, personal bests ``(p, nvars)`` and
# ``(p,)``, the buffer the objective writes its values into ``(p,)``, the best values of
# the last ``stall window + 1`` iterations (a ring), the scalars
# ``st = [k, best, i_best, stall, n_nb, w, n_nb of surv]``, the buffer of one move's
# uniforms, the personal bests' stable argsort (kept sorted from one iteration to the
# next) and the neighbour sampler's ``surv`` (recomputed when ``n_nb`` changes).
# A swarm runs as ``swarm_start``, one evaluation of ``x`` into ``f``, ``swarm_tell``,
# then ``swarm_move``, evaluation, ``swarm_tell`` until ``swarm_tell`` returns a
# flag other than CONTINUE. The generic loop (``_run_swarm``) evaluates a Python
# callable; an objective with a ``compiled_swarm`` method runs the same steps with its
# compiled objective inside one compiled call.

#: ``swarm_tell``'s "keep going" flag (every other value is a MATLAB exit flag)
CONTINUE = 2

# the fields of the option vector built by swarm_options
_MAX_ITER, _WINDOW, _FUNC_TOL, _LIMIT, _W_LO, _W_HI, _Y1, _Y2 = range(8)
_MIN_NB, _ADAPT_ON_STALL, _ZERO_VEL, _VEL_SCALE, _N_PART = range(8, 13)
# the fields of st
_K, _BEST, _I_BEST, _STALL, _N_NB, _W, _SURV_NB = range(7)


def swarm_options(options: PSOOptions, nvars: int) -> np.ndarray:
    """The options of one swarm over ``nvars`` variables as the compiled steps read them.

    Returns
    -------
    ndarray, shape (13,)
        ``max_iter, stall window (0: none), func_tol, objective_limit, inertia low,
        inertia high, self weight, social weight, min_nb, adapt_inertia_on_stall,
        zero_velocity_at_bounds, initial_velocity_scale, p``.
    """
    p = options.swarm_size(nvars)
    low, high = options.inertia_range
    return np.array(
        [
            options.iteration_limit(nvars),
            0 if options.stall_iters is None else options.stall_iters,
            options.func_tol,
            options.objective_limit,
            low,
            high,
            options.self_weight,
            options.social_weight,
            min(p - 1, max(2, math.floor(options.min_neighbors_fraction * p))),
            options.adapt_inertia_on_stall,
            options.zero_velocity_at_bounds,
            options.initial_velocity_scale,
            p,
        ],
        dtype=np.float64,
    )


@numba.njit(cache=True, nogil=True)
def _fill_uniforms(gen, words, out):  # pragma: no cover - compiled
    """Fill the 1-D ``out`` with the next uniforms in [0, 1) of ``gen`` (the numbers of
    ``gen.random(out.size)``), by the fast PCG64 fill when ``words`` holds the
    generator's state (:mod:`agents.pcg64`)."""
    if words.shape[0] == 0:
        for i in range(out.shape[0]):
            out[i] = gen.random()
    else:
        fill_uniform(words, out)


@numba.njit(cache=True, nogil=True)
def swarm_start(gen, words, lb, ub, init, opt):  # pragma: no cover - compiled
    """Draw the initial swarm (step 1); ``init`` ``(k, nvars)`` replaces the first rows.

    Draws, in this order, positions ``lb + (ub - lb) * U`` and velocities
    ``uniform(-r, r)`` with ``r = scale * (ub - lb)``, the same numbers as NumPy's
    ``gen.random`` and ``gen.uniform`` would give. ``words``: empty, or the
    generator's PCG64 state with a skip of ``p * nvars`` steps
    (:func:`agents.pcg64.state_words`).
    """
    p = int(opt[_N_PART])
    nvars = lb.shape[0]
    span = ub - lb
    x = np.empty((p, nvars))
    v = np.empty((p, nvars))
    _fill_uniforms(gen, words, x.reshape(-1))
    _fill_uniforms(gen, words, v.reshape(-1))
    r = opt[_VEL_SCALE] * span
    width = r - (-r)
    x = lb + span * x
    v = -r + width * v
    for i in range(init.shape[0]):
        x[i] = init[i]
    hist = np.empty(int(opt[_WINDOW]) + 1)  # a ring: the last window + 1 bests
    st = np.zeros(7)
    # the uniforms of one move: all of them, or with PCG64 two rows and u_nb
    u = np.empty(p * (2 * nvars + 1) if words.shape[0] == 0 else 2 * nvars + p)
    order = np.arange(p)  # of the personal bests, set by swarm_tell
    return x, v, x.copy(), np.empty(p), np.empty(p), hist, st, u, order, np.empty(p)


@numba.njit(cache=True, nogil=True)
def _adapt_kernel(improved, stall, n_nb, w, min_nb, p, on_stall, low, high):  # pragma: no cover
    """Step 4 of the module's algorithm: new ``(stall counter, neighbourhood size, inertia)``."""
    if improved:
        stall = max(0, stall - 1)
        n_nb = min_nb
    else:
        stall += 1
        n_nb = min(p - 1, n_nb + min_nb)
    if improved or on_stall:
        if stall < 2:
            w = 2.0 * w
        elif stall > 5:
            w = w / 2.0
    return stall, n_nb, min(high, max(low, w))


@numba.njit(cache=True, nogil=True)
def _stop_flag(st, hist, opt):  # pragma: no cover - compiled
    """Step 5: the exit flag after iteration ``k``, or CONTINUE."""
    k = int(st[_K])
    best = st[_BEST]
    window = int(opt[_WINDOW])
    if k >= opt[_MAX_ITER]:
        return 0
    if best <= opt[_LIMIT]:
        return -3
    if window > 0 and k >= window:
        old = hist[(k - window) % hist.shape[0]]
        change = 0.0 if old == best else (old - best) / max(1.0, abs(best))
        if change < opt[_FUNC_TOL]:
            return 1
    return CONTINUE


@numba.njit(cache=True, nogil=True)
def swarm_tell(state, opt):  # pragma: no cover - compiled
    """Take the values ``f`` of the positions ``x`` (NaN counts as ``+inf``).

    After the initial swarm (``k = 0``) they are the personal bests; after a move they
    improve them on strict decrease and the neighbourhood and inertia adapt (step 4).
    Returns the exit flag, or CONTINUE.
    """
    x, v, pbest_x, pbest_f, f, hist, st, u, order, surv = state
    p = f.shape[0]
    for i in range(p):
        if math.isnan(f[i]):
            f[i] = math.inf
    k = int(st[_K])
    if k == 0:
        i_best = 0
        for i in range(p):
            pbest_f[i] = f[i]
            if f[i] < f[i_best]:
                i_best = i
        st[_I_BEST] = i_best
        st[_BEST] = f[i_best]
        st[_STALL] = 0.0
        st[_N_NB] = opt[_MIN_NB]
        st[_W] = opt[_W_HI] if opt[_W_HI] > 0.0 else opt[_W_LO]
        st[_SURV_NB] = 0.0  # surv not computed yet
        order[:] = np.argsort(pbest_f, kind="mergesort")
    else:
        i_min, n_improved = _update_bests(x, f, pbest_x, pbest_f)
        _resort(pbest_f, order, n_improved)
        improved = pbest_f[i_min] < st[_BEST]
        if improved:
            st[_I_BEST] = i_min
            st[_BEST] = pbest_f[i_min]
        stall, n_nb, w = _adapt_kernel(
            improved, int(st[_STALL]), int(st[_N_NB]), st[_W], int(opt[_MIN_NB]), p,
            opt[_ADAPT_ON_STALL] > 0.0, opt[_W_LO], opt[_W_HI],
        )  # fmt: skip
        st[_STALL] = stall
        st[_N_NB] = n_nb
        st[_W] = w
    hist[k % hist.shape[0]] = st[_BEST]
    return _stop_flag(st, hist, opt)


@numba.njit(cache=True, nogil=True)
def _neighbours(state, n_nb, u_nb):  # pragma: no cover - compiled
    """:func:`_best_neighbours` from the swarm's sorted order and cached ``surv``."""
    pbest_f, st, order, surv = state[3], state[6], state[8], state[9]
    last = pbest_f.shape[0] - 1 - n_nb
    if st[_SURV_NB] != n_nb:
        surv[: last + 1] = _survival(pbest_f.shape[0], n_nb)
        st[_SURV_NB] = n_nb
    return _pick_neighbours(pbest_f, order, surv[: last + 1], u_nb)


@numba.njit(cache=True, nogil=True)
def swarm_move(gen, words, state, lb, ub, opt):  # pragma: no cover - compiled
    """Step 3: draw ``u1``, ``u2`` ``(p, nvars)`` and the neighbour uniforms ``(p,)``, in
    that order, and move every particle once. ``words``: as for :func:`swarm_start`."""
    x, v, pbest_x, pbest_f, f, hist, st, u, order, surv = state
    p, nvars = x.shape
    w, y1, y2 = st[_W], opt[_Y1], opt[_Y2]
    n_nb = int(st[_N_NB])
    zero_vel = opt[_ZERO_VEL] > 0.0
    if words.shape[0] == 0:
        _fill_uniforms(gen, words, u)
        u1 = u[: p * nvars].reshape((p, nvars))
        u2 = u[p * nvars : 2 * p * nvars].reshape((p, nvars))
        g = _neighbours(state, n_nb, u[2 * p * nvars :])
        _swarm_step(x, v, pbest_x, g, lb, ub, w, y1, y2, u1, u2, zero_vel)
    else:
        # PCG64: three cursors into the stream, at u1, u2 and u_nb, so that each
        # particle's u1 and u2 rows are drawn right where they are used instead of
        # passing the whole move's uniforms through memory
        at_u2 = skip_ahead(words)
        at_nb = skip_ahead(at_u2)
        u1, u2, u_nb = u[:nvars], u[nvars : 2 * nvars], u[2 * nvars :]
        fill_uniform(at_nb, u_nb)
        g = _neighbours(state, n_nb, u_nb)
        for i in range(p):
            fill_uniform(words, u1)
            fill_uniform(at_u2, u2)
            _move_particle(x, v, pbest_x, i, g[i], lb, ub, w, y1, y2, u1, u2, zero_vel)
        words[0] = at_nb[0]
        words[1] = at_nb[1]
    st[_K] += 1.0


def swarm_result(state) -> tuple[np.ndarray, float, int, int]:
    """``(x_best, f_best, n_iter, n_evals)`` of a finished swarm (exit flag not included)."""
    pbest_x, st = state[2], state[6]
    k = int(st[_K])
    return pbest_x[int(st[_I_BEST])].copy(), float(st[_BEST]), k, pbest_x.shape[0] * (k + 1)


def _evaluate(objective: Objective, x: np.ndarray) -> np.ndarray:
    """Call the batched objective on a copy of ``x`` (p, nvars); NaN becomes +inf."""
    f = np.asarray(objective(x.copy()), dtype=np.float64)
    if f.shape != (x.shape[0],):
        raise ValueError(
            f"objective must return shape ({x.shape[0]},) for input shape {x.shape}, got {f.shape}"
        )
    return np.where(np.isnan(f), np.inf, f)


def _as_bounds(lb: object, ub: object) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array(lb, dtype=np.float64, ndmin=1)
    hi = np.array(ub, dtype=np.float64, ndmin=1)
    for name, arr in (("lb", lo), ("ub", hi)):
        if arr.ndim != 1 or arr.size == 0:
            raise ValueError(f"{name} must have shape (nvars,), nvars >= 1, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {arr}")
    if lo.shape != hi.shape:
        raise ValueError(f"lb and ub must have the same shape, got {lo.shape} and {hi.shape}")
    if np.any(lo > hi):
        bad = np.flatnonzero(lo > hi)
        raise ValueError(f"lb must be <= ub componentwise; violated at indices {bad.tolist()}")
    return lo, hi


def _as_initial_swarm(
    initial_swarm: object, lb: np.ndarray, ub: np.ndarray, p: int
) -> np.ndarray | None:
    if initial_swarm is None:
        return None
    arr = np.array(initial_swarm, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != lb.size:
        raise ValueError(
            f"initial_swarm must have shape (k, {lb.size}), got {np.shape(initial_swarm)}"
        )
    if arr.shape[0] > p:
        raise ValueError(f"initial_swarm has {arr.shape[0]} rows, more than the {p} particles")
    if not np.all(np.isfinite(arr)):
        raise ValueError("initial_swarm must be finite")
    return np.clip(arr, lb, ub)


def _as_generator(rng: object) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if _is_int(rng):
        return np.random.default_rng(int(rng))
    raise TypeError(f"rng must be a numpy.random.Generator or an int seed, got {type(rng)}")


def _run_swarm(
    objective: Objective,
    lb: np.ndarray,
    ub: np.ndarray,
    gen: np.random.Generator,
    opt: np.ndarray,
    init: np.ndarray,
) -> tuple[np.ndarray, float, int, int, int]:
    """One swarm on a Python objective; returns ``(x_best, f_best, n_iter, n_evals,
    exitflag)``."""
    words = np.empty(0, dtype=np.uint64)  # the objective may draw from gen itself
    state = swarm_start(gen, words, lb, ub, init, opt)
    x, f = state[0], state[4]
    f[:] = _evaluate(objective, x)
    flag = swarm_tell(state, opt)
    while flag == CONTINUE:
        swarm_move(gen, words, state, lb, ub, opt)
        f[:] = _evaluate(objective, x)
        flag = swarm_tell(state, opt)
    return (*swarm_result(state), int(flag))


# --------------------------------------------------------------------------- public


def particleswarm(
    objective: Objective,
    lb: np.ndarray,
    ub: np.ndarray,
    rng: np.random.Generator | int,
    options: PSOOptions = PSOOptions(),
    initial_swarm: np.ndarray | None = None,
) -> PSOResult:
    """Minimise a batched objective over a box with MATLAB ``particleswarm`` rules.

    See the module docstring for the exact algorithm and stopping rules.

    Parameters
    ----------
    objective : callable
        ``objective(X) -> f``: ``X`` float64 of shape (p, nvars), one particle per row
        (a fresh array the objective may keep), ``f`` of shape (p,); ``+inf`` is
        allowed, NaN is treated as ``+inf``. An objective may also have a method
        ``compiled_swarm(gen, lb, ub, opt, init)`` that runs one whole swarm in compiled
        code (``swarm_start``, then its own evaluations between ``swarm_tell`` and
        ``swarm_move``, options from :func:`swarm_options`, ``init`` of shape
        ``(k, nvars)``) and returns ``(x_best, f_best, n_iter, n_evals, exitflag)``; it
        is used instead of the loop that calls ``objective(X)``, and must give the same
        result (the planning problems of :mod:`agents.objectives` have one).
    lb, ub : array_like, shape (nvars,)
        Finite bounds with ``lb <= ub`` (``lb == ub`` fixes a variable).
    rng : numpy.random.Generator or int
        Source of all randomness (an int is a seed for ``numpy.random.default_rng``).
    options : PSOOptions, optional
        Swarm options; MATLAB defaults.
    initial_swarm : array_like, shape (k, nvars) or (nvars,), optional
        Positions (clipped into the bounds) that replace the first ``k <= p`` particles
        of every swarm's initial swarm: warm starts.

    Returns
    -------
    PSOResult
        Best point and value, iteration and evaluation counts, exit flag of the
        winning swarm, and whether the zero action was used.

    Raises
    ------
    ValueError
        On bad bounds, a bad ``initial_swarm`` or a wrong objective output shape.
    TypeError
        If ``options`` is not a :class:`PSOOptions` or ``rng`` is neither a
        ``Generator`` nor an int.

    Notes
    -----
    Swarms run one after another on the same generator; once one reaches
    ``objective_limit`` the remaining swarms are skipped. Ties between swarms go to
    the earlier swarm.

    Examples
    --------
    >>> import numpy as np
    >>> res = particleswarm(lambda X: ((X - 1.0) ** 2).sum(axis=1),
    ...                     -5 * np.ones(3), 5 * np.ones(3), rng=0,
    ...                     options=PSOOptions(adapt_inertia_on_stall=True))
    >>> bool(res.fval < 1e-6), res.exitflag, res.used_zero
    (True, 1, False)
    """
    if not isinstance(options, PSOOptions):
        raise TypeError(f"options must be a PSOOptions, got {type(options)}")
    lo, hi = _as_bounds(lb, ub)
    gen = _as_generator(rng)
    p = options.swarm_size(lo.size)
    init = _as_initial_swarm(initial_swarm, lo, hi, p)
    if init is None:
        init = np.empty((0, lo.size))
    opt = swarm_options(options, lo.size)
    compiled = getattr(objective, "compiled_swarm", None)

    best = None
    n_evals = 0
    for _ in range(options.n_swarms):
        if compiled is not None:
            run = compiled(gen, lo, hi, opt, init)
        else:
            run = _run_swarm(objective, lo, hi, gen, opt, init)
        n_evals += run[3]
        if best is None or run[1] < best[1]:
            best = run
        if run[4] == -3:
            break
    x, fval, n_iter, _, exitflag = best

    used_zero = False
    if options.compare_zero:
        zero = np.clip(np.zeros((1, lo.size)), lo, hi)
        f_zero = float(_evaluate(objective, zero)[0])
        n_evals += 1
        if f_zero < fval:
            x, fval, used_zero = zero[0], f_zero, True
    return PSOResult(
        x=x,
        fval=float(fval),
        n_iter=n_iter,
        n_evals=n_evals,
        exitflag=exitflag,
        used_zero=used_zero,
    )
