"""The collision game (docs/games.md): its declaration, the engine's two channels and
its collision rule against the default property, the channels' attackers, and the same
game through play_match, Gym, PettingZoo, the vector environment, SMC and the CLI."""

from __future__ import annotations

import json
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import vformation_env as vf
from agents.ampc import AMPCController
from agents.collision_attack import BirdPlanner, RandomBird, RandomSpoofer, SpoofPlanner
from vformation.cli import main
from vformation.experiments import Experiment, run_experiment
from vformation.registry import make_player
from vformation.smc import TRACE_SIGNALS, RunOptions, parse
from vformation_env.engine import layout as L
from vformation_env.fitness import fitness_unchecked
from vformation_env.games import GAMES, CollisionGame, Game, make_game_spec
from vformation_env.match import match_seeds, play_match
from vformation_env.players import ScriptedPlayer, unpack_observation
from vformation_env.trace import min_pair_distance

from .scripted_players import Push, Steer, quiet

SHORT = {"attack_steps": 5, "recovery_steps": 5}


class Seen(ScriptedPlayer):
    """Wraps a controller and keeps the positions it was shown."""

    role = "controller"

    def __init__(self, inner):
        super().__init__()
        self.inner = inner
        self.shown = []

    def reset(self, seed=None):
        self.inner.reset(seed)

    def act(self, observation):
        self.shown.append(np.array(observation["pos"]))
        return self.inner.act(observation)


class Hard(ScriptedPlayer):
    """An attacker asking every bird for a huge acceleration towards +x."""

    role = "attacker"

    def act(self, observation):
        pos, _, _, _, _ = unpack_observation(observation)
        return np.tile([1e6, 0.0], (pos.shape[0], 1)), {}


# ------------------------------------------------------------------- declaration
def test_declaration_and_defaults():
    spoof = make_game_spec("collision", channel="spoof", M=0.5, R=1)
    bird = make_game_spec("collision", channel="bird")
    assert isinstance(spoof, CollisionGame) and GAMES["collision"] is CollisionGame
    assert make_game_spec("collision").channel == "spoof"
    assert (spoof.attack_window, spoof.counted_from, spoof.max_steps) == (20, 20, 40)
    assert (bird.attack_window, bird.counted_from, bird.max_steps) == (40, 20, 40)
    assert spoof.outcome_rule == bird.outcome_rule == "collision"
    assert (spoof.attack_channel, spoof.adversary_index) == ("spoof", -1)
    assert (bird.attack_channel, bird.adversary_index, bird.M) == ("bird", 0, 0.0)
    assert (spoof.danger_distance, bird.danger_distance) == (1.6, 0.25)
    assert (spoof.d_danger, bird.d_danger) == (1.6, 0.25)
    rdg = make_game_spec("rdg")
    assert (rdg.attack_channel, rdg.adversary_index, rdg.danger_distance) == ("none", -1, 0.0)
    assert Experiment("collision", controller="zero").attacker == "random"
    exp = Experiment("collision", {"channel": "bird"}, controller="zero", attacker="ampc")
    assert exp.attacker_options == {}  # the AMPC attacker's defaults are not its planner's
    assert isinstance(make_player("attacker", "random", spoof), RandomSpoofer)
    assert isinstance(make_player("attacker", "ampc", spoof), SpoofPlanner)
    assert isinstance(make_player("attacker", "random", bird), RandomBird)
    assert isinstance(make_player("attacker", "ampc", bird), BirdPlanner)


@pytest.mark.parametrize(
    ("params", "field"),
    [
        ({"channel": "both"}, "channel"),
        ({"d_danger": 0.0}, "d_danger"),
        ({"d_danger": float("nan")}, "d_danger"),
        ({"adversary": 0}, "adversary"),
        ({"adversary": 8}, "adversary"),
        ({"M": -0.1}, "M"),
        ({"theta_max": 1.0}, "theta_max"),
    ],
)
def test_bad_parameters_name_the_field(params, field):
    with pytest.raises(ValueError, match=field):
        make_game_spec("collision", **params)


def test_default_property_parses():
    spec = make_game_spec("collision", d_danger=0.75)
    formula = parse(spec.default_property, TRACE_SIGNALS)
    assert str(formula) == "G[0,40] mindist >= 0.75 and F[20,40] J < 0.001"


