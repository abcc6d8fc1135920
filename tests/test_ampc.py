"""Tests of the AMPC controller, fixed-horizon MPC and their planning objective."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vformation_env as vf
from agents.ampc import AMPCController, LevelSchedule, MPCController
from agents.objectives import (
    AttackProblem,
    ControlProblem,
    decode_plan,
    encode_plan,
    plan_bounds,
)
from agents.planning import PRESETS, Plan, SearchPreset, get_preset
from vformation.registry import make_controller
from vformation_env.collisions import collision_pairs
from vformation_env.config import FlockConfig
from vformation_env.games import (
    RandomDisplacementGame,
    ReachGame,
    RemoveBirdsGame,
    project_displacement,
)
from vformation_env.match import play_match
from vformation_env.players import PHASE_ATTACK, PHASE_FREE, observation

CFG = FlockConfig()

# A cheap search for the fast tests (small swarms, few iterations).
CHEAP = {"beta": 1.0, "iters_per_var": 3}


# --------------------------------------------------------------------------- reference


def reference_control(x, problem: ControlProblem, cfg: FlockConfig = CFG) -> float:
    """Slow NumPy rollout of one plan with the public model functions."""
    acc = problem.accelerations(x)
    pos, vel, alive = problem.pos, problem.vel, problem.alive
    best = math.inf
    for tau in range(problem.horizon):
        nxt, nvel = vf.step(pos, vel, acc[tau], rho=cfg.rho, v_max=cfg.v_max)
        if tau == 0 and collision_pairs(pos, nxt, alive, cfg.d_min).any():
            return math.inf
        if np.any((np.einsum("bk,bk->b", nvel, nvel) == 0.0) & alive):
            return math.inf
        best = min(best, float(vf.fitness(nxt, nvel, alive, cfg).J))
        pos, vel = nxt, nvel
    return best


def reference_attack(x, problem: AttackProblem) -> float:
    vec = np.zeros((problem.horizon, problem.alive.size, 2))
    vec[:, problem.idx] = decode_plan(x, problem.radius, problem.encoding)
    pos, vel, alive = problem.pos, problem.vel, problem.alive
    worst = math.inf
    for tau in range(problem.horizon):
        disp = project_displacement(vec[tau], alive, problem.n_displaced, np.inf)
        pos, vel = vf.step(pos, vel, None, disp)
        worst = min(worst, float(vf.fitness(pos, vel, alive).J))
    return -worst


def random_state(rng, n_birds=7, spread=0.3):
    pos, vel = vf.sample_ideal_v(n_birds, rng)
    pos = pos + rng.normal(0.0, spread, pos.shape)
    vel = vel + rng.normal(0.0, 0.05, vel.shape)
    alive = rng.random(n_birds) > 0.25
    alive[:2] = True
    return pos, vel, alive


# --------------------------------------------------------------------------- objective


@pytest.mark.parametrize("encoding", ["polar", "cartesian"])
@pytest.mark.parametrize(
    ("n_plans", "cfg"),
    [
        (25, CFG),
        (130, CFG),  # several chunks of lanes, a partial last one
        (70, FlockConfig(v_max=0.9, rho=0.5)),  # the speed cap
        (70, FlockConfig(theta=math.pi / 4)),  # a cone wider than the lane kernel's
    ],
)
def test_control_objective_equals_numpy_rollout(encoding, n_plans, cfg):
    rng = np.random.default_rng(11)
    n_inf = 0
    for trial in range(12):
        pos, vel, alive = random_state(rng)
        h = 1 + trial % 3
        problem = ControlProblem(pos, vel, alive, h, encoding, cfg)
        lb, ub = problem.bounds()
        X = lb + (ub - lb) * rng.random((n_plans, lb.size))
        X[0] = 0.0  # the zero plan
        got = problem(X)
        want = np.array([reference_control(x, problem, cfg) for x in X])
        assert np.array_equal(np.isinf(got), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(got[fin], want[fin], rtol=1e-12, atol=1e-12)
        n_inf += int(np.sum(~fin))
    if cfg is CFG:
        assert n_inf > 0  # some random plans collide: the +inf branch was exercised


@pytest.mark.parametrize("encoding", ["polar", "cartesian"])
@pytest.mark.parametrize("n_displaced", [1, 2, 7])
def test_attack_objective_equals_numpy_rollout(encoding, n_displaced):
    rng = np.random.default_rng(5 + n_displaced)
    for trial in range(6):
        pos, vel, alive = random_state(rng)
        h = 1 + trial % 3
        problem = AttackProblem(pos, vel, alive, h, encoding, n_displaced, 0.75, CFG)
        lb, ub = problem.bounds()
        X = lb + (ub - lb) * rng.random((20, lb.size))
        got = problem(X)
        want = np.array([reference_attack(x, problem) for x in X])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("encoding", ["polar", "cartesian"])
def test_objectives_do_not_depend_on_how_plans_are_batched(encoding):
    # plans are scored in chunks of lanes; a plan's value must not depend on its chunk
    rng = np.random.default_rng(21)
    pos, vel, alive = random_state(rng)
    for problem in (
        ControlProblem(pos, vel, alive, 2, encoding, CFG),
        AttackProblem(pos, vel, alive, 2, encoding, 2, 0.75, CFG),
    ):
        lb, ub = problem.bounds()
        X = lb + (ub - lb) * rng.random((150, lb.size))
        whole = problem(X)
        parts = np.concatenate([problem(X[:1]), problem(X[1:70]), problem(X[70:])])
        np.testing.assert_array_equal(whole, parts)


def test_attack_displacements_follow_the_budget():
    rng = np.random.default_rng(2)
    pos, vel, alive = random_state(rng)
    problem = AttackProblem(pos, vel, alive, 3, "cartesian", 2, 0.5, CFG)
    lb, ub = problem.bounds()
    for x in lb + (ub - lb) * rng.random((20, lb.size)):
        d = problem.displacements(x)
        norms = np.linalg.norm(d, axis=-1)
        assert np.all(norms <= 0.5 + 1e-12)
        assert np.all(np.count_nonzero(norms, axis=1) <= 2)
        assert not np.any(norms[:, ~alive])


def test_collision_and_zero_speed_plans_are_infeasible():
    pos = np.array([[0.0, 0.0], [2.5, 0.0], [0.0, 5.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    alive = np.ones(3, dtype=bool)
    problem = ControlProblem(pos, vel, alive, 2, "cartesian", CFG)
    # birds 0 and 1 fly head-on: keeping the velocities collides in the first step
    assert problem(np.zeros((1, problem.nvars)))[0] == math.inf
    # braking to zero speed: a planned state with a bird at zero speed
    stop = problem.encode(np.broadcast_to(-vel, (2, 3, 2)))
    assert problem(stop[None])[0] == math.inf
    # already closer than d_min: the zero plan keeps the gap (parallel flight) -> finite
    pos2 = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 5.0]])
    vel2 = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    close = ControlProblem(pos2, vel2, alive, 1, "polar", CFG)
    assert np.isfinite(close(np.zeros((1, close.nvars)))[0])


@pytest.mark.parametrize("encoding", ["polar", "cartesian"])
def test_encode_decode_roundtrip_and_bounds(encoding):
    rng = np.random.default_rng(0)
    radius = rng.uniform(0.2, 1.0, 4)
    vec = rng.normal(0.0, 0.3, (3, 4, 2))
    x = encode_plan(vec, radius, encoding)
    lb, ub = plan_bounds(radius, 3, encoding)
    assert np.all(x >= lb) and np.all(x <= ub)
    back = decode_plan(x, radius, encoding)
    norm = np.linalg.norm(vec, axis=-1, keepdims=True)
    clipped = vec * np.minimum(1.0, radius[:, None] / norm)
    np.testing.assert_allclose(back, clipped, atol=1e-12)
    np.testing.assert_array_equal(decode_plan(np.zeros_like(x), radius, encoding), 0.0)


# --------------------------------------------------------------------------- levels


def test_level_schedule_follows_algorithm_1():
    lv = LevelSchedule(phi=1e-3, m=40)
    lv.observe(0, 1.0)
    assert lv.i == 1 and lv.level == 1.0
    assert lv.delta == pytest.approx((1.0 - 1e-3) / 40)
    assert lv.improved(1.0 - 0.03) and not lv.improved(1.0 - 0.02)
    lv.observe(1, 2.5)  # a level may rise: it is the real J reached
    assert lv.i == 2 and lv.level == 2.5 and lv.delta == pytest.approx(2.5 / 39)
    lv.observe(7, 0.4)
    assert lv.delta == pytest.approx(0.4 / 33)
    lv.observe(40, 0.4)  # past the budget
    assert lv.spent and lv.delta == pytest.approx(0.4)
    assert not lv.reached
    lv.observe(3, 5e-4)
    assert lv.reached


class StubPlanner:
    """Returns a plan of value ``values[h]`` (default 1.0) whose first action marks ``h``."""

    def __init__(self, values):
        self.values = values
        self.calls = []

    def plan(self, pos, vel, alive, horizon, rng, previous=None):
        self.calls.append(horizon)
        vectors = np.zeros((horizon, alive.size, 2))
        vectors[0, 0, 0] = horizon / 100.0
        value = self.values.get(horizon, 1.0)
        return Plan(vectors, value, horizon, "polar", 3 * horizon, 10 * horizon, False)


def test_controller_horizon_choice_with_stub_planner():
    spec = RemoveBirdsGame(removed=(2,), m=10)
    ctrl = AMPCController(spec, h_max=4)
    ctrl.reset(seed=0)
    pos, vel = vf.ideal_v(7, heading=0.2, speed=0.7)
    alive = np.ones(7, dtype=bool)
    alive[1] = False
    j0 = float(vf.fitness(pos, vel, alive).J)  # ~1
    delta1 = (j0 - 1e-3) / 10
    # t = 0: h = 1 and 2 improve too little, h = 3 beats the level by more than Delta_1
    ctrl.planner = StubPlanner({1: j0 - 0.5 * delta1, 2: j0 - delta1, 3: j0 - 2 * delta1})
    acc, info = ctrl.act(observation(pos, vel, alive, 0, PHASE_FREE))
    assert info["horizons_tried"] == [1, 2, 3] and info["horizon"] == 3
    assert info["delta"] == pytest.approx(delta1) and info["level"] == pytest.approx(j0)
    assert info["predicted_J"] == pytest.approx(j0 - 2 * delta1)
    assert info["pso_iterations"] == 3 + 6 + 9 and info["evaluations"] == 10 + 20 + 30
    assert acc[0, 0] == pytest.approx(0.03)  # the first action of the h = 3 plan
    # t = 1: nothing improves -> every horizon up to h_max, the h_max plan is applied
    ctrl.planner = StubPlanner({})
    acc, info = ctrl.act(observation(pos, vel, alive, 1, PHASE_FREE))
    assert info["horizons_tried"] == [1, 2, 3, 4] and info["horizon"] == 4
    assert info["delta"] == pytest.approx(j0 / 9)  # Delta_2 = l_1 / (m - 1)
    assert acc[0, 0] == pytest.approx(0.04)


def test_mpc_uses_one_horizon_without_level_test():
    spec = RemoveBirdsGame(removed=(2,), m=10)
    ctrl = MPCController(spec, horizon=3)
    ctrl.reset(seed=0)
    ctrl.planner = StubPlanner({})
    pos, vel = vf.ideal_v(7)
    alive = np.ones(7, dtype=bool)
    alive[1] = False
    _, info = ctrl.act(observation(pos, vel, alive, 0, PHASE_FREE))
    assert info["horizons_tried"] == [3] and info["horizon"] == 3 and info["mode"] == "fixed"


def test_holds_a_v_with_horizon_one_during_an_attack():
    spec = RandomDisplacementGame(M=0.5)
    ctrl = AMPCController(spec, **CHEAP)
    ctrl.reset(seed=1)
    pos, vel = vf.ideal_v(7)
    alive = np.ones(7, dtype=bool)
    acc, info = ctrl.act(observation(pos, vel, alive, 0, PHASE_ATTACK))
    assert info["mode"] == "hold_v" and info["horizons_tried"] == [1]
    assert acc.shape == (7, 2)
    # outside the attack a V needs nothing: the controller stops
    _, info = ctrl.act(observation(pos, vel, alive, 25, PHASE_FREE))
    assert info["mode"] == "stopped" and info["horizon"] == 0


def test_reset_clears_the_level_state():
    spec = RemoveBirdsGame(removed=(2,), m=3)
    ctrl = AMPCController(spec, h_max=2, **CHEAP)
    play_match(spec, ctrl, seed=0)
    assert ctrl.levels.history
    ctrl.reset(seed=0)
    assert ctrl.levels.history == [] and ctrl.levels.i is None and ctrl._previous is None


# --------------------------------------------------------------------------- games


def test_tip_removed_wins_at_step_zero():
    for bird in (1, 7):
        spec = RemoveBirdsGame(removed=(bird,))
        rec = play_match(spec, AMPCController(spec), seed=3)
        assert rec.won and rec.convergence_step == 0 and rec.steps == 0


def test_same_seed_same_game():
    spec = RemoveBirdsGame(removed=(3,), m=4)
    a = play_match(spec, AMPCController(spec, h_max=2, **CHEAP), seed=7)
    b = play_match(spec, AMPCController(spec, h_max=2, **CHEAP), seed=7)
    c = play_match(spec, AMPCController(spec, h_max=2, **CHEAP), seed=8)
    assert a.J == b.J and a.horizons == b.horizons
    assert a.J != c.J


def test_predict_and_registry():
    spec = RemoveBirdsGame(removed=(2,), m=3)
    ctrl = make_controller("ampc", spec, preset="paper", **CHEAP)
    assert isinstance(ctrl, AMPCController) and ctrl.preset.name == "paper"
    mpc = make_controller("mpc", spec, horizon=2, **CHEAP)
    assert isinstance(mpc, MPCController) and mpc.horizon == 2
    pos, vel = vf.ideal_v(7)
    alive = np.ones(7, dtype=bool)
    alive[1] = False
    ctrl.reset(seed=0)
    action, state = ctrl.predict(observation(pos, vel, alive, 0, PHASE_FREE), state="s")
    assert action.shape == (7, 2) and state == "s"
    speed = np.linalg.norm(vel, axis=1)
    assert np.all(np.linalg.norm(action, axis=1) <= CFG.rho * speed + 1e-12)
    assert np.all(action[1] == 0.0)  # the removed bird gets nothing


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"h_max": 0}, "h_max"),
        ({"m": 0}, "m"),
        ({"phi": -1.0}, "phi"),
        ({"beta": 0.0}, "beta"),
        ({"preset": "fast"}, "preset"),
        ({"encodings": ("spherical",)}, "encodings"),
        ({"encodings": ()}, "encodings"),
        ({"n_swarms": 0}, "n_swarms"),
        ({"stall_iters": 0}, "stall_iters"),
        ({"warm_start": "yes"}, "warm_start"),
        ({"swarm_size": 10}, "swarm_size"),
    ],
)
def test_invalid_options_name_the_field(kwargs, field):
    spec = RemoveBirdsGame(removed=(2,))
    with pytest.raises(ValueError, match=field):
        AMPCController(spec, **kwargs)


def test_invalid_mpc_horizon_and_spec():
    spec = RemoveBirdsGame(removed=(2,))
    with pytest.raises(ValueError, match="horizon"):
        MPCController(spec, horizon=0)
    with pytest.raises(ValueError, match="spec"):
        AMPCController("rbg")  # type: ignore[arg-type]


def test_presets_have_the_documented_budgets():
    paper, ref, default = PRESETS["paper"], PRESETS["reference"], PRESETS["default"]
    # paper: p = 20 B h, MATLAB stopping rules, polar
    assert paper.swarm_size(6, 3) == 20 * 6 * 3
    opts = paper.pso_options(6, 3, 1e-3)
    assert opts.max_iter == 200 * 36 and opts.stall_iters == 20 and opts.func_tol == 1e-6
    assert opts.objective_limit == 1e-3 and opts.n_swarms == 1 and paper.encodings == ("polar",)
    # reference: p = max(300, 20 nvars), 100 nvars iterations, no stall rule, 5 swarms
    assert ref.swarm_size(6, 1) == 300 and ref.swarm_size(6, 5) == 20 * 60
    opts = ref.pso_options(6, 2, 1e-3)
    assert opts.max_iter == 100 * 24 and opts.stall_iters is None and opts.n_swarms == 5
    assert opts.objective_limit == 1e-3  # the planner passes ref.objective_limit = 1e-4
    assert ref.objective_limit == 1e-4
    assert set(default.encodings) == {"polar", "cartesian"}
    assert get_preset("paper", warm_start=True).warm_start
    assert isinstance(get_preset(SearchPreset(name="x")), SearchPreset)


@pytest.mark.parametrize(("bird", "seed"), [(2, 3), (3, 0)])
def test_ampc_rebuilds_the_v_after_an_inner_bird_is_removed(bird, seed):
    """The headline, fast: a bird that is no wing tip leaves a gap that AMPC closes.

    Table 1's budget (``m = 40``, ``h_max = 5``, the default search). These two seeds
    converge in 6 and 4 steps (about 1 s and 2.5 s on one core); any win within the
    budget passes, so a change to the search that keeps AMPC working keeps the test.
    """
    spec = RemoveBirdsGame(removed=(bird,), m=40)
    states = []
    rec = play_match(
        spec, AMPCController(spec), seed=seed,
        on_step=lambda outcome, c, a: states.append(outcome.state),
    )  # fmt: skip
    assert rec.J[0] > 0.5  # the gap: far from a V (doing nothing stays at J ~ 1)
    assert rec.won and rec.convergence_step == rec.steps <= spec.m
    assert rec.removed == [bird - 1] and len(states) == rec.steps
    last = states[-1]
    assert last.alive.sum() == 6 and not last.alive[bird - 1]
    # the V is one by the model's own J, recomputed from the state reached
    assert vf.fitness(last.pos, last.vel, last.alive).J == rec.final_J < CFG.phi
    assert max(rec.horizons) > 1  # the horizon adapted: one step ahead was not enough


# --------------------------------------------------------------------------- slow games


@pytest.mark.slow
def test_bird_2_removed_reaches_a_v():
    spec = RemoveBirdsGame(removed=(2,), m=40)
    wins = [play_match(spec, AMPCController(spec), seed=s).won for s in range(10)]
    assert sum(wins) >= 9


@pytest.mark.slow
def test_random_five_bird_flock_reaches_a_v():
    spec = ReachGame(flock=FlockConfig(n_birds=5), m=40)
    wins = [play_match(spec, AMPCController(spec), seed=s).won for s in range(6)]
    assert sum(wins) >= 4


@pytest.mark.slow
def test_mpc_horizon_one_is_worse_than_ampc():
    """Fixed h = 1 needs measurably more steps than AMPC to reach the V.

    Measured on birds 4 and 3 removed (6 seeds each: AMPC 30 + 45 steps, MPC h = 1
    56 + 68; both win every game). On the harder birds 2 + 3 neither moves: in 94.5% of
    the 200 stored Table 2 games AMPC's lowest J stays at 1.0 (the paper: 0.8% wins), and
    MPC h = 1 is no different, so that case cannot show the gap.
    """
    steps = {"ampc": 0, "mpc": 0}
    wins = {"ampc": 0, "mpc": 0}
    for bird in (4, 3):
        spec = RemoveBirdsGame(removed=(bird,), m=40)
        for s in range(6):
            players = {"ampc": AMPCController(spec), "mpc": MPCController(spec, horizon=1)}
            for name, ctrl in players.items():
                rec = play_match(spec, ctrl, seed=s)
                wins[name] += rec.won
                steps[name] += rec.steps
    assert wins["ampc"] >= wins["mpc"]
    assert steps["ampc"] <= 0.8 * steps["mpc"]
