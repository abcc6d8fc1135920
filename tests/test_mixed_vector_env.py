"""MixedVectorEnv: several games' flocks in one batch, and training on it (``--mix``)."""

import numpy as np
import pytest

from train.config import TrainConfig
from train.vec_env import make_vector_env
from vformation_env.mixed_vector_env import MixedVectorEnv

RBG = ("vformation/RemoveBirds-v0", {"removed": None})
RDG = ("vformation/RandomDisplacement-v0", {"M": 0.75})


def envs(n_rbg=3, n_rdg=2):
    return make_vector_env(*RBG, n_rbg), make_vector_env(*RDG, n_rdg)


def test_mixed_batch_is_each_environment_side_by_side():
    mixed = MixedVectorEnv(envs())
    alone = envs()
    obs, _ = mixed.reset(seed=4)
    first = [alone[0].reset(seed=4)[0], alone[1].reset(seed=5)[0]]
    np.testing.assert_array_equal(obs, np.concatenate(first))
    rng = np.random.default_rng(0)
    for _ in range(45):  # past the end of the first games: the autoresets too
        actions = rng.uniform(-0.05, 0.05, (5, 14)).astype(np.float32)
        got = mixed.step(actions)
        parts = [alone[0].step(actions[:3]), alone[1].step(actions[3:])]
        for k in range(4):
            np.testing.assert_array_equal(got[k], np.concatenate([p[k] for p in parts]))
        np.testing.assert_array_equal(got[4]["J"], np.concatenate([p[4]["J"] for p in parts]))
    assert mixed.num_envs == 5 and mixed.slices == [slice(0, 3), slice(3, 5)]


def test_final_info_has_an_entry_per_flock_when_only_some_finished():
    mixed = MixedVectorEnv(envs())
    mixed.reset(seed=0)
    seen = False
    for _ in range(41):
        _, _, term, trunc, info = mixed.step(np.zeros((5, 14), np.float32))
        if "final_info" in info:
            done = term | trunc
            assert info["final_obs"].shape == (5,) and info["final_obs"].dtype == object
            np.testing.assert_array_equal(info["_final_obs"], done)
            assert info["final_info"]["outcome"].shape == (5,)
            assert all((x is None) != d for x, d in zip(info["final_obs"], done, strict=True))
            seen = seen or not done.all()
    assert seen  # some step ended the games of one environment only


def test_mixed_environments_must_share_the_spaces():
    nine = make_vector_env("vformation/RemoveBirds-v0", {"removed": [3], "n_birds": 9}, 2)
    with pytest.raises(ValueError, match="same flock size"):
        MixedVectorEnv([make_vector_env(*RBG, 2), nine])
    with pytest.raises(ValueError, match="at least one"):
        MixedVectorEnv([])
    with pytest.raises(ValueError, match="rows"):
        m = MixedVectorEnv(envs())
        m.reset(seed=0)
        m.step(np.zeros((4, 14), np.float32))


def test_config_checks_the_mix():
    base = {"env_id": RBG[0], "learner": "batched", "env_kwargs": RBG[1]}
    ok = TrainConfig(**base, mix=[{"env_id": RDG[0], "env_kwargs": RDG[1], "n_envs": 4}])
    assert ok.mix[0]["env_kwargs"]["obs_mode"] == "relative"
    assert ok.to_dict()["mix"][0]["n_envs"] == 4
    with pytest.raises(ValueError, match="learner 'batched'"):
        TrainConfig(env_id=RBG[0], mix=[{"env_id": RDG[0], "n_envs": 4}])
    with pytest.raises(ValueError, match=r"mix\[0\].env_id"):
        TrainConfig(**base, mix=[{"env_id": "vformation/AMPCAttack-v0", "n_envs": 4}])
    with pytest.raises(ValueError, match=r"mix\[0\].n_envs"):
        TrainConfig(**base, mix=[{"env_id": RDG[0], "n_envs": 0}])
    with pytest.raises(ValueError, match=r"mix\[0\] must be a dict"):
        TrainConfig(**base, mix=[{"env_id": RDG[0], "n_envs": 2, "seed": 1}])
    with pytest.raises(ValueError, match=r"mix\[0\].env_kwargs obs_mode='full'"):
        TrainConfig(
            **base, mix=[{"env_id": RDG[0], "env_kwargs": {"obs_mode": "full"}, "n_envs": 2}]
        )
    with pytest.raises(ValueError, match=r"mix\[0\].env_kwargs must not set render_mode"):
        TrainConfig(
            **base, mix=[{"env_id": RDG[0], "env_kwargs": {"render_mode": "human"}, "n_envs": 2}]
        )
    with pytest.raises(ValueError, match="list of games"):
        TrainConfig(**base, mix={"env_id": RDG[0]})


def test_training_on_a_mix_counts_every_flock(tmp_path):
    pytest.importorskip("stable_baselines3")
    from train.training import train

    config = TrainConfig(
        env_id=RBG[0],
        env_kwargs=RBG[1],
        n_envs=4,
        mix=[{"env_id": RDG[0], "env_kwargs": RDG[1], "n_envs": 4}],
        timesteps=8 * 16,
        hyperparams={"n_steps": 16, "batch_size": 64, "n_epochs": 1},
        policy_kwargs={"net_arch": [8]},
        action_scale=0.02,
        learner="batched",
        eval_episodes=1,
    )
    data = train(config, tmp_path, verbose=0)
    assert data["timesteps"] == 8 * 16  # 16 steps of the 8 flocks of both games
    assert data["train"]["mix"][0]["env_id"] == RDG[0]