# ------------------------------------------------------------------ the two channels
def test_spoofing_moves_what_the_controller_sees_not_the_flock():
    spec = make_game_spec("collision", channel="spoof", **SHORT, M=0.4, R=2)
    zero = make_player("controller", "zero", spec)
    seen = Seen(zero)
    spoofed = play_match(spec, seen, Push(spec), 3)
    plain = play_match(spec, zero, make_player("attacker", "none", spec), 3)
    # the flock moves as it truly is: the zero controller's flight, offsets or not
    np.testing.assert_array_equal(spoofed.trace.mindist, plain.trace.mindist)
    assert spoofed.J == plain.J
    disp = spoofed.trace.disp
    assert np.all(disp[1 : 1 + SHORT["attack_steps"]] > 0) and np.all(disp[6:] == 0)
    # shown at t: the true positions plus the offsets applied in the step into t
    game = Game(spec)
    game.reset(np.random.default_rng(match_seeds(3)[0]))
    push = Push(spec)
    push.reset(match_seeds(3)[2])
    for t, shown in enumerate(seen.shown):
        offset = shown - game.state.pos
        if t == 0 or t > SHORT["attack_steps"]:
            assert np.all(offset == 0)
        else:
            assert np.count_nonzero(np.any(offset != 0, axis=1)) <= spec.R
            assert np.all(np.hypot(*offset.T) <= spec.M * (1 + 1e-12))
        move = push.act({"pos": game.state.pos, "vel": game.state.vel, "alive": np.ones(7),
                         "step": t, "phase": 1})[0]  # fmt: skip
        out = game.step(np.zeros((7, 2)), move)
        np.testing.assert_array_equal(out.displacement, game._batch.disp[0])
        if game.done:
            break


def test_the_adversarial_bird_obeys_the_attacker_within_the_bound():
    spec = make_game_spec("collision", channel="bird", adversary=3, **SHORT, d_danger=0.01)
    game = Game(spec)
    game.reset(np.random.default_rng(0))
    v0 = game.state.vel.copy()
    acc = np.full((7, 2), 0.01)  # the controller's: ignored for bird 3
    game.step(acc, Hard().act({"pos": np.zeros((7, 2)), "vel": v0, "alive": np.ones(7),
                               "step": 0, "phase": 1})[0])  # fmt: skip
    dv = game.state.vel - v0
    bound = spec.flock.rho * np.hypot(*v0[2])
    np.testing.assert_allclose(dv[2], [bound, 0.0], rtol=1e-12)  # onto rho ||v||
    np.testing.assert_allclose(np.delete(dv, 2, axis=0), 0.01, rtol=1e-12)
    # J is the others': the adversary is not part of the V
    alive = np.ones(7, dtype=bool)
    alive[2] = False
    s = game.state
    want = fitness_unchecked(s.pos[None], s.vel[None], alive[None], spec.flock)[0]
    np.testing.assert_allclose(game.fitness, want, rtol=1e-12)
    everyone = fitness_unchecked(s.pos[None], s.vel[None], np.ones((1, 7), bool), spec.flock)
    assert everyone[0, 0] > 2 * game.fitness[0]


def test_engine_distance_is_the_trace_signal_and_a_close_start_is_lost():
    spec = make_game_spec("collision", channel="bird", **SHORT, d_danger=0.01)
    game = Game(spec)
    game.reset(np.random.default_rng(2))
    rng = np.random.default_rng(5)
    got, states = [game._batch.floats[0, L.MINDIST]], [game.state.pos]
    while not game.done:
        game.step(rng.normal(0, 0.3, (7, 2)), rng.normal(0, 1.0, (7, 2)))
        got.append(game._batch.floats[0, L.MINDIST])
        states.append(game.state.pos)
    want = min_pair_distance(np.array(states), np.ones((len(states), 7), bool))
    np.testing.assert_array_equal(np.array(got), want)
    # the ideal V's closest pairs are 2.14 apart: a bound above that loses at t = 0
    close = make_game_spec("collision", d_danger=3.0)
    record = play_match(close, Steer(), Push(close), 0)
    assert (record.won, record.steps, len(record.trace)) == (False, 0, 1)
    assert not parse(close.default_property, TRACE_SIGNALS).evaluate(record.trace.as_mapping())
    env = vf.ControllerEnv(close, Push(close))
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert (terminated, truncated, info["outcome"], info["t"]) == (True, False, "attacker", 0)
    assert reward == -env.options.outcome_bonus


