"""The learning defaults of every id: a bounded float32 Box observation, float32 actions
in [-1, 1], rewards with episode returns of order one, ``max_episode_steps`` in the
spec; PPO's ``MlpPolicy`` learns on ``gymnasium.make(id)`` as it is."""

from __future__ import annotations

import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vformation_env
from agents.sb3 import LEARNING_VIEW, SB3Player
from agents.simple import NoAttacker, ZeroController
from vformation_env.engine import EnvOptions
from vformation_env.engine.options import LOG_J_EPS, LOG_J_SCALE, REWARD_MODES, j_reward
from vformation_env.games import make_game_spec
from vformation_env.gym_envs import AttackerEnv, ControllerEnv
from vformation_env.registration import ENV_IDS, MAX_EPISODE_STEPS

#: Cheaper AMPC opponents for the AMPC-backed ids (the defaults plan ~0.5 s per step).
CHEAP = {
    "vformation/AMPCAttack-v0": {"opponent_options": {"preset": "paper", "beta": 2, "h_max": 1}},
    "vformation/AttackAMPC-v0": {"fast": True},
}
#: Opponents that do nothing, for PPO's rollouts (where a planner costs seconds).
IDLE = {
    "vformation/AMPCAttack-v0": {"opponent": NoAttacker()},
    "vformation/AttackAMPC-v0": {"opponent": ZeroController(make_game_spec("ampc_attack"))},
}
#: The ids whose opponent is cheap by default (random returns over many episodes).
PLAIN_IDS = ["vformation/Reach-v0", "vformation/RemoveBirds-v0", "vformation/RandomDisplacement-v0"]


def _make(env_id: str, opponents: dict = CHEAP, **kwargs) -> gym.Env:
    return gym.make(env_id, **{**opponents.get(env_id, {}), **kwargs})


def _log_part(j_before: float, j_after: float) -> float:
    """The documented ``"log_j"`` reward without the bonus, by hand."""
    return (math.log(j_before + 1e-4) - math.log(j_after + 1e-4)) / math.log(1e4)


def _random_returns(env: gym.Env, episodes: int) -> np.ndarray:
    env.action_space.seed(0)
    returns = []
    for ep in range(episodes):
        env.reset(seed=ep)
        total, done = 0.0, False
        while not done:
            _, r, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(r)
            done = terminated or truncated
        returns.append(total)
    return np.array(returns)


# ------------------------------------------------------------------ the defaults
def test_options_defaults_are_the_learning_view():
    options = EnvOptions()
    assert (options.obs_mode, options.action_mode) == (
        LEARNING_VIEW["obs_mode"],
        LEARNING_VIEW["action_mode"],
    )
    assert options.reward == "log_j" and options.outcome_bonus == 1.0
    assert REWARD_MODES == ("log_j", "j")
    assert LOG_J_EPS == 1e-4 and LOG_J_SCALE == pytest.approx(1.0 / math.log(1e4))
    for bad in ("J", "log", None, 1):
        with pytest.raises(ValueError, match="reward must be one of"):
            EnvOptions(reward=bad)
    with pytest.raises(ValueError, match="reward must be one of"):
        gym.make("vformation/Reach-v0", reward="raw")


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_default_spaces_are_bounded_float32_boxes(env_id):
    env = _make(env_id)
    space = env.observation_space
    assert isinstance(space, gym.spaces.Box) and space.dtype == np.float32
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    assert space.shape == (5 * 7 + 4,)
    action = env.action_space
    assert isinstance(action, gym.spaces.Box) and action.dtype == np.float32
    assert np.all(action.low == -1.0) and np.all(action.high == 1.0)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and space.contains(obs)
    obs, reward, *_ = env.step(action.sample())
    assert space.contains(obs) and isinstance(reward, float)
    assert env.spec.max_episode_steps == MAX_EPISODE_STEPS[env_id] == 40
    # the full observation dict stays available
    full = _make(env_id, obs_mode="full")
    assert isinstance(full.observation_space, gym.spaces.Dict)
    assert full.observation_space.contains(full.reset(seed=0)[0])


def test_attackers_removal_scores_are_float32_in_the_unit_box():
    spec = make_game_spec("remove_birds", removed=None)
    env = AttackerEnv(spec, ZeroController(spec))
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (7,), dtype=np.float32)
    assert env.observation_space.dtype == np.float32


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env_passes_on_the_defaults(env_id):
    env = _make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning of the checker is a failure
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_ppo_mlp_policy_learns_on_the_default_env(env_id):
    sb3 = pytest.importorskip("stable_baselines3")
    env = _make(env_id, IDLE)
    model = sb3.PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(32)
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))


