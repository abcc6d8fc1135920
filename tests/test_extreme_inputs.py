"""Extreme finite actions: every environment clips them onto the bounds without overflow.

Property-based (hypothesis): action entries drawn from the whole finite double range,
with weight on the edges (the largest double, ``1e154 .. 1e308`` where a squared norm
overflows, subnormals, signed zeros). After such a step the observation, the reward
and ``J`` are finite, each bird's acceleration is its request scaled onto
``rho ||v||`` when the request is longer (and the request itself otherwise), and each
displacement is at most ``M``. The reference norms are computed here in log space, so
that they do not overflow themselves.
"""

from __future__ import annotations

import math
import warnings
from functools import cache

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vformation_env as vf
from vformation_env.games import project_displacement
from vformation_env.registration import ENV_IDS

MAX = float(np.finfo(np.float64).max)
B = 7
SETTINGS = settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)

_EDGES = (
    MAX,
    float(np.nextafter(MAX, 0.0)),
    1e308,
    1e200,
    1.35e154,
    1.3e154,
    1e154,
    1.0,
    0.5,
    0.0,
    2.2250738585072014e-308,  # smallest normal
    1e-310,
    5e-324,  # smallest subnormal
)
_magnitude = st.one_of(
    st.sampled_from(_EDGES),
    st.floats(min_value=1e154, max_value=MAX),
    st.floats(min_value=0.0, max_value=1e-300),  # subnormals included
    st.floats(min_value=0.0, max_value=4.0),
)
component = st.builds(lambda m, neg: -m if neg else m, _magnitude, st.booleans())


def vectors(n: int) -> st.SearchStrategy[np.ndarray]:
    """Arrays of ``n`` extreme finite floats."""
    return st.lists(component, min_size=n, max_size=n).map(np.array)


def log_norm(x: float, y: float) -> float:
    """``log(hypot(x, y))`` without overflow (``-inf`` for a zero vector)."""
    m = max(abs(x), abs(y))
    if m == 0.0:
        return -math.inf
    return math.log(m) + 0.5 * math.log((x / m) ** 2 + (y / m) ** 2)


def assert_clipped(request: np.ndarray, unit: np.ndarray, vel_before, vel_after, alive, rho):
    """Each bird's acceleration ``vel_after - vel_before`` is ``unit_i * request_i`` (a
    ``(B, 2)`` request in units ``unit`` ``(B,)``) scaled onto ``rho ||v_i||``."""
    for i in range(vel_before.shape[0]):
        if not alive[i]:
            continue
        bound = rho * math.hypot(*vel_before[i])
        got = math.hypot(*(vel_after[i] - vel_before[i]))
        asked = log_norm(*request[i]) + math.log(unit[i])
        tol = 1e-9 * bound
        assert got <= bound + tol, (i, got, bound)
        if asked > math.log(bound) + 1e-9:
            assert got == pytest.approx(bound, rel=1e-9), (i, request[i], got, bound)
        elif asked < math.log(bound) - 1e-9:
            assert got == pytest.approx(math.exp(asked), rel=1e-9, abs=tol), (i, request[i])


def assert_finite_step(obs, reward, info) -> None:
    """Finite observation and reward; ``J`` finite, or ``inf`` for a bird braked to a
    dead stop (a full brake ``a = -v`` is a valid action: the game is then lost)."""
    arrays = [obs] if isinstance(obs, np.ndarray) else [obs["pos"], obs["vel"]]
    for a in arrays:
        assert np.all(np.isfinite(a)), "observation is not finite"
    assert np.all(np.isfinite(reward)), "reward is not finite"
    j_val = np.asarray(info["J"])
    assert not np.any(np.isnan(j_val)), "J is NaN"
    stalled = np.isinf(j_val)
    assert np.all(j_val[stalled] > 0)
    assert np.all(np.asarray(info["outcome"])[stalled] == "attacker")


def speed_up(env) -> np.ndarray:
    """An ordinary in-range action that accelerates every bird along its heading (so
    that the bound ``rho ||v||`` exceeds 1 at the next step)."""
    vel = env.unwrapped.flock_state.vel
    u = vel / np.linalg.norm(vel, axis=1, keepdims=True)
    if env.unwrapped.options.obs_mode == "relative":
        u = np.tile([1.0, 0.0], (B, 1))
    if env.unwrapped.options.action_mode == "raw":
        return u * 0.9 * np.linalg.norm(vel, axis=1, keepdims=True)
    return (0.9 * u).reshape(-1).astype(np.float32)


# --------------------------------------------------------------------- single-agent envs
CONTROLLER_CONFIGS = {
    "reach-full-normalized": ("reach", {}),
    "reach-relative-normalized": ("reach", {"obs_mode": "relative", "rho": 0.6}),
    "reach-full-raw": ("reach", {"action_mode": "raw"}),
    "reach-relative-raw": ("reach", {"obs_mode": "relative", "action_mode": "raw"}),
    "rbg-full-normalized": ("remove_birds", {"removed": (3,)}),
}


