"""The environments: PettingZoo and Gymnasium API checks, reproduction of play_match,
observations and actions, episode ends, rewards, errors and the vector environment."""

from __future__ import annotations

import ast
import math
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import vformation_env as vf
from vformation_env.engine import FlockBatch, build_game, child_seed, draw_start_states
from vformation_env.games import Game, make_game_spec, random_displacement
from vformation_env.match import match_seeds, play_match
from vformation_env.players import (
    PHASE_ATTACK,
    PHASE_FREE,
    PHASE_REMOVE,
    ScriptedPlayer,
    unpack_observation,
)
from vformation_env.players import observation as full_observation
from vformation_env.registration import ENV_IDS
from vformation_env.spaces import relative_observation
from vformation_env.state import FlockState

GAMES = ["reach", "remove_birds", "random_displacement", "ampc_attack"]


# ----------------------------------------------------------------------------- players
class SteerController(ScriptedPlayer):
    """Steers every bird towards the mean velocity, with seeded noise."""

    role = "controller"

    def __init__(self, spec=None, gain: float = 0.3, noise: float = 0.05) -> None:
        super().__init__()
        self.gain = gain
        self.noise = noise

    def act(self, observation):
        _, vel, alive, _, _ = unpack_observation(observation)
        mean = vel[alive].mean(axis=0)
        acc = self.gain * (mean - vel) + self.np_random.normal(0.0, self.noise, vel.shape)
        return acc, {"horizon": 1}


class RandomAttacker(ScriptedPlayer):
    """Removes R random birds (RBG) or displaces R random birds (RDG), seeded."""

    role = "attacker"

    def __init__(self, spec) -> None:
        super().__init__()
        self.spec = spec
        self.calls = 0

    def act(self, observation):
        self.calls += 1
        _, _, alive, _, phase = unpack_observation(observation)
        if phase == PHASE_REMOVE:
            mask = np.zeros(alive.size, dtype=np.int8)
            mask[self.np_random.choice(np.flatnonzero(alive), self.spec.n_remove, False)] = 1
            return mask, {}
        disp = random_displacement(
            alive, self.spec.displaced_per_step, self.spec.displacement_bound, self.np_random
        )
        return disp, {}


class PushFirstBird(ScriptedPlayer):
    """Always pushes bird 0 by (M, 0)."""

    role = "attacker"

    def __init__(self, spec) -> None:
        super().__init__()
        self.spec = spec

    def act(self, observation):
        pos, _, _, _, _ = unpack_observation(observation)
        disp = np.zeros_like(pos)
        disp[0, 0] = self.spec.displacement_bound
        return disp, {}


class ZeroControl(ScriptedPlayer):
    role = "controller"

    def act(self, observation):
        pos, _, _, _, _ = unpack_observation(observation)
        return np.zeros_like(pos), {"horizon": 0}


def _record(spec, controller, attacker, seed):
    """play_match and the states it went through."""
    states = []

    def on_step(outcome, c_info, a_info):
        states.append((outcome.state.pos.copy(), outcome.state.vel.copy(), outcome.J))

    record = play_match(spec, controller, attacker, seed=seed, on_step=on_step)
    return record, states


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


# ------------------------------------------------------------------- configuration
def test_build_game_splits_game_flock_and_options():
    spec, options = build_game(
        "rdg", M=0.75, R=2, n_birds=5, phi=2e-3, obs_mode="relative", outcome_bonus=3.0
    )
    assert spec.name == "random_displacement" and spec.M == 0.75 and spec.R == 2
    assert spec.flock.n_birds == 5 and spec.flock.phi == 2e-3
    assert options.obs_mode == "relative" and options.action_mode == "normalized"
    assert options.outcome_bonus == 3.0
    spec2, _ = build_game(spec)
    assert spec2 is spec


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"obs_mode": "pixels"}, "obs_mode"),
        ({"action_mode": "discrete"}, "action_mode"),
        ({"outcome_bonus": -1.0}, "outcome_bonus"),
        ({"outcome_bonus": math.nan}, "outcome_bonus"),
        ({"M": 0.5}, "unknown parameter.*environment options"),
        ({"m": 0}, "m must be"),
        ({"n_birds": 1}, "n_birds"),
        ({"rho": 0.0}, "rho"),
        ({"flock": {"n_bird": 7}}, "unknown flock field"),
        ({"flock": 3}, "flock must be"),
    ],
)
def test_invalid_config_raises_naming_the_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        vf.ControllerEnv("reach", **kwargs)
    with pytest.raises(ValueError, match=match):
        vf.parallel_env("reach", **kwargs)


def test_invalid_construction_errors():
    spec = make_game_spec("remove_birds")
    with pytest.raises(ValueError, match="ready GameSpec"):
        vf.ControllerEnv(spec, m=10)
    with pytest.raises(ValueError, match="game must be one of"):
        vf.parallel_env("chess")
    with pytest.raises(ValueError, match="render_mode"):
        vf.ControllerEnv("reach", render_mode="ansi")
    with pytest.raises(ValueError, match="render_mode"):
        vf.parallel_env("reach", render_mode="rgb_array_list")
    with pytest.raises(ValueError, match="pass an attacker player"):
        vf.ControllerEnv("random_displacement")
    with pytest.raises(ValueError, match="role 'controller'"):
        vf.ControllerEnv("random_displacement", SteerController())
    with pytest.raises(ValueError, match="must be a Player"):
        vf.ControllerEnv("random_displacement", object())
    with pytest.raises(ValueError, match="no move"):
        vf.AttackerEnv("reach", SteerController())
    with pytest.raises(ValueError, match="no move"):
        vf.AttackerEnv("remove_birds", SteerController())  # named birds
    with pytest.raises(ValueError, match="needs a controller"):
        vf.AttackerEnv("random_displacement")


