"""Continuing a saved model (``vformation train ... --resume PATH``, ``TrainConfig.
resume_from``): the network and optimiser come from the saved model, the refusals name
what does not match."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402

from train.config import TrainConfig  # noqa: E402
from train.train_controller import main as train_main  # noqa: E402
from train.training import train  # noqa: E402

ENV_ID = "vformation/RemoveBirds-v0"
TINY = {"n_steps": 16, "batch_size": 64, "n_epochs": 1}


def _config(**overrides):
    base = dict(
        env_id=ENV_ID,
        env_kwargs={"removed": [2]},
        vec_env="vector",
        n_envs=4,
        timesteps=64,
        hyperparams=TINY,
        eval_episodes=0,
    )
    return TrainConfig(**{**base, **overrides})


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    out = tmp_path_factory.mktemp("first")
    train(_config(policy_kwargs={"net_arch": [8]}), out, verbose=0)
    return out


def _params(path):
    policy = PPO.load(path / "model.zip", device="cpu").policy
    return {k: v.clone() for k, v in policy.state_dict().items()}


def test_resume_continues_the_saved_network(saved, tmp_path):
    # with learning rate 0 every update is zero: the continued model is the saved one
    # exactly (a fresh model, or one of another architecture, would differ)
    data = train(
        _config(resume_from=str(saved), hyperparams={"learning_rate": 0.0}, seed=3),
        tmp_path,
        verbose=0,
    )
    before, after = _params(saved), _params(tmp_path)
    assert before.keys() == after.keys()
    assert all(torch.equal(before[k], after[k]) for k in before)
    first = json.loads((saved / "config.json").read_text())
    assert data["resumed_from"] == str(saved)
    assert data["timesteps_before"] == first["timesteps"]
    assert data["timesteps_total"] == first["timesteps"] + data["timesteps"]
    assert data["hyperparams"]["learning_rate"] == 0.0
    assert data["hyperparams"]["n_steps"] == TINY["n_steps"]  # kept from the saved run
    assert PPO.load(tmp_path / "model.zip").learning_rate == 0.0


@pytest.mark.parametrize("learner", ["sb3", "batched"])
def test_resume_learns_from_the_saved_weights(saved, tmp_path, learner):
    train(_config(resume_from=str(saved / "model.zip"), learner=learner), tmp_path, verbose=0)
    before, after = _params(saved), _params(tmp_path)
    assert any(not torch.equal(before[k], after[k]) for k in before)
    assert [tuple(v.shape) for v in before.values()] == [tuple(v.shape) for v in after.values()]


def test_resume_on_the_command_line_into_the_same_directory(saved, tmp_path):
    out = tmp_path / "run"
    argv = [
        "--env", ENV_ID, "--env-kwargs", '{"removed": [2]}', "--vec-env", "vector",
        "--n-envs", "4", "--timesteps", "64", "--eval-episodes", "0", "--quiet",
        "--hyperparams", json.dumps(TINY), "--out", str(out),
    ]  # fmt: skip
    assert train_main(argv) == 0
    with pytest.raises(ValueError, match="--overwrite"):
        train_main([*argv, "--resume", str(out)])
    assert train_main([*argv, "--resume", str(out), "--overwrite"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["timesteps_total"] == 128 and config["train"]["resume_from"] == str(out)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"env_id": "vformation/AttackAMPC-v0", "env_kwargs": {"opponent": "zero"}}, "role"),
        ({"algo": "sac"}, "algo"),
        ({"action_scale": 0.5}, "action_scale"),
        ({"policy_kwargs": {"net_arch": [8]}}, "policy_kwargs"),
    ],
)
def test_resume_refuses_a_model_it_cannot_continue(saved, overrides, match):
    with pytest.raises(ValueError, match=f"resume_from .*{match}"):
        _config(resume_from=str(saved), **overrides)


def test_resume_refuses_missing_models_other_flocks_and_unknown_hyperparams(saved, tmp_path):
    with pytest.raises(ValueError, match="resume_from: no saved model"):
        _config(resume_from=str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="resume_from must be"):
        _config(resume_from="")
    nine = _config(resume_from=str(saved), env_kwargs={"removed": [2], "n_birds": 9})
    with pytest.raises(ValueError, match="observation_shape .*7 birds"):
        train(nine, tmp_path / "nine", verbose=0)
    typo = _config(resume_from=str(saved), hyperparams={"learning_rat": 1e-4})
    with pytest.raises(ValueError, match="learning_rat"):
        train(typo, tmp_path / "typo", verbose=0)
