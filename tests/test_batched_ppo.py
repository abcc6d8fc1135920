"""train.batched_ppo: the same PPO as Stable-Baselines3's, on the vector env's arrays."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.logger import Logger  # noqa: E402

from agents.sb3 import SB3Player  # noqa: E402
from train.batched_ppo import BatchedPPO  # noqa: E402
from train.config import TrainConfig  # noqa: E402
from train.training import train  # noqa: E402
from train.vec_env import GymnasiumVecEnv, make_vector_env  # noqa: E402
from vformation_env.games import make_game_spec  # noqa: E402
from vformation_env.match import play_match  # noqa: E402

ENV_ID = "vformation/RemoveBirds-v0"
KWARGS = {"removed": [2]}


def _learner(
    n_envs: int = 6,
    n_steps: int = 8,
    *,
    budget_end: str = "terminal",
    **ppo_kwargs,
) -> BatchedPPO:
    venv = make_vector_env(ENV_ID, KWARGS, n_envs)
    model = PPO(
        "MlpPolicy",
        GymnasiumVecEnv(venv, info_keys=()),
        n_steps=n_steps,
        seed=0,
        policy_kwargs={"log_std_init": -1.0, "net_arch": [16, 16]},
        **{"batch_size": 16, "n_epochs": 3, **ppo_kwargs},
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    learner = BatchedPPO(model, venv, action_scale=0.05, budget_end=budget_end, seed=3)
    learner.reset()
    return learner


def _params(model: PPO) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def test_returns_and_update_equal_sb3_on_the_same_rollout() -> None:
    # past the 40-step budget: episodes end inside; value clipping and entropy on
    learner = _learner(n_steps=45, clip_range_vf=0.1, ent_coef=0.01)
    model = learner.model
    assert learner.collect_rollout()
    roll = learner.rollout
    assert roll.episode_starts[1:].sum() > 0
    # SB3's buffer with the same samples
    buf = model.rollout_buffer
    buf.reset()
    buf.observations[:] = roll.obs.numpy()
    buf.actions[:] = roll.actions.numpy()
    buf.rewards[:] = roll.rewards.numpy()
    buf.episode_starts[:] = roll.episode_starts.numpy()
    buf.values[:] = roll.values.numpy()
    buf.log_probs[:] = roll.log_probs.numpy()
    buf.full = True
    with torch.no_grad():
        last = learner._heads(torch.as_tensor(learner._last_obs))[1]
    buf.compute_returns_and_advantage(last.reshape(-1, 1), learner._last_starts)
    np.testing.assert_allclose(buf.advantages, roll.advantages.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(buf.returns, roll.returns.numpy(), rtol=1e-5, atol=1e-6)

    start = copy.deepcopy(model.policy.state_dict())
    opt_start = copy.deepcopy(model.policy.optimizer.state_dict())
    np.random.seed(11)  # noqa: NPY002  (both draw minibatches from the global generator)
    model.train()
    sb3 = _params(model)
    model.policy.load_state_dict(start)
    model.policy.optimizer.load_state_dict(opt_start)
    np.random.seed(11)  # noqa: NPY002  (both draw minibatches from the global generator)
    stats = learner.update()
    ours = _params(model)
    changed = False
    for key, value in sb3.items():
        torch.testing.assert_close(ours[key], value, rtol=1e-4, atol=1e-6)
        changed |= not torch.equal(value, start[key])
    assert changed  # the update moved the weights, and both moved them alike
    assert stats["clip_range"] == pytest.approx(0.2)
    assert np.isfinite(stats["value_loss"]) and 0 <= stats["clip_fraction"] <= 1


def test_rollout_is_what_the_environment_saw() -> None:
    learner = _learner(n_envs=4, n_steps=44)
    seen: list[np.ndarray] = []
    step = learner.venv.step

    def spy(actions):
        seen.append(np.array(actions))
        return step(actions)

    learner.venv.step = spy
    obs0 = learner._last_obs.copy()
    assert learner.collect_rollout()
    roll = learner.rollout
    np.testing.assert_array_equal(roll.obs[0].numpy(), obs0)
    clipped = np.clip(roll.actions.numpy(), -1.0, 1.0) * np.float32(0.05)
    np.testing.assert_allclose(np.stack(seen), clipped, rtol=1e-6)
    # RBG's budget is 40 steps: every flock restarts after step 40, and only then
    starts = roll.episode_starts.numpy()
    assert (starts[0] == 1).all() and (starts[40] == 1).all()
    assert starts[1:40].sum() == 0 and starts[41:].sum() == 0
    assert learner.episodes == 4


def test_bootstrap_adds_the_value_of_the_final_observation() -> None:
    rewards = {}
    for end in ("terminal", "bootstrap"):
        learner = _learner(n_envs=3, n_steps=40, budget_end=end)
        finals = []
        step = learner.venv.step

        def spy(actions, step=step, finals=finals):
            out = step(actions)
            if "final_obs" in out[4]:
                finals.append(np.stack(out[4]["final_obs"][out[4]["_final_obs"]]))
            return out

        learner.venv.step = spy
        assert learner.collect_rollout()
        rewards[end] = roll = learner.rollout.rewards.numpy()
        if end == "bootstrap":
            with torch.no_grad():
                v = learner._heads(torch.as_tensor(finals[0], dtype=torch.float32))[1].numpy()
            expected = rewards["terminal"][-1] + learner.model.gamma * v
            np.testing.assert_allclose(roll[-1], expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(rewards["terminal"][:-1], rewards["bootstrap"][:-1])


def test_callback_can_stop_and_sees_finished_episodes() -> None:
    class StopAfter(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.finished = 0
            self.calls = 0

        def _on_step(self) -> bool:
            self.calls += 1
            self.finished += len(self.locals["dones"])
            for info in self.locals["infos"]:
                assert info["outcome"] in ("controller", "attacker", "undecided")
            return self.calls < 50

    learner = _learner(n_envs=4, n_steps=16)
    callback = StopAfter()
    learner.learn(10_000, callback=callback)
    assert callback.calls == 50
    assert learner.model.num_timesteps == 50 * 4
    assert callback.finished == 4  # the 40-step games of 4 flocks


def test_refuses_what_it_does_not_run() -> None:
    learner = _learner()
    with pytest.raises(ValueError, match="SAME_STEP"):
        BatchedPPO(learner.model, make_vector_env_next_step())
    for scale in (0.0, 1.5, "0.1", float("nan")):
        with pytest.raises(ValueError, match="action_scale"):
            BatchedPPO(learner.model, learner.venv, action_scale=scale)
    with pytest.raises(ValueError, match="budget_end"):
        BatchedPPO(learner.model, learner.venv, budget_end="never")
    with pytest.raises(ValueError, match="environments but the model"):
        BatchedPPO(learner.model, make_vector_env(ENV_ID, KWARGS, 2))
    with pytest.raises(ValueError, match="total_timesteps"):
        learner.learn(0)


def make_vector_env_next_step():
    import gymnasium as gym

    return gym.make_vec(
        ENV_ID,
        num_envs=6,
        vectorization_mode="vector_entry_point",
        obs_mode="relative",
        action_mode="normalized",
    )


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"algo": "sac"}, "algo 'ppo'"),
        ({"vec_env": "dummy"}, "vec_env 'vector'"),
        ({"reward": "log_j"}, "reward 'env'"),
        ({"learner": "jax"}, "learner must be one of"),
    ],
)
def test_config_refuses_batched_outside_the_vector_path(changes, match) -> None:
    kwargs = {"env_id": ENV_ID, "learner": "batched", **changes}
    with pytest.raises(ValueError, match=match):
        TrainConfig(**kwargs)


def test_train_batched_saves_a_model_that_plays(tmp_path) -> None:
    config = TrainConfig(
        env_id=ENV_ID,
        env_kwargs=KWARGS,
        n_envs=8,
        timesteps=8 * 16 * 3,
        hyperparams={"n_steps": 16, "batch_size": 64, "n_epochs": 2},
        policy_kwargs={"net_arch": [16, 16]},
        action_scale=0.02,
        learner="batched",
        eval_episodes=2,
    )
    data = train(config, tmp_path, verbose=0)
    assert data["learner"] == "batched" and data["vec_env"] == "vector"
    assert data["timesteps"] == 8 * 16 * 3
    assert data["final_eval"]["episodes"] == 2
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["train"]["learner"] == "batched"
    assert (tmp_path / "best_model.zip").exists() and (tmp_path / "progress.csv").exists()
    spec = make_game_spec("remove_birds", removed=(2,))
    first = play_match(spec, SB3Player(tmp_path / "model.zip", spec), None, seed=5)
    again = play_match(spec, SB3Player(tmp_path / "model.zip", spec), None, seed=5)
    assert first.final_J == again.final_J and np.isfinite(first.final_J)


def test_committed_batched_rbg_controller_wins_its_games() -> None:
    """The committed model of docs/rl.md, played through the match loop."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "results/rl/ppo_rbg_bird2_batched"
    saved = json.loads((path / "config.json").read_text())
    assert saved["train"]["learner"] == "batched"
    assert saved["hyperparams"] == {"n_steps": 16, "batch_size": 1024, "n_epochs": 3}
    assert saved["train"]["n_envs"] == 512 and saved["action_scale"] == 0.02
    spec = make_game_spec("remove_birds", removed=(2,))
    player = SB3Player(path / "model.zip", spec)
    records = [play_match(spec, player, None, seed=seed) for seed in range(5)]
    assert all(r.won for r in records), [r.final_J for r in records]


def test_learning_is_reproducible_from_the_seed() -> None:
    weights = []
    for _ in range(2):
        venv = make_vector_env(ENV_ID, KWARGS, 4)
        model = PPO(
            "MlpPolicy",
            GymnasiumVecEnv(venv, info_keys=()),
            n_steps=8,
            batch_size=16,
            n_epochs=2,
            seed=7,
            policy_kwargs={"net_arch": [8, 8]},
        )
        BatchedPPO(model, venv, action_scale=0.05, seed=7).learn(4 * 8 * 3, log_interval=0)
        weights.append(_params(model))
    for key, value in weights[0].items():
        torch.testing.assert_close(weights[1][key], value, rtol=0, atol=0)
