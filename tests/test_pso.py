"""Tests of agents.pso: MATLAB ``particleswarm`` semantics (docs/model.md, "PSO")."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from agents.pso import (
    PSOOptions,
    PSOResult,
    _adapt_kernel,
    _best_neighbours,
    _resort,
    particleswarm,
)

# MATLAB's shipped code adapts the inertia after every iteration; the convergence
# tests use it (the documentation reading keeps W at 1.1 and converges poorly, see
# PSOOptions.adapt_inertia_on_stall).
MATLAB_CODE = PSOOptions(adapt_inertia_on_stall=True, compare_zero=False)


def sphere(center):
    center = np.asarray(center, dtype=float)
    return lambda X: ((X - center) ** 2).sum(axis=1)


def rastrigin(X):
    return 10.0 * X.shape[1] + (X**2 - 10.0 * np.cos(2.0 * np.pi * X)).sum(axis=1)


class Sequence:
    """Objective whose value at call ``k`` is ``values(k)`` for every particle."""

    def __init__(self, values):
        self.values = values
        self.calls = 0

    def __call__(self, X):
        value = self.values(self.calls)
        self.calls += 1
        return np.full(X.shape[0], value, dtype=float)


class Recorder:
    """Wraps an objective, checks every batch against the bounds and keeps it."""

    def __init__(self, objective, lb, ub):
        self.objective, self.lb, self.ub = objective, np.asarray(lb), np.asarray(ub)
        self.batches = []

    def __call__(self, X):
        assert X.dtype == np.float64 and X.ndim == 2 and X.shape[1] == self.lb.size
        assert X.flags.c_contiguous
        assert np.all(X >= self.lb) and np.all(X <= self.ub), "point outside bounds"
        self.batches.append(X)
        return self.objective(X)


# ----------------------------------------------------------------- convergence


def test_sphere_10d_reaches_minimum():
    lb, ub = -5.0 * np.ones(10), 5.0 * np.ones(10)
    center = np.linspace(-3.0, 3.0, 10)
    results = [particleswarm(sphere(center), lb, ub, s, MATLAB_CODE) for s in range(5)]
    assert sum(r.fval < 1e-6 for r in results) >= 4
    best = min(results, key=lambda r: r.fval)
    np.testing.assert_allclose(best.x, center, atol=1e-3)
    assert all(r.exitflag == 1 for r in results)


def test_rastrigin_2d_reaches_zero():
    # MATLAB's documentation example: the default swarm reaches 0 on 2-D Rastrigin.
    lb, ub = -5.12 * np.ones(2), 5.12 * np.ones(2)
    results = [particleswarm(rastrigin, lb, ub, s, MATLAB_CODE) for s in range(5)]
    assert sum(r.fval < 1e-8 for r in results) >= 4


def test_rastrigin_10d_reaches_low_basin():
    # The global minimum 0 of 10-D Rastrigin is rarely hit exactly by a plain swarm;
    # the fair check is that it ends at the bottom of a basin (every coordinate near
    # an integer) with at most 5 coordinates one basin off (each costs ~0.995),
    # whereas the initial swarm is at f ~ 100.
    lb, ub = -5.12 * np.ones(10), 5.12 * np.ones(10)
    opts = PSOOptions(
        n_particles=500, stall_iters=50, adapt_inertia_on_stall=True, compare_zero=False
    )
    results = [particleswarm(rastrigin, lb, ub, s, opts) for s in range(5)]
    at_basin_bottom = [np.all(np.abs(r.x - np.round(r.x)) < 1e-2) for r in results]
    assert sum(r.fval < 6.0 and b for r, b in zip(results, at_basin_bottom, strict=True)) >= 4


# ----------------------------------------------------------------- bounds and rng


@pytest.mark.parametrize("zero_velocity", [True, False])
def test_every_evaluated_point_respects_bounds(zero_velocity):
    lb = np.array([-1.0, 0.0, 2.0, 3.0])
    ub = np.array([1.0, 0.5, 2.0, 10.0])  # third variable fixed
    rec = Recorder(sphere([5.0, -5.0, 0.0, 20.0]), lb, ub)  # optimum outside the box
    opts = PSOOptions(
        n_particles=30,
        max_iter=40,
        initial_velocity_scale=3.0,
        zero_velocity_at_bounds=zero_velocity,
    )
    res = particleswarm(rec, lb, ub, 0, opts)
    assert np.all(res.x >= lb) and np.all(res.x <= ub)
    pts = np.concatenate(rec.batches)
    assert np.any(pts[:, 0] == ub[0]) and np.any(pts[:, 1] == lb[1])  # clipping hit
    np.testing.assert_allclose(res.x, [1.0, 0.0, 2.0, 10.0])
    assert res.n_evals == len(pts)


def test_same_seed_same_result():
    lb, ub = -5.12 * np.ones(6), 5.12 * np.ones(6)
    opts = PSOOptions(n_particles=40, max_iter=60, compare_zero=False)
    a = particleswarm(rastrigin, lb, ub, 11, opts)
    b = particleswarm(rastrigin, lb, ub, np.random.default_rng(11), opts)
    c = particleswarm(rastrigin, lb, ub, 12, opts)
    assert np.array_equal(a.x, b.x)
    assert (a.fval, a.n_iter, a.n_evals, a.exitflag) == (
        b.fval,
        b.n_iter,
        b.n_evals,
        b.exitflag,
    )
    assert not np.array_equal(a.x, c.x)


# ----------------------------------------------------------------- stopping rules


def test_constant_objective_stalls_at_iteration_20():
    f = Sequence(lambda k: 3.0)
    res = particleswarm(f, -np.ones(3), np.ones(3), 0, PSOOptions(n_particles=10))
    assert (res.n_iter, res.exitflag) == (20, 1)
    assert f.calls == 21 + 1  # iterations 0..20, then the zero action
    assert res.n_evals == 21 * 10 + 1


def test_infinite_objective_stalls_too():
    f = Sequence(lambda k: math.inf)
    res = particleswarm(f, -np.ones(2), np.ones(2), 0, PSOOptions(stall_iters=5))
    assert (res.n_iter, res.exitflag, res.fval) == (5, 1, math.inf)


def test_stall_fires_exactly_when_window_change_drops():
    # best_k = 100 - k up to k = 30, then 70: best_{k-20} > best_k until k = 50.
    f = Sequence(lambda k: 100.0 - min(k, 30))
    opts = PSOOptions(n_particles=8, compare_zero=False)
    res = particleswarm(f, -np.ones(2), np.ones(2), 0, opts)
    assert (res.n_iter, res.exitflag, f.calls, res.fval) == (50, 1, 51, 70.0)


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        (lambda k: 1e9 - 10.0 * k, (20, 1)),  # relative change 2e-7 < 1e-6
        (lambda k: 1e7 - 10.0 * k, (60, 0)),  # relative change 2e-5
        (lambda k: 0.5 - 1e-8 * k, (20, 1)),  # |best| < 1: absolute change 2e-7
        (lambda k: 0.5 - 1e-7 * k, (60, 0)),  # absolute change 2e-6
    ],
)
def test_stall_tolerance_is_relative_to_max_1_abs_best(values, expected):
    opts = PSOOptions(n_particles=4, max_iter=60, compare_zero=False)
    res = particleswarm(Sequence(values), -np.ones(2), np.ones(2), 0, opts)
    assert (res.n_iter, res.exitflag) == expected


def test_stall_window_option():
    opts = PSOOptions(n_particles=4, stall_iters=7)
    res = particleswarm(Sequence(lambda k: 1.0), -np.ones(2), np.ones(2), 0, opts)
    assert (res.n_iter, res.exitflag) == (7, 1)


@pytest.mark.parametrize(("limit", "n_iter"), [(5.0, 5), (10.0, 0), (4.5, 6)])
def test_objective_limit_stops_when_reached(limit, n_iter):
    f = Sequence(lambda k: 10.0 - k)
    opts = PSOOptions(n_particles=5, objective_limit=limit, compare_zero=False)
    res = particleswarm(f, -np.ones(2), np.ones(2), 0, opts)
    assert (res.n_iter, res.exitflag, f.calls) == (n_iter, -3, n_iter + 1)


def test_max_iter_respected_with_stall_disabled():
    f = Sequence(lambda k: 1.0)
    opts = PSOOptions(n_particles=6, max_iter=7, stall_iters=None, compare_zero=False)
    res = particleswarm(f, -np.ones(2), np.ones(2), 0, opts)
    assert (res.n_iter, res.exitflag, f.calls, res.n_evals) == (7, 0, 8, 48)


def test_max_iter_takes_precedence_like_matlab():
    opts = PSOOptions(max_iter=0, objective_limit=math.inf)
    res = particleswarm(Sequence(lambda k: 1.0), -np.ones(2), np.ones(2), 0, opts)
    assert (res.n_iter, res.exitflag) == (0, 0)


def test_default_budget():
    assert PSOOptions().swarm_size(3) == 30
    assert PSOOptions().swarm_size(14) == 100
    assert PSOOptions(n_particles=140).swarm_size(14) == 140
    assert PSOOptions().iteration_limit(14) == 2800
    rec = Recorder(lambda X: np.ones(len(X)), -np.ones(3), np.ones(3))
    particleswarm(rec, -np.ones(3), np.ones(3), 0, PSOOptions(max_iter=1))
    assert [len(b) for b in rec.batches] == [30, 30, 1]


# ----------------------------------------------------------------- zero action


def test_zero_action_used_when_swarm_misses_it():
    f = lambda X: np.abs(X).sum(axis=1)  # noqa: E731
    opts = PSOOptions(n_particles=10, max_iter=2, stall_iters=None)
    res = particleswarm(f, -np.ones(5), np.ones(5), 0, opts)
    assert res.used_zero and res.fval == 0.0
    assert np.array_equal(res.x, np.zeros(5))
    assert res.n_iter == 2 and res.n_evals == 3 * 10 + 1


def test_zero_action_needs_to_be_strictly_better():
    res = particleswarm(Sequence(lambda k: 2.0), -np.ones(2), np.ones(2), 0)
    assert not res.used_zero and not np.array_equal(res.x, np.zeros(2))
    # zero scores worse than the swarm: kept out
    f = lambda X: np.where(np.all(X == 0, axis=1), 10.0, 1.0)  # noqa: E731
    res = particleswarm(f, -np.ones(2), np.ones(2), 0)
    assert not res.used_zero and res.fval == 1.0


def test_zero_action_is_clipped_into_bounds_and_optional():
    lb, ub = np.array([-1.0, 1.0]), np.array([1.0, 2.0])
    rec = Recorder(sphere([0.0, 1.0]), lb, ub)
    opts = PSOOptions(n_particles=6, max_iter=3)
    res = particleswarm(rec, lb, ub, 0, opts)
    np.testing.assert_array_equal(rec.batches[-1], [[0.0, 1.0]])
    assert res.used_zero and res.fval == 0.0
    rec = Recorder(sphere([0.0, 1.0]), lb, ub)
    opts = PSOOptions(n_particles=6, max_iter=3, compare_zero=False)
    res = particleswarm(rec, lb, ub, 0, opts)
    assert len(rec.batches) == 4 and res.n_evals == 24 and not res.used_zero


# ----------------------------------------------------------------- swarms, warm start


def test_n_swarms_returns_best_of_independent_swarms():
    lb, ub = -5.12 * np.ones(8), 5.12 * np.ones(8)
    single = PSOOptions(n_particles=20, max_iter=30, compare_zero=False)
    gen = np.random.default_rng(5)
    runs = [particleswarm(rastrigin, lb, ub, gen, single) for _ in range(3)]
    assert len({r.fval for r in runs}) == 3  # the swarms really differ
    multi = PSOOptions(n_particles=20, max_iter=30, compare_zero=False, n_swarms=3)
    res = particleswarm(rastrigin, lb, ub, 5, multi)
    best = min(runs, key=lambda r: r.fval)
    assert res.fval == best.fval and np.array_equal(res.x, best.x)
    assert res.n_iter == best.n_iter and res.exitflag == best.exitflag
    assert res.n_evals == sum(r.n_evals for r in runs)


def test_objective_limit_skips_remaining_swarms():
    opts = PSOOptions(n_particles=7, n_swarms=5, objective_limit=math.inf)
    f = Sequence(lambda k: 1.0)
    res = particleswarm(f, -np.ones(2), np.ones(2), 0, opts)
    assert (res.exitflag, res.n_iter, res.n_evals, f.calls) == (-3, 0, 8, 2)


def test_initial_swarm_is_used_and_clipped():
    lb, ub = -np.ones(4), np.ones(4)
    center = np.array([0.3, -0.2, 0.9, 0.1])
    rec = Recorder(sphere(center), lb, ub)
    init = np.array([center, [5.0, -5.0, 0.0, 0.5]])
    opts = PSOOptions(n_particles=10, max_iter=0, compare_zero=False)
    res = particleswarm(rec, lb, ub, 0, opts, initial_swarm=init)
    np.testing.assert_array_equal(rec.batches[0][:2], [center, [1.0, -1.0, 0.0, 0.5]])
    assert res.fval == 0.0 and np.array_equal(res.x, center) and res.n_iter == 0
    # one point given as a 1-D array
    res = particleswarm(sphere(center), lb, ub, 0, opts, initial_swarm=center)
    assert res.fval == 0.0


# ----------------------------------------------------------------- internals


@pytest.mark.parametrize("n_nb", [1, 2, 3, 4, 5])
def test_neighbour_sampler_matches_sampling_without_replacement(n_nb):
    # Exact distribution of "best of n_nb others drawn without replacement, and
    # self" (ties broken by index, self wins ties), against the inverse-CDF sampler
    # driven by a fine grid of uniforms.
    pbest = np.array([3.0, 1.0, 4.0, 1.0, 5.0, 9.0])
    p = pbest.size
    exact = np.zeros((p, p))
    for i in range(p):
        others = [j for j in range(p) if j != i]
        subsets = list(itertools.combinations(others, n_nb))
        for sub in subsets:
            c = min(sub, key=lambda j: (pbest[j], j))
            exact[i, c if pbest[c] < pbest[i] else i] += 1.0 / len(subsets)
    n_grid = 30000
    u = (np.arange(n_grid) + 0.5) / n_grid
    freq = np.zeros((p, p))
    for t in range(n_grid):
        g = _best_neighbours(pbest, n_nb, np.full(p, u[t]))
        freq[np.arange(p), g] += 1.0 / n_grid
    np.testing.assert_allclose(freq, exact, atol=2.0 / n_grid)


def test_full_neighbourhood_is_global_best():
    pbest = np.random.default_rng(0).random(50)
    g = _best_neighbours(pbest, 49, np.random.default_rng(1).random(50))
    assert np.all(g == np.argmin(pbest))


def _adapt(improved, stall, n_nb, w, min_nb, p, options):
    """Step 4's kernel with the settings of a PSOOptions."""
    low, high = options.inertia_range
    out = _adapt_kernel(
        improved, stall, n_nb, w, min_nb, p, options.adapt_inertia_on_stall, low, high
    )
    return int(out[0]), int(out[1]), float(out[2])