# ------------------------------------------------------------------ PettingZoo API
@pytest.mark.parametrize("game", GAMES)
@pytest.mark.parametrize(
    "options",
    [{}, {"obs_mode": "relative"}, {"action_mode": "raw"}],
    ids=["full", "relative", "raw"],
)
def test_pettingzoo_parallel_api_and_seed(game, options):
    short = {"m": 8} if game in ("reach", "remove_birds") else {"attack_steps": 4}
    parallel_api_test(vf.parallel_env(game, **short, **options), num_cycles=20)
    parallel_seed_test(lambda: vf.parallel_env(game, **options), num_cycles=10)


def test_pettingzoo_api_with_attacker_choosing_the_removal():
    parallel_api_test(vf.parallel_env("remove_birds", removed=None, m=5), num_cycles=10)
    parallel_seed_test(lambda: vf.parallel_env("remove_birds", removed=None), num_cycles=10)
    _quiet(api_test, vf.env("remove_birds", removed=None, n_remove=2, m=5), num_cycles=10)


@pytest.mark.parametrize("game", GAMES)
def test_pettingzoo_aec_api(game):
    _quiet(api_test, vf.env(game, obs_mode="relative"), num_cycles=10)
    _quiet(api_test, vf.env(game), num_cycles=10)


def test_agents_per_game():
    assert vf.parallel_env("reach").possible_agents == ["controller"]
    assert vf.parallel_env("remove_birds").possible_agents == ["controller"]  # named birds
    two = ["controller", "attacker"]
    assert vf.parallel_env("remove_birds", removed=None).possible_agents == two
    assert vf.parallel_env("random_displacement").possible_agents == two
    assert vf.parallel_env("ampc_attack").possible_agents == two
    env = vf.parallel_env("rdg")
    assert env.action_space("attacker").shape == (14,)
    assert vf.parallel_env("rbg", removed=None).action_space("attacker").shape == (7,)
    assert vf.parallel_env("rdg", action_mode="raw").action_space("attacker").high.max() == 0.5
    assert env.metadata["name"] == "vformation_v0"
    assert env.metadata["render_modes"] == ["human", "rgb_array"]


# --------------------------------------------------------------------- Gymnasium
def _make_registered(env_id, **kwargs):
    return _quiet(gym.make, env_id, **kwargs)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env_on_registered_ids_with_scripted_test_players(env_id):
    kwargs = {}
    if env_id.endswith("AttackAMPC-v0"):
        kwargs["opponent"] = SteerController()
    elif env_id.endswith(("RandomDisplacement-v0", "AMPCAttack-v0")):
        kwargs["opponent"] = RandomAttacker(make_game_spec("rdg"))
    env = _make_registered(env_id, **kwargs)
    _quiet(check_env, env.unwrapped)
    _quiet(check_env, _make_registered(env_id, obs_mode="relative", **kwargs).unwrapped)
    assert env.spec is not None and env.spec.vector_entry_point == ENV_IDS[env_id][1]


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env_on_registered_ids_with_default_opponents(env_id):
    kwargs = {"attack_steps": 2, "recovery_steps": 2} if "AMPC" in env_id else {}
    env = _make_registered(env_id, **kwargs)
    _quiet(check_env, env.unwrapped)


def test_check_env_on_every_game_and_mode():
    for game in GAMES:
        for options in ({}, {"obs_mode": "relative", "action_mode": "raw"}):
            attacker = RandomAttacker(make_game_spec(game)) if game in GAMES[2:] else None
            _quiet(check_env, vf.ControllerEnv(game, attacker, **options))
            if game != "reach":
                cfg = {"removed": None} if game == "remove_birds" else {}
                _quiet(check_env, vf.AttackerEnv(game, SteerController(), **cfg, **options))


