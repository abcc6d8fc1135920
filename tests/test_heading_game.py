"""The heading game (docs/games.md): its declaration, the engine's heading rule against
its default property, the heading terms of the planning objectives, and the same game
through play_match, Gym, PettingZoo, the vector environment, SMC and the CLI."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import vformation_env as vf
from agents.ampc import AMPCController, heading_deviation
from agents.objectives import TURN_ANGLES, AttackProblem, ControlProblem, decode_plan
from vformation.cli import main
from vformation.experiments import Experiment, run_experiment
from vformation.registry import make_player
from vformation.smc import TRACE_SIGNALS, RunOptions, parse
from vformation_env.config import FlockConfig
from vformation_env.engine import layout as L
from vformation_env.fitness import fitness_unchecked
from vformation_env.formations import sample_ideal_v
from vformation_env.games import GAMES, Game, HeadingGame, make_game_spec
from vformation_env.match import match_seeds, play_match

from .scripted_players import Push, Steer, quiet

SHORT = {"attack_steps": 5, "recovery_steps": 5}
#: Two small pushes: a zero controller (which never turns) often stays in a V.
MIXED = {"attack_steps": 2, "recovery_steps": 8, "M": 0.1}


# ------------------------------------------------------------------- declaration
def test_declaration_and_defaults():
    spec = make_game_spec("heading")
    assert isinstance(spec, HeadingGame) and GAMES["heading"] is HeadingGame
    assert (spec.M, spec.R, spec.attack_window, spec.max_steps, spec.counted_from) == (
        0.5, 1, 20, 40, 20,
    )  # fmt: skip
    assert spec.outcome_rule == "heading" and spec.heading_bound == spec.theta_max == 15.0
    assert spec.heading_penalty == spec.heading_weight == 1.0
    assert make_game_spec("rdg").heading_penalty == 0.0 == make_game_spec("rdg").heading_bound
    assert spec.to_dict()["game"] == "heading"
    assert Experiment("heading", controller="zero").attacker == "random"
    assert AMPCController(spec).heading_weight == 1.0
    assert AMPCController(make_game_spec("rdg")).heading_weight == 0.0


@pytest.mark.parametrize(
    ("params", "field"),
    [
        ({"theta_max": 0.0}, "theta_max"),
        ({"theta_max": 180.0}, "theta_max"),
        ({"theta_max": float("nan")}, "theta_max"),
        ({"heading_weight": -1.0}, "heading_weight"),
        ({"heading_weight": float("inf")}, "heading_weight"),
        ({"M": -0.1}, "M"),
        ({"max_energy": 1.0}, "max_energy"),
    ],
)
def test_bad_parameters_name_the_field(params, field):
    with pytest.raises(ValueError, match=field):
        make_game_spec("heading", **params)


def test_default_property_parses():
    spec = make_game_spec("heading", theta_max=7.5)
    formula = parse(spec.default_property, TRACE_SIGNALS)
    assert str(formula) == "G[0,40] abs(dheading) <= 7.5 and F[20,40] J < 0.001"
    assert formula.horizon == spec.max_steps


# ------------------------------------------------------ the heading rule = the property
def test_won_is_the_default_property_and_the_bound_decides():
    spec = make_game_spec("heading", **MIXED, theta_max=2.0)
    formula = parse(spec.default_property, TRACE_SIGNALS)
    zero = make_player("controller", "zero", spec)
    games = [play_match(spec, zero, Push(spec), s) for s in range(6)]
    games += [play_match(spec, Steer(), Push(spec), s) for s in range(6)]
    verdicts = [formula.evaluate(g.trace.as_mapping()) for g in games]
    assert [g.won for g in games] == verdicts
    off = [g for g in games if np.max(np.abs(g.trace.dheading)) > spec.theta_max]
    assert off and any(g.won for g in games)
    for g in off:  # lost at the first step off the bound: the trace ends there
        d = np.abs(g.trace.dheading)
        assert not g.won and d[-1] > spec.theta_max and np.all(d[:-1] <= spec.theta_max)
        assert g.steps < spec.max_steps or d[-1] > spec.theta_max


def test_engine_deviation_is_the_trace_signal():
    spec = make_game_spec("heading", **SHORT, theta_max=179.0)
    game = Game(spec)
    game.reset(np.random.default_rng(3))
    rng = np.random.default_rng(4)
    got = [game._batch.floats[0, L.DHEADING]]
    vels = [game.state.vel]
    while not game.done:
        game.step(rng.normal(0.0, 0.3, (7, 2)))
        got.append(game._batch.floats[0, L.DHEADING])
        vels.append(game.state.vel)
    from vformation_env.trace import flock_heading, wrap_degrees

    heading = flock_heading(np.array(vels), np.ones((len(vels), 7), bool))
    want = wrap_degrees(heading - heading[0])
    np.testing.assert_array_equal(np.array(got), want)
    assert np.max(np.abs(want)) > 1.0  # the flock did turn


def test_smc_counts_the_default_property(tmp_path):
    exp = Experiment("heading", {**MIXED, "theta_max": 2.0}, controller="zero")
    opts = RunOptions(workers=1, progress=False)
    summary = run_experiment(exp, 4, 0, tmp_path / "h.sqlite", options=opts)
    formula = parse(exp.spec.default_property, TRACE_SIGNALS)
    judged = run_experiment(exp, 4, 0, tmp_path / "h.sqlite", options=opts, property=formula)
    assert summary.wins == judged.wins and summary.property is None


# ------------------------------------------------------------ the planning objectives
def _v_state(seed=0):
    cfg = FlockConfig()
    pos, vel = sample_ideal_v(7, np.random.default_rng(seed), config=cfg)
    return pos, vel, np.ones(7, dtype=bool), cfg


def test_control_heading_term_adds_w_dev_squared():
    pos, vel, alive, cfg = _v_state()
    mission = (1.0, 0.0)
    plain = ControlProblem(pos, vel, alive, 1, "polar", cfg)
    zero = ControlProblem(pos, vel, alive, 1, "polar", cfg, 0.0, mission)
    term = ControlProblem(pos, vel, alive, 1, "polar", cfg, 2.5, mission)
    lb, ub = plain.bounds()
    X = np.random.default_rng(1).uniform(lb, ub, (40, lb.size))
    base = plain(X)
    np.testing.assert_array_equal(zero(X), base)  # w = 0: the paper's values, bit for bit
    acc = decode_plan(X, plain.radius, "polar")[:, 0]  # (p, B, 2): one step
    new_vel = vel[None] + acc
    dev = np.array([heading_deviation(v, alive, mission) for v in new_vel])
    finite = np.isfinite(base)
    np.testing.assert_allclose(term(X)[finite], base[finite] + 2.5 * dev[finite] ** 2, rtol=1e-9)


def test_heading_attack_scores_the_turn_gain():
    pos, vel, alive, cfg = _v_state(2)
    mission = (1.0, 0.2)
    w = 0.5
    problem = AttackProblem(pos, vel, alive, 1, "cartesian", 1, 0.5, cfg, w, mission, True)
    lb, ub = problem.bounds()
    X = np.random.default_rng(3).uniform(lb, ub, (16, lb.size))
    dev0 = heading_deviation(vel, alive, problem.mission)
    turns = np.array(TURN_ANGLES) * (1.0 if dev0 > 0 else -1.0)
    want = []
    for x in X:
        p1 = pos + vel + problem.displacements(x)[0]
        c, s = np.cos(turns), np.sin(turns)
        rot = np.stack([c[:, None] * vel[:, 0] - s[:, None] * vel[:, 1],
                        s[:, None] * vel[:, 0] + c[:, None] * vel[:, 1]], axis=-1)  # fmt: skip
        n = turns.size + 1
        j = fitness_unchecked(
            np.repeat(p1[None], n, 0), np.concatenate([vel[None], rot]), np.ones((n, 7), bool),
            cfg,
        )[:, 0]  # fmt: skip
        gain = j[0] - j[1:] - w * ((dev0 + turns) ** 2 - dev0**2)
        want.append(-gain.max())
    np.testing.assert_allclose(problem(X), want, rtol=1e-9, atol=1e-12)
    plain = AttackProblem(pos, vel, alive, 1, "cartesian", 1, 0.5, cfg)
    assert not np.allclose(plain(X), problem(X))


def test_planning_attacker_uses_the_heading_attack():
    spec = make_game_spec("heading", attack_steps=2, recovery_steps=1, M=0.3)
    attacker = make_player("attacker", "ampc", spec, preset="paper", h_max=1, beta=1)
    assert attacker.turn and not make_player("attacker", "ampc", make_game_spec("rdg")).turn
    infos = []
    game = play_match(
        spec, make_player("controller", "zero", spec), attacker, 0,
        on_step=lambda o, c, a: infos.append(a),
    )  # fmt: skip
    disp = game.trace.disp
    assert np.all(disp[1:3] > 0) and np.all(disp <= spec.M * (1 + 1e-6))
    assert "predicted_gain" in infos[0] and math.isnan(infos[0]["predicted_J"])


# ---------------------------------------------------------------- every consumer
def _states(spec, seed):
    states = []
    record = play_match(
        spec, Steer(), Push(spec), seed, on_step=lambda o, c, a: states.append(o.state)
    )
    return record, states


def test_gym_and_parallel_env_play_the_game_of_play_match():
    spec = make_game_spec("heading", **SHORT, theta_max=1.0)
    record, states = _states(spec, 4)
    assert not record.won and record.steps < spec.max_steps  # off the bound early
    _, s_ctrl, s_att = match_seeds(4)

    agent = Steer()
    agent.reset(seed=s_ctrl)
    env = vf.ControllerEnv(spec, Push(spec), action_mode="raw", obs_mode="full")
    obs, _ = env.reset(seed=4)
    for st in states:
        obs, _, terminated, truncated, info = env.step(agent.act(obs)[0])
        np.testing.assert_array_equal(obs["pos"], st.pos)
    assert (terminated, truncated) == (True, False) and info["outcome"] == "attacker"

    ctrl, att = Steer(), Push(spec)
    ctrl.reset(seed=s_ctrl)
    att.reset(seed=s_att)
    par = vf.parallel_env(spec, action_mode="raw", obs_mode="full")
    obs, _ = par.reset(seed=4)
    for st in states:
        acts = {"controller": ctrl.act(obs["controller"])[0]}
        if "attacker" in obs:
            acts["attacker"] = att.act(obs["attacker"])[0]
        obs, _, terms, _, infos = par.step(acts)
        np.testing.assert_array_equal(obs["controller"]["vel"], st.vel)
    assert par.agents == [] and terms["controller"]
    assert infos["controller"]["outcome"] == "attacker"


def test_gym_ids_pass_the_checker():
    env = quiet(gym.make, "vformation/Heading-v0")
    quiet(check_env, env.unwrapped)
    assert env.spec.max_episode_steps == 40 and env.unwrapped.game_spec.name == "heading"
    att = quiet(gym.make, "vformation/AttackHeading-v0", opponent=Steer())
    quiet(check_env, att.unwrapped)


@pytest.mark.parametrize("options", [{}, {"obs_mode": "relative"}], ids=["full", "relative"])
def test_pettingzoo_api_and_seed(options):
    env = vf.parallel_env("heading", **SHORT, **options)
    assert env.possible_agents == ["controller", "attacker"]
    parallel_api_test(env, num_cycles=20)
    parallel_seed_test(lambda: vf.parallel_env("heading", **options), num_cycles=10)


def test_vector_env_ends_a_flock_off_its_heading():
    envs = gym.make_vec("vformation/Heading-v0", num_envs=4, **SHORT, theta_max=3.0)
    envs.reset(seed=1)
    rng = np.random.default_rng(0)
    ended_early = False
    for _ in range(SHORT["attack_steps"]):  # no V counts yet: only the bound ends a game
        act = rng.uniform(-1, 1, envs.action_space.shape).astype(np.float32)
        _, _, term, trunc, info = envs.step(act)
        assert not trunc.any()
        assert np.all(info["outcome"][term] == "attacker")
        ended_early |= bool(term.any())
    assert ended_early
    envs.close()


def test_cli_smc_plays_the_heading_game(tmp_path, capsys):
    db = tmp_path / "cli.sqlite"
    argv = ["smc", "--game", "heading", "--runs", "2", "--controller", "zero", "--workers", "1"]
    argv += ["--db", str(db), "--no-progress", "--json", "--theta-max", "20"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == 2 and out["experiment"]["game"] == "heading"
    assert out["property"] == make_game_spec("heading", theta_max=20.0).default_property
    assert out["experiment"]["params"]["theta_max"] == 20.0
    bad = ["smc", "--game", "rdg", "--theta-max", "3", "--runs", "1", "--db", str(db)]
    assert main(bad) != 0
    assert "--theta-max is for --game heading" in capsys.readouterr().err