@cache
def controller_env(name: str) -> vf.ControllerEnv:
    game, config = CONTROLLER_CONFIGS[name]
    return vf.ControllerEnv(game, **config)


def controller_step_check(env, action: np.ndarray, seed: int) -> None:
    base = env.unwrapped
    env.reset(seed=seed)
    _, _, terminated, truncated, _ = env.step(speed_up(env))
    if terminated or truncated:
        return
    before = base.flock_state
    raw = base.options.action_mode == "raw"
    shaped = action.reshape(base.action_space.shape)
    obs, reward, terminated, truncated, info = env.step(shaped)
    after = base.flock_state
    assert_finite_step(obs, reward, info)
    rho = base.game_spec.flock.rho
    unit = np.ones(B) if raw else rho * np.linalg.norm(before.vel, axis=1)
    assert_clipped(action.reshape(B, 2), unit, before.vel, after.vel, before.alive, rho)


@pytest.mark.parametrize("name", sorted(CONTROLLER_CONFIGS))
@SETTINGS
@given(action=vectors(2 * B), seed=st.integers(0, 2**32 - 1))
def test_controller_env_clips_extreme_actions(name, action, seed):
    controller_step_check(controller_env(name), action, seed)


CHEAP_OPPONENTS = {
    "vformation/AMPCAttack-v0": {"opponent": "random"},  # a random attacker, not AMPC's
    "vformation/AttackAMPC-v0": {"opponent": "zero"},  # a zero controller, not AMPC
}


@cache
def registered_env(env_id: str) -> gym.Env:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make(env_id, disable_env_checker=True, **CHEAP_OPPONENTS.get(env_id, {}))


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
@SETTINGS
@given(action=vectors(2 * B), seed=st.integers(0, 2**32 - 1))
def test_registered_ids_clip_extreme_actions(env_id, action, seed):
    env = registered_env(env_id)
    base = env.unwrapped
    if isinstance(base, vf.ControllerEnv):
        controller_step_check(env, action, seed)
        return
    # the attacker's side (AttackAMPC-v0): extreme displacements against a controller
    env.reset(seed=seed)
    before = base.flock_state
    obs, reward, _, _, info = env.step(action.astype(np.float64))
    after = base.flock_state
    assert_finite_step(obs, reward, info)
    if base.game_spec.attack_channel == "spoof":
        # spoofing moves no bird: the offsets shown to the controller are the batch's
        applied = base._batch.disp[0].copy()
        assert np.array_equal(after.pos, before.pos + after.vel)
    else:
        applied = after.pos - before.pos - after.vel
    check_displacement(action.reshape(B, 2), base.game_spec, before, applied)


def check_displacement(request, spec, before, applied) -> None:
    """The displacement the step applied (``x' - x - v'``, or the spoofing offsets) is
    the projection of the normalized ``request`` onto the ``R`` birds with the largest
    requests (up to ties within rounding) and magnitude ``M``."""
    m_bound, r_max = spec.displacement_bound, spec.displaced_per_step
    size = np.hypot(applied[:, 0], applied[:, 1])
    tol = 1e-9 * (1.0 + np.max(np.abs(before.pos)))
    asked = np.array([log_norm(*request[i]) for i in range(B)]) + math.log(m_bound)
    asked[~before.alive] = -math.inf
    displaced = np.flatnonzero(size > tol)
    visible = np.count_nonzero(asked > math.log(10 * tol))
    assert min(r_max, visible) <= displaced.size <= r_max
    cut = np.sort(asked)[-r_max]  # the R-th largest request
    for i in displaced:
        assert asked[i] >= cut - 1e-9, (i, asked)
        want = m_bound if asked[i] > math.log(m_bound) else math.exp(asked[i])
        assert size[i] == pytest.approx(want, rel=1e-9, abs=tol), (i, request[i])


# --------------------------------------------------------------------- parallel env
@cache
def parallel(game: str, obs_mode: str) -> vf.VFormationParallelEnv:
    return vf.parallel_env(game, M=0.75, R=2, obs_mode=obs_mode)


@pytest.mark.parametrize(
    ("game", "obs_mode"),
    [("random_displacement", "full"), ("ampc_attack", "relative")],
)
@SETTINGS
@given(acc=vectors(2 * B), disp=vectors(2 * B), seed=st.integers(0, 2**32 - 1))
def test_parallel_env_clips_both_agents_extreme_actions(game, obs_mode, acc, disp, seed):
    par = parallel(game, obs_mode)
    par.reset(seed=seed)
    before = par.flock_state
    # in the relative mode both sides are read in the view's frame: norms are the same
    obs, rewards, _, _, infos = par.step({"controller": acc, "attacker": disp})
    after = par.flock_state
    for agent in ("controller", "attacker"):
        assert_finite_step(obs[agent], rewards[agent], infos[agent])
    rho = par.game_spec.flock.rho
    unit = rho * np.linalg.norm(before.vel, axis=1)
    assert_clipped(acc.reshape(B, 2), unit, before.vel, after.vel, before.alive, rho)
    check_displacement(
        disp.reshape(B, 2), par.game_spec, before, after.pos - before.pos - after.vel
    )


