"""Tests of the attackers: bird removal, random displacement and the AMPC attacker."""

from __future__ import annotations

import itertools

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
from agents.simple import ZeroController
from vformation.registry import make_attacker
from vformation_env.games import AMPCAttackGame, RandomDisplacementGame, RemoveBirdsGame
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
