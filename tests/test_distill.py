"""Distilled neural controllers: the policies, the saved model, the label store, the pipeline."""

import functools
import json
import shutil
import sqlite3

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import vformation.registry as registry  # noqa: E402
from agents.ampc import AMPCController  # noqa: E402
from agents.distill import (  # noqa: E402
    DistillOptions,
    LabelSet,
    LabelStore,
    _Recorder,
    distill,
    label_expert_games,
    label_states,
    train_policy,
)
from agents.neural import (  # noqa: E402
    MODEL_VERSION,
    FlatPolicy,
    NeuralController,
    PerBirdPolicy,
    act_policy,
    as_tensors,
    build_policy,
    load_policy,
    neighbour_mask,
    save_policy,
)
from agents.neural_kernel import NEIGHBOUR_TIE  # noqa: E402
from agents.neural_numpy import compile_policy  # noqa: E402
from agents.neural_numpy import neighbour_mask as numpy_neighbour_mask  # noqa: E402
from agents.simple import ZeroController  # noqa: E402
from vformation.cli import main  # noqa: E402
from vformation.experiments import Experiment  # noqa: E402
from vformation.experiments.game import play_experiment  # noqa: E402
from vformation.smc import game_seed_sequence  # noqa: E402
from vformation_env import ControllerEnv  # noqa: E402
from vformation_env.config import FlockConfig  # noqa: E402
from vformation_env.games import Game, make_game_spec  # noqa: E402
from vformation_env.match import match_seeds, observe, play_match  # noqa: E402

torch.set_num_threads(1)
RBG2 = make_game_spec("rbg", removed=(2,))
#: A cheap AMPC: one horizon, a small swarm (~0.02 s a decision; it still wins RBG bird 2).
CHEAP = {"h_max": 1, "beta": 2, "iters_per_var": 10}


# ----------------------------------------------------------------- helpers
def cheap_players(fail_after=None):
    """``(spec, expert, attacker)`` for the pipeline: RBG bird 2, the cheap AMPC."""
    expert = AMPCController(RBG2, **CHEAP)
    if fail_after is not None:
        expert = _Dying(expert, fail_after)
    return RBG2, expert, None


def constant_players():
    return RBG2, _Constant(), None


class _Constant(ZeroController):
    """A stand-in expert whose label is a known function of the state: 0.5 of the bound
    along each bird's heading."""

    def act(self, obs):
        vel = np.asarray(obs["vel"])
        return 0.5 * vel * np.asarray(obs["alive"], bool)[:, None], {"horizon": 0}


class _Dying:
    """A player that raises (a simulated kill) at its ``fail_after``-th decision."""

    role = "controller"
    calls = 0

    def __init__(self, player, fail_after):
        self.player, self.fail_after = player, fail_after

    def reset(self, seed=None):
        self.player.reset(seed=seed)

    def act(self, obs):
        type(self).calls += 1
        if type(self).calls > self.fail_after:
            raise KeyboardInterrupt("killed")
        return self.player.act(obs)


def start_states(n, n_birds=7, seed=0):
    """``n`` states of RBG games (their start and a few zero-control steps)."""
    spec = make_game_spec("rbg", removed=(2,), flock=FlockConfig(n_birds=n_birds))
    out = []
    for s in range(n):
        game = Game(spec)
        game.reset(np.random.default_rng(match_seeds(seed + s)[0]))  # bird 2 removed
        out.append(observe(game))
    return out


