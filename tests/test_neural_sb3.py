"""PPO fine-tuning of a distilled per-bird controller (``--init``): the SB3 policy, the
trained model and its exported actor."""

import json

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402

import vformation_env  # noqa: E402, F401  (registers the ids)
from agents.neural import NeuralController, PerBirdPolicy, act_policy, load_policy, save_policy  # noqa: E402
from agents.neural_sb3 import PerBirdActorCriticPolicy, actor_spec, decode_view  # noqa: E402
from agents.sb3 import SB3Player  # noqa: E402
from train.config import TrainConfig  # noqa: E402
from train.training import train  # noqa: E402
from train.vec_env import GymnasiumVecEnv, make_vector_env  # noqa: E402
from vformation_env.config import FlockConfig  # noqa: E402
from vformation_env.games import make_game_spec  # noqa: E402
from vformation_env.match import play_match  # noqa: E402

torch.set_num_threads(1)
ENV_ID = "vformation/RemoveBirds-v0"
KWARGS = {"removed": [2], "obs_mode": "relative", "action_mode": "normalized"}
SPEC = make_game_spec("remove_birds", removed=(2,))


@pytest.fixture(scope="module")
def per_bird_dir(tmp_path_factory):
    """A small per-bird model with random weights and a fitted normalisation."""
    torch.manual_seed(3)
    policy = PerBirdPolicy(hidden=8, n_birds=7)
    env = gym.make(ENV_ID, removed=[2], obs_mode="full", action_mode="raw")
    states = []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        states.append(obs)
    pos = np.stack([o["pos"] for o in states])
    vel = np.stack([o["vel"] for o in states])
    alive = np.stack([o["alive"] for o in states]).astype(bool)
    t = np.zeros(len(states))
    policy.fit_normalisation(*(torch.as_tensor(x) for x in (pos, vel, alive, t, t)))
    return save_policy(policy, tmp_path_factory.mktemp("pb") / "model", 1.0, {"test": True})


def model_on(path, n_envs=4):
    spec, state = actor_spec(path)
    venv = GymnasiumVecEnv(make_vector_env(ENV_ID, KWARGS, n_envs), info_keys=())
    model = PPO(
        PerBirdActorCriticPolicy,
        venv,
        policy_kwargs={"actor": spec, "log_std_init": -5.0},
        n_steps=16,
        batch_size=32,
        seed=0,
    )
    model.policy.per_bird.load_state_dict(state)
    return model


