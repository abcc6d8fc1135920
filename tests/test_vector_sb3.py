"""Stable-Baselines3 on the compiled vector environment: ``FlockVectorEnv`` in
``AutoresetMode.SAME_STEP``, the :class:`train.vec_env.GymnasiumVecEnv` adapter over it,
the batched timeout bootstrap, the vector path's PPO preset and ``vec_env="auto"``.

The central test plays the vector path (``make_vec_env(..., "vector")``, what SB3 sees)
next to one :class:`~vformation_env.gym_envs.ControllerEnv` per flock, started from the
vector environment's start states and given the same actions, and asks for the same
observations, rewards, flags, terminal observations and ``TimeLimit.truncated`` across
episode ends. In the RDG the vector environment draws its attacker's displacements
from its own batched generator, not as the single environment's scripted ``"random"``
attacker does; the single environments replay the vector environment's draws (a
player returning the displacement the vector environment drew for that flock and
step), so that the displacements, their projection onto ``R`` birds and ``M`` included,
go through both environments' own code.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import vformation_env as vf  # noqa: E402
from agents.sb3 import LEARNING_VIEW  # noqa: E402
from train.config import (  # noqa: E402
    VECTOR_N_ENVS,
    TrainConfig,
    algo_defaults,
    default_n_envs,
    resolve_vec_env,
)
from train.training import TimeoutBootstrap, train  # noqa: E402
from train.vec_env import GymnasiumVecEnv, make_vec_env  # noqa: E402

RDG_SHORT = {"M": 0.5, "attack_steps": 3, "recovery_steps": 4}
CASES = [  # id, game, env kwargs
    ("vformation/Reach-v0", "reach", {"m": 6}),
    ("vformation/RemoveBirds-v0", "remove_birds", {"m": 5}),
    ("vformation/RemoveBirds-v0", "remove_birds", {"removed": [7], "m": 5}),  # wins at once
    ("vformation/RandomDisplacement-v0", "random_displacement", RDG_SHORT),
]
CASE_IDS = ["reach", "rbg_bird2", "rbg_wing_tip", "rdg"]


def _flock_env(venv):
    """The FlockVectorEnv under ``VecMonitor(GymnasiumVecEnv(...))``."""
    adapter = venv.unwrapped
    assert isinstance(adapter, GymnasiumVecEnv)
    return adapter.venv


class _Replay:
    """An attacker player that plays the displacements the vector env drew for flock k."""

    role = "attacker"

    def __init__(self, drawn: dict, k: int) -> None:
        self.drawn, self.k = drawn, k

    def reset(self, seed=None) -> None:
        pass

    def act(self, observation):
        return self.drawn["disp"][self.k].copy(), {}


def _record_displacements(envs) -> dict:
    """Wrap the vector env's batched attacker so that each step's draw is kept."""
    drawn: dict = {"disp": None}
    original = envs._displacements

    def recording(active):
        disp = original(active)
        drawn["disp"] = disp
        return disp

    envs._displacements = recording
    return drawn


def _single(game, kwargs, attacker):
    return vf.ControllerEnv(game, attacker, **{**kwargs, **LEARNING_VIEW})


@pytest.mark.parametrize("env_id, game, kwargs", CASES, ids=CASE_IDS)
def test_vector_path_equals_the_single_env_state_for_state(env_id, game, kwargs):
    n, steps = 5, 14
    venv, kind = make_vec_env(env_id, kwargs, n, "vector")
    assert kind == "vector"
    envs = _flock_env(venv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    drawn = _record_displacements(envs)
    venv.seed(3)
    obs = venv.reset()
    singles = []
    for k in range(n):
        attacker = _Replay(drawn, k) if game == "random_displacement" else None
        single = _single(game, kwargs, attacker)
        s_obs, s_info = single.reset(options={"state": envs.flock_state(k)})
        np.testing.assert_array_equal(obs[k], s_obs)
        assert venv.unwrapped.reset_infos[k] == s_info
        singles.append(single)
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for _ in range(steps):
        actions = rng.uniform(-0.3, 0.3, (n, 14)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        for k, single in enumerate(singles):
            s_obs, s_reward, term, trunc, s_info = single.step(actions[k])
            assert rewards[k] == np.float32(s_reward)
            assert dones[k] == (term or trunc)
            assert infos[k]["J"] == s_info["J"]
            if not dones[k]:
                np.testing.assert_array_equal(obs[k], s_obs)
                assert "terminal_observation" not in infos[k]
                continue
            ends["terminated" if term else "truncated"] += 1
            np.testing.assert_array_equal(infos[k]["terminal_observation"], s_obs)
            assert infos[k]["TimeLimit.truncated"] == (trunc and not term)
            assert {key: infos[k][key] for key in s_info} == s_info  # the final info
            # the flock was reset in this step: the same start state for the single env
            s_obs, s_info = single.reset(options={"state": envs.flock_state(k)})
            np.testing.assert_array_equal(obs[k], s_obs)
            assert venv.unwrapped.reset_infos[k] == s_info
            assert s_info["t"] == 0
    assert ends["terminated"] + ends["truncated"] >= n  # every flock ended at least once
    if kwargs.get("removed") == [7]:
        assert ends["truncated"] == 0
    venv.close()


def test_same_step_is_next_step_without_the_reset_step():
    # Reach draws only start states, in the same order in both modes: the SAME_STEP
    # env's step is the NEXT_STEP env's ending step followed by its reset step
    kw = {"m": 4, "obs_mode": "relative", "parallel": False}
    same = vf.FlockVectorEnv(3, "reach", autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    nxt = vf.FlockVectorEnv(3, "reach", autoreset_mode="NextStep", **kw)
    assert same.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert nxt.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert vf.FlockVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    o_same, _ = same.reset(seed=2)
    o_next, _ = nxt.reset(seed=2)
    np.testing.assert_array_equal(o_same, o_next)
    action = np.full((3, 14), 0.1, dtype=np.float32)
    for t in range(1, 9):
        o_same, r_same, te_same, tr_same, i_same = same.step(action)
        o_next, r_next, te_next, tr_next, i_next = nxt.step(action)
        np.testing.assert_array_equal(r_same, r_next)
        np.testing.assert_array_equal(te_same, te_next)
        np.testing.assert_array_equal(tr_same, tr_next)
        if t % 4:
            assert "final_obs" not in i_same
            np.testing.assert_array_equal(o_same, o_next)
            continue
        assert np.all(tr_same) and i_same["_final_obs"].all() and i_same["_final_info"].all()
        for k in range(3):
            np.testing.assert_array_equal(i_same["final_obs"][k], o_next[k])
        np.testing.assert_array_equal(i_same["final_info"]["J"], i_next["J"])
        np.testing.assert_array_equal(i_same["final_info"]["t"], [4, 4, 4])
        o_next, *_, i_next = nxt.step(action)  # NEXT_STEP: the reset step
        np.testing.assert_array_equal(o_same, o_next)
        np.testing.assert_array_equal(i_same["t"], [0, 0, 0])
        np.testing.assert_array_equal(i_same["J"], i_next["J"])


def test_same_step_final_obs_marks_only_the_finished_flocks_full_mode():
    envs = vf.FlockVectorEnv(
        4, "remove_birds", m=3, obs_mode="full", autoreset_mode=AutoresetMode.SAME_STEP
    )
    envs.reset(seed=0)
    envs._batch.t[1] = 1  # flock 1 is one step ahead: it ends one step earlier
    for _ in range(2):
        obs, _, terminated, truncated, info = envs.step(np.zeros((4, 14), dtype=np.float32))
    done = terminated | truncated
    assert done.tolist() == [False, True, False, False]
    np.testing.assert_array_equal(info["_final_obs"], done)
    np.testing.assert_array_equal(info["final_info"]["_t"], done)
    assert info["final_info"]["t"][1] == 3 and info["t"].tolist() == [2, 0, 2, 2]
    assert info["final_obs"][0] is None and info["final_obs"][2] is None
    final = info["final_obs"][1]
    assert set(final) == {"pos", "vel", "alive", "step", "phase"} and final["step"] == 3
    assert obs["step"].tolist() == [2, 0, 2, 2]
    assert not np.array_equal(final["pos"], obs["pos"][1])  # the new episode's flock


def test_autoreset_mode_is_checked():
    with pytest.raises(ValueError, match="autoreset_mode must be"):
        vf.FlockVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="autoreset_mode must be"):
        vf.FlockVectorEnv(2, autoreset_mode="same_step")
    envs = gym.make_vec("vformation/Reach-v0", num_envs=2, autoreset_mode=AutoresetMode.SAME_STEP)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    with pytest.raises(ValueError, match="flock index"):
        envs.flock_state(2)


def test_adapter_copies_only_the_asked_info_keys_for_running_envs():
    venv, _ = make_vec_env("vformation/Reach-v0", {"m": 3}, 3, "vector")
    adapter = venv.unwrapped
    venv.seed(0)
    venv.reset()
    assert set(adapter.reset_infos[0]) >= {"t", "J", "outcome", "phase"}
    action = np.zeros((3, 14), dtype=np.float32)
    _, _, dones, infos = venv.step(action)
    assert not dones.any() and [set(i) for i in infos] == [{"J"}] * 3
    venv.step(action)
    _, _, dones, infos = venv.step(action)
    assert dones.all()
    for info in infos:  # the whole final info, the terminal observation, the flag
        assert info["t"] == 3 and info["outcome"] == "attacker"
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (39,)
        assert "episode" in info  # VecMonitor's
    assert [i["t"] for i in adapter.reset_infos] == [0, 0, 0]
    # info_keys=None: every key for every env, as DummyVecEnv gives
    full, _ = make_vec_env("vformation/Reach-v0", {"m": 3}, 3, "vector", vector_info_keys=None)
    full.reset()
    _, _, _, infos = full.step(action)
    assert set(infos[0]) == set(adapter.reset_infos[0]) | {"TimeLimit.truncated"}
    with pytest.raises(ValueError, match="collection of keys"):
        GymnasiumVecEnv(_flock_env(full), info_keys="J")


def test_auto_picks_the_vector_path():
    auto, kind = make_vec_env("vformation/RemoveBirds-v0", {}, 2, "auto")
    assert kind == "vector" and isinstance(_flock_env(auto), vf.FlockVectorEnv)
    assert not _flock_env(auto)._batch._advance.__name__.endswith("parallel")
    fallback, kind = make_vec_env("vformation/AMPCAttack-v0", {}, 1, "auto")
    assert kind == "dummy" and isinstance(fallback.venv, DummyVecEnv)
    for env_id in ("vformation/Reach-v0", "vformation/RandomDisplacement-v0"):
        assert resolve_vec_env(env_id, "auto") == "vector"
    assert resolve_vec_env("vformation/AttackAMPC-v0", "auto") == "dummy"
    assert TrainConfig().n_envs == VECTOR_N_ENVS
    assert TrainConfig(vec_env="dummy").n_envs == default_n_envs("controller", "dummy") == 8
    assert TrainConfig(env_id="vformation/AttackAMPC-v0").n_envs == 2
    assert TrainConfig(algo="sac").n_envs == 8
    assert TrainConfig(n_envs=64).algo_kwargs()["n_steps"] == 256


def test_vector_ppo_preset():
    cases = [(64, 256, 4096), (256, 64, 4096), (1024, 16, 4096), (4096, 16, 4096),
             (1000, 16, 4000), (8, 2048, 4096), (1, 16384, 4096)]  # fmt: skip
    for n_envs, n_steps, batch in cases:
        kw = algo_defaults("ppo", n_envs, "vector")
        assert (kw["n_steps"], kw["batch_size"], kw["n_epochs"]) == (n_steps, batch, 4)
        assert (n_steps * n_envs) % batch == 0
    assert algo_defaults("ppo", 8) == {"n_steps": 256, "batch_size": 256}  # other kinds
    cfg = TrainConfig(n_envs=1024, hyperparams={"n_epochs": 2})
    assert cfg.algo_kwargs() == {"n_steps": 16, "batch_size": 4096, "n_epochs": 2}
    assert cfg.algo_kwargs("dummy")["batch_size"] == 256


def _first_rollout(callback):
    venv, _ = make_vec_env("vformation/RemoveBirds-v0", {"m": 5}, 8, "vector")
    model = PPO("MlpPolicy", venv, n_steps=12, batch_size=96, n_epochs=1, seed=0, device="cpu")
    model.learn(96, callback=callback)
    return model.rollout_buffer.rewards.copy()


def test_timeout_bootstrap_equals_sb3s_own_loop():
    boot = TimeoutBootstrap()
    ours = _first_rollout(boot)
    theirs = _first_rollout(None)
    # 12 steps of 8 flocks with 5-step games: 16 truncations, bootstrapped in 2 calls
    assert boot.bootstrapped == 16 and boot.calls == 2
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-6)  # float32 batches
    plain = _first_rollout(_Unbootstrapped())
    assert np.sum(~np.isclose(plain, theirs)) == 16  # the bootstrap changed 16 rewards


class _Unbootstrapped(TimeoutBootstrap):
    """Clears the flags without adding the values: the rewards without a bootstrap."""

    def _on_step(self) -> bool:
        for i in np.flatnonzero(self.locals["dones"]):
            self.locals["infos"][i]["TimeLimit.truncated"] = False
        return True


def test_train_on_the_vector_path_from_the_command_line(tmp_path, capsys):
    from vformation.cli import main

    fast = {"n_steps": 16, "batch_size": 512, "n_epochs": 1}
    status = main(
        ["train", "controller", "--vec-env", "vector", "--n-envs", "64", "--timesteps", "2048",
         "--env-kwargs", '{"m": 10}', "--hyperparams", json.dumps(fast),
         "--eval-episodes", "1", "--quiet", "--out", str(tmp_path)]
    )  # fmt: skip
    assert status == 0 and "vector" in capsys.readouterr().out
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["vec_env"] == "vector" and saved["timesteps"] == 2048
    assert saved["train"]["n_envs"] == 64 and saved["hyperparams"]["n_steps"] == 16
    assert saved["train_episodes"] >= 64 * 3  # 32 steps per flock, games of 10 steps


def test_train_auto_on_the_vector_path(tmp_path):
    cfg = TrainConfig(
        env_id="vformation/RandomDisplacement-v0",
        env_kwargs=RDG_SHORT,
        n_envs=32,
        timesteps=1024,
        hyperparams={"n_steps": 16, "batch_size": 256, "n_epochs": 1},
        eval_episodes=1,
    )
    data = train(cfg, tmp_path, verbose=0)
    assert data["vec_env"] == "vector" and data["timesteps"] == 1024