def synthetic_labels(n=64, n_birds=7):
    """States with an equivariant target: 0.3 of the bound toward the others' centroid."""
    obs = start_states(n, n_birds)
    pos = np.stack([o["pos"] for o in obs]) + np.random.default_rng(1).normal(
        0, 0.3, (n, n_birds, 2)
    )
    vel = np.stack([o["vel"] for o in obs])
    alive = np.stack([o["alive"] for o in obs]).astype(bool)
    m = alive[..., None]
    others = ((pos * m).sum(1, keepdims=True) - pos) / (m.sum(1, keepdims=True) - 1)
    r = others - pos
    r /= np.linalg.norm(r, axis=-1, keepdims=True)
    acc = np.where(m, 0.3 * np.linalg.norm(vel, axis=-1, keepdims=True) * r, 0.0)
    zeros = np.zeros(n, dtype=np.int64)
    return LabelSet(pos, vel, alive, zeros, zeros + 2, zeros + 40, acc)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A per-bird policy trained briefly on synthetic B = 7 labels, saved."""
    torch.manual_seed(0)
    policy = PerBirdPolicy(hidden=16, n_birds=7)
    history = train_policy(policy, synthetic_labels(), epochs=40, batch_size=32, lr=3e-3)
    path = save_policy(policy, tmp_path_factory.mktemp("m") / "model", 1.0, {"test": True})
    return policy, path, history


# ------------------------------------------------------------------ policies
def test_per_bird_policy_is_permutation_equivariant():
    policy = PerBirdPolicy(hidden=16)
    data = synthetic_labels(8)
    x = data.inputs()
    policy.fit_normalisation(*x)
    perm = np.random.default_rng(3).permutation(7)
    with torch.no_grad():
        a = policy(*x, rho=1.0).numpy()
        b = policy(
            *as_tensors(data.pos[:, perm], data.vel[:, perm], data.alive[:, perm],
                        np.zeros(8), np.zeros(8)),
            rho=1.0,
        ).numpy()  # fmt: skip
    np.testing.assert_allclose(a[:, perm], b, atol=1e-6)
    assert np.abs(a).max() > 1e-4  # a real output, not zeros


@pytest.mark.parametrize("centred", [False, True])
@pytest.mark.parametrize("arch", ["per_bird", "flat"])
def test_outputs_stay_within_the_control_bound(arch, centred):
    policy = build_policy(arch, 7, hidden=8, centred=centred)
    for p in policy.parameters():  # large weights: saturated outputs
        torch.nn.init.normal_(p, std=5.0)
    data = synthetic_labels(16)
    data.pos += np.random.default_rng(2).normal(0, 2.0, data.pos.shape)  # birds unalike
    with torch.no_grad():
        acc = policy(*data.inputs(), rho=0.7).numpy()
    bound = 0.7 * np.linalg.norm(data.vel, axis=-1)
    norm = np.linalg.norm(acc, axis=-1)
    assert np.all(norm <= bound * (1 + 1e-12))
    assert np.all(acc[~data.alive] == 0.0)
    if not centred:
        assert norm.max() > 0.5 * bound.max()  # saturated, yet within
    else:  # the flock's mean acceleration is zero where nothing was shortened
        inside = np.all(norm < bound * (1 - 1e-9), axis=1)
        fresh = build_policy(arch, 7, hidden=8, centred=True)
        with torch.no_grad():
            small = fresh(*data.inputs(), rho=0.7).numpy()
        np.testing.assert_allclose((small * data.alive[..., None]).sum(1), 0.0, atol=1e-12)
        np.testing.assert_allclose((acc * data.alive[..., None]).sum(1)[inside], 0.0, atol=1e-9)


def test_training_reduces_the_error(trained):
    _, _, history = trained
    assert history[-1] < 0.5 * history[0]


def test_per_bird_model_plays_nine_birds_after_training_on_seven(trained):
    _, path, _ = trained
    spec9 = make_game_spec("rbg", removed=(2,), flock=FlockConfig(n_birds=9))
    player = NeuralController(path, spec9)
    game = play_match(spec9, player, seed=5)
    assert game.steps >= 1 and np.all(np.isfinite(game.J))
    acc, info = player.act(observe_start(spec9, 5))
    assert acc.shape == (9, 2) and info == {"horizon": 0} and np.abs(acc).max() > 0


def observe_start(spec, seed):
    game = Game(spec)
    game.reset(np.random.default_rng(match_seeds(seed)[0]))
    if game.removal_pending:
        game.remove([1])
    return observe(game)


def test_flat_model_refuses_another_flock_size(tmp_path):
    policy = FlatPolicy(7, hidden=8)
    path = save_policy(policy, tmp_path / "flat", 1.0)
    spec9 = make_game_spec("rbg", removed=(2,), flock=FlockConfig(n_birds=9))
    with pytest.raises(ValueError, match="learned B = 7"):
        NeuralController(path, spec9)
    NeuralController(path, RBG2)  # B = 7 plays


# ------------------------------------------------------- saved model, same game
def test_saved_model_plays_the_same_game_everywhere(trained, monkeypatch):
    policy, path, _ = trained
    seed = 11
    a = NeuralController(path, RBG2)
    b = registry.make_controller(f"nn:{path}", RBG2)
    obs = observe_start(RBG2, seed)
    # the controller plays the NumPy copy: float32 rounding away from torch's forward
    np.testing.assert_allclose(a.act(obs)[0], act_policy(policy, obs, RBG2), rtol=0, atol=1e-6)
    np.testing.assert_array_equal(a.act(obs)[0], act_policy(compile_policy(policy), obs, RBG2))
    game_a = play_match(RBG2, a, seed=seed)
    game_b = play_match(RBG2, b, seed=seed)
    assert game_a.J == game_b.J and game_a.steps == game_b.steps
    # the Gymnasium environment, the model's accelerations as raw actions
    env = ControllerEnv(RBG2, obs_mode="full", action_mode="raw")
    obs, info = env.reset(seed=seed)
    js = [info["J"]] if "J" in info else []
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(b.act(obs)[0])
        js.append(info["J"])
        done = terminated or truncated
    np.testing.assert_array_equal(js, game_a.J[-len(js) :])
    assert len(js) >= game_a.steps
    # the SMC game function, through the name "distilled"
    monkeypatch.setattr(registry, "DISTILLED_MODEL", path)
    config = Experiment("rbg", {"removed": (2,)}, controller="distilled").to_config()
    record = play_experiment(config, 3, 7)
    again = play_match(RBG2, NeuralController(path, RBG2), seed=game_seed_sequence(7, 3))
    assert record.final_J == again.final_J and record.steps == again.steps


@pytest.mark.parametrize("arch", ["per_bird", "flat"])
def test_numpy_inference_equals_the_torch_forward(arch):
    torch.manual_seed(1)
    policy = build_policy(arch, 7, hidden=16)
    rng = np.random.default_rng(5)
    pos = rng.normal(size=(6, 7, 2)) * 3
    vel = rng.normal(size=(6, 7, 2)) * 0.3 + [0.0, 1.0]
    alive = rng.random((6, 7)) > 0.2
    t_frac, attacking = rng.random(6), (rng.random(6) > 0.5).astype(float)
    with torch.inference_mode():
        want = policy(*as_tensors(pos, vel, alive, t_frac, attacking), rho=1.0).numpy()
    got = compile_policy(policy)(pos, vel, alive, t_frac, attacking, 1.0)
    assert got.shape == want.shape and np.abs(want).max() > 1e-3
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


@pytest.mark.parametrize(("centred", "neighbours"), [(True, None), (False, None), (True, 3)])
def test_the_compiled_kernel_equals_numpy_and_torch(centred, neighbours):
    """The per-bird policy plays through agents.neural_kernel; its NumPy form and torch
    are the references: they agree to float32 rounding for any B and removed birds, and
    a flock gets the same numbers alone as in a batch of different flocks."""
    torch.manual_seed(2)
    policy = build_policy("per_bird", 7, hidden=16, centred=centred, neighbours=neighbours)
    inference = compile_policy(policy)
    rng = np.random.default_rng(8)
    for n_birds in (2, 5, 7, 11):
        pos = rng.normal(size=(4, n_birds, 2)) * 3
        vel = rng.normal(size=(4, n_birds, 2)) * 0.3 + [0.0, 1.0]
        vel[0, 0] = 0.0  # a bird at rest: its frame is the x axis, its bound zero
        alive = rng.random((4, n_birds)) > 0.3
        alive[:, :2] = True  # at least two birds in each flock
        alive[1] = True
        t_frac, attacking = rng.random(4), np.array([1.0, 0.0, 1.0, 0.0])
        args = (pos, vel, alive, t_frac, attacking, 0.8)
        batch = inference(*args)
        for k in range(4):
            alone = inference(pos[k : k + 1], vel[k : k + 1], alive[k : k + 1],
                              t_frac[k : k + 1], attacking[k : k + 1], 0.8)  # fmt: skip
            np.testing.assert_array_equal(alone[0], batch[k])
        with torch.inference_mode():
            want = policy(*as_tensors(pos, vel, alive, t_frac, attacking), rho=0.8).numpy()
        assert np.abs(want).max() > 1e-3
        np.testing.assert_allclose(batch, inference.per_bird_numpy(*args), rtol=0, atol=1e-6)
        np.testing.assert_allclose(batch, want, rtol=0, atol=1e-6)
        assert np.all(batch[~alive] == 0.0) and np.all(batch[0, 0] == 0.0)
        bound = 0.8 * np.linalg.norm(vel, axis=-1)
        assert np.all(np.linalg.norm(batch, axis=-1) <= bound + 1e-12)


def test_each_bird_sees_its_nearest_neighbours_ties_to_the_lower_index():
    # a V with mirror-image wings: from the leader (index 2) birds 1 and 3 are at the
    # same distance, and so are 0 and 4; k = 3 takes 1, 3 and then 0 (the lower index)
    pos = np.array([[[-2.0, -2.0], [-1.0, -1.0], [0.0, 0.0], [1.0, -1.0], [2.0, -2.0]]])
    dist = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
    dist[0, 2, 0] += 1e-12  # within NEIGHBOUR_TIE: still a tie
    mask = np.ones((1, 5, 5), dtype=bool) & ~np.eye(5, dtype=bool)
    mask[0, :, 4] &= np.arange(5) != 1  # bird 1 does not see bird 4 (a removed pair)
    want = np.array([[0, 1, 1, 1, 0],   # bird 0: 1, 2 and then 3 (nearer than 4)
                     [1, 0, 1, 1, 0],
                     [1, 1, 0, 1, 0],   # the leader: 1 and 3, then 0 before 4
                     [0, 1, 1, 0, 1],
                     [0, 1, 1, 1, 0]], dtype=bool)  # fmt: skip
    got = neighbour_mask(torch.as_tensor(dist), torch.as_tensor(mask), 3).numpy()[0]
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(numpy_neighbour_mask(dist, mask, 3, NEIGHBOUR_TIE)[0], want)
    # more neighbours than birds: all of them; one: the nearest
    assert (neighbour_mask(torch.as_tensor(dist), torch.as_tensor(mask), 10).numpy() == mask).all()
    assert neighbour_mask(torch.as_tensor(dist), torch.as_tensor(mask), 1).sum(-1).eq(1).all()


def test_a_neighbours_model_saves_loads_and_plays_the_same(tmp_path):
    torch.manual_seed(4)
    policy = build_policy("per_bird", 7, hidden=8, neighbours=2)
    policy.fit_normalisation(*synthetic_labels(8).inputs())
    path = save_policy(policy, tmp_path / "k2", 1.0)
    loaded, header = load_policy(path)
    assert header["version"] == MODEL_VERSION and header["neighbours"] == 2
    assert loaded.neighbours == 2
    spec9 = make_game_spec("rbg", removed=(3,), flock=FlockConfig(n_birds=9))
    obs = observe_start(spec9, 2)
    player = NeuralController(path, spec9)
    np.testing.assert_allclose(player.act(obs)[0], act_policy(policy, obs, spec9), atol=1e-6)
    # it differs from the same weights seeing every bird
    everyone = build_policy("per_bird", 7, hidden=8)
    everyone.load_state_dict(policy.state_dict())
    everyone.load_normalisation(policy.normalisation())
    assert np.abs(act_policy(everyone, obs, spec9) - act_policy(policy, obs, spec9)).max() > 1e-4
    # a version-1 header (no neighbours) still loads, as every bird seeing all
    head = json.loads((path / "model.json").read_text())
    head["version"] = 1
    del head["neighbours"]
    (path / "model.json").write_text(json.dumps(head))
    assert load_policy(path)[0].neighbours is None


def test_neural_players_through_the_cli_and_their_digest_in_the_config(trained, tmp_path, capsys):
    _, path, _ = trained
    code = main(["play", "--game", "rbg", "--remove", "2", "--controller", f"nn:{path}",
                 "--seed", "3", "--json"])  # fmt: skip
    assert code == 0
    played = json.loads(capsys.readouterr().out)
    game = play_match(RBG2, NeuralController(path, RBG2), seed=3)
    assert played["steps"] == game.steps
    entry = Experiment("rbg", {"removed": (2,)}, controller=f"nn:{path}").to_config()["controller"]
    digest = entry["model_sha256"]
    copy = tmp_path / "copy"
    shutil.copytree(path, copy)
    assert (
        Experiment("rbg", controller=f"nn:{copy}").to_config()["controller"]["model_sha256"]
        == digest
    )  # the same files: the same digest
    (copy / "weights.pt").write_bytes((copy / "weights.pt").read_bytes() + b"\0")
    changed = Experiment("rbg", controller=f"nn:{copy}").to_config()["controller"]
    assert changed["model_sha256"] != digest  # retrained in place: another experiment
    with pytest.raises(ValueError, match=r"'nn:PATH' \(a saved neural controller\)"):
        Experiment("rbg", controller="nn")
    with pytest.raises(ValueError, match="attacker must be one of"):
        Experiment("rdg", attacker=f"nn:{path}")


def test_distilled_without_the_committed_model_names_the_path_and_command(tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "DISTILLED_MODEL", tmp_path / "missing")
    with pytest.raises(ValueError, match=r"missing.*vformation distill"):
        registry.make_controller("distilled", RBG2)


def test_bad_arguments_are_refused(trained, tmp_path):
    _, path, _ = trained
    with pytest.raises(ValueError, match="controller only"):
        NeuralController(path, RBG2, role="attacker")
    with pytest.raises(ValueError, match="no neural model"):
        NeuralController(tmp_path, RBG2)
    with pytest.raises(ValueError, match="torch_threads"):
        NeuralController(path, RBG2, torch_threads=0)
    with pytest.raises(ValueError, match="hidden"):
        PerBirdPolicy(hidden=2)
    for bad in (0, 2.0, True):
        with pytest.raises(
            ValueError, match=r"neighbours must be None or an integer in \[1, 1024\]"
        ):
            PerBirdPolicy(neighbours=bad)
    with pytest.raises(ValueError, match="neighbours is an option of the per_bird"):
        build_policy("flat", 7, neighbours=3)
    with pytest.raises(ValueError, match="neighbours is an option of the per_bird"):
        DistillOptions(arch="flat", neighbours=3)
    with pytest.raises(ValueError, match="n_birds"):
        FlatPolicy(1)
    with pytest.raises(ValueError, match="neural controller; it cannot play the attacker"):
        registry.make_attacker(f"nn:{path}", RBG2)
    for field, value in [("arch", "cnn"), ("labels", 0), ("dagger_rounds", -1), ("lr", 0.0),
                         ("workers", 0), ("epochs", 1.5), ("neighbours", 0)]:  # fmt: skip
        with pytest.raises(ValueError, match=field):
            DistillOptions(**{field: value})
    (tmp_path / "bad").mkdir()
    with pytest.raises(ValueError, match="directory"):
        LabelStore(tmp_path / "bad")


# ------------------------------------------------------------------ the store
def rows(path):
    with sqlite3.connect(path) as conn:
        return conn.execute(
            "SELECT source, game, step, COUNT(*) FROM labels GROUP BY source, game, step"
        ).fetchall()


def test_expert_games_resume_after_a_kill_without_duplicates(tmp_path):
    db = tmp_path / "labels.sqlite"
    _Dying.calls = 0
    with LabelStore(db) as store:
        did = store.register({"test": "expert"})
        with pytest.raises(KeyboardInterrupt):
            label_expert_games(store, did, functools.partial(cheap_players, 12), 30, seed=0)
        before = store.games(did, "expert")
        assert 0 < len(before) < 12  # the finished games were kept
    with LabelStore(db) as store:
        chosen = label_expert_games(store, did, cheap_players, 30, seed=0)
        counts = store.label_counts(did, "expert")
        assert sum(counts[g] for g in chosen) >= 30
        assert set(before) <= set(store.games(did, "expert"))
    assert all(n == 1 for *_, n in rows(db))
    # the same games from a fresh store: resuming changed nothing
    with LabelStore(tmp_path / "fresh.sqlite") as fresh:
        fid = fresh.register({"test": "expert"})
        assert label_expert_games(fresh, fid, cheap_players, 30, seed=0) == chosen
        a = fresh.load(fid, ["expert"], {"expert": chosen})
    with LabelStore(db) as store:
        b = store.load(did, ["expert"], {"expert": chosen})
    np.testing.assert_array_equal(a.acc, b.acc)


def test_relabelling_resumes_after_a_kill_without_duplicates(tmp_path):
    db = tmp_path / "labels.sqlite"
    states = []
    for k, obs in enumerate(start_states(6)):
        states.append({**obs, "alive": np.asarray(obs["alive"], bool), "game": k, "step": 0,
                       "max_steps": 40, "priority": k})  # fmt: skip
    played = [(k, False, 40, 1.0) for k in range(6)]
    _Dying.calls = 0
    with LabelStore(db) as store:
        did = store.register({"test": "dagger"})
        assert store.add_round(did, "dagger:x:1", played, states)
        assert not store.add_round(did, "dagger:x:1", played, states)  # stored once
        with pytest.raises(KeyboardInterrupt):
            label_states(store, did, "dagger:x:1", functools.partial(cheap_players, 2), seed=0)
        assert store.count(did, "dagger:x:1") == 2
        assert store.count(did, "dagger:x:1", labelled=False) == 4
        first = store.load(did, ["dagger:x:1"]).acc.copy()
    with LabelStore(db) as store:
        assert label_states(store, did, "dagger:x:1", cheap_players, seed=0) == 4
        assert store.count(did, "dagger:x:1") == 6
        assert label_states(store, did, "dagger:x:1", cheap_players, seed=0) == 0
        np.testing.assert_array_equal(
            store.load(did, ["dagger:x:1"], {"dagger:x:1": [0, 1]}).acc, first
        )
    assert len(rows(db)) == 6 and all(n == 1 for *_, n in rows(db))


def test_store_refuses_another_format(tmp_path):
    path = tmp_path / "other.sqlite"
    with sqlite3.connect(path) as conn:
        conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        conn.execute("INSERT INTO meta VALUES ('format', 'something-else')")
    with pytest.raises(ValueError, match="not a vformation-labels store"):
        LabelStore(path)


# ------------------------------------------------------------------ pipeline
def test_pipeline_and_cli_write_a_model_that_plays(tmp_path, capsys):
    out = tmp_path / "model"
    argv = ["distill", "--game", "rbg", "--remove", "2", "--labels", "20", "--dagger-rounds",
            "1", "--dagger-games", "2", "--dagger-labels", "10", "--epochs", "2", "--hidden",
            "8", "--db", tmp_path / "l.sqlite", "--out", out, "--no-progress"]  # fmt: skip
    argv = [str(a) for a in argv]
    argv += [f"--expert-opt={k}={v}" for k, v in CHEAP.items()]
    assert main(argv) == 0, capsys.readouterr().err
    assert "model written to" in capsys.readouterr().out
    game = play_match(RBG2, NeuralController(out, RBG2), seed=0)
    assert game.steps >= 1
    # --out exists: refused unless --overwrite
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "--overwrite" in err
    assert main([*argv, "--overwrite", "--json"]) == 0  # the labels come from the store
    assert main(["distill", "--out", str(tmp_path / "x"), "--arch", "cnn"]) == 2


def centred_error(acc, label, obs):
    """Per-bird error of ``acc`` against ``label``, both relative to the flock's mean, in
    units of the control bound."""
    alive = np.asarray(obs["alive"], bool)
    bound = np.linalg.norm(obs["vel"], axis=-1)[alive]
    a, b = acc[alive] - acc[alive].mean(0), label[alive] - label[alive].mean(0)
    return np.linalg.norm(a - b, axis=-1) / bound


def one_horizon_players():
    """RBG bird 2 and AMPC with ``h_max = 1`` (``default`` preset, ~0.07 s a decision)."""
    return RBG2, AMPCController(RBG2, h_max=1), None


@pytest.mark.slow
def test_tiny_distillation_beats_the_zero_controller(tmp_path):
    """200 labels of AMPC ``h_max = 1`` and one DAgger round (~45 s): on the states of
    expert games of other seeds, the learner's accelerations are closer to the expert's
    than the zero controller's (relative to the flock's mean, in units of the bound)."""
    with LabelStore(tmp_path / "l.sqlite") as store:
        result = distill(
            one_horizon_players,
            {"test": "tiny"},
            store,
            DistillOptions(labels=200, dagger_rounds=1, dagger_games=4, dagger_labels=40,
                           epochs=100, batch_size=32, hidden=64, lr=2e-3),
            out=tmp_path / "model",
        )  # fmt: skip
    assert result.labels["expert"] >= 200 and result.labels["dagger:per_bird:1"] == 40
    learner = NeuralController(tmp_path / "model", RBG2)
    expert = _Recorder(AMPCController(RBG2, h_max=1))
    nn_err, zero_err = [], []
    for seed in range(500, 504):
        play_match(RBG2, expert, seed=seed)
        for obs, label, _ in expert.steps:
            nn_err.append(centred_error(learner.act(obs)[0], label, obs))
            zero_err.append(centred_error(np.zeros_like(label), label, obs))
    nn_rms = np.sqrt(np.mean(np.concatenate(nn_err) ** 2))
    zero_rms = np.sqrt(np.mean(np.concatenate(zero_err) ** 2))
    assert nn_rms < 0.8 * zero_rms, (nn_rms, zero_rms)


_KILLED_RUN = """
import sys
from agents.ampc import AMPCController
from agents.distill import LabelStore, label_expert_games
from vformation_env.games import make_game_spec