# ------------------------------------------------------------------ the reward
def test_log_j_reward_of_a_step_is_the_documented_formula():
    env = ControllerEnv("reach", m=10)
    _, info = env.reset(seed=3)
    j0 = info["J"]
    _, reward, terminated, truncated, info = env.step(np.zeros(14, dtype=np.float32))
    assert not (terminated or truncated)
    assert reward == pytest.approx(_log_part(j0, info["J"]), rel=1e-12, abs=1e-15)
    # the raw mode: the same game, the decrease of J
    raw = ControllerEnv("reach", m=10, reward="j")
    raw.reset(seed=3)
    _, r_raw, *_ = raw.step(np.zeros(14, dtype=np.float32))
    assert r_raw == pytest.approx(j0 - info["J"], rel=1e-12)
    assert j_reward("log_j", np.array([j0]), np.array([info["J"]]))[0] == reward


def test_log_j_return_telescopes_and_keeps_the_bonus():
    env = ControllerEnv("reach", m=8, outcome_bonus=0.5)
    _, info = env.reset(seed=1)
    j_start, total, done = info["J"], 0.0, False
    while not done:
        _, r, terminated, truncated, info = env.step(np.zeros(14, dtype=np.float32))
        total += r
        done = terminated or truncated
    assert truncated and info["outcome"] == "attacker"
    assert total == pytest.approx(_log_part(j_start, info["J"]) - 0.5, abs=1e-9)


def test_a_win_is_rewarded_with_the_bonus():
    # removing the wing tip (bird 7) of an ideal V leaves a V: the first step wins
    env = ControllerEnv("remove_birds", removed=[7])
    _, info = env.reset(seed=0)
    assert info["J"] < 1e-3
    _, reward, terminated, truncated, info = env.step(np.zeros(14, dtype=np.float32))
    assert (terminated, truncated, info["outcome"]) == (True, False, "controller")
    assert reward == 1.0


def test_the_attackers_removal_step_follows_the_same_rule():
    spec = make_game_spec("remove_birds", removed=None)
    for mode in REWARD_MODES:
        env = AttackerEnv(spec, ZeroController(spec), reward=mode)
        _, info = env.reset(seed=2)
        j0 = info["J"]
        scores = -np.ones(7, dtype=np.float32)
        scores[3] = 1.0  # remove bird 4
        _, reward, terminated, _, info = env.step(scores)
        assert info["t"] == 0 and not terminated
        own = _log_part(j0, info["J"]) if mode == "log_j" else j0 - info["J"]
        assert reward == pytest.approx(-own, rel=1e-12, abs=1e-15)


def test_the_vector_env_and_the_parallel_env_get_the_engines_reward():
    action = np.zeros(14, dtype=np.float32)
    vec = vformation_env.FlockVectorEnv(3, "reach", m=6, parallel=False)
    _, info = vec.reset(seed=0)
    _, r_vec, _, _, info_after = vec.step(np.zeros((3, 14), dtype=np.float32))
    for k in range(3):
        assert r_vec[k] == pytest.approx(_log_part(info["J"][k], info_after["J"][k]), abs=1e-12)
    par = vformation_env.parallel_env("random_displacement", M=0.5)
    _, infos = par.reset(seed=0)
    _, rewards, _, _, infos_after = par.step({"controller": action, "attacker": action})
    own = _log_part(infos["controller"]["J"], infos_after["controller"]["J"])
    assert rewards["controller"] == pytest.approx(own, abs=1e-12)
    assert rewards["attacker"] == -rewards["controller"]


@pytest.mark.parametrize("env_id", PLAIN_IDS)
def test_random_returns_are_of_order_one(env_id):
    returns = _random_returns(gym.make(env_id), 10)
    assert np.all(np.abs(returns) < 5.0), returns
    # the raw decrease of J fails the same bound by far
    raw = _random_returns(gym.make(env_id, reward="j"), 10)
    assert np.max(np.abs(raw)) > 50.0, raw


@pytest.mark.parametrize("env_id", ["vformation/AMPCAttack-v0", "vformation/AttackAMPC-v0"])
def test_random_returns_against_cheap_opponents_are_of_order_one(env_id):
    returns = _random_returns(_make(env_id), 2)
    assert np.all(np.abs(returns) < 5.0), returns


