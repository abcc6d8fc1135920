"""The lane (SIMD) fitness kernel: its arithmetic exp and atan, and agreement with the
scalar kernel and the NumPy oracle on every kind of batch it serves."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

import vformation_env as vf
from tests.fitness_oracle import oracle_fitness
from vformation_env import lanes
from vformation_env.config import FlockConfig
from vformation_env.fitness import _fitness_kernel, fitness_unchecked, state_fitness
from vformation_env.wash import wash


@numba.njit
def _elementwise(which, x):
    """``exp_neg`` (which = 0), ``atan_small`` (1), ``cos_sin`` (2) or ``erf_small`` (3)
    of every element."""
    out = np.empty((2, x.shape[0]))
    for k in range(x.shape[0]):
        if which == 0:
            out[0, k] = lanes.exp_neg(x[k])
        elif which == 1:
            out[0, k] = lanes.atan_small(x[k])
        elif which == 3:
            out[0, k] = lanes.erf_small(x[k])
        else:
            out[0, k], out[1, k] = lanes.cos_sin(x[k])
    return out


def test_exp_neg_matches_libm_over_the_range_used():
    q = np.concatenate([np.linspace(0.0, 700.0, 400_001), [0.0, 1e-300, 5e-324, 40.0, 44.0]])
    exact = np.exp(-q)
    rel = np.abs(_elementwise(0, q)[0] - exact) / exact
    assert rel.max() < 5e-16
    assert _elementwise(0, np.array([0.0]))[0, 0] == 1.0


def test_atan_small_matches_libm_on_the_cone():
    t = math.tan(math.pi / 6)
    x = np.concatenate([np.linspace(-t, t, 400_001), [0.0, -0.0, 1e-300, t, -t]])
    err = np.abs(_elementwise(1, x)[0] - np.arctan(x))
    assert err.max() < 2.5e-16
    assert lanes.THETA_LIMIT == pytest.approx(math.pi / 6)


def test_cos_sin_match_libm_on_the_angles_used():
    b = np.concatenate([np.linspace(-7.0, 14.0, 400_001), [0.0, math.pi / 2, math.pi]])
    cos_b, sin_b = _elementwise(2, b)
    assert np.abs(cos_b - np.cos(b)).max() < 2.5e-16
    assert np.abs(sin_b - np.sin(b)).max() < 2.5e-16


def test_erf_small_matches_libm_where_erf_has_not_saturated():
    edges = [0.0, -0.0, 1e-300, 1.0, -1.0, 2.5, -2.5, 6.0, -6.0]
    z = np.concatenate([np.linspace(-6.0, 6.0, 400_001), np.nextafter(edges, 7.0), edges])
    err = np.abs(_elementwise(3, z)[0] - np.array([math.erf(x) for x in z]))
    assert err.max() < 2.5e-16
    assert _elementwise(3, np.array([0.0]))[0, 0] == 0.0
    # beyond the range it serves it stays finite (those lanes are multiplied by 0)
    far = _elementwise(3, np.array([7.0, -50.0, 1e300, -1e300]))[0]
    assert np.all(np.isfinite(far))


def _scalar(pos, vel, alive, c):
    out = np.empty((pos.shape[0], 4))
    scratch = np.empty((3, pos.shape[1]))
    for k in range(pos.shape[0]):
        out[k] = state_fitness(pos[k], vel[k], alive[k], c.w, c.d0, c.lam, c.theta, scratch)
    return out


def _batches(rng, n, n_birds):
    pos0, vel0 = vf.ideal_v(n_birds, heading=0.4, speed=0.8)
    yield (
        "near V",
        pos0 + rng.normal(0, 0.3, (n, n_birds, 2)),
        vel0 + rng.normal(0, 0.1, (n, n_birds, 2)),
    )
    yield "uniform", rng.uniform(0, 5, (n, n_birds, 2)), rng.uniform(0.25, 0.75, (n, n_birds, 2))
    yield "clustered", rng.normal(0, 0.6, (n, n_birds, 2)), rng.normal(0.5, 0.3, (n, n_birds, 2))
    # exact geometry: axis-aligned velocities, birds abreast, in line, on the cone edge
    pos = np.zeros((n, n_birds, 2))
    spacing = rng.choice([0.5, 1.0, 2.0 - (0.5 - math.pi / 8)], n)
    pos[:, :, 1] = np.arange(n_birds) * spacing[:, None]
    pos[:, :, 0] = rng.integers(-2, 3, (n, n_birds)).astype(float)
    vel = np.zeros((n, n_birds, 2))
    vel[:, :, 0] = 0.7
    yield "axis-aligned", pos, vel


@pytest.mark.parametrize("n_birds", [2, 3, 7, 15])
@pytest.mark.parametrize("n", [1, 63, 64, 65, 200])
def test_lane_kernel_matches_scalar_kernel_and_oracle(n_birds, n):
    rng = np.random.default_rng(1000 * n_birds + n)
    c = FlockConfig()
    for name, pos, vel in _batches(rng, n, n_birds):
        pos = np.ascontiguousarray(pos)
        vel = np.ascontiguousarray(vel)
        alive = np.ones((n, n_birds), dtype=bool)
        got = fitness_unchecked(pos, vel, alive)
        np.testing.assert_allclose(got, _scalar(pos, vel, alive, c), rtol=1e-12, atol=1e-13)
        ref = oracle_fitness(pos, vel, alive)
        np.testing.assert_allclose(got[:, 0], ref[0], rtol=1e-9, atol=1e-13, err_msg=name)


def _chunk(pos, vel, members):
    """``lanes.chunk_fitness`` on flocks ``(n, B, 2)`` stored one per lane: ``(4, n)``."""
    n, n_birds = pos.shape[:2]
    lane = np.zeros((4, n_birds, lanes.LANES))
    for row, arr in enumerate((pos[..., 0], pos[..., 1], vel[..., 0], vel[..., 1])):
        lane[row, :, :n] = arr.T
    out = np.empty((4, lanes.LANES))
    c = FlockConfig()
    lanes.chunk_fitness(
        lane[0], lane[1], lane[2], lane[3], n, members, c.w, c.d0, c.lam, c.theta,
        np.empty((3, n_birds, lanes.LANES)), np.empty((13, lanes.LANES)), out,
    )  # fmt: skip
    return out[:, :n]


@pytest.mark.parametrize("n_birds", [7, 15])
def test_packed_passes_give_every_lane_the_bits_it_gets_alone(n_birds):
    """In a chunk where few lanes need the clear-view or the wash pass of a pair, those
    lanes are packed and scored together; a chunk of one lane never packs. Both must
    give the same bits, lane by lane (what keeps the planners' games replayable)."""
    rng = np.random.default_rng(n_birds)
    pos0, vel0 = vf.ideal_v(n_birds, heading=0.4, speed=0.8)
    n = lanes.LANES
    pos = pos0 + rng.normal(0.0, 0.02, (n, n_birds, 2))
    vel = vel0 + rng.normal(0.0, 0.01, (n, n_birds, 2))
    wild = rng.choice(n, 9, replace=False)  # few lanes far from the V: sparse passes
    pos[wild] += rng.normal(0.0, 1.5, (wild.size, n_birds, 2))
    vel[wild] += rng.normal(0.0, 0.2, (wild.size, n_birds, 2))
    members = np.flatnonzero(np.arange(n_birds) != 2).astype(np.int64)
    together = _chunk(pos, vel, members)
    alone = np.concatenate([_chunk(pos[k : k + 1], vel[k : k + 1], members) for k in range(n)], 1)
    np.testing.assert_array_equal(together, alone)
    assert np.ptp(together[0, wild]) > 0.1 and np.ptp(together[0]) > 0.1


def test_shared_mask_is_exact_and_mixed_masks_fall_back():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 6, (130, 7, 2))
    vel = rng.uniform(0.25, 0.75, (130, 7, 2))
    shared = np.ones((130, 7), dtype=bool)
    shared[:, [1, 4]] = False
    got = fitness_unchecked(pos, vel, shared)
    smaller = fitness_unchecked(
        np.ascontiguousarray(pos[:, shared[0]]),
        np.ascontiguousarray(vel[:, shared[0]]),
        np.ones((130, 5), dtype=bool),
    )
    np.testing.assert_array_equal(got, smaller)  # removed birds ignored exactly
    mixed = rng.random((130, 7)) < 0.7
    mixed[:, :2] = True
    np.testing.assert_array_equal(
        fitness_unchecked(pos, vel, mixed), _scalar(pos, vel, mixed, FlockConfig())
    )


