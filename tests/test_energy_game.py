"""The energy game (docs/games.md): its declaration, the engine's budget rule against its
default property, and the same game through play_match, Gym, PettingZoo, the vector
environment, SMC and the CLI."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import vformation_env as vf
from vformation.cli import main
from vformation.experiments import Experiment, run_experiment
from vformation.registry import make_player
from vformation.smc import TRACE_SIGNALS, RunOptions, parse
from vformation_env.games import GAMES, EnergyGame, make_game_spec
from vformation_env.match import match_seeds, play_match

from .scripted_players import Push, Steer, quiet

SHORT = {"attack_steps": 5, "recovery_steps": 5}
#: Budgets no game can exceed: every short game is won.
LOOSE = {"max_out_of_v": 11, "max_energy": 1e6}


def _budgets(trace, phi=1e-3):
    """(counted steps out of V, energy) of a whole-game trace."""
    return int(np.sum(trace.J >= phi)), math.fsum(trace.UB - 1.0)


# ------------------------------------------------------------------- declaration
def test_declaration_and_defaults():
    spec = make_game_spec("energy")
    assert isinstance(spec, EnergyGame) and GAMES["energy"] is EnergyGame
    assert (spec.M, spec.R, spec.attack_window, spec.max_steps) == (0.5, 1, 20, 40)
    assert spec.counted_from == 0 and spec.outcome_rule == "budget"
    assert (spec.out_of_v_budget, spec.energy_budget) == (spec.max_out_of_v, spec.max_energy)
    assert make_game_spec("rdg").outcome_rule == "reach"
    assert spec.to_dict()["game"] == "energy"
    assert Experiment("energy", controller="zero").attacker == "random"


@pytest.mark.parametrize(
    ("params", "field"),
    [
        ({"M": -0.1}, "M"),
        ({"M": float("nan")}, "M"),
        ({"R": 0}, "R"),
        ({"R": 8}, "R"),
        ({"attack_steps": -1}, "attack_steps"),
        ({"attack_steps": 0, "recovery_steps": 0}, "attack_steps"),
        ({"max_out_of_v": -1}, "max_out_of_v"),
        ({"max_out_of_v": 2.5}, "max_out_of_v"),
        ({"max_energy": -1.0}, "max_energy"),
        ({"max_energy": float("inf")}, "max_energy"),
        ({"m": 40}, "m"),
    ],
)
def test_bad_parameters_name_the_field(params, field):
    with pytest.raises(ValueError, match=field):
        make_game_spec("energy", **params)


def test_default_property_parses_and_reads_the_budgets():
    spec = make_game_spec("energy", max_out_of_v=25, max_energy=7.5)
    formula = parse(spec.default_property, TRACE_SIGNALS)
    assert str(formula) == "count[0,40](J >= 0.001) <= 25 and sum[0,40](UB - 1) <= 7.5"
    assert formula.horizon == spec.max_steps


# ------------------------------------------------------ the budget rule = the property
#: A zero controller keeps whatever two small pushes left: some games stay in a V.
MIXED = {"attack_steps": 2, "recovery_steps": 8, "M": 0.1}


def test_won_is_the_default_property_and_both_budgets_decide():
    free = make_game_spec("energy", **MIXED, **LOOSE)
    zero = make_player("controller", "zero", free)
    games = [play_match(free, zero, Push(free), seed) for seed in range(6)]
    assert all(g.won and g.steps == free.max_steps for g in games)
    out, energy = zip(*(_budgets(g.trace) for g in games), strict=True)
    assert all(g.convergence_step == k for g, k in zip(games, out, strict=True))
    cases = [
        {"max_out_of_v": 11, "max_energy": float(np.median(energy))},
        {"max_out_of_v": int(np.median(out)), "max_energy": 1e6},
    ]
    for budgets in cases:
        spec = make_game_spec("energy", **MIXED, **budgets)
        formula = parse(spec.default_property, TRACE_SIGNALS)
        won = [play_match(spec, zero, Push(spec), seed).won for seed in range(6)]
        want = [
            k <= budgets["max_out_of_v"] and e <= budgets["max_energy"]
            for k, e in zip(out, energy, strict=True)
        ]
        assert won == want and 0 < sum(won) < 6
        verdicts = [formula.evaluate(g.trace.as_mapping()) for g in games]
        assert verdicts == want


def test_smc_counts_the_default_property(tmp_path):
    exp = Experiment("energy", {**MIXED, "max_out_of_v": 5, "max_energy": 1.0}, controller="zero")
    opts = RunOptions(workers=1, progress=False)
    summary = run_experiment(exp, 4, 0, tmp_path / "e.sqlite", options=opts)
    formula = parse(exp.spec.default_property, TRACE_SIGNALS)
    judged = run_experiment(exp, 4, 0, tmp_path / "e.sqlite", options=opts, property=formula)
    assert summary.wins == judged.wins and 0 < summary.wins < 4 and summary.property is None


# ---------------------------------------------------------------- every consumer
def _states(spec, seed):
    states = []
    record = play_match(
        spec, Steer(), Push(spec), seed, on_step=lambda o, c, a: states.append(o.state)
    )
    return record, states


def test_gym_and_parallel_env_play_the_game_of_play_match():
    spec = make_game_spec("energy", **SHORT, max_out_of_v=6, max_energy=0.5)
    record, states = _states(spec, 4)
    _, s_ctrl, s_att = match_seeds(4)

    agent = Steer()
    agent.reset(seed=s_ctrl)
    env = vf.ControllerEnv(spec, Push(spec), action_mode="raw", obs_mode="full")
    obs, _ = env.reset(seed=4)
    for st in states:
        obs, _, terminated, truncated, info = env.step(agent.act(obs)[0])
        np.testing.assert_array_equal(obs["pos"], st.pos)
    assert (terminated, truncated) == (False, True)
    assert info["outcome"] == ("controller" if record.won else "attacker")

    ctrl, att = Steer(), Push(spec)
    ctrl.reset(seed=s_ctrl)
    att.reset(seed=s_att)
    par = vf.parallel_env(spec, action_mode="raw", obs_mode="full")
    obs, _ = par.reset(seed=4)
    for st in states:
        acts = {"controller": ctrl.act(obs["controller"])[0]}
        if "attacker" in obs:
            acts["attacker"] = att.act(obs["attacker"])[0]
        obs, _, _, truncs, infos = par.step(acts)
        np.testing.assert_array_equal(obs["controller"]["vel"], st.vel)
    assert par.agents == [] and truncs["controller"]
    assert infos["controller"]["outcome"] == ("controller" if record.won else "attacker")


def test_gym_ids_pass_the_checker():
    env = quiet(gym.make, "vformation/Energy-v0")
    quiet(check_env, env.unwrapped)
    assert env.spec.max_episode_steps == 40 and env.unwrapped.game_spec.name == "energy"
    att = quiet(gym.make, "vformation/AttackEnergy-v0", opponent=Steer())
    quiet(check_env, att.unwrapped)


@pytest.mark.parametrize("options", [{}, {"obs_mode": "relative"}], ids=["full", "relative"])
def test_pettingzoo_api_and_seed(options):
    env = vf.parallel_env("energy", **SHORT, **options)
    assert env.possible_agents == ["controller", "attacker"]
    parallel_api_test(env, num_cycles=20)
    parallel_seed_test(lambda: vf.parallel_env("energy", **options), num_cycles=10)


def test_vector_env_decides_by_the_budgets():
    spec = make_game_spec("energy", **SHORT)
    envs = gym.make_vec("vformation/Energy-v0", num_envs=4, **SHORT, max_energy=2.0)
    _, info = envs.reset(seed=1)
    j, ub = [info["J"]], [info["ub"]]
    zero = np.zeros(envs.action_space.shape, dtype=np.float32)
    for t in range(spec.max_steps):
        _, _, term, trunc, info = envs.step(zero)
        j.append(info["J"])
        ub.append(info["ub"])
        assert not term.any() and trunc.all() == (t == spec.max_steps - 1)
    j, ub = np.array(j), np.array(ub)
    out, energy = (j >= spec.flock.phi).sum(axis=0), (ub - 1.0).sum(axis=0)
    want = np.where((out <= spec.max_out_of_v) & (energy <= 2.0), "controller", "attacker")
    np.testing.assert_array_equal(info["outcome"], want)
    envs.close()


def test_cli_smc_plays_the_energy_game(tmp_path, capsys):
    db = tmp_path / "cli.sqlite"
    argv = ["smc", "--game", "energy", "--runs", "2", "--controller", "zero", "--workers", "1"]
    argv += ["--db", str(db), "--no-progress", "--json", "--max-energy", "1e6"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == 2 and out["experiment"]["game"] == "energy"
    assert out["property"] == make_game_spec("energy", max_energy=1e6).default_property
    assert out["experiment"]["params"]["max_energy"] == 1e6
    bad = ["smc", "--game", "rdg", "--max-energy", "3", "--runs", "1", "--db", str(db)]
    assert main(bad) != 0
    assert "--max-energy is for --game energy" in capsys.readouterr().err


def test_planning_attacker_plays_within_the_budget():
    spec = make_game_spec("energy", attack_steps=2, recovery_steps=1, M=0.3)
    attacker = make_player("attacker", "ampc", spec, preset="paper", h_max=1, beta=1)
    game = play_match(spec, make_player("controller", "zero", spec), attacker, 0)
    disp = game.trace.disp
    assert game.steps == 3 and np.all(disp[1:3] > 0) and disp[3] == 0
    assert np.all(disp <= spec.M * (1 + 1e-6))  # R = 1 bird, |d| <= M (float32 trace)
