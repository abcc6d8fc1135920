"""Settling into the V: the one-step search over the length of a neural controller's step."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import vformation.registry as registry  # noqa: E402
from agents.neural import NeuralController  # noqa: E402
from agents.settle import SETTLE_SCALES, settle  # noqa: E402
from vformation.experiments import Experiment  # noqa: E402
from vformation.experiments.game import play_experiment  # noqa: E402
from vformation_env.config import FlockConfig  # noqa: E402
from vformation_env.dynamics import step  # noqa: E402
from vformation_env.fitness import fitness  # noqa: E402
from vformation_env.formations import ideal_v  # noqa: E402
from vformation_env.games import make_game_spec  # noqa: E402

torch.set_num_threads(1)
FLOCK = FlockConfig()


def near_v(n_birds=7, seed=0, scale=0.01):
    """An ideal V with its positions nudged: ``J`` a little above ``phi``."""
    pos, vel = ideal_v(n_birds)
    rng = np.random.default_rng(seed)
    return pos + scale * rng.standard_normal(pos.shape), vel.copy()


def predicted_J(pos, vel, alive, acc):
    p, v = step(pos, vel, acc, rho=FLOCK.rho)
    return float(fitness(p, v, alive, FLOCK).J)


def test_near_a_v_the_step_with_the_lowest_predicted_J_is_flown():
    pos, vel = near_v()
    alive = np.ones(7, dtype=bool)
    rng = np.random.default_rng(1)
    acc = 0.3 * rng.standard_normal(pos.shape)  # inside the bound of |v| = 1 mostly
    acc = np.clip(acc, -0.5, 0.5)
    j_now = float(fitness(pos, vel, alive, FLOCK).J)
    out = settle(pos[None], vel[None], alive[None], acc[None], FLOCK, below=10 * j_now + 1)[0]
    by_hand = [predicted_J(pos, vel, alive, s * acc) for s in SETTLE_SCALES]
    best = SETTLE_SCALES[int(np.argmin(by_hand))]
    np.testing.assert_array_equal(out, best * acc)
    # a random push away from a V is worse than none: the search shortens it
    assert best < 1.0
    assert predicted_J(pos, vel, alive, out) == min(by_hand)


def test_far_from_a_v_or_above_the_threshold_the_step_is_kept():
    pos, vel = near_v(scale=2.0)
    alive = np.ones(7, dtype=bool)
    acc = np.full(pos.shape, 0.2)
    j_now = float(fitness(pos, vel, alive, FLOCK).J)
    out = settle(pos[None], vel[None], alive[None], acc[None], FLOCK, below=j_now)[0]
    np.testing.assert_array_equal(out, acc)  # J(s) < below is strict


def test_ties_keep_the_networks_own_step():
    pos, vel = near_v()
    alive = np.ones(7, dtype=bool)
    zero = np.zeros_like(pos)
    out = settle(pos[None], vel[None], alive[None], zero[None], FLOCK, below=np.inf)[0]
    np.testing.assert_array_equal(out, zero)
    assert SETTLE_SCALES[0] == 1.0


def test_a_batch_is_each_flock_on_its_own():
    flocks = [near_v(seed=s, scale=sc) for s, sc in [(0, 0.01), (1, 3.0), (2, 0.02), (3, 0.005)]]
    pos = np.stack([f[0] for f in flocks])
    vel = np.stack([f[1] for f in flocks])
    alive = np.ones((4, 7), dtype=bool)
    alive[2, 3] = False  # a removed bird: ignored by J and the step
    acc = np.clip(0.3 * np.random.default_rng(5).standard_normal(pos.shape), -0.5, 0.5)
    acc[2, 3] = 0.0
    out = settle(pos, vel, alive, acc, FLOCK, below=0.5)
    for k in range(4):
        one = settle(pos[k : k + 1], vel[k : k + 1], alive[k : k + 1], acc[k : k + 1], FLOCK, 0.5)
        np.testing.assert_array_equal(out[k], one[0])
    np.testing.assert_array_equal(out[1], acc[1])  # the scattered flock is above 0.5


@pytest.mark.parametrize("bad", [0.0, -1e-3, "abc", True, float("nan"), float("inf")])
def test_a_bad_threshold_is_refused_by_name(bad):
    spec = make_game_spec("rbg", removed=(3,))
    with pytest.raises(ValueError, match="settle_below"):
        NeuralController(registry.DISTILLED_MODEL, spec, settle_below=bad)


def test_act_and_act_batch_agree_with_the_search_on():
    spec = make_game_spec("rbg", removed=(3,))
    ctrl = NeuralController(registry.DISTILLED_MODEL, spec, settle_below=1e9)
    plain = NeuralController(registry.DISTILLED_MODEL, spec)
    pos, vel = near_v()
    alive = np.ones(7, dtype=bool)
    alive[2] = False
    obs = {"pos": pos, "vel": vel, "alive": alive, "step": np.array([25]), "phase": np.array([2])}
    acc, info = ctrl.act(obs)
    assert info == {"horizon": 0}
    batch = {k: np.asarray(v)[None] for k, v in obs.items()}
    batch["step"] = np.array([25.0])
    batch["phase"] = np.array([2])
    np.testing.assert_allclose(ctrl.act_batch(batch)[0], acc, rtol=0, atol=1e-12)
    # the search scales the network's own step by one of the scales
    own = plain.act(obs)[0]
    ratios = [s for s in SETTLE_SCALES if np.allclose(acc, s * own, rtol=0, atol=1e-12)]
    assert ratios
    assert "settle_below=1000000000.0" in repr(ctrl)


def test_the_committed_network_settles_into_a_v_it_overshoots_at_eleven_birds():
    # master seed 1, game 3 of RBG bird 3 at B = 11: the network alone comes near a V
    # and flies past it (J 1.3 at the end); with the search it wins at step 33
    flock = {"n_birds": 11}
    plain = Experiment("rbg", {"removed": (3,)}, flock=flock, controller="distilled")
    settled = Experiment(
        "rbg", {"removed": (3,)}, flock=flock, controller="distilled",
        controller_options={"settle_below": 0.005},
    )  # fmt: skip
    assert plain.to_config() != settled.to_config()  # another experiment in the store
    lost = play_experiment(plain.to_config(), 3, 1)
    won = play_experiment(settled.to_config(), 3, 1)
    assert not lost.won and lost.final_J > 1.0
    assert won.won and won.duration == 33
