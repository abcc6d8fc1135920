"""AttackerVectorEnv: the attacker's side of K flocks against one batched controller,
its ids' vector entry points and the batched learner on it."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import vformation_env  # noqa: F401  (registers the ids)
from agents.neural import TORCH_BATCH, NeuralController
from agents.sb3 import SB3Player
from train.config import TrainConfig, resolve_vec_env
from train.training import train
from vformation.envs import has_vector_env, make_attacker_vector_env
from vformation.registry import DISTILLED_MODEL
from vformation_env.attacker_vector_env import AttackerVectorEnv
from vformation_env.games import make_game_spec
from vformation_env.gym_envs import AttackerEnv
from vformation_env.match import play_match

GAMES = [
    ("ampc_attack", {"M": 1.0}),
    ("energy", {}),
    ("collision", {"channel": "spoof"}),
    ("collision", {"channel": "bird"}),
]


def controller(spec):
    return NeuralController(DISTILLED_MODEL, spec)


@pytest.mark.parametrize(("game", "params"), GAMES, ids=[f"{g}-{p}" for g, p in GAMES])
def test_each_flock_plays_the_single_environments_game(game, params):
    spec = make_game_spec(game, **params)
    venv = AttackerVectorEnv(3, spec, controller(spec), parallel=False)
    obs, _ = venv.reset(seed=7)
    singles = []
    for k in range(3):
        env = AttackerEnv(spec, controller(spec))
        first, _ = env.reset(options={"state": venv.flock_state(k)})
        np.testing.assert_allclose(first, obs[k], rtol=1e-6, atol=1e-6)
        singles.append(env)
    rng = np.random.default_rng(1)
    for _ in range(spec.max_steps):
        actions = rng.uniform(-1, 1, (3, *venv.single_action_space.shape)).astype(np.float32)
        obs, rewards, term, trunc, info = venv.step(actions)
        for k, env in enumerate(singles):
            o, r, te, tr, inf = env.step(actions[k])
            # float32 network arithmetic in batches of 3 and of 1: rounding only
            np.testing.assert_allclose(o, obs[k], rtol=1e-4, atol=1e-4)
            np.testing.assert_allclose(r, rewards[k], rtol=1e-4, atol=1e-6)
            assert (te, tr, inf["outcome"]) == (term[k], trunc[k], info["outcome"][k])
        if (term | trunc).any():
            break  # NEXT_STEP: the finished flocks restart at the next step
    assert venv.agent_side == "attacker"


def test_act_batch_is_act_per_flock_on_both_paths():
    spec = make_game_spec("ampc_attack", M=1.0)
    player = controller(spec)
    venv = AttackerVectorEnv(TORCH_BATCH + 3, spec, player, parallel=False)
    venv.reset(seed=0)
    for _ in range(3):
        venv.step(np.random.default_rng(0).uniform(-1, 1, (TORCH_BATCH + 3, 14)))
    batch = venv._batch  # noqa: SLF001
    big = batch.full_observations(seen=True)  # torch path
    small = {key: value[:5] for key, value in big.items()}  # NumPy path
    want = np.stack([player.act(batch.full_observation(k, seen=True))[0] for k in range(5)])
    np.testing.assert_allclose(player.act_batch(big)[:5], want, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(player.act_batch(small), want, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="batched observation"):
        player.act_batch({**small, "step": small["step"][:2]})
    with pytest.raises(ValueError, match="dict of arrays 'pos'"):
        player.act_batch({"pos": small["pos"]})


def test_vector_entry_points_and_their_refusals():
    venv = gym.make_vec(
        "vformation/AttackAMPC-v0",
        num_envs=4,
        vectorization_mode="vector_entry_point",
        opponent="distilled",
        M=0.5,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    assert isinstance(venv, AttackerVectorEnv) and venv.game_spec.displacement_bound == 0.5
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    for env_id in ("vformation/AttackEnergy-v0", "vformation/AttackHeading-v0"):
        assert isinstance(
            gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", opponent="distilled"),
            AttackerVectorEnv,
        )
    with pytest.raises(ValueError, match="batched controller.*'ampc'.*sync"):
        gym.make_vec("vformation/AttackAMPC-v0", 2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="fast=True"):
        make_attacker_vector_env("vformation/AttackAMPC-v0", 2, opponent="distilled", fast=True)
    spec = make_game_spec("ampc_attack")
    with pytest.raises(ValueError, match="act_batch"):
        AttackerVectorEnv(2, spec, object())
    with pytest.raises(ValueError, match="needs a batched controller"):
        AttackerVectorEnv(2, spec)
    rbg = make_game_spec("remove_birds", removed=None)
    with pytest.raises(ValueError, match="displaces birds, not 'remove_birds'"):
        AttackerVectorEnv(2, rbg, controller(rbg))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 14)))


def test_auto_picks_the_vector_path_only_against_a_batched_controller():
    env_id = "vformation/AttackAMPC-v0"
    assert has_vector_env(env_id, {"opponent": "distilled"})
    assert has_vector_env(env_id, {"opponent": f"nn:{DISTILLED_MODEL}"})
    assert not has_vector_env(env_id, {"opponent": "mpc"})
    assert not has_vector_env(env_id, {})  # the id's default, AMPC
    assert has_vector_env("vformation/Reach-v0")
    assert not has_vector_env("vformation/AMPCAttack-v0")
    assert resolve_vec_env(env_id, "auto", {"opponent": "distilled"}) == "vector"
    assert resolve_vec_env(env_id, "auto", {"opponent": "zero"}) == "dummy"


#: The RBG network (docs/distill.md): it loses the AMPC game even to noise.
RBG_NETWORK = DISTILLED_MODEL.parent / "finetune_rbg_bird4" / "actor"


def test_batched_learner_trains_an_attacker_that_plays_the_match(tmp_path):
    config = TrainConfig(
        env_id="vformation/AttackAMPC-v0",
        env_kwargs={"M": 1.0, "opponent": f"nn:{RBG_NETWORK}"},
        n_envs=16,
        timesteps=16 * 16 * 6,
        hyperparams={"n_steps": 16, "batch_size": 128, "n_epochs": 1},
        learner="batched",
        eval_episodes=2,
    )
    data = train(config, tmp_path, verbose=0)
    assert data["vec_env"] == "vector" and data["timesteps"] == 1536
    # 96 steps of each flock, games of at most 40 steps: at least two finished in each;
    # the wins counted are the attacker's (the RBG network loses to noise)
    assert data["train_episodes"] >= 32
    assert data["train_win_rate"] > 0.5
    spec = make_game_spec("ampc_attack", M=1.0)
    record = play_match(
        spec,
        NeuralController(RBG_NETWORK, spec),
        SB3Player(tmp_path / "model.zip", spec, role="attacker"),
        seed=3,
    )
    assert record.steps > 0 and np.isfinite(record.final_J)


def test_a_saved_sb3_controller_plays_batched_as_it_plays_each_flock():
    path = "results/rl/ppo_rdg_M0.5_batched/model.zip"
    spec = make_game_spec("ampc_attack", M=1.0)
    venv = make_attacker_vector_env(
        "vformation/AttackAMPC-v0", 6, opponent=f"sb3:{path}", M=1.0, parallel=False
    )
    venv.reset(seed=0)
    for _ in range(4):
        venv.step(np.random.default_rng(2).uniform(-1, 1, (6, 14)))
    batch = venv._batch  # noqa: SLF001
    player = SB3Player(path, spec)
    want = np.stack([player.act(batch.full_observation(k, seen=True))[0] for k in range(6)])
    got = player.act_batch(batch.full_observations(seen=True))
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)  # float32 batch rounding
    with pytest.raises(ValueError, match="deterministic controller"):
        SB3Player(path, spec, deterministic=False).act_batch(batch.full_observations())
    with pytest.raises(ValueError, match="batched observation of 7 birds"):
        player.act_batch({**batch.full_observations(), "pos": np.zeros((6, 9, 2))})


def test_an_attacker_learns_against_several_controllers_in_one_rollout(tmp_path):
    rdg_ppo = "sb3:results/rl/ppo_rdg_M0.5_batched/model.zip"
    base = dict(
        env_id="vformation/AttackAMPC-v0",
        env_kwargs={"M": 1.0, "opponent": "distilled"},
        n_envs=8,
        learner="batched",
    )
    with pytest.raises(ValueError, match=r"mix\[0\].env_id must be an attacker id"):
        TrainConfig(**base, mix=[{"env_id": "vformation/AttackAMPC-v0", "n_envs": 4}])
    with pytest.raises(ValueError, match=r"mix\[0\].env_id must be an attacker id"):
        TrainConfig(**base, mix=[{"env_id": "vformation/RemoveBirds-v0", "n_envs": 4}])
    config = TrainConfig(
        **base,
        mix=[
            {
                "env_id": "vformation/AttackAMPC-v0",
                "env_kwargs": {"M": 1.0, "opponent": rdg_ppo},
                "n_envs": 8,
            }
        ],
        timesteps=16 * 16 * 6,
        hyperparams={"n_steps": 16, "batch_size": 128, "n_epochs": 1},
        eval_episodes=1,
    )
    data = train(config, tmp_path, verbose=0)
    assert data["timesteps"] == 1536 and data["train_episodes"] >= 32


def test_learned_attacker_by_name():
    from vformation.registry import LEARNED_ATTACKER, make_attacker

    spec = make_game_spec("ampc_attack", M=1.0)
    player = make_attacker("learned", spec)
    assert isinstance(player, SB3Player) and player.path == LEARNED_ATTACKER
    assert player.deterministic is False  # LEARNED_ATTACKER_OPTIONS
    assert make_attacker("learned", spec, deterministic=True).deterministic is True
    record = play_match(spec, controller(spec), player, seed=0)
    assert record.steps > 0
    with pytest.raises(ValueError, match="unknown controller 'learned'"):
        from vformation.registry import make_controller

        make_controller("learned", spec)


def test_learned_attacker_is_keyed_by_its_model(tmp_path, monkeypatch):
    # a retrained committed attacker must not be answered from the old one's stored games
    import shutil

    from vformation import registry
    from vformation.experiments import MODEL_DIGEST_KEY, Experiment

    entry = Experiment("ampc", {"M": 1.0}, attacker="learned").to_config()["attacker"]
    digest = entry[MODEL_DIGEST_KEY]
    sb3 = Experiment("ampc", {"M": 1.0}, attacker=f"sb3:{registry.LEARNED_ATTACKER}")
    assert sb3.to_config()["attacker"][MODEL_DIGEST_KEY] == digest  # the same two files
    copy = tmp_path / "learned"
    shutil.copytree(registry.LEARNED_ATTACKER.parent, copy)
    monkeypatch.setattr(registry, "LEARNED_ATTACKER", copy / "model.zip")
    assert (
        Experiment("ampc", {"M": 1.0}, attacker="learned").to_config()["attacker"][MODEL_DIGEST_KEY]
        == digest
    )
    (copy / "model.zip").write_bytes((copy / "model.zip").read_bytes() + b"\0")
    changed = Experiment("ampc", {"M": 1.0}, attacker="learned").to_config()["attacker"]
    assert changed[MODEL_DIGEST_KEY] != digest