# ------------------------------------------------------------------ episode length
@pytest.mark.parametrize("env_id", PLAIN_IDS)
def test_time_limit_never_cuts_a_game_short(env_id):
    env = gym.make(env_id)
    limit = env.spec.max_episode_steps
    env.action_space.seed(1)
    for ep in range(3):
        env.reset(seed=ep)
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            steps += 1
            done = terminated or truncated
        # the game ended itself, with the flags it set: a truncation is a spent budget
        assert info["outcome"] != "running"
        assert steps == info["t"] <= limit
        assert not (terminated and truncated)
        assert not truncated or info["t"] == limit == env.unwrapped.game_spec.max_steps


def test_time_limit_keeps_a_win_terminated():
    env = gym.make("vformation/RemoveBirds-v0", removed=[7])
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert (terminated, truncated, info["outcome"]) == (True, False, "controller")


def test_a_longer_budget_warns_about_the_time_limit():
    with pytest.warns(UserWarning, match="max_episode_steps is 40"):
        gym.make("vformation/Reach-v0", m=60)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("vformation/Reach-v0", m=10)
    assert env.unwrapped.episode_steps == 10
    with pytest.warns(UserWarning):  # make does not tell its entry point about -1
        env = gym.make("vformation/Reach-v0", m=45, max_episode_steps=-1)
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(14, dtype=np.float32))
        steps += 1
        done = terminated or truncated
    assert steps == 45


def test_make_vec_passes_max_episode_steps_to_the_vector_env():
    venv = gym.make_vec("vformation/Reach-v0", num_envs=2)
    assert venv.single_observation_space == gym.make("vformation/Reach-v0").observation_space
    venv.close()
    with pytest.warns(UserWarning, match="lasts up to 60 steps"):
        gym.make_vec("vformation/Reach-v0", num_envs=2, m=60).close()
    gym.make_vec("vformation/Reach-v0", num_envs=2, m=60, max_episode_steps=60).close()
    with pytest.raises(ValueError, match="shorter than the game's budget"):
        gym.make_vec("vformation/Reach-v0", num_envs=2, max_episode_steps=10)
    with pytest.raises(ValueError, match="max_episode_steps must be"):
        gym.make_vec("vformation/Reach-v0", num_envs=2, max_episode_steps=0)


def test_an_attacker_choosing_the_removal_has_one_more_step():
    spec = make_game_spec("remove_birds", removed=None, m=5)
    env = AttackerEnv(spec, ZeroController(spec))
    assert env.episode_steps == 6
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        done = terminated or truncated
    assert steps <= env.episode_steps


def test_log_j_wrapper_is_the_same_whatever_the_env_reward():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.wrappers import LogJReward

    totals = {}
    for mode in REWARD_MODES:
        venv = DummyVecEnv([lambda mode=mode: ControllerEnv("reach", m=12, reward=mode)])
        shaped = LogJReward(venv, "controller", eps=1e-3)
        assert shaped.env_reward == mode
        shaped.seed(4)
        shaped.reset()
        rng = np.random.default_rng(0)
        rewards = []
        for _ in range(12):
            _, r, _, _ = shaped.step(rng.uniform(-0.3, 0.3, (1, 14)).astype(np.float32))
            rewards.append(float(r[0]))
        totals[mode] = np.array(rewards)
    np.testing.assert_allclose(totals["log_j"], totals["j"], rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="env_reward must be one of"):
        LogJReward(venv, "controller", env_reward="J")


# ------------------------------------------------------------------ saved models
def test_sb3_player_reads_the_view_from_config_json(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    env = gym.make("vformation/RemoveBirds-v0")
    PPO("MlpPolicy", env, n_steps=16, batch_size=16, device="cpu").save(tmp_path / "model.zip")
    config = {"role": "controller", "algo": "ppo", "n_birds": 7, "game": {"game": "remove_birds"}}
    spec = make_game_spec("rbg")
    (tmp_path / "config.json").write_text(json.dumps({**config, **LEARNING_VIEW}))
    assert SB3Player(tmp_path, spec).role == "controller"
    # a config.json without obs_mode means the old default, the full observation
    (tmp_path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"obs_mode='full' \(config.json names no obs_mode"):
        SB3Player(tmp_path, spec)
