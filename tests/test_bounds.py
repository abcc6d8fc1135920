"""The controller's pruned objective (``agents.objectives.PRUNE_STATES``): it skips the
clear-view and wash passes of planned states whose lower bound ``VM**2`` cannot lower a
plan's value, and must give the plain kernel's values and plans bit for bit; the
attacker's objectives, where the bound cannot skip a state, do not depend on the flag."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents.objectives as objectives
import vformation_env as vf
from agents.objectives import AttackProblem, ControlProblem
from agents.planning import AttackPlanner, ControlPlanner, get_preset
from vformation_env.config import FlockConfig


def _values(
    problem: ControlProblem | AttackProblem, X: np.ndarray, prune: bool, monkeypatch
) -> np.ndarray:
    monkeypatch.setattr(objectives, "PRUNE_STATES", prune)
    return problem(X)


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def _states(n_birds: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """An ideal V with bird 3 removed and a perturbed flock, both of ``n_birds``."""
    rng = np.random.default_rng(n_birds)
    pos, vel = vf.sample_ideal_v(n_birds, rng)
    alive = np.ones(n_birds, dtype=bool)
    alive[2] = False
    pos2 = pos + rng.normal(0.0, 0.3, pos.shape)
    vel2 = vel + rng.normal(0.0, 0.05, vel.shape)
    return [(pos, vel, alive), (pos2, vel2, np.ones(n_birds, dtype=bool))]


def _mixed_plans(problem: ControlProblem, n_plans: int, rng) -> np.ndarray:
    """Random plans, with every 6th one near the zero plan: those keep ``VM**2`` below
    their value at every step, so their later states are scored in the pooled chunk
    (more than LANES of them over the batch), the others' later states are skipped."""
    lb, ub = problem.bounds()
    X = lb + (ub - lb) * rng.random((n_plans, lb.size))
    near_zero = np.clip(1e-3 * (ub - lb) * rng.random((n_plans, lb.size)), lb, ub)
    if problem.encoding == "cartesian":
        near_zero = 0.5 * (lb + ub) + near_zero * 0.5
    X[::6] = near_zero[::6]
    return X


@pytest.mark.parametrize("n_birds", [7, 15])
@pytest.mark.parametrize("encoding", ["polar", "cartesian"])
@pytest.mark.parametrize("horizon", [1, 3, 5])
def test_pruned_values_equal_the_plain_kernel_bit_for_bit(n_birds, encoding, horizon, monkeypatch):
    cfg = FlockConfig(n_birds=n_birds)
    rng = np.random.default_rng(100 * n_birds + horizon)
    for pos, vel, alive in _states(n_birds):
        problem = ControlProblem(pos, vel, alive, horizon, encoding, cfg)
        X = _mixed_plans(problem, 900, rng)
        plain = _values(problem, X, False, monkeypatch)
        pruned = _values(problem, X, True, monkeypatch)
        assert np.isfinite(plain).mean() > 0.5  # mostly feasible plans: values compared
        assert _same_bits(pruned, plain)


def test_infeasible_plans_stay_infinite_and_the_heading_term_is_kept(monkeypatch):
    cfg = FlockConfig(n_birds=7)
    pos, vel, alive = _states(7)[1]
    rng = np.random.default_rng(3)
    for weight in (0.0, 0.7):
        problem = ControlProblem(pos, vel, alive, 4, "cartesian", cfg, weight, (0.6, 0.8))
        X = _mixed_plans(problem, 400, rng)
        # bird 0 brakes to a stop at the first step in some plans (J = inf there)
        X[1::7, 0:2] = -vel[0]
        plain = _values(problem, X, False, monkeypatch)
        pruned = _values(problem, X, True, monkeypatch)
        assert np.isinf(plain[1::7]).all()
        assert _same_bits(pruned, plain)


@pytest.mark.parametrize("n_birds", [7, 15])
def test_planner_finds_the_same_plan_with_and_without_pruning(n_birds, monkeypatch):
    cfg = FlockConfig(n_birds=n_birds)
    preset = get_preset("default", beta=2.0, iters_per_var=2)
    pos, vel, alive = _states(n_birds)[0]
    plans = []
    for prune in (False, True):
        monkeypatch.setattr(objectives, "PRUNE_STATES", prune)
        planner = ControlPlanner(cfg, preset, phi=1e-3)
        plans.append(planner.plan(pos, vel, alive, 3, np.random.default_rng(5)))
    plain, pruned = plans
    assert math.isfinite(plain.value) and plain.evaluations > 1000
    assert pruned.value == plain.value and pruned.evaluations == plain.evaluations
    assert pruned.iterations == plain.iterations and pruned.encoding == plain.encoding
    assert _same_bits(pruned.vectors, plain.vectors)


# --------------------------------------------------------------------------- attacker
# The attacker's model keeps the velocities (a = 0), so VM is the same at every planned
# state and VM**2 <= J(s_tau) for every tau: the bound is never above the running min
# and skips nothing (docs/ampc.md). No attacker state is skipped; these cases hold its
# values and plans to the flag all the same.


def _attack_problem(pos, vel, alive, horizon, encoding, cfg, **kwargs) -> AttackProblem:
    return AttackProblem(pos, vel, alive, horizon, encoding, 1, 0.5, cfg, **kwargs)


@pytest.mark.parametrize("encoding", ["polar", "cartesian"])
@pytest.mark.parametrize("horizon", [1, 3, 5])
def test_attacker_values_do_not_depend_on_the_flag(encoding, horizon, monkeypatch):
    cfg = FlockConfig(n_birds=7)
    rng = np.random.default_rng(horizon)
    for pos, vel, alive in _states(7):
        for kwargs in ({}, {"objective": "energy", "out_weight": 0.5}):
            problem = _attack_problem(pos, vel, alive, horizon, encoding, cfg, **kwargs)
            X = _mixed_plans(problem, 300, rng)
            plain = _values(problem, X, False, monkeypatch)
            pruned = _values(problem, X, True, monkeypatch)
            assert np.isfinite(plain).all() and np.ptp(plain) > 0.0
            assert _same_bits(pruned, plain)
        # the bound: VM**2 of the (constant) velocities is at most every plan's min J
        vm = vf.fitness(pos, vel, alive).vm
        assert np.all(-plain_j(pos, vel, alive, horizon, encoding, cfg, X) >= vm * vm)


def plain_j(pos, vel, alive, horizon, encoding, cfg, X) -> np.ndarray:
    """The J objective's values of ``X`` (``-min over tau of J``)."""
    return _attack_problem(pos, vel, alive, horizon, encoding, cfg)(X)


@pytest.mark.parametrize("objective", ["j", "energy"])
def test_attack_planner_finds_the_same_plan_with_either_flag(objective, monkeypatch):
    cfg = FlockConfig(n_birds=7)
    preset = get_preset("default", beta=1.0, iters_per_var=2)
    pos, vel, alive = _states(7)[1]
    plans = []
    for prune in (False, True):
        monkeypatch.setattr(objectives, "PRUNE_STATES", prune)
        planner = AttackPlanner(cfg, preset, 1, 0.5, objective=objective, out_weight=0.5)
        plans.append(planner.plan(pos, vel, alive, 3, np.random.default_rng(5)))
    plain, pruned = plans
    assert math.isfinite(plain.value) and plain.evaluations > 100
    assert pruned.value == plain.value and pruned.evaluations == plain.evaluations
    assert _same_bits(pruned.vectors, plain.vectors)