# ------------------------------------------------------- the collision rule = property
def test_won_is_the_default_property_won_collided_and_budget():
    spec = make_game_spec("collision", channel="bird", **SHORT, d_danger=1.0)
    formula = parse(spec.default_property, TRACE_SIGNALS)
    zero = make_player("controller", "zero", spec)
    games = [play_match(spec, zero, make_player("attacker", "none", spec), 0)]
    games += [play_match(spec, zero, BirdPlanner(spec), s) for s in range(2)]
    games += [play_match(spec, Steer(), RandomBird(spec), s) for s in range(3)]
    verdicts = [formula.evaluate(g.trace.as_mapping()) for g in games]
    assert [g.won for g in games] == verdicts
    close = [g for g in games if np.nanmin(g.trace.mindist) < spec.d_danger]
    budget = [g for g in games if not g.won and g not in close]
    assert games[0].won and games[0].steps == spec.counted_from  # the others' V holds
    assert close and budget
    for g in close:  # lost at the first state too close: the trace ends there
        d = g.trace.mindist
        assert not g.won and d[-1] < spec.d_danger and np.all(d[:-1] >= spec.d_danger)
    for g in budget:
        assert g.steps == spec.max_steps


def test_smc_counts_the_default_property(tmp_path):
    exp = Experiment("collision", {**SHORT, "channel": "bird"}, controller="zero")
    opts = RunOptions(workers=1, progress=False)
    summary = run_experiment(exp, 3, 0, tmp_path / "c.sqlite", options=opts)
    formula = parse(exp.spec.default_property, TRACE_SIGNALS)
    judged = run_experiment(exp, 3, 0, tmp_path / "c.sqlite", options=opts, property=formula)
    assert summary.wins == judged.wins and summary.property is None


# ------------------------------------------------------------------ the attackers
def test_bird_planner_closes_in_cheaply():
    spec = make_game_spec("collision", channel="bird")
    state = spec.initial_state(1)
    obs = {"pos": state.pos, "vel": state.vel, "alive": np.ones(7), "step": 0, "phase": 1}
    planner = BirdPlanner(spec)
    start = time.perf_counter()
    acc, info = planner.act(obs)
    cost = time.perf_counter() - start
    assert np.all(acc[1:] == 0)
    assert np.hypot(*acc[0]) <= spec.flock.rho * np.hypot(*state.vel[0]) * (1 + 1e-12)
    assert info["predicted_distance"] < 1.0 < min_pair_distance(state.pos, np.ones(7, bool))
    assert cost < 0.05  # seconds; the AMPC controller takes ~0.4 s a decision


def test_spoof_planner_shows_a_bird_away_from_its_neighbour():
    spec = make_game_spec("collision", channel="spoof", M=0.5, R=1)
    state = spec.initial_state(1)
    obs = {"pos": state.pos, "vel": state.vel, "alive": np.ones(7), "step": 0, "phase": 1}
    planner = SpoofPlanner(spec, keep=True)
    switch = SpoofPlanner(spec)
    planner.reset(0)
    switch.reset(0)
    off, info = planner.act(obs)
    np.testing.assert_array_equal(switch.act(obs)[0], off)
    moved = np.flatnonzero(np.any(off != 0, axis=1))
    assert moved.size == 1 and np.isclose(np.hypot(*off[moved[0]]), spec.M)
    gap = min_pair_distance(state.pos, np.ones(7, bool))
    np.testing.assert_allclose(info["predicted_distance"], gap - spec.M, atol=1e-3)
    # the controller corrected as predicted (the bird moved by -offset): the planner
    # keeps the offset, which holds the bird there (no more than M from the seen V)
    obs.update(step=1, pos=state.pos - off)
    again, info2 = planner.act(obs)
    np.testing.assert_array_equal(again, off)
    np.testing.assert_allclose(info2["predicted_distance"], gap - spec.M, atol=1e-3)
    # by default it switches ends: the partner is shown away, as far (a tie)
    other, info3 = switch.act(obs)
    partner = np.flatnonzero(np.any(other != 0, axis=1))
    assert partner.size == 1 and partner[0] != moved[0]
    assert np.isclose(np.hypot(*other[partner[0]]), spec.M)
    np.testing.assert_allclose(info3["predicted_distance"], info2["predicted_distance"])


