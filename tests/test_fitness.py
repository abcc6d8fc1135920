"""The fitness J: ideal V, invariances, hand-worked terms, kernel vs NumPy oracle, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vformation_env as vf
from tests.fitness_oracle import oracle_fitness

LAM = 0.5 - math.pi / 8
UP_LAT = 2.0 - LAM  # 2w - lambda


def _rotate(a: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return a @ np.array([[c, s], [-s, c]])


def _close(a, b, rtol=1e-9, atol=1e-12):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=atol)


# ----------------------------------------------------------------------------- ideal V
@pytest.mark.parametrize("n_birds", range(3, 16))
@pytest.mark.parametrize("heading", [0.0, 0.7, math.pi / 2, 2.9, -2.2, math.pi])
@pytest.mark.parametrize("speed", [0.5, 1.0, 3.7])
def test_ideal_v_is_a_v(n_birds, heading, speed):
    pos, vel = vf.ideal_v(n_birds, heading, speed, origin=(12.5, -3.0))
    terms = vf.fitness(pos, vel)
    assert terms.J < 1e-12
    assert terms.vm == 0.0
    assert terms.cv == 0.0
    assert abs(terms.ub - 1.0) < 1e-12


def test_ideal_v_numbering_and_geometry():
    pos, vel = vf.ideal_v(7, heading=0.0, speed=1.0)
    assert vf.leader_index(7) == 3  # bird 4
    np.testing.assert_allclose(pos[3], [0.0, 0.0])
    # bird 1 (left tip, index 0) is 3 places behind, on the left (+y for heading 0)
    np.testing.assert_allclose(pos[0], [-3.0, 3 * UP_LAT])
    np.testing.assert_allclose(pos[6], [-3.0, -3 * UP_LAT])
    np.testing.assert_allclose(vel, np.tile([1.0, 0.0], (7, 1)))
    assert vf.leader_index(2) == 0 and vf.leader_index(8) == 3


def test_sample_ideal_v_is_reproducible_and_a_v():
    a = vf.sample_ideal_v(7, 123)
    b = vf.sample_ideal_v(7, np.random.default_rng(123))
    np.testing.assert_array_equal(a[0], b[0])
    speeds = []
    for seed in range(20):
        pos, vel = vf.sample_ideal_v(7, seed)
        assert vf.fitness(pos, vel).J < 1e-12
        speeds.append(np.linalg.norm(vel[0]))
    assert 0.5 <= min(speeds) and max(speeds) <= 1.0


def test_random_flock_respects_ranges_and_spacing():
    for seed in range(20):
        pos, vel = vf.random_flock(7, seed)
        assert np.all((pos >= 0) & (pos <= 3))
        assert np.all((vel >= 0.25) & (vel <= 0.75))
        d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(7) * 10
        assert d.min() >= 1.0
    np.testing.assert_array_equal(vf.random_flock(7, 5)[0], vf.random_flock(7, 5)[0])
    with pytest.raises(ValueError, match="pos_range"):
        vf.random_flock(40, 0, max_tries=2000)


# ------------------------------------------------------------------------- invariances
finite = st.floats(-20, 20, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_birds=st.integers(2, 9),
    angle=st.floats(-math.pi, math.pi),
    shift=st.tuples(finite, finite),
    spread=st.sampled_from([0.5, 2.0, 5.0]),
)
def test_rotation_translation_invariance(seed, n_birds, angle, shift, spread):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, spread, (n_birds, 2))
    vel = rng.uniform(-1, 1, (n_birds, 2))
    vel[np.linalg.norm(vel, axis=1) < 1e-3] = 0.5
    base = vf.fitness(pos, vel)
    moved = vf.fitness(_rotate(pos, angle) + np.asarray(shift), _rotate(vel, angle))
    for a, b in zip(base, moved, strict=True):
        # geometry is recomputed in rotated coordinates: allow rounding at that level
        _close(a, b, rtol=1e-7, atol=1e-7)


# ------------------------------------------------------------------ hand-worked terms
def test_bird_right_in_front_blocks_whole_cone():
    # 1 ahead on the line of flight: its wings span [45, 135] degrees, covering the cone
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    vel = np.array([[1.0, 0.0], [1.0, 0.0]])
    t = vf.fitness(pos, vel)
    assert t.cv == pytest.approx(2.0, abs=1e-15)  # bird 0 fully blocked; bird 1 sees clear
    assert t.vm == 0.0


def test_abreast_bird_within_wing_blocks_whole_cone():
    # j exactly abreast (ahead = 0, including a signed -0.0) and closer than w
    for vel0 in ([-1.0, 0.0], [1.0, 0.0]):
        pos = np.array([[0.0, 0.0], [0.0, -0.5]])
        vel = np.array([vel0, vel0])
        t = vf.fitness(pos, vel)
        assert t.cv == pytest.approx(4.0, abs=1e-15)  # both block each other fully


def test_bird_abreast_outside_wing_does_not_block():
    pos = np.array([[0.0, 0.0], [0.0, 3.0]])
    vel = np.array([[1.0, 0.0], [1.0, 0.0]])
    assert vf.fitness(pos, vel).cv == 0.0


def test_partial_block_matches_angles():
    # j ahead by 2 and at lateral 1.5: blocked interval [atan(2/2.5), atan(2/0.5)] clipped
    pos = np.array([[0.0, 0.0], [2.0, 1.5]])
    vel = np.array([[1.0, 0.0], [1.0, 0.0]])
    lo = max(math.atan(2 / 2.5), math.pi / 3)
    hi = min(math.atan2(2, 0.5), 2 * math.pi / 3)
    assert vf.fitness(pos, vel).cv == pytest.approx((hi - lo) / (math.pi / 6), rel=1e-12)


def test_follower_at_upwash_optimum_gets_full_benefit():
    # follower 1 behind the leader, at lateral 2w - lambda: um = 1, leader um = 0
    pos = np.array([[0.0, 0.0], [-1.0, UP_LAT]])
    vel = np.array([[0.8, 0.0], [0.8, 0.0]])
    t = vf.fitness(pos, vel)
    assert t.ub == pytest.approx(1.0, abs=1e-15)  # (1 - 0) + (1 - 1)
    assert t.J == pytest.approx(0.0, abs=1e-15)


def test_upwash_partial_and_cosine_factor():
    # follower at (ahead 1.5, lat 2w - lambda), heading rotated by 0.4 rad from the leader
    pos = np.array([[0.0, 0.0], [-1.5, UP_LAT]])
    vel = np.array([[1.0, 0.0], [math.cos(0.4), math.sin(0.4)]])
    t = vf.fitness(pos, vel)
    _, _, _, ub = oracle_fitness(pos, vel)
    assert t.ub == pytest.approx(ub, rel=1e-12)
    # the follower's own upwash from the leader uses ITS heading: compute it by hand
    u = vel[1]
    r = pos[0] - pos[1]
    ahead, lat = u @ r, abs(-u[1] * r[0] + u[0] * r[1])
    up = (
        math.cos(0.4)
        * math.erf(8 * math.sqrt(2) * (lat - (1 - LAM)))
        * math.exp(-0.5 * (5 * (lat - UP_LAT) ** 2 + 5 * (ahead - 1) ** 2))
    )
    assert t.ub == pytest.approx(2 - up, rel=1e-12)


def test_downwash_right_behind_is_negative():
    pos = np.array([[0.0, 0.0], [-0.8, 0.0]])  # follower straight behind
    vel = np.array([[1.0, 0.0], [1.0, 0.0]])
    t = vf.fitness(pos, vel)
    down = math.erf(8 * math.sqrt(2) * (0 - (1 - LAM))) * math.exp(-0.5 * (0.8**2 / 0.7))
    assert down < 0
    assert t.ub == pytest.approx(1 + 1 - down, rel=1e-12)


def test_equal_velocities_vm_zero_and_opposite_vm():
    pos = np.array([[0.0, 0.0], [5.0, 5.0], [-4.0, 7.0]])
    assert vf.fitness(pos, np.tile([0.3, -0.4], (3, 1))).vm == 0.0
    vel = np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    # pairs (0,1) and (1,2): (2 / 2)^2 each, pair (0,2): 0
    assert vf.fitness(pos, vel).vm == pytest.approx(2.0)


# ------------------------------------------------------------ kernel vs NumPy oracle
def _states(rng: np.random.Generator, n: int, n_birds: int, kind: str):
    if kind == "uniform":
        pos = rng.uniform(0, 6, (n, n_birds, 2))
        vel = rng.uniform(-1, 1, (n, n_birds, 2))
    elif kind == "clustered":
        pos = rng.normal(0, 0.7, (n, n_birds, 2))
        vel = rng.normal(0, 0.5, (n, n_birds, 2)) + np.array([0.6, 0.2])
    elif kind == "near_v":
        pos0, vel0 = vf.ideal_v(n_birds, heading=rng.uniform(0, 6.3), speed=0.8)
        pos = pos0 + rng.normal(0, 0.3, (n, n_birds, 2))
        vel = vel0 + rng.normal(0, 0.1, (n, n_birds, 2))
    elif kind == "axis_aligned":
        # integer grid positions, velocities along the axes with components exactly 0,
        # so birds sit exactly abreast / exactly in line and ahead can be +-0.0
        pos = rng.integers(-3, 4, (n, n_birds, 2)).astype(float) * np.array([1.0, 0.5])
        dirs = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        vel = dirs[rng.integers(0, 4, (n, n_birds))] * rng.choice([0.5, 1.0], (n, n_birds, 1))
    else:
        raise AssertionError(kind)
    small = np.linalg.norm(vel, axis=-1) < 1e-3
    vel[small] = [0.5, 0.0]
    return pos, vel


_KINDS = ["uniform", "clustered", "near_v", "axis_aligned"]


@pytest.mark.parametrize("kind", _KINDS)
@pytest.mark.parametrize("n_birds", [2, 3, 7, 15])
def test_kernel_matches_numpy_oracle(kind, n_birds):
    # a seed fixed by the case (str hashes are salted per process: not reproducible)
    rng = np.random.default_rng([_KINDS.index(kind), n_birds])
    pos, vel = _states(rng, 1500, n_birds, kind)
    got = vf.fitness(pos, vel)
    want = oracle_fitness(pos, vel)
    for name, a, b in zip(("J", "vm", "cv", "ub"), got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-13, err_msg=name)


def test_kernel_matches_oracle_with_masks():
    rng = np.random.default_rng(7)
    pos, vel = _states(rng, 2000, 7, "clustered")
    alive = rng.random((2000, 7)) < 0.7
    got = vf.fitness(pos, vel, alive)
    want = oracle_fitness(pos, vel, alive)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-13)


def test_masked_birds_are_ignored_exactly():
    rng = np.random.default_rng(3)
    for _ in range(50):
        pos, vel = _states(rng, 1, 7, "near_v")
        pos, vel = pos[0], vel[0]
        removed = rng.choice(7, size=2, replace=False)
        alive = np.ones(7, bool)
        alive[removed] = False
        # garbage in removed birds (even zero speed) must not matter
        pos2, vel2 = pos.copy(), vel.copy()
        pos2[removed] = rng.uniform(-1, 1, (2, 2))
        vel2[removed] = 0.0
        masked = vf.fitness(pos2, vel2, alive)
        smaller = vf.fitness(pos[alive], vel[alive])
        for a, b in zip(masked, smaller, strict=True):
            assert float(a) == float(b)


def test_batch_shapes_and_broadcast_mask():
    pos, vel = vf.ideal_v(5)
    pos = np.broadcast_to(pos, (3, 4, 5, 2))
    vel = np.broadcast_to(vel, (3, 4, 5, 2))
    t = vf.fitness(pos, vel, np.array([True, True, False, True, True]))
    assert t.J.shape == (3, 4) and t.ub.shape == (3, 4)
    single = vf.fitness(*vf.ideal_v(5))
    assert single.J.shape == ()


def test_removing_a_bird_leaves_j_about_one():
    # docs/model.md, the PSO encoding: "do nothing" scores J ~ 1 after a removal: two
    # birds lose their upwash (or, for the leader, birds 3 and 5 become two leaders),
    # so UB = 2
    pos, vel = vf.ideal_v(7)
    for removed in (1, 2, 3):
        alive = np.ones(7, bool)
        alive[removed] = False
        t = vf.fitness(pos, vel, alive)
        assert t.cv == 0.0 and t.vm == 0.0
        assert t.J == pytest.approx(1.0, abs=1e-3)
    alive = np.ones(7, bool)
    alive[0] = False  # a tip: still a V
    assert vf.fitness(pos, vel, alive).J < 1e-12


# ------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("pos", "vel", "alive", "match"),
    [
        (np.zeros((7, 3)), np.ones((7, 3)), None, r"pos must have shape \(\.\.\., B, 2\)"),
        (np.zeros((7, 2)), np.ones((6, 2)), None, "vel must have the same shape"),
        (np.zeros((1, 2)), np.ones((1, 2)), None, "B >= 2"),
        (np.full((3, 2), np.nan), np.ones((3, 2)), None, "pos contains NaN"),
        (np.zeros((3, 2)), np.full((3, 2), np.inf), None, "vel contains NaN"),
        (np.arange(6.0).reshape(3, 2), np.ones((3, 2)), np.ones(4, bool), "alive must have shape"),
        (np.arange(6.0).reshape(3, 2), np.ones((3, 2)), np.ones(3), "boolean mask"),
        (np.arange(6.0).reshape(3, 2), np.array([[1, 0], [0, 0], [1, 1.0]]), None, "zero speed"),
        ([["a", "b"], ["c", "d"]], np.ones((2, 2)), None, "real-valued"),
    ],
)
def test_bad_input_raises_clear_value_error(pos, vel, alive, match):
    with pytest.raises(ValueError, match=match):
        vf.fitness(pos, vel, alive)


def test_zero_speed_of_removed_bird_is_fine():
    # a removed bird takes no part: its zero speed is no error, and J is that of the
    # two birds left (whatever the removed bird's position and velocity)
    pos = np.arange(6.0).reshape(3, 2) * 3
    vel = np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    got = vf.fitness(pos, vel, np.array([True, False, True]))
    want = vf.fitness(pos[[0, 2]], vel[[0, 2]])
    oracle = oracle_fitness(pos[None, [0, 2]], vel[None, [0, 2]])
    for name, a, b, c in zip(("J", "vm", "cv", "ub"), got, want, oracle, strict=True):
        assert np.isfinite(a) and a == b, name
        np.testing.assert_allclose(a, c[0], rtol=1e-9, atol=1e-13, err_msg=name)
    assert got.J > 0.1  # not a V: the test does not pass by a zero everywhere
