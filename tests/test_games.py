"""Game specs, the Game engine, project_displacement / random_displacement and play_match."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vformation_env as vf
from vformation_env.games import (
    AMPCAttackGame,
    Game,
    RandomDisplacementGame,
    ReachGame,
    RemoveBirdsGame,
    make_game_spec,
    project_displacement,
    random_displacement,
)
from vformation_env.match import GameRecord, match_seeds, observe, play_match
from vformation_env.players import (
    PHASE_ATTACK,
    PHASE_FREE,
    PHASE_REMOVE,
    Player,
    ScriptedPlayer,
    observation,
    unpack_observation,
)
from vformation_env.state import FlockState


class Zero(ScriptedPlayer):
    role = "controller"

    def act(self, obs):
        pos, _, _, _, _ = unpack_observation(obs)
        return np.zeros_like(pos), {"horizon": 2}


class Noisy(ScriptedPlayer):
    role = "controller"

    def act(self, obs):
        pos, _, _, t, _ = unpack_observation(obs)
        return self.np_random.normal(0.0, 0.05, pos.shape), {"horizon": 1 + t % 3}


class Remover(ScriptedPlayer):
    """Removes the given birds; displaces bird 0 by (dx, 0) in the attack window."""

    role = "attacker"

    def __init__(self, birds=(0,), dx=0.0):
        super().__init__()
        self.birds = birds
        self.dx = dx
        self.seen = []

    def act(self, obs):
        pos, _, alive, t, phase = unpack_observation(obs)
        self.seen.append((t, phase))
        if phase == PHASE_REMOVE:
            mask = np.zeros(alive.size, dtype=np.int8)
            mask[list(self.birds)] = 1
            return mask, {"kind": "remove"}
        disp = np.zeros_like(pos)
        disp[0, 0] = self.dx
        return disp, {"kind": "push"}


class RandomPusher(ScriptedPlayer):
    role = "attacker"

    def __init__(self, spec):
        super().__init__()
        self.spec = spec

    def act(self, obs):
        _, _, alive, _, _ = unpack_observation(obs)
        return random_displacement(alive, self.spec.R, self.spec.M, self.np_random), {}


# ---------------------------------------------------------------------- specs
def test_make_game_spec_defaults_are_the_papers():
    reach = make_game_spec("reach")
    assert isinstance(reach, ReachGame) and reach.m == 40 and reach.start == "random_flock"
    assert (reach.max_steps, reach.attack_window, reach.counted_from) == (40, 0, 0)
    rbg = make_game_spec("rbg")
    assert isinstance(rbg, RemoveBirdsGame) and rbg.removed == (2,) and rbg.n_remove == 1
    assert rbg.removes_birds and rbg.max_steps == 40 and rbg.start == "ideal_v"
    rdg = make_game_spec("rdg")
    assert isinstance(rdg, RandomDisplacementGame)
    assert (rdg.M, rdg.R, rdg.max_steps, rdg.attack_window, rdg.counted_from) == (
        0.5,
        1,
        40,
        20,
        20,
    )
    assert rdg.displaced_per_step == 1 and rdg.displacement_bound == 0.5
    ampc = make_game_spec("ampc", M=1.0)
    assert isinstance(ampc, AMPCAttackGame) and ampc.M == 1.0 and ampc.name == "ampc_attack"
    for spec in (reach, rbg, rdg, ampc):
        assert spec.flock == vf.FlockConfig() and spec.flock.n_birds == 7
        assert spec.flock.phi == 1e-3


def test_spec_parameters_and_to_dict():
    spec = make_game_spec("remove_birds", removed=[4, 2], m=30)
    assert spec.removed == (2, 4) and spec.n_remove == 2 and spec.m == 30
    d = spec.to_dict()
    assert d["game"] == "remove_birds" and d["removed"] == [2, 4] and d["m"] == 30
    assert d["flock"]["n_birds"] == 7
    chooser = make_game_spec("remove_birds", removed=None, n_remove=2)
    assert chooser.removed is None and chooser.n_remove == 2
    custom = make_game_spec("rdg", vf.FlockConfig(n_birds=5), R=5, attack_steps=0)
    assert custom.flock.n_birds == 5 and custom.max_steps == 20 and custom.counted_from == 0
    assert make_game_spec("reach", start="ideal_v").start == "ideal_v"


@pytest.mark.parametrize(
    ("game", "params", "match"),
    [
        ("chess", {}, "game must be one of"),
        ("reach", {"M": 1.0}, "unknown parameter"),
        ("reach", {"m": 0}, "m must be"),
        ("reach", {"start": "grid"}, "start must be"),
        ("rbg", {"removed": (0,)}, "removed must be"),
        ("rbg", {"removed": (8,)}, "removed must be"),
        ("rbg", {"removed": (2, 2)}, "distinct"),
        ("rbg", {"removed": (2, 3), "n_remove": 1}, "disagrees"),
        ("rbg", {"removed": None, "n_remove": 6}, "n_remove must be"),
        ("rdg", {"M": -0.1}, "M must be"),
        ("rdg", {"R": 0}, "R must be"),
        ("rdg", {"R": 8}, "R must be"),
        ("rdg", {"attack_steps": 0, "recovery_steps": 0}, ">= 1"),
        ("rdg", {"recovery_steps": -1}, "recovery_steps"),
    ],
)
def test_invalid_specs_raise(game, params, match):
    with pytest.raises(ValueError, match=match):
        make_game_spec(game, **params)


def test_initial_states():
    ideal = make_game_spec("rbg").initial_state(3)
    assert ideal.alive.all() and float(ideal.fitness().J) < 1e-9
    again = make_game_spec("rbg").initial_state(3)
    np.testing.assert_array_equal(ideal.pos, again.pos)
    flock = make_game_spec("reach").initial_state(np.random.default_rng(1))
    gaps = np.linalg.norm(flock.pos[:, None] - flock.pos[None], axis=-1) + 9 * np.eye(7)
    assert gaps.min() >= 1.0 and 0.25 <= flock.vel.min() and flock.vel.max() <= 0.75


# ------------------------------------------------------- project/random displacement
def test_project_displacement_keeps_the_r_largest_and_caps_them():
    alive = np.ones(5, dtype=bool)
    disp = np.array([[0.1, 0.0], [3.0, 4.0], [0.0, -0.5], [0.3, 0.4], [0.0, 0.0]])
    out = project_displacement(disp, alive, 2, 1.0)
    np.testing.assert_allclose(out, [[0, 0], [0.6, 0.8], [0, -0.5], [0, 0], [0, 0]])
    # ties: lower index first
    tie = project_displacement(np.full((3, 2), 0.1), np.ones(3, bool), 1, 1.0)
    np.testing.assert_array_equal(tie, [[0.1, 0.1], [0, 0], [0, 0]])
    # removed birds are never displaced and do not use up R
    alive = np.array([True, False, True, True, True])
    out = project_displacement(disp, alive, 2, 10.0)
    np.testing.assert_allclose(out[1], 0.0)
    np.testing.assert_allclose(out[2], [0, -0.5])
    np.testing.assert_allclose(out[3], [0.3, 0.4])
    assert np.count_nonzero(np.linalg.norm(out, axis=1)) == 2


def test_project_displacement_rejects_bad_input():
    alive = np.ones(3, dtype=bool)
    with pytest.raises(ValueError, match="shape"):
        project_displacement(np.zeros((2, 2)), alive, 1, 1.0)
    with pytest.raises(ValueError, match="NaN"):
        project_displacement(np.full((3, 2), np.nan), alive, 1, 1.0)


def test_random_displacement():
    alive = np.array([True, True, False, True, True, True, True])
    rng = np.random.default_rng(0)
    mags = []
    for _ in range(200):
        disp = random_displacement(alive, 2, 0.75, rng)
        norms = np.linalg.norm(disp, axis=1)
        assert np.count_nonzero(norms) == 2 and norms[2] == 0.0 and norms.max() <= 0.75
        mags.extend(norms[norms > 0])
    assert 0.3 < np.mean(mags) < 0.45  # U[0, M] has mean M / 2
    np.testing.assert_array_equal(
        random_displacement(alive, 2, 0.5, 4), random_displacement(alive, 2, 0.5, 4)
    )


# ----------------------------------------------------------------------- Game
def test_game_named_removal_and_budget():
    spec = make_game_spec("rbg", removed=(3,), m=6)
    game = Game(spec)
    state = game.reset(0)
    assert not state.alive[2] and state.alive.sum() == 6 and not game.removal_pending
    assert len(game.J_history) == 1 and 0.5 < game.J_history[0] < 2.0
    for t in range(6):
        assert not game.done
        out = game.step(np.zeros((7, 2)))
        assert out.t == t + 1 and out.truncated == (t == 5) and not out.terminated
        np.testing.assert_allclose(out.J, float(out.state.fitness().J))
        np.testing.assert_allclose(out.J, out.vm**2 + out.cv**2 + (out.ub - 1) ** 2)
    assert game.done and len(game.J_history) == 7
    with pytest.raises(RuntimeError, match="over"):
        game.step(np.zeros((7, 2)))


def test_game_removal_by_the_attacker():
    spec = make_game_spec("rbg", removed=None, n_remove=2)
    game = Game(spec)
    game.reset(1)
    assert game.removal_pending and game.J_history == []
    with pytest.raises(RuntimeError, match="remove"):
        game.step(np.zeros((7, 2)))
    with pytest.raises(ValueError, match="exactly R = 2"):
        game.remove([1])
    state = game.remove([1, 5])
    assert not state.alive[1] and not state.alive[5] and len(game.J_history) == 1
    with pytest.raises(RuntimeError, match="only allowed once"):
        game.remove([2, 3])


def test_a_tip_removed_is_a_win_at_t0():
    game = Game(make_game_spec("rbg", removed=(1,)))
    game.reset(0)
    assert game.won and game.done and game.convergence_step == 0


def test_game_counts_j_only_in_the_counted_window():
    spec = make_game_spec("rdg", attack_steps=3, recovery_steps=3)
    game = Game(spec)
    game.reset(2)  # an ideal V: J ~ 0 from the start
    for t in range(3):
        assert game.attacking
        out = game.step(np.zeros((7, 2)), np.zeros((7, 2)))
        assert out.J < 1e-9 and out.terminated == (t == 2)
    assert game.won and game.convergence_step == 0 and not game.attacking
    assert game.counted(3) and not game.counted(2) and not game.counted(7)


def test_game_displacements_only_in_the_window_and_projected():
    spec = make_game_spec("rdg", M=0.5, R=1, attack_steps=2, recovery_steps=2)
    game = Game(spec)
    game.reset(0)
    disp = np.zeros((7, 2))
    disp[3] = [3.0, 4.0]
    disp[5] = [0.1, 0.0]
    for t in range(4):
        before = game.state
        out = game.step(np.zeros((7, 2)), disp)
        drift = out.state.pos - (before.pos + before.vel)
        want = np.zeros((7, 2))
        if t < 2:
            want[3] = [0.3, 0.4]
        np.testing.assert_allclose(out.displacement, want)
        np.testing.assert_allclose(drift, want, atol=1e-12)


def test_game_step_rejects_bad_actions_and_counts_collisions():
    game = Game(make_game_spec("reach", m=3))
    with pytest.raises(RuntimeError, match="reset"):
        game.step(np.zeros((7, 2)))
    pos = np.array([[0.0, 0.0], [2.5, 0.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    game = Game(make_game_spec("reach", vf.FlockConfig(n_birds=2), m=3))
    game.reset(state=FlockState.from_arrays(pos, vel))
    with pytest.raises(ValueError, match="shape"):
        game.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="NaN"):
        game.step(np.full((2, 2), np.nan))
    out = game.step(np.zeros((2, 2)))  # head-on: they end 0.5 apart
    assert out.collisions == 1 and game.collisions == 1


def test_game_acceleration_is_clipped_and_ignored_for_removed_birds():
    spec = make_game_spec("rbg", removed=(2,), m=5)
    game = Game(spec)
    before = game.reset(4)
    acc = np.full((7, 2), 10.0)
    out = game.step(acc)
    delta = out.state.vel - before.vel
    speed = np.linalg.norm(before.vel, axis=1)
    np.testing.assert_allclose(np.linalg.norm(delta, axis=1)[before.alive], speed[before.alive])
    np.testing.assert_array_equal(delta[1], 0.0)


# -------------------------------------------------------------------- play_match
def test_play_match_is_reproducible_and_seeds_the_players_apart():
    spec = make_game_spec("rdg", M=1.0, attack_steps=5, recovery_steps=5)
    a = play_match(spec, Noisy(), RandomPusher(spec), seed=7)
    b = play_match(spec, Noisy(), RandomPusher(spec), seed=7)
    c = play_match(spec, Noisy(), RandomPusher(spec), seed=8)
    assert a.J == b.J and a.J != c.J
    s_state, s_ctrl, s_att = match_seeds(7)
    assert len({s_state.spawn_key, s_ctrl.spawn_key, s_att.spawn_key}) == 3
    start = spec.initial_state(np.random.default_rng(s_state))
    assert a.J[0] == pytest.approx(float(start.fitness().J))


def test_play_match_record():
    spec = make_game_spec("rbg", removed=(3,), m=4)
    record = play_match(spec, Zero(), seed=0)
    assert isinstance(record, GameRecord)
    assert not record.won and record.steps == 4 and record.convergence_step is None
    assert len(record.J) == 5 and record.final_J == record.J[-1]
    assert record.horizons == [2, 2, 2, 2] and record.mean_horizon == 2.0
    assert record.removed == [2] and record.wall_time > 0
    d = record.to_dict()
    assert d["removed"] == [2] and d["steps"] == 4
    win = play_match(make_game_spec("rbg", removed=(7,)), Zero(), seed=0)
    assert win.won and win.steps == 0 and win.convergence_step == 0 and win.J[0] < 1e-3


def test_play_match_with_a_removing_attacker_and_callback():
    spec = make_game_spec("rbg", removed=None, n_remove=2, m=3)
    attacker = Remover(birds=(1, 4))
    calls = []
    record = play_match(spec, Zero(), attacker, seed=1, on_step=lambda o, c, a: calls.append(o.t))
    assert record.removed == [1, 4] and calls == [1, 2, 3]
    assert attacker.seen == [(0, PHASE_REMOVE)]  # asked once, at t = 0


def test_play_match_asks_the_attacker_only_in_the_window():
    spec = make_game_spec("rdg", attack_steps=3, recovery_steps=2)
    attacker = Remover(dx=0.2)
    play_match(spec, Zero(), attacker, seed=0)
    assert attacker.seen == [(0, PHASE_ATTACK), (1, PHASE_ATTACK), (2, PHASE_ATTACK)]


def test_play_match_needs_an_attacker_when_the_game_gives_it_a_move():
    with pytest.raises(ValueError, match="needs an attacker"):
        play_match(make_game_spec("rdg"), Zero())
    with pytest.raises(ValueError, match="needs an attacker"):
        play_match(make_game_spec("rbg", removed=None), Zero())


def test_observe_and_the_player_protocol():
    game = Game(make_game_spec("rbg", removed=None))
    game.reset(0)
    obs = observe(game)
    assert obs["phase"] == PHASE_REMOVE and obs["step"] == 0 and obs["alive"].dtype == np.int8
    game.remove([0])
    assert observe(game)["phase"] == PHASE_FREE
    assert isinstance(Zero(), Player) and Zero().predict(obs)[0].shape == (7, 2)
    with pytest.raises(ValueError, match="full observation"):
        unpack_observation(np.zeros(39))
    built = observation(game.state.pos, game.state.vel, game.state.alive, 5, PHASE_ATTACK)
    pos, vel, alive, step, phase = unpack_observation(built)
    assert step == 5 and phase == PHASE_ATTACK and not alive[0]
    with pytest.raises(RuntimeError, match="reset"):
        observe(Game(make_game_spec("reach")))


def test_j_history_matches_the_fitness_of_the_states():
    spec = make_game_spec("reach", m=5)
    states = []
    record = play_match(spec, Noisy(), seed=3, on_step=lambda o, c, a: states.append(o.state))
    for j_val, state in zip(record.J[1:], states, strict=True):
        assert j_val == float(state.fitness(spec.flock).J)
    assert math.isfinite(record.final_J)


# ---------------------------------------------------------------- the engine vs NumPy
def _numpy_projection(disp, alive, n_displaced, bound):
    """An independent NumPy reading of the budget rule (the oracle of attack_budget)."""
    d = np.where(alive[:, None], np.asarray(disp, dtype=np.float64), 0.0)
    norm = np.linalg.norm(d, axis=1)
    keep = np.zeros(alive.shape, dtype=bool)
    order = np.argsort(-norm, kind="stable")[:n_displaced]
    keep[order] = norm[order] > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(norm > bound, bound / norm, 1.0)
    return np.where(keep[:, None], d * scale[:, None], 0.0)


@pytest.mark.parametrize("n_displaced", [1, 2, 7])
def test_project_displacement_is_the_numpy_rule(n_displaced):
    rng = np.random.default_rng(n_displaced)
    for _ in range(50):
        disp = rng.normal(size=(7, 2)) * rng.choice([0.1, 1.0])
        disp[rng.integers(7)] = disp[rng.integers(7)]  # a tie now and then
        alive = rng.random(7) > 0.2
        got = project_displacement(disp, alive, n_displaced, 0.5)
        assert np.array_equal(got, _numpy_projection(disp, alive, n_displaced, 0.5))


@pytest.mark.parametrize("game", ["rdg", "rbg", "reach"])
def test_game_steps_as_the_numpy_model(game):
    # Game steps through the compiled engine; the NumPy model (FlockState.step:
    # dynamics.step, collisions.count_collisions; fitness) is the independent oracle
    spec = make_game_spec(game)
    rng = np.random.default_rng(3)
    g = Game(spec)
    state = g.reset(rng)
    while not g.done:
        acc = rng.normal(size=(7, 2)) * 0.3
        disp = rng.normal(size=(7, 2)) * 0.4
        out = g.step(acc, disp)
        want, hits = state.step(acc, out.displacement, spec.flock)
        assert np.array_equal(out.state.pos, want.pos)
        assert np.array_equal(out.state.vel, want.vel)
        assert out.collisions == hits
        assert out.J == float(want.fitness(spec.flock).J)
        state = want


def test_bird_velocity_at_is_onto_bound_then_capped_velocity():
    """The planners' written-out transition equals the engine's two rule helpers, bit for bit."""
    from vformation_env.dynamics import bird_velocity_at, capped_velocity, onto_bound

    rng = np.random.default_rng(7)
    for _ in range(2000):
        vx, vy, ax, ay = rng.normal(size=4) * rng.choice([1e-3, 1.0, 30.0])
        rho = float(rng.choice([0.0, 0.5, 1.0, 2.0]))
        v_max = float(rng.choice([0.0, 0.5, 2.0]))
        speed = math.sqrt(vx * vx + vy * vy)
        bx, by = onto_bound(ax, ay, math.sqrt(ax * ax + ay * ay), rho * speed)
        expected = capped_velocity(vx + bx, vy + by, v_max)
        assert bird_velocity_at(vx, vy, speed, ax, ay, rho, v_max) == expected