def test_decode_view_inverts_the_learning_view():
    env = gym.make(ENV_ID, removed=[2])
    obs, _ = env.reset(seed=1)
    pos, vel, alive, t, attacking = decode_view(torch.as_tensor(obs[None]), 7)
    assert alive[0].tolist() == [True, False, True, True, True, True, True]
    full = env.unwrapped.full_observation
    w = np.asarray(full["alive"], bool)
    c = full["pos"][w].mean(0)
    # distances are frame-free: compare them with the world's
    got = torch.cdist(pos[0, w], pos[0, w]).numpy()
    want = np.linalg.norm(full["pos"][w][:, None] - full["pos"][w][None], axis=-1)
    np.testing.assert_allclose(got, want, atol=1e-5)
    np.testing.assert_allclose(pos[0, w].numpy().mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(
        torch.linalg.vector_norm(vel[0, w], dim=-1).numpy(),
        np.linalg.norm(full["vel"][w], axis=-1),
        rtol=1e-5,
    )
    assert c.shape == (2,) and float(t[0]) == 0.0 and float(attacking[0]) == 0.0


def test_sb3_policy_plays_the_distilled_network_exactly(per_bird_dir):
    """The deterministic PPO action is the per-bird network's: the same game, through the
    learning view, as the network played on the full observation (the first steps: a
    random network soon scatters the flock, and float32 rounding then grows)."""
    model = model_on(per_bird_dir)
    policy, _ = load_policy(per_bird_dir)

    def play(view: bool):
        kwargs = {} if view else {"obs_mode": "full", "action_mode": "raw"}
        env = gym.make(ENV_ID, removed=[2], **kwargs)
        obs, info = env.reset(seed=4)
        js = []
        for _ in range(5):
            if view:
                action = model.predict(obs, deterministic=True)[0]
            else:
                action = act_policy(policy, obs, env.unwrapped.game_spec)
            obs, _, term, trunc, info = env.step(action)
            js.append(info["J"])
            if term or trunc:
                break
        return np.array(js)

    np.testing.assert_allclose(play(True), play(False), rtol=1e-4)


def test_saved_model_keeps_the_actor_and_its_normalisation(per_bird_dir, tmp_path):
    model = model_on(per_bird_dir)
    with torch.no_grad():
        for p in model.policy.per_bird.parameters():
            p.add_(0.01)
    model.save(tmp_path / "model.zip")
    again = PPO.load(tmp_path / "model.zip")
    obs = np.stack([gym.make(ENV_ID, removed=[2]).reset(seed=s)[0] for s in range(3)])
    a = model.predict(obs, deterministic=True)[0]
    b = again.predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(a, b)
    assert np.abs(a).max() > 0


def test_config_refuses_init_where_it_cannot_fine_tune(per_bird_dir):
    base = {"env_id": ENV_ID, "init_from": str(per_bird_dir)}
    with pytest.raises(ValueError, match="algo 'ppo'"):
        TrainConfig(**base, algo="sac")
    with pytest.raises(ValueError, match="action_scale 1"):
        TrainConfig(**base, action_scale=0.02)
    with pytest.raises(ValueError, match="a controller id"):
        TrainConfig(env_id="vformation/AttackAMPC-v0", init_from=str(per_bird_dir))
    with pytest.raises(ValueError, match="a model directory path"):
        TrainConfig(env_id=ENV_ID, init_from=3)


def test_init_from_a_flat_model_is_refused(tmp_path):
    from agents.neural import FlatPolicy

    path = save_policy(FlatPolicy(7, hidden=8), tmp_path / "flat", 1.0)
    with pytest.raises(ValueError, match="'flat' model"):
        actor_spec(path)


def test_fine_tune_saves_a_model_and_an_actor_that_play_the_same_game(per_bird_dir, tmp_path):
    config = TrainConfig(
        env_id=ENV_ID,
        env_kwargs=KWARGS,
        n_envs=8,
        timesteps=8 * 16 * 2,
        hyperparams={"n_steps": 16, "batch_size": 64, "n_epochs": 1, "learning_rate": 1e-3},
        policy_kwargs={"log_std_init": -3.0},
        learner="batched",
        init_from=str(per_bird_dir),
        eval_episodes=1,
    )
    data = train(config, tmp_path, verbose=0)
    assert data["init_from"] == str(per_bird_dir) and data["actor"] == "actor"
    assert json.loads((tmp_path / "config.json").read_text())["train"]["init_from"] == str(
        per_bird_dir
    )
    before, _ = load_policy(per_bird_dir)
    after, header = load_policy(tmp_path / "actor")
    assert header["training"]["fine_tuned_from"] == str(per_bird_dir)
    moved = [
        float((a - b).abs().max())
        for a, b in zip(after.state_dict().values(), before.state_dict().values(), strict=True)
    ]
    assert max(moved) > 0  # PPO changed the network
    sb3 = play_match(SPEC, SB3Player(tmp_path / "model.zip", SPEC), None, seed=2)
    nn_ = play_match(SPEC, NeuralController(tmp_path / "actor", SPEC), None, seed=2)
    # float32 views: the same first steps (a barely trained network soon scatters the flock)
    np.testing.assert_allclose(sb3.J[:5], nn_.J[:5], rtol=1e-4)
    # the exported actor plays another flock size
    spec9 = make_game_spec("remove_birds", removed=(3,), flock=FlockConfig(n_birds=9))
    record = play_match(spec9, NeuralController(tmp_path / "actor", spec9), None, seed=0)
    assert np.isfinite(record.final_J)


def test_committed_distilled_controller_wins_its_games():
    """The committed ``distilled`` model (docs/distill.md: one network distilled from the
    RBG and the RDG networks on seven datasets, each bird seeing its 3 nearest) through
    the registry and the match loop: RBG with bird 2 removed, RDG at M = 0.75 and RBG
    with bird 3 removed from a flock of 9 (trained on 7 only), five seeded games each."""
    from vformation.registry import DISTILLED_MODEL, make_controller, make_player

    header = json.loads((DISTILLED_MODEL / "model.json").read_text())
    assert header["arch"] == "per_bird" and header["neighbours"] == 3
    assert len(header["training"]["options"]["also"]) == 6 and header["n_birds"] == 7
    nine = FlockConfig(n_birds=9)
    for spec in (
        make_game_spec("rbg", removed=(2,)),
        make_game_spec("rdg", M=0.75),
        make_game_spec("rbg", removed=(3,), flock=nine),
    ):
        player = make_controller("distilled", spec)
        attacker = make_player("attacker", "random", spec) if spec.attack_window else None
        records = [play_match(spec, player, attacker, seed=seed) for seed in range(5)]
        assert all(r.won for r in records), (spec.name, [r.final_J for r in records])