def test_adapt_matlab_documentation_reading():
    opts = PSOOptions()
    # improvement with c < 2 doubles W (clipped to 1.1); neighbourhood reset
    assert _adapt(True, 0, 50, 0.4, 25, 100, opts) == (0, 25, 0.8)
    assert _adapt(True, 1, 50, 0.8, 25, 100, opts) == (0, 25, 1.1)
    # improvement after 7 stalls: c = 6 > 5 halves W
    assert _adapt(True, 7, 99, 1.1, 25, 100, opts) == (6, 25, 0.55)
    # improvement with 2 <= c <= 5 leaves W
    assert _adapt(True, 4, 75, 0.55, 25, 100, opts) == (3, 25, 0.55)
    # no improvement: c grows, N grows up to p - 1, W unchanged
    assert _adapt(False, 0, 25, 1.1, 25, 100, opts) == (1, 50, 1.1)
    assert _adapt(False, 9, 75, 1.1, 25, 100, opts) == (10, 99, 1.1)
    assert _adapt(False, 10, 99, 1.1, 25, 100, opts) == (11, 99, 1.1)


def test_adapt_on_stall_c_port_reading():
    opts = PSOOptions(adapt_inertia_on_stall=True)
    assert _adapt(False, 0, 25, 0.3, 25, 100, opts) == (1, 50, 0.6)
    assert _adapt(False, 5, 25, 1.1, 25, 100, opts) == (6, 50, 0.55)
    assert _adapt(False, 9, 25, 0.15, 25, 100, opts) == (10, 50, 0.1)  # clipped
    assert _adapt(False, 3, 25, 0.7, 25, 100, opts) == (4, 50, 0.7)