def players():
    spec = make_game_spec("rbg", removed=(2,))
    return spec, AMPCController(spec, h_max=1, beta=2, iters_per_var=10), None

with LabelStore(sys.argv[1]) as store:
    label_expert_games(store, store.register({"test": "kill"}), players, 10**6, seed=0)
"""


@pytest.mark.slow
def test_a_sigkilled_labelling_run_resumes_without_duplicates(tmp_path):
    """A real kill (SIGKILL) while the expert games are being stored, then a resume."""
    import subprocess
    import sys
    import time

    db = tmp_path / "labels.sqlite"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_RUN, str(db)])
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            time.sleep(0.5)
            if db.exists():
                with sqlite3.connect(db) as conn:
                    if conn.execute("SELECT COUNT(*) FROM games").fetchone()[0] >= 3:
                        break
    finally:
        proc.kill()
        proc.wait()
    with LabelStore(db) as store:
        did = store.register({"test": "kill"})
        before = store.games(did, "expert")
        assert len(before) >= 3
        stored = store.count(did, "expert")
        chosen = label_expert_games(store, did, cheap_players, stored + 20, seed=0)
        assert set(before) <= set(chosen) | set(store.games(did, "expert"))
        assert store.count(did, "expert") >= stored + 20
    assert all(n == 1 for *_, n in rows(db))


def test_also_trains_one_network_on_the_labels_of_another_game(tmp_path):
    """``--also``: the labels of an RDG dataset join those of this RBG run; a resumed run
    trains once (the stored DAgger round is not replayed)."""
    db = tmp_path / "l.sqlite"
    common = ["--labels", "12", "--epochs", "1", "--hidden", "8", "--db", str(db), "--json",
              "--no-progress", "--expert", "zero", "--keep-lost-expert-games"]  # fmt: skip
    rdg = ["distill", "--game", "rdg", "--M", "0.5", *common, "--dagger-rounds", "0"]
    assert main([*rdg, "--out", str(tmp_path / "rdg")]) == 0
    other = json.loads((tmp_path / "rdg" / "model.json").read_text())["training"]["dataset"]
    with LabelStore(db) as store:
        own, expert = store.training_labels(other, keep_lost=True)
    assert len(own) == len(expert) >= 12
    rbg = ["distill", "--game", "rbg", "--remove", "2", *common, "--dagger-rounds", "1",
           "--dagger-games", "1", "--dagger-labels", "3", "--also", other]  # fmt: skip
    assert main([*rbg, "--out", str(tmp_path / "joint")]) == 0
    header = json.loads((tmp_path / "joint" / "model.json").read_text())
    labels = header["training"]["labels"]
    assert labels[f"also:{other}"] == len(own)
    assert labels["expert"] >= 12 and labels["dagger:per_bird:1"] == 3
    # refusals: a malformed id, an id the store does not hold, the run's own dataset
    assert main([*rbg, "--also", "xyz", "--out", str(tmp_path / "a")]) == 2
    assert main([*rbg[:-1], "0123456789abcdef", "--out", str(tmp_path / "b")]) == 2
    assert main([*rbg[:-1], header["training"]["dataset"], "--out", str(tmp_path / "c")]) == 2


def test_a_resumed_run_trains_only_once(tmp_path):
    options = DistillOptions(labels=10, dagger_rounds=2, dagger_games=1, dagger_labels=2,
                             epochs=1, hidden=8, keep_lost_expert_games=True)  # fmt: skip
    lines: list[str] = []
    with LabelStore(tmp_path / "l.sqlite") as store:
        first = distill(constant_players, {"test": "resume"}, store, options, progress=lines.append)
        trained_first = sum(m.startswith("training") for m in lines)
        lines.clear()
        again = distill(constant_players, {"test": "resume"}, store, options, progress=lines.append)
    assert trained_first == 3  # before each round, and at the end
    assert sum(m.startswith("training") for m in lines) == 1
    assert first.labels == again.labels
    for a, b in zip(first.policy.state_dict().values(), again.policy.state_dict().values(),
                    strict=True):  # fmt: skip
        torch.testing.assert_close(a, b)


def test_an_expert_that_never_wins_is_refused_not_played_for_ever(tmp_path):
    with LabelStore(tmp_path / "l.sqlite") as store:
        did = store.register({"test": "loser"})
        with pytest.raises(ValueError, match="won none of its 12 games.*--keep-lost-expert-games"):
            label_expert_games(store, did, constant_players, 30, seed=0, no_win_limit=12)
        assert len(store.games(did, "expert")) == 12  # the games played are kept
        # keeping the lost games, the same expert gives its labels
        chosen = label_expert_games(store, did, constant_players, 30, seed=0, keep_lost=True)
        assert chosen and sum(store.label_counts(did, "expert")[g] for g in chosen) >= 30
