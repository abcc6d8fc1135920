"""Bad input to the environments, the games and ``fitness``: clear errors that name the
parameter (or the agent) and what is allowed, and an environment that stays usable.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import vformation_env as vf
from vformation_env.config import FlockConfig
from vformation_env.fitness import MAX_MAGNITUDE, MIN_SPEED
from vformation_env.games import RemoveBirdsGame, make_game_spec
from vformation_env.state import FlockState

B = 7


def _snapshot(par) -> tuple[np.ndarray, ...]:
    b = par.unwrapped._batch
    return b.pos.copy(), b.vel.copy(), b.alive.copy(), b.ints.copy(), b.floats.copy()


def _assert_same(a, b) -> None:
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def _valid(par) -> dict[str, np.ndarray]:
    return {a: np.zeros(par.action_space(a).shape, np.float32) for a in par.agents}


# --------------------------------------------------------------------- parallel env: actions
@pytest.fixture
def rdg():
    par = vf.parallel_env("random_displacement")
    par.reset(seed=0)
    return par


def test_unknown_agent_key_is_an_error_naming_it(rdg):
    before = _snapshot(rdg)
    actions = {**_valid(rdg), "Attacker": np.full(2 * B, np.nan)}
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['Attacker'\]") as err:
        rdg.step(actions)
    assert "['controller', 'attacker']" in str(err.value)
    _assert_same(before, _snapshot(rdg))


def test_misspelt_agent_key_names_the_missing_and_the_unknown(rdg):
    actions = {"controller": np.zeros(2 * B), "Attacker": np.zeros(2 * B)}
    with pytest.raises(
        ValueError, match=r"missing \['attacker'\], unknown key\(s\) \['Attacker'\]"
    ):
        rdg.step(actions)


def test_attacker_key_in_a_game_without_attacker_is_unknown():
    par = vf.parallel_env("reach")
    par.reset(seed=0)
    with pytest.raises(
        ValueError, match=r"agent \['controller'\] .*unknown key\(s\) \['attacker'\]"
    ):
        par.step({"controller": np.zeros(2 * B), "attacker": np.zeros(2 * B)})


def test_missing_agent_is_an_error_naming_it(rdg):
    with pytest.raises(ValueError, match=r"missing \['attacker'\]"):
        rdg.step({"controller": np.zeros(2 * B)})


@pytest.mark.parametrize("actions", [None, [np.zeros(14), np.zeros(14)], np.zeros((2, 14)), "ab"])
def test_actions_that_are_not_a_dict_are_a_type_error(rdg, actions):
    with pytest.raises(TypeError, match=r"actions must be a dict \{agent: action\}"):
        rdg.step(actions)


@pytest.mark.parametrize(
    ("agent", "value", "match"),
    [
        ("controller", None, "the controller's action is None"),
        ("attacker", np.zeros(3), r"the attacker's action must have shape \(14,\), got \(3,\)"),
        ("attacker", "abc", "the attacker's action must be a real-valued numeric array"),
        ("controller", np.zeros(14, complex), "real-valued numeric array .* complex128"),
        ("controller", np.full(14, np.inf), "the controller's action contains NaN or infinite"),
        ("attacker", np.full(14, np.nan), "the attacker's action contains NaN or infinite"),
    ],
)
def test_invalid_action_names_the_agent_and_changes_nothing(rdg, agent, value, match):
    before = _snapshot(rdg)
    with pytest.raises(ValueError, match=match):
        rdg.step({**_valid(rdg), agent: value})
    _assert_same(before, _snapshot(rdg))
    rdg.step(_valid(rdg))  # still usable
    assert rdg.unwrapped._batch.clock[0, 0] == 1


def test_nan_in_the_removal_scores_names_the_attacker():
    par = vf.parallel_env("remove_birds", removed=None)
    par.reset(seed=0)
    with pytest.raises(ValueError, match="the attacker's action contains NaN"):
        par.step({"controller": np.zeros(2 * B), "attacker": np.full(B, np.nan)})
    assert par.unwrapped._batch.pending[0]


@pytest.mark.parametrize("seed", [-1, -(2**40)])
def test_negative_seed_is_a_value_error_naming_seed(rdg, seed):
    with pytest.raises(ValueError, match="seed must be a non-negative int or None"):
        rdg.reset(seed=seed)


@pytest.mark.parametrize("seed", [1.5, True, "0", [0]])
def test_non_integer_seed_is_a_type_error_naming_seed(rdg, seed):
    with pytest.raises(TypeError, match="seed must be a non-negative int or None"):
        rdg.reset(seed=seed)


def test_numpy_integer_seed_is_the_same_as_int(rdg):
    rdg.reset(seed=np.int64(5))
    a = rdg.full_observation["pos"]
    rdg.reset(seed=5)
    np.testing.assert_array_equal(a, rdg.full_observation["pos"])


# --------------------------------------------------------------------- AEC form
def test_aec_refuses_an_invalid_action_at_its_own_turn():
    aec = vf.env("random_displacement")
    aec.reset(seed=0)
    before = _snapshot(aec)
    assert aec.agent_selection == "controller"
    for bad in (np.full(2 * B, np.nan), np.zeros(3), "x", None):
        with pytest.raises(ValueError, match="the controller's action"):
            aec.step(bad)
        assert aec.agent_selection == "controller"  # the same agent acts again
    _assert_same(before, _snapshot(aec))
    aec.step(np.zeros(2 * B, np.float32))
    assert aec.agent_selection == "attacker"
    with pytest.raises(ValueError, match="the attacker's action contains NaN"):
        aec.step(np.full(2 * B, np.nan))
    assert aec.agent_selection == "attacker"
    _assert_same(before, _snapshot(aec))
    aec.step(np.zeros(2 * B, np.float32))  # the game advances once both have acted
    assert aec.agent_selection == "controller"
    assert aec.infos["controller"]["t"] == 1


def test_aec_dead_agent_must_be_stepped_with_none():
    aec = vf.env("reach", m=1)
    aec.reset(seed=0)
    aec.step(np.zeros(2 * B, np.float32))  # the budget of one step is spent
    assert aec.truncations["controller"]
    with pytest.raises(ValueError, match="'controller' is done .* step it with None"):
        aec.step(np.zeros(2 * B, np.float32))
    aec.step(None)
    assert aec.agents == []


def test_aec_passes_pettingzoo_api_test():
    from pettingzoo.test import api_test

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        api_test(vf.env("remove_birds", removed=None), num_cycles=30)


# --------------------------------------------------------------------- Gym envs: shapes
def test_gym_wrong_shape_names_the_action_and_shape():
    env = vf.ControllerEnv("reach")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(14,\), got \(7, 2\)"):
        env.step(np.zeros((B, 2)))
    with pytest.raises(ValueError, match="action is None"):
        env.step(None)
    with pytest.raises(ValueError, match="the controller's action contains NaN"):
        env.step(np.full(2 * B, np.nan))
    _, _, _, _, info = env.step(np.zeros(2 * B))  # still usable
    assert info["t"] == 1


def test_gym_attacker_env_wrong_shape():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make("vformation/AttackAMPC-v0", opponent="zero", disable_env_checker=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(14,\), got \(15,\)"):
        env.step(np.zeros(15))
    with pytest.raises(ValueError, match="the attacker's action contains NaN"):
        env.step(np.full(14, np.nan))


def test_vector_env_wrong_shape_and_nan_name_the_flock():
    envs = vf.FlockVectorEnv(3, "reach", parallel=False)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 14\), got \(14,\)"):
        envs.step(np.zeros(14))
    bad = np.zeros((3, 14))
    bad[2, 5] = np.nan
    with pytest.raises(
        ValueError, match=r"controller's action contains NaN .*flock 2, bird index 2"
    ):
        envs.step(bad)


def test_start_state_beyond_the_fitness_bound_is_refused():
    pos, vel = vf.ideal_v(B)
    env = vf.ControllerEnv("reach", obs_mode="full")
    with pytest.raises(ValueError, match=r"options\['state'\]\.vel .* MAX_MAGNITUDE"):
        env.reset(seed=0, options={"state": FlockState.from_arrays(pos, vel * 1e155)})
    obs, _ = env.reset(seed=0, options={"state": FlockState.from_arrays(pos, vel)})
    np.testing.assert_array_equal(obs["vel"], vel)


# --------------------------------------------------------------------- fitness
def test_fitness_huge_speeds_are_refused_naming_the_bound():
    pos, vel = vf.ideal_v(B, heading=0.3, speed=0.8)
    # before: J = 9360 (the squares overflowed), not the 0 of an ideal V
    with pytest.raises(ValueError, match=r"vel: bird 0 .* MAX_MAGNITUDE = 1e\+100"):
        vf.fitness(pos, vel * 1e155)
    # before: NaN
    mixed = vel.copy()
    mixed[3] = [1e160, 1.0]
    with pytest.raises(
        ValueError, match=r"vel: bird 3 of the flock has a coordinate of magnitude 1e\+160"
    ):
        vf.fitness(pos, mixed)
    far = pos.copy()
    far[6, 1] = 2e100
    with pytest.raises(ValueError, match=r"pos: bird 6 .*batch index \(1,\)"):
        vf.fitness(np.stack([pos, far]), np.stack([vel, vel]))


def test_fitness_is_exact_up_to_the_bound():
    pos, vel = vf.ideal_v(B, heading=0.3, speed=0.8)
    scale = MAX_MAGNITUDE / np.max(np.abs(vel))
    assert float(vf.fitness(pos, vel * scale).J) < 1e-12  # J is scale-free in the speed
    assert float(vf.fitness(pos, vel * 1e-150).J) < 1e-12


def test_fitness_tiny_speeds_are_refused_naming_the_bound():
    pos, vel = vf.ideal_v(B, heading=0.3, speed=0.8)
    with pytest.raises(ValueError, match="vel: bird 0 .* MIN_SPEED"):
        vf.fitness(pos, vel * 1e-160)
    assert MIN_SPEED == pytest.approx(1.49e-154, rel=1e-2)


def test_fitness_bounds_ignore_removed_birds():
    pos, vel = vf.ideal_v(B)
    alive = np.ones(B, bool)
    alive[0] = False
    pos2, vel2 = pos.copy(), vel.copy()
    pos2[0], vel2[0] = 1e300, 1e-200
    assert float(vf.fitness(pos2, vel2, alive).J) == float(vf.fitness(pos, vel, alive).J)


@pytest.mark.parametrize("config", ["x", {"w": 1.0}, 3])
def test_fitness_config_of_another_type_is_a_type_error(config):
    pos, vel = vf.ideal_v(B)
    with pytest.raises(TypeError, match="config must be a FlockConfig or None, got"):
        vf.fitness(pos, vel, config=config)


# --------------------------------------------------------------------- game parameters
@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"removed": []}, r"removed must list 1\.\.5 distinct birds in 1\.\.7, got \[\]"),
        (
            {"removed": (1, 2, 3, 4, 5, 6)},
            r"removed must list 1\.\.5 distinct .*\(1, 2, 3, 4, 5, 6\)",
        ),
        ({"removed": (2, 2)}, r"removed must list 1\.\.5 distinct birds"),
        ({"removed": [[1, 2]]}, r"removed must list .*got \[\[1, 2\]\]"),
        ({"removed": [1, [2, 3]]}, r"removed must list"),
        ({"removed": [9]}, r"removed must be an integer in \[1, 7\], got 9$"),
        ({"removed": ["2"]}, r"removed must be an integer in \[1, 7\], got '2'"),
        ({"removed": None, "n_remove": 6}, r"n_remove must be an integer in \[1, 5\], got 6"),
        ({"removed": None, "n_remove": 0}, r"n_remove must be an integer in \[1, 5\], got 0"),
    ],
)
def test_remove_birds_errors_name_the_parameter_given(params, match):
    with pytest.raises(ValueError, match=match):
        make_game_spec("rbg", **params)


@pytest.mark.parametrize("removed", [(2,), None])
def test_remove_birds_with_two_birds_names_n_birds(removed):
    with pytest.raises(
        ValueError, match=r"n_birds must be >= 3 for the remove-birds game .*, got 2$"
    ):
        RemoveBirdsGame(flock=FlockConfig(n_birds=2), removed=removed)
    with pytest.raises(ValueError, match="n_birds must be >= 3"):
        vf.parallel_env("remove_birds", n_birds=2, removed=removed)


def test_remove_birds_valid_lists_are_normalised():
    assert make_game_spec("rbg", removed=np.array([5, 1])).removed == (1, 5)
    assert make_game_spec("rbg", removed=np.int64(3)).removed == (3,)
    spec = make_game_spec("rbg", FlockConfig(n_birds=3), removed=[2])
    assert spec.removed == (2,) and spec.n_remove == 1


def test_empty_budget_names_both_parts():
    with pytest.raises(
        ValueError, match=r"attack_steps \+ recovery_steps must be >= 1, got 0 \+ 0"
    ):
        make_game_spec("rdg", attack_steps=0, recovery_steps=0)


# --------------------------------------------------------------------- agents per game
@pytest.mark.parametrize(
    ("game", "params", "agents"),
    [
        ("reach", {}, ["controller"]),
        ("remove_birds", {}, ["controller"]),
        ("remove_birds", {"removed": [3]}, ["controller"]),
        ("remove_birds", {"removed": None}, ["controller", "attacker"]),
        ("random_displacement", {}, ["controller", "attacker"]),
        ("ampc_attack", {}, ["controller", "attacker"]),
        ("random_displacement", {"attack_steps": 0}, ["controller"]),
    ],
)
def test_agents_of_each_game_are_as_documented(game, params, agents):
    # README "Environments" and the parallel_env docstring list these
    par = vf.parallel_env(game, **params)
    assert par.possible_agents == agents
    par.reset(seed=0)
    assert par.agents == agents