# ----------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_particles", 1),
        ("n_particles", 10.0),
        ("n_particles", True),
        ("max_iter", -1),
        ("stall_iters", 0),
        ("func_tol", -1e-3),
        ("func_tol", math.nan),
        ("objective_limit", math.nan),
        ("inertia_range", (1.1, 0.1)),
        ("inertia_range", (-0.5, 0.5)),
        ("inertia_range", (0.1, math.inf)),
        ("inertia_range", 0.5),
        ("self_weight", -1.0),
        ("social_weight", math.inf),
        ("min_neighbors_fraction", 1.5),
        ("adapt_inertia_on_stall", 1),
        ("initial_velocity_scale", -0.1),
        ("zero_velocity_at_bounds", "yes"),
        ("n_swarms", 0),
        ("compare_zero", None),
    ],
)
def test_invalid_option_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        PSOOptions(**{field: value})


def test_options_normalised():
    opts = PSOOptions(func_tol=0, inertia_range=[0, 1], n_particles=np.int64(5))
    assert opts.inertia_range == (0.0, 1.0) and isinstance(opts.func_tol, float)
    assert type(opts.n_particles) is int


@pytest.mark.parametrize(
    ("lb", "ub", "name"),
    [
        ([0.0, 1.0], [1.0, 0.5], "lb"),
        ([0.0, math.nan], [1.0, 1.0], "lb"),
        ([0.0, 0.0], [1.0, math.inf], "ub"),
        ([0.0, 0.0], [1.0, 1.0, 1.0], "same shape"),
        ([[0.0, 0.0]], [[1.0, 1.0]], "lb"),
        ([], [], "lb"),
    ],
)
def test_invalid_bounds(lb, ub, name):
    with pytest.raises(ValueError, match=name):
        particleswarm(sphere([0.0]), lb, ub, 0)