def test_import_does_not_import_agents():
    # the ids' entry points are strings into vformation.envs, resolved at gym.make:
    # importing the model and its environments loads no player and no upper layer
    code = (
        "import sys, vformation_env; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'agents', 'vformation', 'train'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    assert all(entry.startswith("vformation.envs:") for entry, _ in ENV_IDS.values())


def _imported_packages(path):
    """The top-level packages a module imports anywhere (its functions included)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module":
            if node.args and isinstance(node.args[0], ast.Constant):
                found.add(str(node.args[0].value).split(".")[0])
    return found


def test_the_layers_import_downwards_only():
    # vformation_env <- agents <- vformation <- train: train adds its command to the
    # CLI through an entry point, so no module of vformation imports train
    root = Path(__file__).resolve().parents[1]
    above = {"vformation_env": {"agents", "vformation", "train"}, "vformation": {"train"}}
    for package, forbidden in above.items():
        files = sorted((root / package).rglob("*.py"))
        assert files
        for path in files:
            bad = _imported_packages(path) & forbidden
            assert not bad, f"{path.relative_to(root)} imports {sorted(bad)}"
    assert "train" in _imported_packages(root / "train" / "cli.py")  # the walk finds imports


def test_train_commands_come_from_the_entry_point():
    from importlib.metadata import entry_points

    from vformation.cli import COMMAND_ENTRY_POINTS, COMMANDS, build_parser

    names = {ep.name: ep.value for ep in entry_points(group=COMMAND_ENTRY_POINTS)}
    assert names.get("train") == "train.cli:add_train_command"
    assert not any(add.__module__.startswith("train") for add in COMMANDS)
    parser = build_parser()
    for side in ("controller", "attacker", "selfplay"):
        args = parser.parse_args(["train", side, "--out", "runs/x"])
        assert args.command == "train" and args.train_command == side and callable(args.handler)


def test_registered_opponents_by_name_and_instance():
    env = _make_registered(
        "vformation/RandomDisplacement-v0", opponent=RandomAttacker(make_game_spec("rdg"))
    )
    assert isinstance(env.unwrapped.attacker, RandomAttacker)
    with pytest.raises(ValueError, match="opponent_options apply only"):
        _make_registered(
            "vformation/RandomDisplacement-v0",
            opponent=RandomAttacker(make_game_spec("rdg")),
            opponent_options={"M": 1.0},
        )
    with pytest.raises(ValueError, match="reach game has no attacker"):
        _make_registered("vformation/Reach-v0", opponent="random")
    rbg = _make_registered("vformation/RemoveBirds-v0")  # named bird: no player built
    assert rbg.unwrapped.attacker is None
    with pytest.raises(ValueError, match="unknown attacker"):
        _make_registered("vformation/RemoveBirds-v0", removed=None, opponent="nobody")


def test_attack_ampc_fast_controller():
    env = _make_registered("vformation/AttackAMPC-v0", fast=True)
    assert env.unwrapped.controller.h_max == 2
    with pytest.raises(ValueError, match="fast=True"):
        _make_registered("vformation/AttackAMPC-v0", fast=True, opponent="mpc")


# ------------------------------------------------------- reproduction of play_match
@pytest.mark.parametrize(
    ("game", "params"),
    [
        ("reach", {"m": 12}),
        ("remove_birds", {"removed": None, "n_remove": 2, "m": 8}),
        ("random_displacement", {"M": 1.0, "R": 2, "attack_steps": 6, "recovery_steps": 4}),
    ],
)
def test_controller_env_reproduces_play_match(game, params):
    spec = make_game_spec(game, **params)
    needs_attacker = game != "reach"
    record, states = _record(
        spec, SteerController(), RandomAttacker(spec) if needs_attacker else None, seed=11
    )
    agent = SteerController()
    env = vf.ControllerEnv(
        spec, RandomAttacker(spec) if needs_attacker else None, action_mode="raw", obs_mode="full"
    )
    agent.reset(seed=match_seeds(11)[1])
    obs, info = env.reset(seed=11)
    assert info["J"] == record.J[0]
    for k, (pos, vel, j_val) in enumerate(states):
        obs, _, terminated, truncated, info = env.step(agent.act(obs)[0])
        np.testing.assert_array_equal(obs["pos"], pos)
        np.testing.assert_array_equal(obs["vel"], vel)
        assert info["J"] == j_val and info["t"] == k + 1
    assert terminated == record.won and truncated == (not record.won)
    assert info["total_collisions"] == record.collisions
    want_convergence = -1 if record.convergence_step is None else record.convergence_step
    assert info["convergence_step"] == want_convergence
    if game == "remove_birds":
        np.testing.assert_array_equal(np.flatnonzero(obs["alive"] == 0), record.removed)


def test_parallel_env_driven_by_players_reproduces_play_match():
    spec = make_game_spec("rdg", M=0.75, attack_steps=5, recovery_steps=5)
    record, states = _record(spec, SteerController(), RandomAttacker(spec), seed=3)
    ctrl, att = SteerController(), RandomAttacker(spec)
    _, s_ctrl, s_att = match_seeds(3)
    ctrl.reset(seed=s_ctrl)
    att.reset(seed=s_att)
    env = vf.parallel_env(spec, action_mode="raw", obs_mode="full")
    obs, _ = env.reset(seed=3)
    for pos, vel, _ in states:
        actions = {"controller": ctrl.act(obs["controller"])[0]}
        actions["attacker"] = att.act(obs["attacker"])[0]
        obs, rewards, _, _, infos = env.step(actions)
        np.testing.assert_array_equal(obs["attacker"]["pos"], pos)
        np.testing.assert_array_equal(obs["controller"]["vel"], vel)
        assert rewards["controller"] == -rewards["attacker"]
    assert env.agents == []
    assert infos["controller"]["outcome"] == ("controller" if record.won else "attacker")


def test_attacker_env_reproduces_play_match():
    spec = make_game_spec("rdg", R=2, attack_steps=6, recovery_steps=3)
    record, states = _record(spec, SteerController(), RandomAttacker(spec), seed=5)
    agent = RandomAttacker(spec)
    agent.reset(seed=match_seeds(5)[2])
    env = vf.AttackerEnv(spec, SteerController(), action_mode="raw", obs_mode="full")
    obs, _ = env.reset(seed=5)
    for pos, vel, _ in states:
        action = agent.act(obs)[0] if obs["phase"] == PHASE_ATTACK else np.zeros((7, 2))
        obs, *_ = env.step(action)
        np.testing.assert_array_equal(obs["pos"], pos)
        np.testing.assert_array_equal(obs["vel"], vel)


def test_ampc_controller_through_the_env_reproduces_play_match():
    from vformation.registry import make_player

    spec = make_game_spec("rdg", attack_steps=3, recovery_steps=2)
    record, states = _record(
        spec, make_player("controller", "ampc", spec), make_player("attacker", "random", spec), 2
    )
    agent = make_player("controller", "ampc", spec)
    agent.reset(seed=match_seeds(2)[1])
    env = vf.ControllerEnv(
        spec, make_player("attacker", "random", spec), action_mode="raw", obs_mode="full"
    )
    obs, _ = env.reset(seed=2)
    for pos, vel, _ in states:
        obs, _, terminated, truncated, _ = env.step(agent.act(obs)[0])
        np.testing.assert_array_equal(obs["pos"], pos)
        np.testing.assert_array_equal(obs["vel"], vel)
    assert terminated == record.won


def test_start_states_are_those_of_the_game_spec():
    for game in ("reach", "remove_birds"):
        spec = make_game_spec(game)
        for seed in range(40):
            want = spec.initial_state(np.random.default_rng(seed))
            pos, vel = draw_start_states(spec, np.random.default_rng(seed), 1, exact=True)
            np.testing.assert_array_equal(pos[0], want.pos)
            np.testing.assert_array_equal(vel[0], want.vel)
        pos, vel = draw_start_states(spec, np.random.default_rng(0), 200)
        gaps = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1) + np.eye(7) * 9
        if game == "reach":
            assert gaps.min() >= 1.0 and pos.min() >= 0.0 and pos.max() <= 3.0
            assert vel.min() >= 0.25 and vel.max() <= 0.75
        else:
            assert np.all(vf.fitness(pos, vel).J < 1e-9)


def test_batched_transition_equals_game_step_flock_by_flock():
    spec, options = build_game(
        "rdg", M=0.8, R=3, rho=0.7, v_max=1.2, action_mode="raw", obs_mode="full", reward="j"
    )
    rng = np.random.default_rng(4)
    n = 16
    pos = rng.uniform(0, 4, (n, 7, 2))
    vel = rng.uniform(-1, 1, (n, 7, 2))
    alive = rng.random((n, 7)) > 0.2
    batch = FlockBatch(spec, options, n, attacker_agent=True)
    batch.start(np.arange(n), pos, vel, alive)
    acc = rng.normal(size=(n, 7, 2))
    disp = rng.normal(size=(n, 7, 2))
    batch.advance(acc, disp)
    for k in range(n):
        game = Game(spec)
        game.reset(state=FlockState(pos[k], vel[k], alive[k]))
        out = game.step(acc[k], disp[k])
        np.testing.assert_array_equal(batch.pos[k], out.state.pos)
        np.testing.assert_array_equal(batch.vel[k], out.state.vel)
        assert batch.fit[k, 0] == out.J and batch.hits[k] == out.collisions
        assert batch.reward[k] == game.J_history[0] - out.J


# ------------------------------------------------------------ observations, actions
def test_full_observation_is_the_players_observation():
    env = vf.ControllerEnv("remove_birds", removed=(3, 5), obs_mode="full")
    obs, _ = env.reset(seed=0)
    s = env.flock_state
    want = full_observation(s.pos, s.vel, s.alive, 0, PHASE_FREE)
    assert obs.keys() == want.keys()
    for key in want:
        np.testing.assert_array_equal(obs[key], want[key])
        assert type(obs[key]) is type(want[key])
        if isinstance(want[key], np.ndarray):
            assert obs[key].dtype == want[key].dtype
    assert obs in env.observation_space
    np.testing.assert_array_equal(obs["alive"], [1, 1, 0, 1, 0, 1, 1])


def test_removed_birds_in_observations():
    env = vf.ControllerEnv("remove_birds", removed=(4,), action_mode="raw", m=5, obs_mode="full")
    obs, info = env.reset(seed=1)
    start = env.flock_state
    full = vf.fitness(start.pos, start.vel, start.alive)
    assert info["J"] == float(full.J) and 0.5 < info["J"] < 2.0  # the leader is gone
    acc = np.full((7, 2), 0.05)
    obs, *_ = env.step(acc)
    # the removed bird flies on with its velocity, untouched by the action
    np.testing.assert_array_equal(obs["pos"][3], start.pos[3] + start.vel[3])
    np.testing.assert_array_equal(obs["vel"][3], start.vel[3])
    assert obs["alive"][3] == 0
    rel_env = vf.ControllerEnv("remove_birds", removed=(4,), obs_mode="relative")
    rel, _ = rel_env.reset(seed=1)
    np.testing.assert_array_equal(rel[15:20], 0.0)
    assert np.all(rel[[4, 9, 14, 24, 29, 34]] == 1.0)


def test_relative_view_formula():
    rng = np.random.default_rng(2)
    pos = rng.uniform(-20, 20, (7, 2))
    vel = rng.uniform(0.2, 1.0, (7, 2))
    alive = np.array([1, 1, 1, 0, 1, 1, 1], dtype=bool)
    view = relative_observation(pos, vel, alive, step=6, max_steps=40, phase=PHASE_ATTACK)
    centroid = pos[alive].mean(axis=0)
    mean_vel = vel[alive].mean(axis=0)
    psi = math.atan2(mean_vel[1], mean_vel[0])
    q = np.array([[math.cos(psi), math.sin(psi)], [-math.sin(psi), math.cos(psi)]])
    rows = view[:35].reshape(7, 5)
    want_p = np.clip((pos - centroid) @ q.T / 3.0, -10, 10)
    want_v = np.clip(vel @ q.T, -10, 10)
    np.testing.assert_allclose(rows[alive, :2], want_p[alive], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(rows[alive, 2:4], want_v[alive], rtol=1e-6)
    np.testing.assert_array_equal(rows[~alive], 0.0)
    np.testing.assert_allclose(view[35:], [6 / 40, 0.0, 1.0, 0.0])
    # invariant under translation and rotation of the world
    rot = np.array([[0.6, -0.8], [0.8, 0.6]])
    moved = relative_observation(pos @ rot.T + 5.0, vel @ rot.T, alive, 6, 40, PHASE_ATTACK)
    np.testing.assert_allclose(moved, view, atol=1e-5)
    assert view.dtype == np.float32 and view.shape == (39,)


def test_normalized_actions_scale_to_the_bound():
    env = vf.ControllerEnv("remove_birds", rho=0.5, obs_mode="full")  # Q = I
    env.reset(seed=3)
    before = env.flock_state
    speed = np.linalg.norm(before.vel, axis=1)
    action = np.tile([1.0, 1.0], 7).astype(np.float32)  # a corner: scaled onto the disc
    env.step(action)
    acc = env.flock_state.vel - before.vel
    alive = before.alive
    np.testing.assert_allclose(np.linalg.norm(acc, axis=1)[alive], 0.5 * speed[alive])
    np.testing.assert_allclose(acc[alive, 0], acc[alive, 1])
    half = vf.ControllerEnv("remove_birds", rho=0.5, obs_mode="full")
    half.reset(seed=3)
    half.step(np.tile([0.5, 0.0], 7).astype(np.float32))
    acc = half.flock_state.vel - before.vel
    np.testing.assert_allclose(acc[alive, 0], 0.25 * speed[alive])


def test_relative_mode_reads_actions_in_the_heading_frame():
    env = vf.ControllerEnv("remove_birds", obs_mode="relative")
    env.reset(seed=8)
    before = env.flock_state
    env.step(np.tile([0.5, 0.0], 7).astype(np.float32))  # "forward" in the heading frame
    acc = env.flock_state.vel - before.vel
    heading = before.vel[before.alive].mean(axis=0)
    heading /= np.linalg.norm(heading)
    speed = np.linalg.norm(before.vel[before.alive], axis=1)[:, None]
    np.testing.assert_allclose(acc[before.alive], 0.5 * speed * heading, atol=1e-12)


def test_attacker_normalized_displacement_is_projected():
    spec = make_game_spec("rdg", M=0.6, R=2)
    env = vf.AttackerEnv(spec, ZeroControl(), obs_mode="full")  # Q = I
    env.reset(seed=0)
    before = env.flock_state
    move = np.zeros(14, dtype=np.float32)
    move[[0, 1]] = 1.0  # bird 0: (M, M), longer than M: scaled onto M
    move[4] = -0.5  # bird 2: (-M/2, 0)
    move[6] = 0.1  # bird 3: the smallest, dropped (R = 2)
    env.step(move)
    drift = env.flock_state.pos - (before.pos + before.vel)
    want = np.zeros((7, 2))
    want[0] = 0.6 / math.sqrt(2.0)
    want[2, 0] = -0.3
    np.testing.assert_allclose(drift, want, atol=1e-12)


def test_removal_by_scores_in_the_parallel_env():
    env = vf.parallel_env("remove_birds", removed=None, n_remove=2, obs_mode="full", reward="j")
    obs, _ = env.reset(seed=0)
    assert obs["attacker"]["phase"] == PHASE_REMOVE
    j_before = env._batch.fit[0, 0]
    scores = np.array([0.1, 0.9, -1, 0.9, 0.2, 0.0, 0.3], dtype=np.float32)
    obs, rewards, term, trunc, infos = env.step(
        {"controller": np.ones(14, np.float32), "attacker": scores}
    )
    np.testing.assert_array_equal(obs["controller"]["alive"], [1, 0, 1, 0, 1, 1, 1])
    assert infos["attacker"]["t"] == 0 and obs["attacker"]["phase"] == PHASE_FREE
    assert rewards["attacker"] == pytest.approx(infos["attacker"]["J"] - j_before)
    np.testing.assert_array_equal(env.flock_state.vel, vf.FlockState(**_start(0)).vel)
    obs, *_ = env.step({"controller": np.zeros(14), "attacker": np.zeros(7)})
    assert obs["controller"]["step"] == 1


def _start(seed):
    spec = make_game_spec("remove_birds", removed=None, n_remove=2)
    state = spec.initial_state(np.random.default_rng(match_seeds(seed)[0]))
    return {"pos": state.pos, "vel": state.vel, "alive": state.alive}


# ------------------------------------------------------------------ episode ends
def test_attack_window_and_budget_of_the_displacement_games():
    spec = make_game_spec("rdg", M=0.5)
    attacker = PushFirstBird(spec)
    env = vf.ControllerEnv(spec, attacker, action_mode="raw", obs_mode="full")
    obs, _ = env.reset(seed=0)
    for t in range(40):
        before = env.flock_state
        assert obs["phase"] == (PHASE_ATTACK if t < 20 else PHASE_FREE)
        obs, _, terminated, truncated, info = env.step(np.zeros((7, 2)))
        drift = obs["pos"][0] - (before.pos[0] + before.vel[0])
        np.testing.assert_allclose(drift, [0.5, 0.0] if t < 20 else [0.0, 0.0], atol=1e-12)
        assert not terminated  # zero control never repairs the pushed bird
        assert truncated == (t == 39)
    assert info["t"] == 40 and info["outcome"] == "attacker"
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((7, 2)))


def test_a_v_counts_only_from_the_end_of_the_attack_window():
    spec = make_game_spec("rdg", attack_steps=5, recovery_steps=5)
    env = vf.AttackerEnv(spec, ZeroControl(), action_mode="raw")
    env.reset(seed=1)  # an ideal V, and the attacker does nothing: J stays ~0
    for t in range(5):
        _, reward, terminated, truncated, info = env.step(np.zeros((7, 2)))
        assert info["J"] < 1e-9 and info["t"] == t + 1
        assert terminated == (t == 4) and not truncated
    assert info["outcome"] == "controller" and info["convergence_step"] == 0
    assert reward == pytest.approx(-1.0)  # the attacker lost the bonus


def test_budgets_of_reach_and_rbg():
    for game, m in (("reach", 7), ("remove_birds", 9)):
        env = vf.ControllerEnv(game, m=m)
        env.reset(seed=0)
        for t in range(m):
            _, _, terminated, truncated, info = env.step(np.zeros(14, np.float32))
            assert not terminated and truncated == (t == m - 1)
        assert info["t"] == m and info["outcome"] == "attacker"


def test_a_v_at_the_start_ends_at_the_first_step_without_moving():
    env = vf.ControllerEnv("remove_birds", removed=(1,), outcome_bonus=2.0, obs_mode="full")
    obs, info = env.reset(seed=0)
    assert info["J"] < 1e-3
    obs2, reward, terminated, truncated, info = env.step(np.ones(14, np.float32))
    assert terminated and not truncated and reward == 2.0
    assert info["t"] == 0 and info["convergence_step"] == 0 and info["outcome"] == "controller"
    np.testing.assert_array_equal(obs2["pos"], obs["pos"])


def test_rewards_telescope_to_the_change_of_j_plus_the_bonus():
    env = vf.ControllerEnv("reach", m=15, outcome_bonus=0.5, reward="j")
    _, info = env.reset(seed=4)
    j0, total = info["J"], 0.0
    truncated = terminated = False
    while not (terminated or truncated):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += reward
    bonus = 0.5 if terminated else -0.5
    assert total == pytest.approx(j0 - info["J"] + bonus)


def test_a_bird_stopped_dead_loses_the_game():
    pos, vel = vf.ideal_v(7, heading=0.0, speed=0.5)
    env = vf.ControllerEnv("remove_birds", removed=(2,))
    env.reset(seed=0, options={"state": FlockState.from_arrays(pos, vel)})
    action = np.zeros(14, np.float32)
    action[6] = -1.0  # bird 4: a = -v exactly
    _, reward, terminated, truncated, info = env.step(action)
    assert terminated and not truncated and reward == -1.0
    assert info["outcome"] == "attacker" and math.isinf(info["J"])


# ------------------------------------------------------------------------ errors
def test_invalid_actions_raise():
    env = vf.ControllerEnv("reach")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(13))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((7, 2)))
    with pytest.raises(ValueError, match="numeric"):
        env.step(["a"] * 14)
    bad = np.zeros(14)
    bad[3] = np.nan
    state = env.flock_state
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)
    np.testing.assert_array_equal(env.flock_state.pos, state.pos)  # nothing happened
    par = vf.parallel_env("rdg")
    par.reset(seed=0)
    with pytest.raises(ValueError, match="missing"):
        par.step({"controller": np.zeros(14)})
    with pytest.raises(ValueError, match="attacker's action contains NaN"):
        par.step({"controller": np.zeros(14), "attacker": np.full(14, np.inf)})
    with pytest.raises(ValueError, match="attacker's action must have shape"):
        par.step({"controller": np.zeros(14), "attacker": np.zeros(7)})
    rdg = vf.ControllerEnv("rdg", RandomAttacker(make_game_spec("rdg")))
    with pytest.raises(RuntimeError, match="reset"):
        rdg.step(np.zeros(14))
    with pytest.raises(ValueError, match="FlockState"):
        rdg.reset(options={"state": np.zeros((7, 4))})


def test_bad_scripted_opponent_action_raises():
    class Broken(ScriptedPlayer):
        role = "attacker"

        def act(self, observation):
            return np.zeros(3), {}

    env = vf.ControllerEnv("rdg", Broken())
    env.reset(seed=0)
    with pytest.raises(ValueError, match="attacker player's displacement must have shape"):
        env.step(np.zeros(14))


# ------------------------------------------------------------------------ seeding
def test_seeded_episodes_are_reproducible_opponent_included():
    spec = make_game_spec("rdg", M=1.0)

    def rollout(env, seed):
        obs, _ = env.reset(seed=seed)
        out = [obs["pos"].copy()]
        for _ in range(5):
            obs, *_ = env.step(np.zeros(14))
            out.append(obs["pos"].copy())
        obs, _ = env.reset()  # the next episode follows from the seed too
        out.append(obs["pos"].copy())
        return np.array(out)

    root = np.random.SeedSequence(9)
    children = np.random.SeedSequence(9).spawn(6)
    for i in (0, 2, 4):
        want = children[i].generate_state(4)
        np.testing.assert_array_equal(child_seed(root, i).generate_state(4), want)
    a = rollout(vf.ControllerEnv(spec, RandomAttacker(spec), obs_mode="full"), 9)
    b = rollout(vf.ControllerEnv(spec, RandomAttacker(spec), obs_mode="full"), 9)
    c = rollout(vf.ControllerEnv(spec, RandomAttacker(spec), obs_mode="full"), 10)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


# -------------------------------------------------------------------- vector env
VECTOR_IDS = [i for i, (_, vector) in sorted(ENV_IDS.items()) if vector is not None]


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_make_vec_uses_the_vector_entry_point(env_id):
    words = ("Displacement", "Energy", "Heading", "Collision", "AMPC")
    displaces = any(word in env_id for word in words)
    budget = {"attack_steps": 3, "recovery_steps": 2} if displaces else {"m": 5}
    if env_id.startswith("vformation/Attack"):  # the attacker's side: a batched controller,
        budget["opponent"] = "distilled"  # which never reaches this V: games to the budget
        budget["phi"] = 1e-12
        if "Collision" in env_id:  # spoofed views leave the flock an ideal V (J = 0)
            budget["channel"] = "bird"
    if "Heading" in env_id:  # random actions turn the flock: keep every game to its budget
        budget["theta_max"] = 179.0
    if "Collision" in env_id:  # ... or bring birds close
        budget["d_danger"] = 1e-6
    envs = gym.make_vec(env_id, num_envs=6, **budget)
    assert isinstance(envs, vf.FlockVectorEnv)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, info = envs.reset(seed=0)
    assert obs in envs.observation_space and info["t"].shape == (6,)
    for _ in range(5):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert obs in envs.observation_space
        assert reward.shape == (6,) and reward.dtype == np.float64
    assert np.all(terminated | truncated) and np.all(info["t"] <= 5)
    done = terminated | truncated
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    # NEXT_STEP: the flocks that ended are reset by this step, their action ignored
    assert np.all(info["t"][done] == 0) and np.all(reward[done] == 0.0)
    assert not np.any(terminated[done] | truncated[done])
    envs.close()


def test_vector_env_dynamics_equal_the_single_env():
    envs = vf.FlockVectorEnv(3, "remove_birds", removed=(2, 6), action_mode="raw", obs_mode="full")
    obs, _ = envs.reset(seed=1)
    rng = np.random.default_rng(0)
    singles = []
    for k in range(3):
        single = vf.ControllerEnv(
            "remove_birds", removed=(2, 6), action_mode="raw", obs_mode="full"
        )
        state = FlockState.from_arrays(obs["pos"][k], obs["vel"][k])
        single.reset(options={"state": state})
        singles.append(single)
    for _ in range(6):
        acc = rng.normal(0, 0.2, (3, 7, 2))
        obs, reward, *_, info = envs.step(acc)
        for k, single in enumerate(singles):
            s_obs, s_reward, *_, s_info = single.step(acc[k])
            np.testing.assert_array_equal(obs["pos"][k], s_obs["pos"])
            assert reward[k] == s_reward and info["J"][k] == s_info["J"]


def test_vector_env_builtin_attackers():
    envs = vf.FlockVectorEnv(
        64, "rdg", M=0.5, R=2, action_mode="raw", obs_mode="full", parallel=False
    )
    obs, _ = envs.reset(seed=0)
    before_pos, before_vel = obs["pos"].copy(), obs["vel"].copy()
    obs, *_ = envs.step(np.zeros((64, 7, 2)))
    drift = np.linalg.norm(obs["pos"] - (before_pos + before_vel), axis=-1)
    assert np.all((drift > 0).sum(axis=1) == 2) and drift.max() <= 0.5 + 1e-12
    rbg = vf.FlockVectorEnv(64, "rbg", removed=None, n_remove=2, obs_mode="full")
    obs, _ = rbg.reset(seed=0)
    assert np.all(obs["alive"].sum(axis=1) == 5)
    assert len({tuple(np.flatnonzero(a == 0)) for a in obs["alive"]}) > 5
    with pytest.raises(ValueError, match="supports the games"):
        vf.FlockVectorEnv(4, "ampc_attack")
    with pytest.raises(ValueError, match="built-in attacker"):
        gym.make_vec("vformation/RandomDisplacement-v0", num_envs=2, opponent="random")
    with pytest.raises(ValueError, match="num_envs"):
        vf.FlockVectorEnv(0)


def test_vector_env_seeding_and_relative_mode():
    a = vf.FlockVectorEnv(5, "reach", obs_mode="relative")
    b = vf.FlockVectorEnv(5, "reach", obs_mode="relative")
    actions = np.random.default_rng(1).uniform(-1, 1, (30, 5, 14)).astype(np.float32)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    for act in actions:
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ra, rb)
    assert oa.shape == (5, 39) and oa.dtype == np.float32 and oa in a.observation_space
    with pytest.raises(ValueError, match="NaN"):
        a.step(np.full((5, 14), np.nan))
    with pytest.raises(ValueError, match="shape"):
        a.step(np.zeros((4, 14)))


# --------------------------------------------------------------- applied displacement
@pytest.mark.parametrize("parallel", [False, True])
def test_batch_keeps_the_applied_displacement_of_the_last_step(parallel):
    # what a rendered frame draws: the displacement after the projection onto R birds
    # and magnitude M, exactly Game.step's, zero outside the attack window
    spec, options = build_game(
        "rdg", M=0.8, R=2, attack_steps=2, recovery_steps=3, action_mode="raw", obs_mode="full"
    )
    rng = np.random.default_rng(5)
    n = 6
    pos = rng.uniform(0, 4, (n, 7, 2))
    vel = rng.uniform(0.3, 1, (n, 7, 2))
    alive = rng.random((n, 7)) > 0.2
    batch = FlockBatch(spec, options, n, attacker_agent=True, parallel=parallel)
    batch.start(np.arange(n), pos, vel, alive)
    assert batch.disp.shape == (n, 7, 2) and not batch.disp.any()
    acc = rng.normal(0, 0.1, (n, 7, 2))
    disp = rng.normal(size=(n, 7, 2))
    batch.advance(acc, disp)
    for k in range(n):
        game = Game(spec)
        game.reset(state=FlockState(pos[k], vel[k], alive[k]))
        out = game.step(acc[k], disp[k])
        np.testing.assert_array_equal(batch.disp[k], out.displacement)
        assert (np.linalg.norm(batch.disp[k], axis=1) > 0).sum() == 2
    active = np.ones(n, dtype=bool)
    active[0] = False  # a flock that does not step (being reset) has none
    batch.advance(acc, disp, active)
    assert not batch.disp[0].any() and batch.disp[1:].any()
    batch.start(np.array([1]), pos[1:2], vel[1:2])  # a new episode has none
    assert not batch.disp[1].any() and batch.disp[2:].any()
    batch.advance(acc, disp)  # from t = 1 (flock 0), 0 (flock 1) and 2: the window is over
    assert batch.disp[0].any() and batch.disp[1].any() and not batch.disp[2:].any()


def test_env_displacement_of_the_step_is_the_one_play_match_applied():
    spec = make_game_spec("rdg", M=0.75, attack_steps=4, recovery_steps=2)
    applied = []
    play_match(
        spec, SteerController(), RandomAttacker(spec), seed=9,
        on_step=lambda outcome, c, a: applied.append(outcome.displacement.copy()),
    )  # fmt: skip
    agent = SteerController()
    agent.reset(seed=match_seeds(9)[1])
    env = vf.ControllerEnv(spec, RandomAttacker(spec), action_mode="raw", obs_mode="full")
    obs, _ = env.reset(seed=9)
    for want in applied:
        obs, *_ = env.step(agent.act(obs)[0])
        np.testing.assert_array_equal(env._batch.disp[0], want)


# ------------------------------------------------------- parallel and serial engines
def test_parallel_advance_equals_the_serial_advance():
    # FlockBatch(parallel=True) runs the compiled step on numba's threads
    # (engine.kernel.advance_parallel); it must give the serial path's games bit for bit:
    # states, rewards, outcomes, collisions, applied displacements and relative views
    spec, options = build_game(
        "rdg", M=0.8, R=2, attack_steps=2, recovery_steps=4, obs_mode="relative",
        action_mode="raw",
    )  # fmt: skip
    rng = np.random.default_rng(11)
    n = 8
    pos = np.empty((n, 7, 2))
    vel = np.empty((n, 7, 2))
    kick = np.zeros((n, 7, 2))
    for k in range(4):  # a V with one bird off the common velocity: won once corrected
        pos[k], vel[k] = vf.ideal_v(heading=0.3 * k, speed=0.8, origin=(5.0 * k, 0.0))
        kick[k, k + 1] = [0.3, -0.2]
        vel[k] += kick[k]
    for k in range(4, n):  # random flocks shaken by the attacker: lost at the budget
        pos[k], vel[k] = vf.random_flock(rng=rng)
    alive = np.ones((n, 7), dtype=bool)
    alive[5, 2] = False
    # world-frame accelerations (a scripted controller), heading-frame displacements
    sides = {"controller_agent": False, "attacker_agent": True}
    serial = FlockBatch(spec, options, n, **sides, parallel=False)
    par = FlockBatch(spec, options, n, **sides, parallel=True)
    for batch in (serial, par):
        batch.start(np.arange(n), pos, vel, alive)

    def same():
        for name in ("pos", "vel", "alive", "ints", "floats", "rel", "disp", "pending"):
            np.testing.assert_array_equal(getattr(par, name), getattr(serial, name), name)
        np.testing.assert_array_equal(par.terminated, serial.terminated)
        np.testing.assert_array_equal(par.truncated, serial.truncated)

    same()
    done = np.zeros(n, dtype=bool)
    for t in range(spec.max_steps + 1):  # + 1: flock 6 sits out one step
        acc = np.ascontiguousarray(rng.normal(0, 0.15, (n, 7, 2)))
        acc[:4] = -kick[:4] if t == 0 else 0.0
        disp = np.ascontiguousarray(rng.normal(0, 1.0, (n, 7, 2)))
        disp[:4] = 0.0
        active = ~done
        if t == 1:
            active[6] = False  # a flock left out of one step (as while it is reset)
        for batch in (serial, par):
            batch.advance(acc, disp, active)
        same()
        done |= serial.terminated | serial.truncated
    assert done.all()
    outcomes = serial.clock[:, 1]
    assert set(outcomes[:4].tolist()) == {1} and 1 not in outcomes[4:].tolist()
    assert serial.clock[:, 3].sum() > 0  # some collisions were counted (and compared)
