"""The batched two-player env (:mod:`vformation_env.batched_parallel_env`) held to ``K``
single PettingZoo games, state for state, across autoresets; its checks of bad input."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import vformation_env as vf
from vformation_env.batched_parallel_env import BatchedParallelEnv

B = 7
INFO_KEYS = ("t", "J", "vm", "cv", "ub", "collisions", "total_collisions", "outcome",
             "convergence_step", "phase")  # fmt: skip
SHORT_RDG = {"attack_steps": 3, "recovery_steps": 2}
REL, FULL = {"obs_mode": "relative"}, {"obs_mode": "full"}

CASES = {
    "rdg": ("random_displacement", {**SHORT_RDG, **REL}),
    "rdg-full-raw": ("random_displacement", {**SHORT_RDG, **FULL, "action_mode": "raw"}),
    "ampc-R2": ("ampc_attack", {**SHORT_RDG, "M": 1.0, "R": 2, **REL}),
    "rbg-attacker": ("remove_birds", {"removed": None, "n_remove": 2, "m": 4, **REL}),
    "rbg-attacker-full-padded": ("remove_birds", {"removed": None, "m": 3, "obs_mode": "full",
                                                   "same_action_spaces": True, "reward": "j"}),
    "rbg-named": ("remove_birds", {"m": 4, "obs_mode": "relative"}),
    "reach-cut": ("reach", {"m": 6, "max_cycles": 3, "obs_mode": "relative"}),
    "rdg-cut-threads": ("random_displacement", {**SHORT_RDG, "max_cycles": 4, "parallel": True,
                                                "obs_mode": "relative"}),
}  # fmt: skip


def _row(obs, k):
    if isinstance(obs, dict):
        return {key: value[k] for key, value in obs.items()}
    return obs[k]


def _assert_obs_equal(single, batched_row):
    if isinstance(single, dict):
        assert single.keys() == batched_row.keys()
        for key in single:
            np.testing.assert_array_equal(np.asarray(single[key]), batched_row[key], err_msg=key)
    else:
        assert single.dtype == batched_row.dtype
        np.testing.assert_array_equal(single, batched_row)


def _assert_info_equal(single, batched, k):
    for key in INFO_KEYS:
        assert single[key] == batched[key][k], key
        assert batched["_" + key][k]


def _assert_game_equal(single, batched, k):
    s, b = single.flock_state, batched.flock_state(k)
    np.testing.assert_array_equal(s.pos, b.pos)
    np.testing.assert_array_equal(s.vel, b.vel)
    np.testing.assert_array_equal(s.alive, b.alive)
    np.testing.assert_array_equal(single.state(), batched.state()[k])


def _random_actions(env, rng):
    """Actions of every agent, a little beyond the box (clipped by the game's rule)."""
    out = {}
    for agent in env.agents:
        shape = (env.num_envs, *env.action_space(agent).shape)
        out[agent] = rng.uniform(-1.2, 1.2, shape).astype(env.action_space(agent).dtype)
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_batch_equals_single_games_state_for_state(case):
    game, kwargs = CASES[case]
    single_kwargs = {k: v for k, v in kwargs.items() if k != "parallel"}
    n_games = 4
    batched = BatchedParallelEnv(n_games, game, **{"parallel": False, **kwargs})
    singles = [vf.parallel_env(game, **single_kwargs) for _ in range(n_games)]
    obs, infos = batched.reset(seed=11)
    assert batched.agents == singles[0].possible_agents
    for k, single in enumerate(singles):
        s_obs, s_infos = single.reset(options={"state": batched.flock_state(k)})
        for agent in batched.agents:
            _assert_obs_equal(s_obs[agent], _row(obs[agent], k))
            _assert_info_equal(s_infos[agent], infos[agent], k)
        _assert_game_equal(single, batched, k)
    rng = np.random.default_rng(5)
    resets = removals = 0
    for _ in range(14):
        actions = _random_actions(batched, rng)
        removals += int(batched._batch.pending.sum())
        obs, rewards, terms, truncs, infos = batched.step(actions)
        for k, single in enumerate(singles):
            s_obs, s_rew, s_term, s_trunc, s_info = single.step(
                {a: actions[a][k] for a in single.agents}
            )
            done = bool(terms["controller"][k] or truncs["controller"][k])
            for agent in single.possible_agents:
                assert s_rew[agent] == rewards[agent][k]
                assert s_term[agent] == terms[agent][k]
                assert s_trunc[agent] == truncs[agent][k]
                if done:  # the single game's last step is in final_obs / final_info
                    assert infos[agent]["_final_obs"][k]
                    _assert_obs_equal(s_obs[agent], _row(infos[agent]["final_obs"], k))
                    final = infos[agent]["final_info"]
                    _assert_info_equal(s_info[agent], final, k)
                else:
                    _assert_obs_equal(s_obs[agent], _row(obs[agent], k))
                    _assert_info_equal(s_info[agent], infos[agent], k)
            if done:
                resets += 1
                assert single.agents == []
                s_obs, s_infos = single.reset(options={"state": batched.flock_state(k)})
                for agent in single.possible_agents:
                    _assert_obs_equal(s_obs[agent], _row(obs[agent], k))
                    _assert_info_equal(s_infos[agent], infos[agent], k)
            _assert_game_equal(single, batched, k)
    assert resets >= n_games  # every game ended at least once within 14 steps
    if batched._batch.spec.removal_by_attacker:
        assert removals > n_games  # removal steps after autoresets too


def test_rewards_are_zero_sum_and_sides_are_told():
    env = BatchedParallelEnv(3, "rdg", parallel=False, obs_mode="relative")
    obs, _ = env.reset(seed=0)
    view = 5 * B + 4
    np.testing.assert_array_equal(obs["controller"][:, view:], [[1, 0]] * 3)
    np.testing.assert_array_equal(obs["attacker"][:, view:], [[0, 1]] * 3)
    np.testing.assert_array_equal(obs["controller"][:, :view], obs["attacker"][:, :view])
    np.testing.assert_array_equal(env.state(), obs["controller"][:, :view])
    _, rewards, *_ = env.step(_random_actions(env, np.random.default_rng(0)))
    np.testing.assert_array_equal(rewards["attacker"], -rewards["controller"])
    assert env.observation_space("attacker").shape == (view + 2,)
    assert env.state_space.shape == (view,)


def test_disabled_autoreset_holds_ended_games_until_reset_mask():
    env = BatchedParallelEnv(
        3, "rdg", autoreset_mode="Disabled", max_cycles=2, parallel=False, **SHORT_RDG
    )
    assert env.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    env.reset(seed=1)
    zeros = {a: np.zeros((3, 2 * B), np.float32) for a in env.agents}
    env.step(zeros)
    _, _, _, truncs, infos = env.step(zeros)
    assert truncs["controller"].all() and "final_obs" not in infos["controller"]
    held, held0 = env.flock_state(1), env.flock_state(0)
    _, rewards, terms, truncs, infos = env.step(zeros)  # ended games stand still
    np.testing.assert_array_equal(env.flock_state(1).pos, held.pos)
    assert not rewards["controller"].any()
    assert not (terms["controller"] | truncs["controller"]).any()
    assert (infos["controller"]["t"] == 2).all()
    mask = np.array([False, True, False])
    _, infos = env.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(infos["controller"]["t"], [2, 0, 2])
    env.step(zeros)
    assert env.flock_state(1).pos[0, 0] != held.pos[0, 0]
    np.testing.assert_array_equal(env.flock_state(0).pos, held0.pos)  # game 0 still held
    np.testing.assert_array_equal(env._batch.t, [2, 1, 2])


def test_seeded_batches_are_reproducible():
    def run(seed):
        env = BatchedParallelEnv(5, "rbg", removed=None, m=3, parallel=False)
        out = [env.reset(seed=seed)[0]["attacker"]]
        rng = np.random.default_rng(0)
        for _ in range(6):
            out.append(env.step(_random_actions(env, rng))[0]["attacker"])
        return np.array(out)

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


# ------------------------------------------------------------------ bad input
@pytest.fixture
def rdg():
    env = BatchedParallelEnv(3, "rdg", parallel=False)
    env.reset(seed=0)
    return env


def _snapshot(env):
    b = env._batch
    return b.pos.copy(), b.vel.copy(), b.ints.copy(), b.floats.copy()


def _valid(env):
    return {a: np.zeros((3, *env.action_space(a).shape), np.float32) for a in env.agents}


@pytest.mark.parametrize(
    ("agent", "value", "match"),
    [
        ("controller", np.zeros((2, 14)), r"the controller's actions must have shape \(3, 14\)"),
        ("attacker", np.zeros(14), r"attacker's actions must have shape \(3, 14\), got \(14,\)"),
        ("attacker", np.full((3, 14), "a"), "the attacker's actions must be a real-valued"),
        ("controller", None, "the controller's actions is None"),
    ],
)  # fmt: skip
def test_bad_action_shapes_and_types_raise_naming_the_agent(rdg, agent, value, match):
    before = _snapshot(rdg)
    with pytest.raises(ValueError, match=match):
        rdg.step({**_valid(rdg), agent: value})
    for a, b in zip(before, _snapshot(rdg), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("agent", ["controller", "attacker"])
def test_nan_actions_name_the_agent_and_the_game_and_change_nothing(rdg, agent):
    actions = _valid(rdg)
    actions[agent][2, 5] = np.nan
    before = _snapshot(rdg)
    with pytest.raises(ValueError, match=rf"the {agent}'s actions contain NaN .*\(game 2\)"):
        rdg.step(actions)
    for a, b in zip(before, _snapshot(rdg), strict=True):
        np.testing.assert_array_equal(a, b)
    rdg.step(_valid(rdg))  # still usable
    assert (rdg._batch.t == 1).all()


def test_nan_removal_scores_are_refused_before_the_removal():
    env = BatchedParallelEnv(2, "rbg", removed=None, parallel=False)
    env.reset(seed=0)
    actions = {"controller": np.zeros((2, 14)), "attacker": np.zeros((2, 7))}
    actions["attacker"][1, 0] = np.inf
    with pytest.raises(ValueError, match=r"attacker's actions contain NaN .*\(game 1\)"):
        env.step(actions)
    assert env._batch.pending.all()


def test_missing_unknown_and_non_dict_actions(rdg):
    with pytest.raises(ValueError, match=r"missing \['attacker'\], unknown key\(s\) \[\]"):
        rdg.step({"controller": np.zeros((3, 14))})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['Attacker'\]"):
        rdg.step({**_valid(rdg), "Attacker": np.zeros((3, 14))})
    with pytest.raises(TypeError, match="actions must be a dict"):
        rdg.step(np.zeros((2, 3, 14)))
    with pytest.raises(ValueError, match="unknown agent 'referee'"):
        rdg.action_space("referee")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 0}, "num_envs must be an integer >= 1"),
        ({"num_envs": True}, "num_envs must be an integer >= 1"),
        ({"autoreset_mode": AutoresetMode.NEXT_STEP}, "autoreset_mode must be"),
        ({"autoreset_mode": "later"}, "autoreset_mode must be"),
        ({"max_cycles": 0}, "max_cycles must be None or an integer >= 1"),
        ({"max_cycles": 2.5}, "max_cycles must be None or an integer >= 1"),
        ({"action_mode": "raw", "same_action_spaces": True}, "same_action_spaces=True needs"),
        ({"M": -1.0}, "M"),
    ],
)
def test_bad_construction_raises_naming_the_parameter(kwargs, match):
    kwargs = {"num_envs": 2, **kwargs}
    with pytest.raises(ValueError, match=match):
        BatchedParallelEnv(kwargs.pop("num_envs"), "rdg", **kwargs)