def test_the_controller_plans_the_adversary_unless_told_not_to():
    spec = make_game_spec("collision", channel="bird")
    assert AMPCController(spec).skip == -1
    assert AMPCController(make_game_spec("rdg"), plan_adversary=False).skip == -1
    blind = AMPCController(spec, plan_adversary=False, preset="paper", h_max=1, beta=1)
    assert blind.skip == 0
    state = spec.initial_state(0)
    pos = state.pos.copy()
    pos[0] += 30.0  # the adversary far from its place: J of the others is still 0
    obs = {"pos": pos, "vel": state.vel, "alive": np.ones(7), "step": 0, "phase": 1}
    blind.reset(0)
    _, info = blind.act(obs)
    assert info["mode"] == "hold_v" and info["level"] < spec.flock.phi


# ---------------------------------------------------------------- every consumer
def test_gym_and_parallel_env_play_the_game_of_play_match():
    spec = make_game_spec("collision", channel="spoof", **SHORT, M=0.5, d_danger=0.5)
    seen = Seen(Steer())
    states = []
    record = play_match(spec, seen, Push(spec), 4, on_step=lambda o, c, a: states.append(o.state))
    _, s_ctrl, s_att = match_seeds(4)

    agent = Steer()
    agent.reset(seed=s_ctrl)
    env = vf.ControllerEnv(spec, Push(spec), action_mode="raw", obs_mode="full")
    obs, _ = env.reset(seed=4)
    for shown in seen.shown:
        np.testing.assert_array_equal(obs["pos"], shown)  # the agent is shown the offsets
        obs, _, terminated, truncated, info = env.step(agent.act(obs)[0])
    assert info["outcome"] == ("controller" if record.won else "attacker")

    push = Push(spec)
    push.reset(seed=s_att)
    ctrl = Steer()
    att_env = vf.AttackerEnv(spec, ctrl, action_mode="raw", obs_mode="full")
    obs, _ = att_env.reset(seed=4)
    for st in states:  # the attacker sees the truth; the scripted controller the offsets
        obs, *_ = att_env.step(push.act(obs)[0])
        np.testing.assert_array_equal(obs["pos"], st.pos)

    ctrl, att = Steer(), Push(spec)
    ctrl.reset(seed=s_ctrl)
    att.reset(seed=s_att)
    par = vf.parallel_env(spec, action_mode="raw", obs_mode="full")
    obs, _ = par.reset(seed=4)
    for shown in seen.shown:
        np.testing.assert_array_equal(obs["controller"]["pos"], shown)
        acts = {"controller": ctrl.act(obs["controller"])[0]}
        if "attacker" in obs:
            acts["attacker"] = att.act(obs["attacker"])[0]
        obs, _, terms, truncs, infos = par.step(acts)
        if not par.agents:
            break
    assert par.agents == []
    assert infos["controller"]["outcome"] == ("controller" if record.won else "attacker")


def test_bird_channel_through_the_envs():
    spec = make_game_spec("collision", channel="bird", **SHORT, d_danger=1.0)
    record = play_match(spec, Steer(), BirdPlanner(spec), 2)
    _, s_ctrl, _ = match_seeds(2)
    agent = Steer()
    agent.reset(seed=s_ctrl)
    env = vf.ControllerEnv(spec, BirdPlanner(spec), action_mode="raw", obs_mode="full")
    obs, _ = env.reset(seed=2)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs)[0])
        done = terminated or truncated
    assert info["t"] == record.steps
    assert info["outcome"] == ("controller" if record.won else "attacker")


@pytest.mark.parametrize("channel", ["spoof", "bird"])
def test_gym_ids_pass_the_checker(channel):
    env = quiet(gym.make, "vformation/Collision-v0", channel=channel)
    quiet(check_env, env.unwrapped)
    assert env.spec.max_episode_steps == 40 and env.unwrapped.game_spec.channel == channel
    att = quiet(gym.make, "vformation/AttackCollision-v0", channel=channel, opponent=Steer())
    quiet(check_env, att.unwrapped)