@pytest.mark.parametrize("init", [np.zeros((2, 3)), np.zeros((11, 2)), np.array([[0.0, math.nan]])])
def test_invalid_initial_swarm(init):
    opts = PSOOptions(n_particles=10)
    with pytest.raises(ValueError, match="initial_swarm"):
        particleswarm(sphere([0.0, 0.0]), -np.ones(2), np.ones(2), 0, opts, init)


def test_invalid_objective_output_rng_and_options():
    with pytest.raises(ValueError, match="objective"):
        particleswarm(lambda X: np.zeros((len(X), 1)), -np.ones(2), np.ones(2), 0)
    with pytest.raises(TypeError, match="rng"):
        particleswarm(sphere([0.0, 0.0]), -np.ones(2), np.ones(2), "seed")
    with pytest.raises(TypeError, match="options"):
        particleswarm(sphere([0.0, 0.0]), -np.ones(2), np.ones(2), 0, {"n_swarms": 2})


def test_nan_objective_counts_as_inf():
    f = lambda X: np.where(X[:, 0] > 0, np.nan, (X**2).sum(axis=1))  # noqa: E731
    res = particleswarm(f, -np.ones(2), np.ones(2), 0, PSOOptions(max_iter=20))
    assert np.isfinite(res.fval) and res.x[0] <= 0
    assert isinstance(res, PSOResult)