def test_bad_reset_arguments(rdg):
    with pytest.raises(ValueError, match="seed must be a non-negative int"):
        rdg.reset(seed=-1)
    with pytest.raises(ValueError, match=r"reset_mask'\] must be a bool array of shape \(3,\)"):
        rdg.reset(options={"reset_mask": np.ones(2, bool)})
    fresh = BatchedParallelEnv(2, "rdg", parallel=False)
    with pytest.raises(RuntimeError, match="reset"):
        fresh.step(_valid(rdg))
    with pytest.raises(ValueError, match="first reset"):
        fresh.reset(options={"reset_mask": np.ones(2, bool)})
    with pytest.raises(ValueError, match=r"k must be a game index in \[0, 2\]"):
        rdg.flock_state(3)


# ------------------------------------------------------------------ SB3 view of one side
class _FixedAttacker:
    """A frozen 'model': the same normalized displacement request in every game."""

    move = np.linspace(-1, 1, 2 * B, dtype=np.float32)

    def predict(self, obs, deterministic=True):
        assert obs.shape[1:] == (5 * B + 4,)  # the view without the side entries
        return np.tile(self.move, (len(obs), 1)), None


def test_two_player_vec_env_is_the_batched_env_seen_by_one_side():
    pytest.importorskip("stable_baselines3")
    from train.vec_env import TwoPlayerVecEnv

    view = 5 * B + 4
    venv = TwoPlayerVecEnv(3, "random_displacement", "controller", _FixedAttacker(), SHORT_RDG, 0.5)
    ref = BatchedParallelEnv(3, "rdg", parallel=False, **SHORT_RDG, **REL)
    venv.seed(7)
    obs = venv.reset()
    ref_obs, ref_infos = ref.reset(seed=7)
    np.testing.assert_array_equal(obs, ref_obs["controller"][:, :view])
    assert venv.reset_infos[2]["J"] == ref_infos["controller"]["J"][2]
    rng = np.random.default_rng(1)
    done_seen = 0
    for _ in range(12):
        act = rng.uniform(-1, 1, (3, 2 * B)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(act)
        other = np.tile(_FixedAttacker.move * np.float32(0.5), (3, 1))
        ref_obs, ref_rew, terms, truncs, ref_infos = ref.step(
            {"controller": act, "attacker": other}
        )
        np.testing.assert_array_equal(obs, ref_obs["controller"][:, :view])
        np.testing.assert_array_equal(rewards, ref_rew["controller"].astype(np.float32))
        np.testing.assert_array_equal(dones, terms["controller"] | truncs["controller"])
        info = ref_infos["controller"]
        for i in range(3):
            cut = bool(truncs["controller"][i] and not terms["controller"][i])
            assert infos[i]["TimeLimit.truncated"] == cut
            if dones[i]:
                done_seen += 1
                last = info["final_obs"][i, :view]
                np.testing.assert_array_equal(infos[i]["terminal_observation"], last)
                assert infos[i]["J"] == info["final_info"]["J"][i]
                assert venv.reset_infos[i]["t"] == 0 == info["t"][i]
            else:
                assert infos[i]["J"] == info["J"][i] and infos[i]["t"] == info["t"][i]
    assert done_seen >= 3
    assert venv.get_attr("options") == [ref.options] * 3  # what LogJReward reads