# --------------------------------------------------------------------- vector env
@cache
def vector_env(game: str) -> vf.FlockVectorEnv:
    return vf.FlockVectorEnv(3, game, parallel=False, action_mode="raw", obs_mode="full")


@pytest.mark.parametrize("game", ["reach", "random_displacement"])
@SETTINGS
@given(action=vectors(3 * 2 * B), seed=st.integers(0, 2**32 - 1))
def test_vector_env_clips_extreme_actions(game, action, seed):
    envs = vector_env(game)
    envs.reset(seed=seed)
    before = envs._batch.vel.copy()
    alive = envs._batch.alive.copy()
    obs, reward, _, _, info = envs.step(action.reshape(3, B, 2))
    assert_finite_step(obs, reward, info)
    after = obs["vel"]
    for k in range(3):
        request = action.reshape(3, B, 2)[k]
        assert_clipped(request, np.ones(B), before[k], after[k], alive[k], 1.0)


def test_vector_env_on_threads_clips_the_largest_double():
    # parallel=True: the threaded step
    envs = gym.make_vec("vformation/Reach-v0", num_envs=4, obs_mode="full")
    envs.reset(seed=0)
    envs.step(np.full((4, 2 * B), 0.9, np.float32))
    before = envs.unwrapped._batch.vel.copy()
    obs, reward, _, _, info = envs.step(np.full((4, 2 * B), MAX))
    assert_finite_step(obs, reward, info)
    dv = np.linalg.norm(obs["vel"] - before, axis=-1)
    np.testing.assert_allclose(dv, np.linalg.norm(before, axis=-1), rtol=1e-9)


# --------------------------------------------------------------------- the cases
def test_huge_raw_acceleration_is_clipped_not_zeroed():
    # 1.4e154 ** 2 overflows: the old step read the norm as inf and applied 0
    env = vf.ControllerEnv("reach", action_mode="raw", obs_mode="full")
    obs, _ = env.reset(seed=0)
    action = np.zeros((B, 2))
    action[0] = [1.4e154, 0.0]
    after, *_ = env.step(action)
    assert after["vel"][0, 0] - obs["vel"][0, 0] == pytest.approx(np.hypot(*obs["vel"][0]))
    np.testing.assert_array_equal(after["vel"][1:], obs["vel"][1:])


def test_largest_double_after_an_ordinary_step_is_no_nan():
    # the bound exceeds 1 after a speed-up, so max * bound overflowed to inf and the
    # clip made it inf * 0 = NaN: scored as an attacker win
    env = vf.ControllerEnv("reach", obs_mode="full")
    env.reset(seed=0)
    env.step(speed_up(env))
    before = env.flock_state
    obs, reward, terminated, _, info = env.step(np.full(2 * B, MAX))
    assert_finite_step(obs, reward, info)
    assert info["outcome"] == "running" and not terminated
    dv = np.linalg.norm(obs["vel"] - before.vel, axis=1)
    np.testing.assert_allclose(dv, np.linalg.norm(before.vel, axis=1), rtol=1e-12)


def test_huge_displacements_keep_their_order():
    # two requests beyond the largest double's norm: the longer one is displaced
    par = vf.parallel_env("rdg", action_mode="raw", obs_mode="full", M=0.5, R=1)
    par.reset(seed=1)
    before = par.flock_state
    disp = np.zeros((B, 2))
    disp[2] = [MAX, MAX / 2]
    disp[5] = [MAX, MAX]
    par.step({"controller": np.zeros((B, 2)), "attacker": disp})
    applied = par.flock_state.pos - before.pos - par.flock_state.vel
    size = np.hypot(applied[:, 0], applied[:, 1])
    assert size[5] == pytest.approx(0.5) and np.all(np.delete(size, 5) < 1e-12)
    np.testing.assert_allclose(applied[5], [0.5 / np.sqrt(2)] * 2)


# --------------------------------------------------------------------- the model functions
@SETTINGS
@given(acc=vectors(2 * B), disp=vectors(2 * B), seed=st.integers(0, 2**32 - 1))
def test_model_step_and_projection_clip_extreme_values(acc, disp, seed):
    # the public NumPy model functions (the projection is the engine's compiled rule)
    rng = np.random.default_rng(seed)
    pos, vel = rng.uniform(-5, 5, (B, 2)), rng.uniform(-1, 1, (B, 2))
    acc, disp = acc.reshape(B, 2), disp.reshape(B, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning either
        pos2, vel2 = vf.step(pos, vel, acc, rho=0.8)
        projected = project_displacement(disp, np.ones(B, bool), 2, 0.6)
    assert np.all(np.isfinite(pos2)) and np.all(np.isfinite(projected))
    assert_clipped(acc, np.ones(B), vel, vel2, np.ones(B, bool), 0.8)
    size = np.hypot(projected[:, 0], projected[:, 1])
    assert np.count_nonzero(size) <= 2 and np.all(size <= 0.6 * (1 + 1e-12))