@pytest.mark.parametrize("channel", ["spoof", "bird"])
@pytest.mark.parametrize("options", [{}, {"obs_mode": "full"}], ids=["relative", "full"])
def test_pettingzoo_api_and_seed(channel, options):
    env = vf.parallel_env("collision", channel=channel, **SHORT, **options)
    assert env.possible_agents == ["controller", "attacker"]
    parallel_api_test(env, num_cycles=20)
    parallel_seed_test(
        lambda: vf.parallel_env("collision", channel=channel, **options), num_cycles=10
    )


def test_spoofed_relative_views_controller_sees_offsets_attacker_the_truth():
    from vformation_env.spaces import relative_observation

    spec = make_game_spec("collision", channel="spoof", **SHORT, d_danger=0.1)
    par = vf.parallel_env(spec)
    obs, _ = par.reset(seed=0)
    # t = 0: no offsets yet (the last two entries are the side)
    np.testing.assert_array_equal(obs["controller"][:-2], obs["attacker"][:-2])
    rng = np.random.default_rng(1)
    obs, *_ = par.step({a: rng.uniform(-1, 1, 14).astype(np.float32) for a in par.agents})
    b = par._batch
    t_max = spec.max_steps
    truth = relative_observation(b.pos[0], b.vel[0], b.alive[0], 1, t_max, 1)
    seen = relative_observation(b.seen_positions(0), b.vel[0], b.alive[0], 1, t_max, 1)
    np.testing.assert_allclose(obs["attacker"][:-2], truth, atol=1e-6)
    np.testing.assert_allclose(obs["controller"][:-2], seen, atol=1e-6)
    assert not np.allclose(obs["controller"], obs["attacker"])
    np.testing.assert_array_equal(par.state(), b.true_rel[0])


@pytest.mark.parametrize("channel", ["spoof", "bird"])
def test_vector_env_ends_a_flock_too_close(channel):
    envs = gym.make_vec(
        "vformation/Collision-v0", num_envs=4, channel=channel, **SHORT, d_danger=2.0
    )
    envs.reset(seed=1)
    rng = np.random.default_rng(0)
    ended_early = False
    for _ in range(SHORT["attack_steps"]):  # no V counts yet: only a close pair ends a game
        act = rng.uniform(-1, 1, envs.action_space.shape).astype(np.float32)
        _, _, term, trunc, info = envs.step(act)
        assert not trunc.any()
        assert np.all(info["outcome"][term] == "attacker")
        ended_early |= bool(term.any())
    assert ended_early
    envs.close()


def test_cli_smc_plays_the_collision_game(tmp_path, capsys):
    db = tmp_path / "cli.sqlite"
    argv = ["smc", "--game", "collision", "--channel", "bird", "--runs", "2"]
    argv += ["--controller", "zero", "--workers", "1", "--db", str(db), "--no-progress"]
    argv += ["--json", "--d-danger", "0.8", "--attack-steps", "5", "--recovery-steps", "5"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == 2 and out["experiment"]["game"] == "collision"
    spec = make_game_spec("collision", channel="bird", d_danger=0.8, **SHORT)
    assert out["property"] == spec.default_property
    assert out["experiment"]["params"]["channel"] == "bird"
    bad = ["smc", "--game", "rdg", "--channel", "spoof", "--runs", "1", "--db", str(db)]
    assert main(bad) != 0
    assert "--channel is for --game collision" in capsys.readouterr().err
    bad = ["smc", "--game", "collision", "--channel", "bird", "--M", "1", "--db", str(db)]
    assert main(bad) != 0
    assert "--M and --R are for --channel spoof" in capsys.readouterr().err


def test_cli_render_draws_the_collision_game(tmp_path):
    out = tmp_path / "frames"
    argv = ["render", "--game", "collision", "--channel", "spoof", "--controller", "zero"]
    argv += ["--attack-steps", "2", "--recovery-steps", "1", "--out", str(out)]
    argv += ["--size", "160x120"]
    assert main(argv) == 0
    assert len(list(out.glob("*.png"))) >= 2
