"""The RLlib example (:mod:`train.rllib_selfplay`): the two-player game through RLlib's
``ParallelPettingZooEnv``, one PPO policy per side.

Skipped without Ray's RLlib (``pip install -e ".[rllib]"``). The training tests start
one local Ray instance (about 15 s on a 2-core machine) and are marked slow.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray.rllib")
pytest.importorskip("torch")

import ray  # noqa: E402
from ray.tune.registry import register_env  # noqa: E402

from train import rllib_selfplay  # noqa: E402
from train.rllib_selfplay import (  # noqa: E402
    ENV_NAME,
    POLICIES,
    build_config,
    evaluate,
    greedy_actions,
    load_policies,
    make_env,
    policy_for_agent,
    side_returns,
)
from vformation_env.parallel_env import ATTACKER, CONTROLLER  # noqa: E402

#: A short game and tiny batches: one iteration is a fraction of a second.
SMALL = {
    "game": "random_displacement",
    "env_kwargs": {"max_cycles": 5},
    "train_batch_size": 40,
    "minibatch_size": 20,
    "num_epochs": 1,
    "hidden": (8,),
    "seed": 0,
}


def _weights(algo, policy: str) -> dict[str, np.ndarray]:
    """A copy of the parameters of one side's RLModule in the learner (the env runners
    hold an inference-only copy, without the value function)."""
    state = algo.learner_group.get_weights([policy])[policy]
    return {k: np.array(v, copy=True) for k, v in state.items()}


def test_the_wrapper_steps_the_game_and_renders() -> None:
    env = make_env(
        {
            "game": "random_displacement",
            "render_mode": "rgb_array",
            "max_cycles": 3,
            "obs_mode": "relative",
            "action_mode": "normalized",
        }
    )
    assert set(env.observation_space.spaces) == set(POLICIES)
    assert set(env.action_space.spaces) == set(POLICIES)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(POLICIES)
    assert env.observation_space.contains(obs)
    env.action_space.seed(0)
    for step in range(3):
        obs, rewards, terminateds, truncateds, infos = env.step(env.action_space.sample())
        assert set(rewards) == set(POLICIES)
        assert rewards[CONTROLLER] == pytest.approx(-rewards[ATTACKER])
        assert env.observation_space.contains(obs)
        assert truncateds["__all__"] == (step == 2)  # max_cycles=3 cuts the game
        assert not terminateds["__all__"]
    frame = env.render()  # the wrapper calls par_env.render(self.render_mode)
    assert frame.shape == (480, 640, 3)
    assert frame.dtype == np.uint8
    assert frame.std() > 0
    env.close()


def test_render_without_a_render_mode_returns_none() -> None:
    env = make_env({"game": "random_displacement"})
    env.reset(seed=1)
    with pytest.warns(UserWarning, match="render"):
        assert env.render() is None


def test_make_env_refuses_a_game_with_one_agent() -> None:
    with pytest.raises(ValueError, match="needs both"):
        make_env({"game": "reach"})


def test_policy_mapping_is_one_policy_per_side() -> None:
    assert [policy_for_agent(a, None) for a in (CONTROLLER, ATTACKER)] == list(POLICIES)
    with pytest.raises(ValueError, match="agent_id"):
        policy_for_agent("referee", None)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"game": "reach"}, "game"),
        ({"minibatch_size": 900}, "minibatch_size"),
        ({"num_env_runners": -1}, "num_env_runners"),
        ({"lr": 0.0}, "lr"),
        ({"hidden": ()}, "hidden"),
        ({"env_kwargs": {"M": -1.0}}, "M"),
        ({"env_kwargs": {"game": "reach"}}, "game"),
    ],
)
def test_build_config_refuses_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build_config(**kwargs)


def test_side_returns_reads_both_sides() -> None:
    result = {"env_runners": {"agent_episode_returns_mean": {CONTROLLER: -1.5}}}
    returns = side_returns(result)
    assert returns[CONTROLLER] == -1.5
    assert math.isnan(returns[ATTACKER])


def test_load_policies_needs_both_sides(tmp_path: Path) -> None:
    (tmp_path / "learner_group" / "learner" / "rl_module" / CONTROLLER).mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="attacker"):
        load_policies(tmp_path)


def test_main_without_a_valid_argument_exits_2(capsys) -> None:
    with pytest.raises(SystemExit) as err:
        rllib_selfplay.main(["--minibatch-size", "500", "--train-batch-size", "100"])
    assert err.value.code == 2
    assert "minibatch_size" in capsys.readouterr().err


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray instance for the module's training tests."""
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    register_env(ENV_NAME, make_env)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_one_iteration_trains_both_policies_and_checkpoints(local_ray, tmp_path: Path) -> None:
    algo = build_config(**SMALL).build_algo()
    try:
        before = {p: _weights(algo, p) for p in POLICIES}
        result = algo.train()
        after = {p: _weights(algo, p) for p in POLICIES}
        path = Path(algo.save_to_path(str(tmp_path / "checkpoint")))
    finally:
        algo.stop()
    for policy in POLICIES:
        changed = [
            k for k in before[policy] if not np.array_equal(before[policy][k], after[policy][k])
        ]
        assert changed, f"the {policy}'s weights did not change"
    learners = result["learners"]
    for policy in POLICIES:
        assert learners[policy]["num_module_steps_trained"] > 0
    returns = side_returns(result)
    assert all(math.isfinite(r) for r in returns.values())
    assert returns[CONTROLLER] == pytest.approx(-returns[ATTACKER])  # zero-sum
    assert result["env_runners"]["episode_len_mean"] == 5  # max_cycles
    policies = load_policies(path)
    for policy in POLICIES:
        restored = policies[policy].get_state()
        for key, value in after[policy].items():
            np.testing.assert_allclose(np.asarray(restored[key]), value)
    env = make_env({"game": "random_displacement"}).par_env
    observations, _ = env.reset(seed=3)
    actions = greedy_actions(policies, observations)
    for agent, action in actions.items():
        assert env.action_space(agent).contains(action)
    # the sides' own networks: different actions for the same state
    assert not np.array_equal(actions[CONTROLLER], actions[ATTACKER])
    # greedy: the same observation gives the same action
    np.testing.assert_array_equal(
        greedy_actions(policies, observations)[CONTROLLER], actions[CONTROLLER]
    )
    played = evaluate(policies, {"game": "random_displacement", "max_cycles": 4}, games=2)
    assert played["games"] == 2
    assert 0 <= played["controller_wins"] <= 2
    assert played["returns"][CONTROLLER] == pytest.approx(-played["returns"][ATTACKER])