def test_zero_speed_lane_is_infinite_and_leaves_the_others_alone():
    rng = np.random.default_rng(4)
    pos = rng.uniform(0, 6, (70, 7, 2))
    vel = rng.uniform(0.25, 0.75, (70, 7, 2))
    vel[5, 3] = 0.0
    alive = np.ones((70, 7), dtype=bool)
    out = fitness_unchecked(pos, vel, alive)
    assert out[5, 0] == math.inf and np.isnan(out[5, 1:]).all()
    keep = np.arange(70) != 5
    np.testing.assert_allclose(
        out[keep],
        _scalar(pos[keep], vel[keep], alive[keep], FlockConfig()),
        rtol=1e-12,
        atol=1e-13,
    )


@pytest.mark.parametrize("theta", [math.pi / 12, math.pi / 6, math.pi / 4, 1.4])
def test_every_cone_angle(theta):
    rng = np.random.default_rng(5)
    c = FlockConfig(theta=theta)
    pos = rng.normal(0, 1.5, (100, 7, 2))
    vel = rng.normal(0.5, 0.3, (100, 7, 2))
    alive = np.ones((100, 7), dtype=bool)
    out = np.empty((100, 4))
    _fitness_kernel(pos, vel, alive, c.w, c.d0, c.lam, c.theta, out)
    np.testing.assert_allclose(out, _scalar(pos, vel, alive, c), rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("n_alive", [0, 1, 2])
def test_flocks_of_fewer_than_three_birds(n_alive):
    rng = np.random.default_rng(6)
    pos = rng.uniform(0, 4, (80, 7, 2))
    vel = rng.uniform(0.25, 0.75, (80, 7, 2))
    alive = np.zeros((80, 7), dtype=bool)
    alive[:, 3 : 3 + n_alive] = True
    np.testing.assert_allclose(
        fitness_unchecked(pos, vel, alive),
        _scalar(pos, vel, alive, FlockConfig()),
        rtol=1e-12,
        atol=1e-13,
    )


def test_lane_wash_is_the_twin_of_the_scalar_wash_term():
    """The lane kernel's vectorised wash equals :func:`vformation_env.wash.wash` pair
    by pair, across the upwash bump, the downwash trough and their edges (two-bird
    flocks: ``UB = 2 - min(up_01, 1) - min(up_10, 1)``)."""
    c = FlockConfig()
    lat_up, lat_down = 2.0 * c.w - c.lam, c.w - c.lam
    ahead = np.concatenate([np.linspace(-1.0, 6.0, 71), [0.0, c.d0, 1e-300]])
    lat = np.concatenate(
        [np.linspace(0.0, 6.0, 61), [lat_down, np.nextafter(lat_down, 0.0), lat_up]]
    )
    # z = 8 sqrt(2) (lat - lat_down) at the erf saturation edge, +-6
    lat = np.concatenate([lat, lat_down + np.array([6.0, -6.0]) / (8.0 * math.sqrt(2.0))])
    lat = lat[lat >= 0.0]
    a, b = (x.ravel() for x in np.meshgrid(ahead, lat))
    n = a.size
    rng = np.random.default_rng(7)
    turn = rng.uniform(-0.6, 0.6, n)  # bird 1's heading: cos(v_0, v_1) != 1
    pos = np.zeros((n, 2, 2))
    pos[:, 1, 0], pos[:, 1, 1] = a, b
    vel = np.zeros((n, 2, 2))
    vel[:, 0, 0] = 0.7
    vel[:, 1, 0], vel[:, 1, 1] = 0.7 * np.cos(turn), 0.7 * np.sin(turn)
    alive = np.ones((n, 2), dtype=bool)
    got = fitness_unchecked(pos, vel, alive)[:, 3]  # the lane kernel (one shared mask)

    u = vel / np.hypot(vel[..., 0], vel[..., 1])[..., None]
    want = np.empty(n)
    for k in range(n):
        um = 0.0
        for i, j in ((0, 1), (1, 0)):
            rx, ry = pos[k, j] - pos[k, i]
            ah = u[k, i, 0] * rx + u[k, i, 1] * ry + 0.0
            lt = abs(u[k, i, 0] * ry - u[k, i, 1] * rx)
            cos_ij = u[k, i, 0] * u[k, j, 0] + u[k, i, 1] * u[k, j, 1]
            term = wash(ah, lt, cos_ij, lat_up, lat_down, c.d0) if ah >= 0.0 else 0.0
            um += min(term, 1.0)
        want[k] = 2.0 - um
    np.testing.assert_allclose(got, want, rtol=0.0, atol=2e-15)
    assert np.ptp(want) > 1.0  # the grid spans the bump and the trough
