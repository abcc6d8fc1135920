"""Tests of the attackers: bird removal, random displacement and the AMPC attacker (its
J objective and the energy game's)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import vformation_env as vf
from agents.attackers import (
    TIE_TOLERANCE,
    AMPCAttacker,
    RandomDisplacementAttacker,
    RemoveBirdsAttacker,
    removal_candidates,
    worst_removal,
)
from agents.objectives import AttackProblem
from agents.simple import ZeroController
from vformation.registry import make_attacker
from vformation_env.config import FlockConfig
from vformation_env.fitness import fitness_unchecked
from vformation_env.games import (
    AMPCAttackGame,
    EnergyGame,
    RandomDisplacementGame,
    RemoveBirdsGame,
)
from vformation_env.match import play_match
from vformation_env.players import PHASE_ATTACK, PHASE_FREE, PHASE_REMOVE, observation


def obs(pos, vel, alive, t=0, phase=PHASE_ATTACK):
    return observation(pos, vel, alive, t, phase)


# --------------------------------------------------------------------------- removal


def test_given_birds_are_removed_with_paper_numbering():
    spec = RemoveBirdsGame(removed=None, n_remove=2, m=1)
    rec = play_match(spec, ZeroController(spec), RemoveBirdsAttacker(spec, birds=(3, 4)), seed=0)
    assert rec.removed == [2, 3]


def test_worst_removal_scores_every_subset():
    rng = np.random.default_rng(4)
    pos, vel = vf.sample_ideal_v(7, rng)
    pos = pos + rng.normal(0.0, 0.4, pos.shape)
    alive = np.ones(7, dtype=bool)
    alive[6] = False
    for r in (1, 2, 3):
        birds, j = worst_removal(pos, vel, alive, r)
        brute = {}
        for combo in itertools.combinations(range(6), r):
            keep = alive.copy()
            keep[list(combo)] = False
            brute[combo] = float(vf.fitness(pos, vel, keep).J)
        best = max(brute.values())
        tol = TIE_TOLERANCE * max(1.0, best)
        first = next(c for c, v in brute.items() if v >= best - tol)  # lexicographic
        assert tuple(birds.tolist()) == first and j == pytest.approx(brute[first], rel=1e-12)
        assert len(removal_candidates(alive, r)) == len(brute)


@pytest.mark.parametrize("heading", [0.0, 1.3, 4.0])
def test_worst_removal_of_an_ideal_v(heading):
    pos, vel = vf.ideal_v(7, heading=heading, speed=0.6)
    alive = np.ones(7, dtype=bool)
    # every interior bird leaves J = 1 up to 2e-5: a tie, the lowest number wins
    birds, j = worst_removal(pos, vel, alive, 1)
    assert birds.tolist() == [1] and j == pytest.approx(1.0, abs=1e-4)
    # two birds that are not neighbours: two followers lose their upwash (J = 4)
    birds, j = worst_removal(pos, vel, alive, 2)
    assert birds.tolist() == [1, 3] and j == pytest.approx(4.0, abs=1e-3)


def test_remove_attacker_in_a_game_and_afterwards():
    spec = RemoveBirdsGame(removed=None, n_remove=1, m=1)
    attacker = RemoveBirdsAttacker(spec)
    rec = play_match(spec, ZeroController(spec), attacker, seed=1)
    assert rec.removed == [1]  # bird 2 (see test_worst_removal_of_an_ideal_v)
    pos, vel = vf.ideal_v(7)
    alive = np.ones(7, dtype=bool)
    action, info = attacker.act(obs(pos, vel, alive, 3, PHASE_FREE))
    assert np.all(action == 0.0) and action.shape == (7, 2) and info == {}
    rnd = RemoveBirdsAttacker(spec, strategy="random")
    rnd.reset(seed=5)
    mask, info = rnd.act(obs(pos, vel, alive, 0, PHASE_REMOVE))
    assert mask.sum() == 1 and info["removed"] == np.flatnonzero(mask).tolist()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"birds": (2, 3)}, "birds"),
        ({"birds": (9,)}, "birds"),
        ({"birds": (0,)}, "birds"),
        ({"strategy": "clever"}, "strategy"),
    ],
)
def test_remove_attacker_rejects_bad_options(kwargs, field):
    with pytest.raises(ValueError, match=field):
        RemoveBirdsAttacker(RemoveBirdsGame(removed=None, n_remove=1), **kwargs)


# --------------------------------------------------------------------------- random


@pytest.mark.parametrize(("R", "M"), [(1, 0.5), (2, 1.0), (7, 0.75)])
def test_random_displacement_respects_r_and_m(R, M):
    spec = RandomDisplacementGame(R=R, M=M)
    attacker = RandomDisplacementAttacker(spec)
    attacker.reset(seed=R)
    pos, vel = vf.ideal_v(7)
    alive = np.ones(7, dtype=bool)
    if R < 7:
        alive[3] = False
    n_alive = int(alive.sum())
    norms = []
    chosen = np.zeros(7)
    for t in range(400):
        disp, info = attacker.act(obs(pos, vel, alive, t % 20))
        n = np.linalg.norm(disp, axis=1)
        assert np.count_nonzero(n) == min(R, n_alive)
        assert np.all(n <= M) and np.all(n[~alive] == 0.0)
        assert info["birds"] == np.flatnonzero(n).tolist()
        norms.extend(n[n > 0])
        chosen += n > 0
    norms = np.array(norms)
    # magnitudes U[0, M]: mean M/2, both ends reached
    assert norms.mean() == pytest.approx(M / 2, rel=0.1)
    assert norms.max() > 0.97 * M and norms.min() < 0.03 * M
    assert np.all(chosen[alive] > 0)  # every bird of the flock gets picked
    # outside the window: nothing
    disp, _ = attacker.act(obs(pos, vel, alive, 25, PHASE_FREE))
    assert np.all(disp == 0.0)


def test_random_attacker_is_reproducible_and_validated():
    spec = RandomDisplacementGame(R=1, M=1.0)
    a, b = RandomDisplacementAttacker(spec), RandomDisplacementAttacker(spec)
    a.reset(seed=3)
    b.reset(seed=3)
    pos, vel = vf.ideal_v(7)
    alive = np.ones(7, dtype=bool)
    for t in range(5):
        np.testing.assert_array_equal(
            a.act(obs(pos, vel, alive, t))[0], b.act(obs(pos, vel, alive, t))[0]
        )
    with pytest.raises(ValueError, match="M"):
        RandomDisplacementAttacker(spec, M=-1.0)
    with pytest.raises(ValueError, match="R"):
        RandomDisplacementAttacker(spec, R=8)


# --------------------------------------------------------------------------- AMPC


CHEAP = {"h_max": 1, "beta": 1.0, "iters_per_var": 5}


def test_ampc_attacker_respects_r_and_m_and_reports_birds():
    spec = AMPCAttackGame(M=0.8, R=2)
    attacker = AMPCAttacker(spec, **CHEAP)
    attacker.reset(seed=0)
    pos, vel = vf.ideal_v(7, heading=0.5)
    alive = np.ones(7, dtype=bool)
    for t in range(3):
        disp, info = attacker.act(obs(pos, vel, alive, t))
        n = np.linalg.norm(disp, axis=1)
        assert np.count_nonzero(n) <= 2 and np.all(n <= 0.8 + 1e-12)
        assert info["birds"] == np.flatnonzero(n).tolist()
        assert info["horizon"] == 1 and info["predicted_J"] > info["level"]
        pos = pos + vel + disp
    disp, info = attacker.act(obs(pos, vel, alive, 30, PHASE_FREE))
    assert np.all(disp == 0.0) and info["horizon"] == 0


def test_ampc_attacker_raises_j_more_than_random():
    spec = AMPCAttackGame(M=1.0, R=1, attack_steps=3, recovery_steps=0)
    rdg = RandomDisplacementGame(M=1.0, R=1, attack_steps=3, recovery_steps=0)
    smart, naive = [], []
    for seed in range(6):
        smart.append(
            play_match(spec, ZeroController(spec), AMPCAttacker(spec, **CHEAP), seed=seed).final_J
        )
        naive.append(
            play_match(rdg, ZeroController(rdg), RandomDisplacementAttacker(rdg), seed=seed).final_J
        )
    assert np.mean(smart) > 2.0 * np.mean(naive)
    assert np.median(smart) > np.median(naive)


def test_ampc_attacker_level_rule_grows_the_horizon():
    spec = AMPCAttackGame(M=0.3, R=1)
    attacker = AMPCAttacker(spec, h_max=3, beta=1.0, iters_per_var=2)
    attacker.reset(seed=1)
    pos, vel = vf.ideal_v(7)
    alive = np.ones(7, dtype=bool)
    _, info = attacker.act(obs(pos, vel, alive, 0))
    # from a V any displacement beats Delta = phi / 20: horizon 1 is accepted
    assert info["horizons_tried"] == [1]
    assert info["delta"] == pytest.approx(spec.flock.phi / 20)
    assert attacker.threshold(10, 2.0) == pytest.approx(2.0 / 10)
    # an unreachable threshold makes it try every horizon up to h_max
    attacker.threshold = lambda t, level: np.inf  # type: ignore[method-assign]
    _, info = attacker.act(obs(pos, vel, alive, 1))
    assert info["horizons_tried"] == [1, 2, 3] and info["horizon"] == 3


def test_ampc_attacker_same_seed_same_game_and_registry():
    spec = AMPCAttackGame(M=0.5, attack_steps=2, recovery_steps=1)
    a = play_match(spec, ZeroController(spec), make_attacker("ampc", spec, **CHEAP), seed=2)
    b = play_match(spec, ZeroController(spec), make_attacker("ampc", spec, **CHEAP), seed=2)
    assert a.J == b.J
    assert isinstance(make_attacker("random", spec), RandomDisplacementAttacker)
    assert isinstance(make_attacker("remove", RemoveBirdsGame()), RemoveBirdsAttacker)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"h_max": 0}, "h_max"), ({"M": -0.1}, "M"), ({"R": 9}, "R"), ({"beta": -1}, "beta")],
)
def test_ampc_attacker_rejects_bad_options(kwargs, field):
    with pytest.raises(ValueError, match=field):
        AMPCAttacker(AMPCAttackGame(), **kwargs)


# --------------------------------------------------------------------------- energy


def _energy_cost(problem: AttackProblem, x: np.ndarray) -> float:
    """NumPy rollout (a = 0) of the energy objective's cost of one plan."""
    disp = problem.displacements(x)
    pos = problem.pos + np.cumsum(problem.vel[None] + disp, axis=0)
    vel = np.broadcast_to(problem.vel, pos.shape)
    alive = np.broadcast_to(problem.alive, pos.shape[:2])
    terms = fitness_unchecked(
        np.ascontiguousarray(pos), np.ascontiguousarray(vel), np.ascontiguousarray(alive),
        problem.config,
    )  # fmt: skip
    out = terms[:, 0] >= problem.config.phi
    return float(np.sum(terms[:, 3] - 1.0) + problem.out_weight * np.count_nonzero(out))