@pytest.mark.slow
def test_the_command_line_prints_both_sides_and_saves(local_ray, tmp_path, capsys) -> None:
    out = tmp_path / "run"
    argv = [
        "--iterations",
        "2",
        "--train-batch-size",
        "40",
        "--minibatch-size",
        "20",
        "--num-epochs",
        "1",
        "--hidden",
        "8",
        "--env-kwargs",
        '{"max_cycles": 5, "M": 1.0}',
        "--eval-games",
        "1",
        "--out",
        str(out),
    ]
    assert rllib_selfplay.main(argv) == 0
    printed = capsys.readouterr().out
    assert "controller" in printed and "attacker" in printed
    report = json.loads((out / "rllib_selfplay.json").read_text())
    assert [row["iteration"] for row in report["history"]] == [1, 2]
    assert [row["env_steps"] for row in report["history"]] == [40, 80]
    for row in report["history"]:
        assert row["returns"][CONTROLLER] == pytest.approx(-row["returns"][ATTACKER])
    assert report["config"]["env_kwargs"] == {"max_cycles": 5, "M": 1.0}
    assert report["evaluation"]["games"] == 1
    assert "greedy play, 1 games" in printed
    assert (out / "checkpoint" / "rllib_checkpoint.json").is_file()
    assert ray.is_initialized()  # train() leaves a Ray instance it did not start
    assert rllib_selfplay.main(argv) == 1  # an existing checkpoint needs --overwrite
    assert "--overwrite" in capsys.readouterr().err
