"""Dynamics, control bound, collisions, config validation and FlockState."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vformation_env as vf
from vformation_env.collisions import state_collides
from vformation_env.dynamics import step_inplace


def test_step_is_the_papers_transition():
    pos = np.array([[0.0, 0.0], [3.0, 1.0]])
    vel = np.array([[1.0, 0.0], [0.0, 2.0]])
    acc = np.array([[0.5, 0.5], [0.0, -1.0]])
    disp = np.array([[0.0, 0.1], [-0.2, 0.0]])
    p1, v1 = vf.step(pos, vel, acc, disp)
    np.testing.assert_allclose(v1, vel + acc)
    np.testing.assert_allclose(p1, pos + vel + acc + disp)


def test_acceleration_beyond_bound_is_scaled_onto_it():
    vel = np.array([[2.0, 0.0], [0.0, 1.0]])
    acc = np.array([[0.0, 10.0], [0.3, 0.0]])
    clipped = vf.clip_acceleration(acc, vel, rho=0.5)
    np.testing.assert_allclose(clipped, [[0.0, 1.0], [0.3, 0.0]])  # 2nd is inside the bound
    _, v1 = vf.step(np.zeros((2, 2)), vel, acc, rho=0.5)
    np.testing.assert_allclose(v1, vel + clipped)


def test_speed_cap():
    _, v1 = vf.step(np.zeros((1, 2)), np.array([[1.0, 0.0]]), np.array([[1.0, 0.0]]), v_max=1.5)
    np.testing.assert_allclose(v1, [[1.5, 0.0]])


def test_compiled_step_matches_numpy_step():
    rng = np.random.default_rng(0)
    for v_max in (None, 0.9):
        pos = rng.normal(size=(7, 2))
        vel = rng.normal(size=(7, 2))
        acc = rng.normal(size=(7, 2)) * 2
        want_p, want_v = vf.step(pos, vel, acc, rho=0.7, v_max=v_max)
        p, v = pos.copy(), vel.copy()
        step_inplace(p, v, acc, 0.7, -1.0 if v_max is None else v_max)
        np.testing.assert_allclose(p, want_p, rtol=1e-14)
        np.testing.assert_allclose(v, want_v, rtol=1e-14)


def test_step_rejects_bad_actions():
    pos, vel = vf.ideal_v(3)
    with pytest.raises(ValueError, match="acc must have shape"):
        vf.step(pos, vel, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="disp contains NaN"):
        vf.step(pos, vel, None, np.full((3, 2), np.nan))
    with pytest.raises(ValueError, match="rho"):
        vf.step(pos, vel, np.zeros((3, 2)), rho=0.0)


def test_closest_approach_crossing_segments():
    # two birds crossing the same point at the same time: closest approach 0
    pos = np.array([[-1.0, 0.0], [0.0, -1.0]])
    nxt = np.array([[1.0, 0.0], [0.0, 1.0]])
    d = vf.closest_approach(pos, nxt)
    assert d[0, 1] == pytest.approx(0.0, abs=1e-15) and d[1, 0] == d[0, 1]
    # bird 2 stops at the crossing: |(-1 + 2s, 0) - (0, -1 + s)|^2 = 5 s^2 - 6 s + 2 is
    # least at s = 0.6, where the distance is sqrt(0.2) (neither endpoint: 1 and 1)
    nxt2 = np.array([[1.0, 0.0], [0.0, 0.0]])
    d2 = vf.closest_approach(pos, nxt2)
    assert d2[0, 1] == pytest.approx(math.sqrt(0.2), abs=1e-12)
    grid = np.linspace(0, 1, 100001)
    brute = np.min(np.hypot(-1 + 2 * grid, 1 - grid))
    assert d2[0, 1] == pytest.approx(brute, abs=1e-9)


def test_collision_rule_strict_and_already_close_pairs():
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    same = pos + 1.0  # move together at exactly distance 1: no collision (strict <)
    assert not vf.collision_pairs(pos, same).any()
    closer = np.array([[1.0, 1.0], [1.9, 1.0]])
    assert vf.collision_pairs(pos, closer)[0, 1]
    # a pair already at 0.5 may move apart or keep its distance, not come closer
    near = np.array([[0.0, 0.0], [0.5, 0.0]])
    assert not vf.collision_pairs(near, near + [[0, 0], [0.3, 0]]).any()
    assert not vf.collision_pairs(near, near + 0.2).any()
    assert vf.collision_pairs(near, near + [[0.1, 0], [0, 0]]).any()
    # removed birds never collide
    assert not vf.collision_pairs(pos, closer, np.array([True, False])).any()
    assert vf.count_collisions(pos, closer) == 1


def test_compiled_collision_matches_numpy():
    rng = np.random.default_rng(1)
    for _ in range(500):
        pos = rng.uniform(0, 3, (5, 2))
        nxt = pos + rng.normal(0, 0.7, (5, 2))
        alive = rng.random(5) < 0.8
        want = vf.collision_pairs(pos, nxt, alive, 1.0).any()
        assert state_collides(pos, nxt, alive, 1.0) == want


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("n_birds", 1, r"n_birds must be an integer in \[2, inf\]"),
        ("n_birds", 7.5, "n_birds"),
        ("w", 0.0, r"w must be a finite number in \(0.0, inf\]"),
        ("rho", -1.0, "rho"),
        ("phi", 0.0, "phi"),
        ("theta", math.pi, "theta"),
        ("lam", 2.0, "lam"),
        ("d_min", -0.1, "d_min"),
        ("v_max", 0.0, "v_max"),
        ("d0", float("nan"), "d0"),
    ],
)
def test_config_validation_names_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        vf.FlockConfig(**{field: value})


def test_config_defaults_are_the_papers():
    c = vf.FlockConfig()
    assert (c.n_birds, c.w, c.d0, c.phi, c.rho, c.d_min) == (7, 1.0, 1.0, 1e-3, 1.0, 1.0)
    assert c.lam == pytest.approx(0.5 - math.pi / 8)
    assert c.theta == pytest.approx(math.pi / 6)
    assert c.upwash_lateral == pytest.approx(1.8927, abs=1e-4)
    assert c.v_max is None
    assert c.replace(rho=0.5).rho == 0.5


def test_flock_state_step_remove_and_readonly():
    pos, vel = vf.ideal_v(7)
    s = vf.FlockState.from_arrays(pos, vel)
    with pytest.raises(ValueError):
        s.pos[0, 0] = 1.0
    s2 = s.remove([1])
    assert s2.alive.sum() == 6 and s.alive.all()
    acc = np.full((7, 2), 0.1)
    nxt, hits = s2.step(acc, None)
    assert hits == 0
    np.testing.assert_allclose(nxt.vel[1], vel[1])  # removed bird gets no acceleration
    np.testing.assert_allclose(nxt.vel[0], vel[0] + 0.1)
    assert s.as_array().shape == (7, 4)
    assert float(s.fitness().J) < 1e-12
    with pytest.raises(ValueError, match="birds must be indices"):
        s.remove([7])