@pytest.mark.parametrize("encoding", ["polar", "cartesian"])
@pytest.mark.parametrize("horizon", [1, 4])
def test_energy_objective_is_the_predicted_cost(encoding, horizon):
    rng = np.random.default_rng(horizon)
    pos, vel = vf.sample_ideal_v(7, rng)
    pos = pos + rng.normal(0.0, 0.2, pos.shape)
    alive = np.ones(7, dtype=bool)
    alive[5] = False
    cfg = FlockConfig()
    problem = AttackProblem(
        pos, vel, alive, horizon, encoding, 2, 0.6, cfg, objective="energy", out_weight=0.5
    )
    lb, ub = problem.bounds()
    X = lb + (ub - lb) * rng.random((70, lb.size))
    X[0] = 0.0 if encoding == "cartesian" else lb  # the do-nothing plan
    values = problem(X)
    expected = np.array([-_energy_cost(problem, x) for x in X])
    np.testing.assert_allclose(values, expected, rtol=1e-12, atol=1e-12)
    assert np.all(values < 0.0) and np.ptp(values) > 0.1  # a real spread of costs
    # the out-of-V term: the weight moves every plan by 0.5 per planned state out of a V
    plain = AttackProblem(pos, vel, alive, horizon, encoding, 2, 0.6, cfg, objective="energy")
    n_out = (plain(X) - values) / 0.5
    np.testing.assert_allclose(n_out, np.round(n_out), atol=1e-9)
    n_out = np.round(n_out)
    assert np.all((n_out >= 0) & (n_out <= horizon)) and n_out.max() >= 1
    # the J objective of the same plans is unchanged by the new fields' defaults
    j_only = AttackProblem(pos, vel, alive, horizon, encoding, 2, 0.6, cfg)
    assert j_only.objective == "j" and not np.array_equal(j_only(X), values)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"objective": "ub"}, "objective"),
        ({"objective": "energy", "turn": True}, "objective"),
        ({"objective": "energy", "out_weight": -1.0}, "out_weight"),
        ({"objective": "energy", "out_weight": math.nan}, "out_weight"),
    ],
)
def test_attack_problem_rejects_bad_objectives(kwargs, field):
    pos, vel = vf.ideal_v(7)
    with pytest.raises(ValueError, match=field):
        AttackProblem(pos, vel, np.ones(7, bool), 2, "polar", 1, 0.5, FlockConfig(), **kwargs)