# ----------------------------------------------------------------- compiled swarms


def _planning_problems():
    from agents.objectives import AttackProblem, ControlProblem
    from vformation_env.config import FlockConfig

    rng = np.random.default_rng(11)
    config = FlockConfig()
    pos = rng.normal(size=(7, 2)) * 2.5
    vel = np.tile([0.6, 0.1], (7, 1)) + rng.normal(size=(7, 2)) * 0.1
    alive = np.ones(7, dtype=bool)
    alive[2] = False
    return [
        ControlProblem(pos, vel, alive, 2, "polar", config),
        ControlProblem(pos, vel, alive, 1, "cartesian", config),
        AttackProblem(pos, vel, alive, 2, "cartesian", 1, 0.75, config),
        AttackProblem(pos, vel, alive, 1, "polar", 2, 0.5, config),
    ]


COMPILED_CASES = [
    PSOOptions(n_particles=40, max_iter=80, adapt_inertia_on_stall=True),
    PSOOptions(n_particles=25, n_swarms=3, stall_iters=5, func_tol=1e-3),
    PSOOptions(n_particles=30, stall_iters=None, max_iter=15, zero_velocity_at_bounds=False),
    PSOOptions(n_particles=12, initial_velocity_scale=0.2, objective_limit=-math.inf),
    PSOOptions(n_particles=10, max_iter=0),
    PSOOptions(n_particles=20, objective_limit=0.5, n_swarms=2),
]


