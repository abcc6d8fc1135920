"""RL baselines: the learning-view conversions, the SB3 vector-env adapter, training on
every id, saved models acting through the policy API and the SMC harness, self-play."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from agents.sb3 import (  # noqa: E402
    SB3Player,
    decode_acceleration,
    decode_displacement,
    encode_acceleration,
    encode_displacement,
    learning_view,
    load_config,
    removal_mask,
    removal_scores,
    world_flock,
)
from agents.simple import ZeroController  # noqa: E402
from train.config import TrainConfig  # noqa: E402
from train.selfplay import selfplay  # noqa: E402
from train.training import train  # noqa: E402
from train.vec_env import GymnasiumVecEnv, TwoPlayerVecEnv, make_env, make_vec_env  # noqa: E402
from train.wrappers import LogJReward  # noqa: E402
from vformation.experiments import Experiment, run_experiment  # noqa: E402
from vformation.registry import make_player  # noqa: E402
from vformation.smc import RunOptions, Store, game_seed_sequence  # noqa: E402
from vformation_env.config import FlockConfig  # noqa: E402
from vformation_env.games import make_game_spec  # noqa: E402
from vformation_env.gym_envs import AttackerEnv, ControllerEnv  # noqa: E402
from vformation_env.match import play_match  # noqa: E402

FAST_PPO = {"n_steps": 128, "batch_size": 128, "n_epochs": 2}


def _random_flock(rng, n_birds=7, dead=()):
    pos = rng.uniform(-5, 5, (n_birds, 2))
    vel = rng.uniform(-1, 1, (n_birds, 2))
    alive = np.ones(n_birds, dtype=bool)
    alive[list(dead)] = False
    return pos, vel, alive


# ------------------------------------------------------------------ conversions
@pytest.mark.parametrize(
    "game, kwargs",
    [("reach", {}), ("remove_birds", {"removed": (3,)}), ("random_displacement", {"M": 1.0})],
)
def test_learning_view_is_the_environments_view(game, kwargs):
    attacker = None
    spec = make_game_spec(game, **kwargs)
    if game == "random_displacement":
        attacker = make_player("attacker", "random", spec)
    env = ControllerEnv(game, attacker, obs_mode="relative", **kwargs)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    done = False
    while not done:
        view, _ = learning_view(env.full_observation, env.game_spec.max_steps)
        assert view.dtype == np.float32
        np.testing.assert_array_equal(view, obs)
        obs, _, term, trunc, _ = env.step(rng.uniform(-0.3, 0.3, 14).astype(np.float32))
        done = term or trunc


def test_decoded_actions_play_the_environments_game():
    """A relative/normalized env and a full/raw env fed the decoded actions stay equal."""
    spec = make_game_spec("random_displacement", M=0.75)
    learn = ControllerEnv(spec, make_player("attacker", "random", spec), obs_mode="relative")
    raw = ControllerEnv(
        spec, make_player("attacker", "random", spec), action_mode="raw", obs_mode="full"
    )
    obs, _ = learn.reset(seed=11)
    raw.reset(seed=11)
    rng = np.random.default_rng(1)
    done = False
    while not done:
        full = raw.full_observation
        view, frame = learning_view(full, spec.max_steps)
        np.testing.assert_array_equal(view, obs)
        u = rng.uniform(-1.2, 1.2, 14).astype(np.float32)  # corners: scaled onto the bound
        acc = decode_acceleration(u, full["vel"], full["alive"].astype(bool), frame, spec.flock.rho)
        assert np.all(np.linalg.norm(acc, axis=1) <= np.linalg.norm(full["vel"], axis=1) + 1e-12)
        obs, r1, t1, tr1, i1 = learn.step(u)
        _, r2, t2, tr2, i2 = raw.step(acc)
        np.testing.assert_allclose(learn.flock_state.pos, raw.flock_state.pos, rtol=0, atol=1e-9)
        np.testing.assert_allclose(learn.flock_state.vel, raw.flock_state.vel, rtol=0, atol=1e-9)
        assert (t1, tr1) == (t2, tr2)
        assert r1 == pytest.approx(r2, abs=1e-9)
        done = t1 or tr1


def test_decoded_displacements_play_the_attackers_game():
    spec = make_game_spec("ampc_attack", M=1.0, R=2)
    learn = AttackerEnv(spec, ZeroController(spec), obs_mode="relative")
    raw = AttackerEnv(spec, ZeroController(spec), action_mode="raw", obs_mode="full")
    learn.reset(seed=5)
    raw.reset(seed=5)
    rng = np.random.default_rng(2)
    for _ in range(spec.attack_window):
        full = raw.full_observation
        _, frame = learning_view(full, spec.max_steps)
        u = rng.uniform(-1, 1, 14).astype(np.float32)
        learn.step(u)
        raw.step(decode_displacement(u, frame, spec.displacement_bound))
        np.testing.assert_allclose(learn.flock_state.pos, raw.flock_state.pos, rtol=0, atol=1e-9)


def test_acceleration_encoding_is_invertible():
    rng = np.random.default_rng(4)
    for trial in range(50):
        pos, vel, alive = _random_flock(rng, dead=(trial % 7,))
        full = {"pos": pos, "vel": vel, "alive": alive.astype(np.int8), "step": 3, "phase": 2}
        _, frame = learning_view(full, 40)
        rho = 0.7
        # inside the unit disc: decode then encode is the identity
        u = rng.uniform(-1, 1, (7, 2))
        u /= np.maximum(1.0, np.linalg.norm(u, axis=1, keepdims=True))
        u[~alive] = 0.0
        acc = decode_acceleration(u.reshape(-1), vel, alive, frame, rho)
        np.testing.assert_allclose(
            encode_acceleration(acc, vel, alive, frame, rho), u.reshape(-1), atol=1e-6
        )
        # within the bound: encode then decode is the identity
        a = rng.normal(size=(7, 2))
        bound = rho * np.linalg.norm(vel, axis=1)
        a *= (0.99 * bound / np.linalg.norm(a, axis=1))[:, None] / np.sqrt(2)
        a[~alive] = 0.0
        u2 = encode_acceleration(a, vel, alive, frame, rho)
        np.testing.assert_allclose(decode_acceleration(u2, vel, alive, frame, rho), a, atol=1e-6)


def test_displacement_and_removal_encodings_are_invertible():
    rng = np.random.default_rng(5)
    frame = np.array([math.cos(2.0), math.sin(2.0)])
    d = rng.uniform(-0.5, 0.5, (7, 2))
    u = encode_displacement(d, frame, 0.8)
    np.testing.assert_allclose(decode_displacement(u, frame, 0.8), d, atol=1e-6)
    u = rng.uniform(-1, 1, 14)
    np.testing.assert_allclose(
        encode_displacement(decode_displacement(u, frame, 0.8), frame, 0.8), u, atol=1e-6
    )
    alive = np.array([1, 1, 0, 1, 1, 1, 1], dtype=bool)
    for mask in ([0, 1, 0, 0, 0, 0, 0], [1, 0, 0, 0, 1, 0, 0]):
        mask = np.array(mask)
        assert np.array_equal(removal_mask(removal_scores(mask), alive, int(mask.sum())), mask)
    # the scores pick the highest birds in the flock, ties to the lower index
    scores = np.array([0.1, 0.5, 0.9, 0.5, -1.0, 0.0, 0.2])
    assert np.flatnonzero(removal_mask(scores, alive, 2)).tolist() == [1, 3]


def test_view_is_invertible_given_centroid_and_frame():
    rng = np.random.default_rng(6)
    pos, vel, alive = _random_flock(rng, dead=(2,))
    full = {"pos": pos, "vel": vel, "alive": alive.astype(np.int8), "step": 5, "phase": 1}
    view, frame = learning_view(full, 40)
    centroid = pos[alive].mean(axis=0)
    p2, v2, a2 = world_flock(view, centroid, frame)
    assert np.array_equal(a2, alive)
    np.testing.assert_allclose(p2[alive], pos[alive], atol=1e-5)  # float32 view
    np.testing.assert_allclose(v2[alive], vel[alive], atol=1e-6)
    assert view[-4] == np.float32(5 / 40) and view[-3:].tolist() == [0.0, 1.0, 0.0]


def test_learning_view_rejects_a_flat_observation():
    with pytest.raises(ValueError, match="full observation"):
        learning_view(np.zeros(39, dtype=np.float32), 40)


# ---------------------------------------------------------------- vector envs
def _rollout(venv, steps, seed=7):
    venv.seed(seed)
    obs = [venv.reset()]
    rng = np.random.default_rng(0)
    rewards, dones, terminal = [], [], []
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (venv.num_envs, 14)).astype(np.float32)
        o, r, d, infos = venv.step(actions)
        obs.append(o)
        rewards.append(r)
        dones.append(d)
        terminal += [
            (i, info["terminal_observation"], info["outcome"], info["TimeLimit.truncated"])
            for i, info in enumerate(infos)
            if d[i]
        ]
    return np.array(obs), np.array(rewards), np.array(dones), terminal


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED])
def test_gymnasium_vec_env_adapter_matches_dummy_vec_env(mode):
    kw = {"obs_mode": "relative", "m": 12}
    fns = [lambda: ControllerEnv("remove_birds", **kw) for _ in range(3)]
    ref = _rollout(DummyVecEnv(fns), 30)
    got = _rollout(GymnasiumVecEnv(SyncVectorEnv(fns, autoreset_mode=mode)), 30)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    np.testing.assert_array_equal(got[2], ref[2])
    assert len(got[3]) == len(ref[3]) > 0
    for (i, o, out, tl), (j, p, out2, tl2) in zip(got[3], ref[3], strict=True):
        assert (i, out, tl) == (j, out2, tl2)
        np.testing.assert_array_equal(o, p)


def test_next_step_vector_env_is_refused():
    venv = gym.make_vec("vformation/RemoveBirds-v0", num_envs=2, obs_mode="relative")
    with pytest.raises(ValueError, match="NEXT_STEP"):
        GymnasiumVecEnv(venv)
    # make_vec_env asks the vector environment for SAME_STEP ("auto" picks it too);
    # tests/test_vector_sb3.py checks that path state for state
    for kind in ("vector", "auto"):
        got, resolved = make_vec_env("vformation/RemoveBirds-v0", {}, 2, kind)
        assert resolved == "vector" and isinstance(got.venv, GymnasiumVecEnv)
        assert got.venv.autoreset_mode == AutoresetMode.SAME_STEP and got.num_envs == 2


def test_log_j_reward_keeps_the_bonus_and_telescopes():
    venv, _ = make_vec_env("vformation/RemoveBirds-v0", {"m": 15, "reward": "j"}, 1, "dummy")
    shaped = LogJReward(venv, "controller", eps=1e-4)
    shaped.seed(1)
    shaped.reset()
    j_start = j_before = venv.unwrapped.reset_infos[0]["J"]
    total, env_total, done = 0.0, 0.0, False
    rng = np.random.default_rng(0)
    while not done:
        _, r, d, infos = shaped.step(rng.uniform(-0.2, 0.2, (1, 14)).astype(np.float32))
        total += float(r[0])
        env_total += j_before - infos[0]["J"]
        j_before = infos[0]["J"]
        done = bool(d[0])
    bonus = -1.0 if infos[0]["outcome"] == "attacker" else 1.0
    expect = math.log(j_start + 1e-4) - math.log(infos[0]["J"] + 1e-4) + bonus
    assert total == pytest.approx(expect, rel=1e-4, abs=1e-4)
    assert infos[0]["episode"]["r"] == pytest.approx(env_total + bonus, rel=1e-4, abs=1e-4)


def test_train_config_validation():
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="env_id"):
        TrainConfig(env_id="Pendulum-v1")
    with pytest.raises(ValueError, match="obs_mode"):
        TrainConfig(env_kwargs={"obs_mode": "full"})
    with pytest.raises(ValueError, match="timesteps"):
        TrainConfig(timesteps=0)
    with pytest.raises(ValueError, match="JSON"):
        TrainConfig(env_kwargs="{not json")
    assert TrainConfig(env_id="vformation/AttackAMPC-v0").role == "attacker"


# ---------------------------------------------------------------- training
ENVS = [  # id, env kwargs, action_scale
    ("vformation/Reach-v0", {"m": 20}, 1.0),
    ("vformation/RemoveBirds-v0", {}, 0.2),
    ("vformation/RandomDisplacement-v0", {"M": 0.5}, 0.5),
    (
        "vformation/AttackAMPC-v0",
        {"opponent": "zero", "attack_steps": 10, "recovery_steps": 5},
        1.0,
    ),
]


@pytest.fixture(scope="module")
def rbg_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo_rbg")
    cfg = TrainConfig(
        env_id="vformation/RemoveBirds-v0",
        timesteps=2000,
        n_envs=4,
        hyperparams=FAST_PPO,
        eval_freq=1024,
        eval_episodes=2,
    )
    data = train(cfg, out, verbose=0)
    return out, data


@pytest.mark.parametrize("env_id, kwargs, scale", ENVS, ids=[e[0].split("/")[1] for e in ENVS])
def test_ppo_trains_saves_loads_and_acts(tmp_path, env_id, kwargs, scale):
    cfg = TrainConfig(
        env_id=env_id,
        timesteps=2000,
        n_envs=2,
        env_kwargs=kwargs,
        hyperparams=FAST_PPO,
        eval_episodes=2,
        seed=1,
        action_scale=scale,
    )
    data = train(cfg, tmp_path, verbose=0)
    assert data["timesteps"] >= 2000
    assert data["final_eval"]["episodes"] == 2
    assert (tmp_path / "model.zip").is_file() and (tmp_path / "evaluations.json").is_file()
    saved = load_config(tmp_path)
    assert saved["role"] == cfg.role and saved["algo"] == "ppo"
    assert saved["action_scale"] == scale
    # rebuild the model's game from config.json and play it through the policy API
    env = make_env(saved["env_id"], saved["env_kwargs"])
    spec = env.unwrapped.game_spec
    player = make_player(cfg.role, f"sb3:{tmp_path / 'model.zip'}", spec)
    if cfg.role == "controller":
        attacker = None
        if spec.attack_window:
            attacker = make_player("attacker", "random", spec)
        record = play_match(spec, player, attacker, seed=3)
    else:
        record = play_match(spec, ZeroController(spec), player, seed=3)
    assert record.steps >= 1
    # the player and the environment play the same game (predict on the learning view
    # returns the environment's action, action_scale included)
    obs, _ = env.reset(seed=3)
    done = False
    while not done:
        action, _ = player.predict(obs)
        obs, _, term, trunc, info = env.step(action)
        done = term or trunc
    assert info["J"] == pytest.approx(record.final_J, rel=1e-9, abs=1e-12)


def test_sac_trains_and_acts(tmp_path):
    cfg = TrainConfig(
        algo="sac",
        timesteps=300,
        n_envs=1,
        hyperparams={"learning_starts": 100, "batch_size": 32},
        eval_episodes=1,
    )
    train(cfg, tmp_path, verbose=0)
    spec = make_game_spec("remove_birds", removed=(4,))  # another bird than it learned
    player = SB3Player(tmp_path / "model.zip", spec)
    acc, info = player.act(
        {
            "pos": np.zeros((7, 2)),
            "vel": np.ones((7, 2)),
            "alive": np.ones(7),
            "step": 0,
            "phase": 2,
        }
    )
    assert acc.shape == (7, 2) and info == {"horizon": 0}
    assert np.all(np.linalg.norm(acc, axis=1) <= math.sqrt(2) + 1e-12)


def test_eval_history_and_best_model(rbg_model):
    out, data = rbg_model
    history = json.loads((out / "evaluations.json").read_text())["evaluations"]
    assert [h["timesteps"] for h in history][:1] == [1024]
    assert history[-1]["timesteps"] == data["timesteps"]
    assert (out / "best_model.zip").is_file()
    assert SB3Player(out / "best_model.zip", make_game_spec("rbg")).role == "controller"


def test_sb3_player_checks_what_it_loads(rbg_model, tmp_path):
    out, _ = rbg_model
    spec = make_game_spec("rbg")
    with pytest.raises(ValueError, match="trained as the controller"):
        SB3Player(out / "model.zip", spec, role="attacker")
    with pytest.raises(ValueError, match="the game has 5"):
        SB3Player(out / "model.zip", make_game_spec("rbg", FlockConfig(n_birds=5), removed=(2,)))
    with pytest.raises(ValueError, match="no saved model"):
        SB3Player(tmp_path / "missing.zip", spec)
    (tmp_path / "model.zip").write_bytes((out / "model.zip").read_bytes())
    with pytest.raises(ValueError, match="config.json"):
        SB3Player(tmp_path / "model.zip", spec)


def test_sb3_player_stochastic_is_seeded(rbg_model):
    out, _ = rbg_model
    spec = make_game_spec("rbg", removed=(3,))
    player = SB3Player(out, spec, deterministic=False)
    runs = [play_match(spec, player, seed=9).J for _ in range(2)]
    assert runs[0] == runs[1]
    det = SB3Player(out, spec)
    assert play_match(spec, det, seed=9).J != runs[0]


def test_smc_harness_evaluates_an_sb3_controller(rbg_model, tmp_path):
    out, _ = rbg_model
    exp = Experiment("rbg", {"removed": [2]}, controller=f"sb3:{out / 'model.zip'}")
    summary = run_experiment(
        exp, 4, 0, tmp_path / "smc.sqlite", options=RunOptions(workers=1, progress=False)
    )
    # the same four games played by hand: game i draws from game_seed_sequence(0, i)
    spec = make_game_spec("rbg", removed=(2,))
    player = SB3Player(out / "model.zip", spec)
    games = [play_match(spec, player, seed=game_seed_sequence(0, i)) for i in range(4)]
    assert summary.runs == 4 and summary.wins == sum(g.won for g in games)
    with Store(tmp_path / "smc.sqlite") as store:
        stored = sorted(store.runs(summary.config_id), key=lambda r: r.game_index)
    assert [(r.won, r.steps, r.final_J) for r in stored] == [
        (g.won, g.steps, pytest.approx(g.final_J, rel=1e-12)) for g in games
    ]


def test_a_retrained_model_is_another_experiment(rbg_model, tmp_path):
    import shutil

    from vformation.experiments import MODEL_DIGEST_KEY, check_model_digests

    src, _ = rbg_model
    copy = tmp_path / "model"
    shutil.copytree(src, copy)
    exp = Experiment("rbg", {"removed": [2]}, controller=f"sb3:{copy / 'model.zip'}")
    config = exp.to_config()
    digest = config["controller"][MODEL_DIGEST_KEY]
    assert len(digest) == 64 and Experiment.from_config(config).key == exp.key
    check_model_digests(config)  # unchanged: fine
    with (copy / "config.json").open("a") as fh:
        fh.write("\n")  # "retrained": other files at the same path
    assert exp.to_config()["controller"][MODEL_DIGEST_KEY] != digest
    with pytest.raises(ValueError, match="files changed"):
        check_model_digests(config)


def test_cli_smc_with_an_sb3_controller(rbg_model, tmp_path, capsys):
    from vformation.cli import main

    out, _ = rbg_model
    status = main(
        ["smc", "--game", "rbg", "--remove", "2", "--controller", f"sb3:{out / 'model.zip'}",
         "--runs", "3", "--workers", "1", "--db", str(tmp_path / "cli.sqlite"), "--json",
         "--no-progress"]
    )  # fmt: skip
    assert status == 0
    assert json.loads(capsys.readouterr().out)["runs"] == 3


def test_train_subcommand_runs(tmp_path, capsys):
    from vformation.cli import main

    status = main(
        ["train", "attacker", "--opponent", "zero", "--timesteps", "256", "--n-envs", "1",
         "--vec-env", "dummy", "--hyperparams", json.dumps(FAST_PPO), "--eval-episodes", "1",
         "--env-kwargs", '{"attack_steps": 4, "recovery_steps": 2}', "--quiet",
         "--out", str(tmp_path)]
    )  # fmt: skip
    assert status == 0
    assert "saved" in capsys.readouterr().out
    saved = load_config(tmp_path)
    assert saved["role"] == "attacker" and saved["env_kwargs"]["opponent"] == "zero"
    before = (tmp_path / "model.zip").read_bytes()
    again = ["train", "attacker", "--opponent", "zero", "--timesteps", "64", "--quiet",
             "--out", str(tmp_path)]  # fmt: skip
    assert main(again) == 2  # a saved model is never replaced silently
    assert "--overwrite" in capsys.readouterr().err
    assert (tmp_path / "model.zip").read_bytes() == before


# ---------------------------------------------------------------- two players
def test_two_player_vec_env_with_scripted_and_learned_opponents():
    venv = TwoPlayerVecEnv(2, "ampc_attack", "attacker", ZeroController(None), {"attack_steps": 3})
    venv.seed(0)
    obs = venv.reset()
    assert obs.shape == (2, 39)
    seen_done = False
    for _ in range(30):
        obs, r, d, infos = venv.step(np.zeros((2, 14), dtype=np.float32))
        seen_done |= bool(d.any())
        for i in np.flatnonzero(d):
            assert infos[i]["terminal_observation"].shape == (39,)
    assert seen_done


def test_selfplay_alternates_and_saves_loadable_models(tmp_path):
    summary = selfplay(
        tmp_path,
        game="ampc_attack",
        env_kwargs={"attack_steps": 5, "recovery_steps": 5},
        rounds=3,
        round_steps=256,
        n_envs=2,
        scripted_controller="zero",
        scripted_attacker="random",
        eval_episodes=1,
        hyperparams=FAST_PPO,
        action_scale=0.5,
    )
    sides = [r["side"] for r in summary["rounds"]]
    assert sides == ["controller", "attacker", "controller"]
    assert "learned_vs_learned" in summary["rounds"][1]
    spec = make_game_spec("ampc_attack", attack_steps=5, recovery_steps=5)
    for k, side in enumerate(sides):
        player = SB3Player(tmp_path / f"round{k}_{side}" / "model.zip", spec, role=side)
        assert player.role == side
    assert summary["rounds"][2]["timesteps"] > summary["rounds"][0]["timesteps"]
    assert load_config(tmp_path / "round1_attacker")["action_scale"] == 0.5
    # each side's SB3 log is kept beside its rounds, not in a folder of the system's temp dir
    for side in ("controller", "attacker"):
        assert (tmp_path / f"log_{side}" / "progress.csv").stat().st_size > 0