def test_ampc_attacker_plans_the_energy_objective_in_the_energy_game():
    spec = EnergyGame(M=0.5, R=1)
    attacker = AMPCAttacker(spec, h_max=2, beta=1.0, iters_per_var=2)
    assert attacker.objective == "energy" and attacker.planner.objective == "energy"
    assert attacker.out_weight == pytest.approx(spec.max_energy / spec.max_out_of_v)
    assert "objective='energy'" in repr(attacker)
    j_attacker = make_attacker("ampc", spec, objective="j", **CHEAP)
    assert j_attacker.objective == "j" and j_attacker.out_weight == 0.0
    # the other games keep the J objective, and cannot ask for the energy one
    assert AMPCAttacker(AMPCAttackGame(), **CHEAP).objective == "j"
    for kwargs in ({"objective": "energy"}, {"objective": "J"}):
        with pytest.raises(ValueError, match="objective"):
            AMPCAttacker(AMPCAttackGame(), **kwargs)
    with pytest.raises(ValueError, match="objective"):
        AMPCAttacker(spec, objective="energy", turn=True)
    attacker.reset(seed=3)
    pos, vel = vf.ideal_v(7)
    alive = np.ones(7, dtype=bool)
    disp, info = attacker.act(obs(pos, vel, alive, 0))
    # from an ideal V the level (the state's cost) is 0 and Delta = phi / 20
    assert info["level"] == pytest.approx(0.0, abs=1e-9) and math.isnan(info["predicted_J"])
    assert info["delta"] == pytest.approx(spec.flock.phi / 20)
    assert info["horizons_tried"] == [1] and info["predicted_cost"] > info["delta"]
    assert np.count_nonzero(np.linalg.norm(disp, axis=1)) == 1
    # away from the V the level is the observed cost, UB - 1 plus c when out of a V
    pos = pos + vel + disp
    terms = fitness_unchecked(pos[None], vel[None], alive[None], spec.flock)[0]
    _, info = attacker.act(obs(pos, vel, alive, 1))
    level = terms[3] - 1.0 + (attacker.out_weight if terms[0] >= spec.flock.phi else 0.0)
    assert info["level"] == pytest.approx(level, rel=1e-12) and level > 0.0
    # a horizon below h_max is accepted only once the mean cost per step beats l + Delta
    assert info["horizons_tried"] in ([1], [1, 2])
    if info["horizons_tried"] == [1]:
        assert info["predicted_cost"] - info["level"] > info["delta"]
    attacker.threshold = lambda t, level: np.inf  # type: ignore[method-assign]
    _, info = attacker.act(obs(pos, vel, alive, 2))
    assert info["horizons_tried"] == [1, 2] and info["horizon"] == 2