@pytest.mark.parametrize("options", COMPILED_CASES)
@pytest.mark.parametrize("bitgen", [np.random.PCG64, np.random.MT19937])
def test_compiled_swarm_matches_the_generic_loop(options, bitgen):
    for k, problem in enumerate(_planning_problems()):
        lb, ub = problem.bounds()
        init = np.zeros((1, lb.size)) if k % 2 else None
        gen_c = np.random.Generator(bitgen(100 + k))
        gen_g = np.random.Generator(bitgen(100 + k))
        compiled = particleswarm(problem, lb, ub, gen_c, options, initial_swarm=init)
        plain = problem.__call__  # a bound method: no compiled_swarm, so the generic loop
        generic = particleswarm(plain, lb, ub, gen_g, options, initial_swarm=init)
        np.testing.assert_array_equal(compiled.x, generic.x)
        assert (compiled.fval, compiled.n_iter, compiled.n_evals) == (
            generic.fval,
            generic.n_iter,
            generic.n_evals,
        )
        assert (compiled.exitflag, compiled.used_zero) == (generic.exitflag, generic.used_zero)
        # the generator is left where the generic loop leaves it
        np.testing.assert_array_equal(gen_c.random(4), gen_g.random(4))


@pytest.mark.parametrize("n_changed", [0, 1, 5, 16, 17, 200])
def test_resort_keeps_the_stable_argsort_of_decreasing_values(n_changed):
    rng = np.random.default_rng(n_changed)
    values = np.round(rng.random(300), 2)  # many ties
    values[:20] = np.inf
    order = np.argsort(values, kind="mergesort")
    for _ in range(30):
        changed = rng.choice(300, size=min(n_changed, 300), replace=False)
        values[changed] -= np.round(rng.random(changed.size), 2) * rng.integers(0, 2, changed.size)
        _resort(values, order, changed.size)
        np.testing.assert_array_equal(order, np.argsort(values, kind="mergesort"))
