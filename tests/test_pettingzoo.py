"""The PettingZoo env, complete: PettingZoo's own checkers for every game (parallel and
AEC API, both seed tests, render, max_cycles, state), the side in the observations,
``state()``, ``max_cycles``, equal action spaces for SuperSuit and RLlib's render call."""

from __future__ import annotations

import warnings
from functools import partial
from types import SimpleNamespace

import numpy as np
import pytest

mpl = pytest.importorskip("matplotlib")
mpl.use("Agg")  # render_test opens "human" mode: never a window

from pettingzoo.test import (  # noqa: E402
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)
from pettingzoo.utils.conversions import aec_wrapper_fn, parallel_to_aec  # noqa: E402

import vformation_env as vf  # noqa: E402
from vformation_env.parallel_env import SIDE_ENTRIES  # noqa: E402

B = 7
VIEW = 5 * B + 4
# every game of the parallel env, with a short budget; ``start="random_flock"`` where a
# game must last: from an ideal V, a removal can leave a V (the game ends at once)
GAMES = {
    "reach": ("reach", {"m": 6}),
    "rbg-named": ("remove_birds", {"m": 6}),
    "rbg-attacker": ("remove_birds", {"removed": None, "m": 6}),
    "rdg": ("random_displacement", {"attack_steps": 3, "recovery_steps": 3}),
    "ampc": ("ampc_attack", {"attack_steps": 3, "recovery_steps": 3}),
}
LASTING = {"rbg-attacker": {"start": "random_flock"}}
MODES = [{"obs_mode": "relative"}, {"obs_mode": "full"}]


def _quiet(fn, *args, **kwargs):
    """Run a PettingZoo checker without its advisory warnings (unbounded Box spaces in
    the full mode, "human" mode headless)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


# ------------------------------------------------------------------ PettingZoo's checkers
@pytest.mark.parametrize("mode", MODES, ids=["relative", "full"])
@pytest.mark.parametrize("case", list(GAMES))
def test_parallel_api_and_seed_tests(case, mode):
    game, short = GAMES[case]
    _quiet(parallel_api_test, vf.parallel_env(game, **short, **mode), num_cycles=20)
    _quiet(parallel_seed_test, lambda: vf.parallel_env(game, **short, **mode), num_cycles=10)


@pytest.mark.parametrize("mode", MODES, ids=["relative", "full"])
@pytest.mark.parametrize("case", list(GAMES))
def test_aec_api_and_seed_tests(case, mode):
    game, short = GAMES[case]
    # the package's AEC form and PettingZoo's own conversion of the parallel env
    _quiet(api_test, vf.env(game, **short, **mode), num_cycles=10)
    _quiet(api_test, parallel_to_aec(vf.parallel_env(game, **short, **mode)), num_cycles=10)
    _quiet(seed_test, lambda: vf.env(game, **short, **mode), num_cycles=10)
    factory = aec_wrapper_fn(partial(vf.parallel_env, game, **short, **mode))
    _quiet(seed_test, factory, num_cycles=10)


@pytest.mark.parametrize("case", list(GAMES))
def test_max_cycles_test(case):
    game, _ = GAMES[case]
    kwargs = LASTING.get(case, {})
    mod = SimpleNamespace(
        parallel_env=partial(vf.parallel_env, game, **kwargs),
        env=partial(vf.env, game, **kwargs),
    )
    _quiet(max_cycles_test, mod)  # max_cycles=4 < every budget: cut at 4 steps


@pytest.mark.parametrize("case", list(GAMES))
def test_render_test(case):
    game, short = GAMES[case]
    _quiet(render_test, lambda render_mode: vf.env(game, render_mode=render_mode, **short))


@pytest.mark.parametrize("mode", MODES, ids=["relative", "full"])
@pytest.mark.parametrize("case", list(GAMES))
def test_state_test(case, mode):
    game, short = GAMES[case]
    _quiet(state_test, vf.env(game, **short, **mode), vf.parallel_env(game, **short, **mode), 10)


# ------------------------------------------------------------------ the side, the state
def test_observations_tell_each_agent_its_side():
    par = vf.parallel_env("rdg", obs_mode="relative")
    obs, _ = par.reset(seed=0)
    assert par.observation_space("attacker").shape == (VIEW + SIDE_ENTRIES,)
    np.testing.assert_array_equal(obs["controller"][VIEW:], [1, 0])
    np.testing.assert_array_equal(obs["attacker"][VIEW:], [0, 1])
    np.testing.assert_array_equal(obs["controller"][:VIEW], obs["attacker"][:VIEW])
    assert par.observation_space("controller") == par.observation_space("attacker")
    full = vf.parallel_env("rdg", obs_mode="full")
    obs, _ = full.reset(seed=0)
    assert (obs["controller"]["side"], obs["attacker"]["side"]) == (0, 1)
    assert full.observation_space("attacker")["side"].n == 2
    reach = vf.parallel_env("reach", obs_mode="relative")
    obs, _ = reach.reset(seed=0)
    np.testing.assert_array_equal(obs["controller"][VIEW:], [1, 0])


def test_state_is_the_view_or_the_world_frame_flock():
    par = vf.parallel_env("rbg", removed=None, obs_mode="relative")
    obs, _ = par.reset(seed=2)
    assert par.state_space.shape == (VIEW,) and par.state().dtype == np.float32
    np.testing.assert_array_equal(par.state(), obs["attacker"][:VIEW])
    assert par.state()[-3] == 1.0  # phase: the removal is due
    full = vf.parallel_env("rbg", removed=None, obs_mode="full")
    full.reset(seed=2)
    scores = np.zeros(B, np.float32)
    scores[4] = 1.0
    full.step({"controller": np.zeros(2 * B), "attacker": scores})
    state, flock = full.state(), full.flock_state
    np.testing.assert_array_equal(state[: 2 * B], flock.pos.reshape(-1))
    np.testing.assert_array_equal(state[2 * B : 4 * B], flock.vel.reshape(-1))
    np.testing.assert_array_equal(state[4 * B : 5 * B], [1, 1, 1, 1, 0, 1, 1])
    np.testing.assert_array_equal(state[5 * B :], [0, 0, 0, 1])  # t = 0, phase free
    assert full.state_space.contains(state)
    assert vf.env("rdg").state_space == vf.parallel_env("rdg").state_space  # AEC: the same


# ------------------------------------------------------------------ max_cycles
def _play(par, seed, steps):
    par.reset(seed=seed)
    out = []
    for _ in range(steps):
        out.append(par.step({a: np.full(par.action_space(a).shape, 0.3) for a in par.agents}))
        if not par.agents:
            break
    return out


def test_max_cycles_cuts_the_game_without_an_outcome():
    whole = _play(vf.parallel_env("rdg"), 4, 40)
    cut = _play(vf.parallel_env("rdg", max_cycles=5), 4, 40)
    assert len(whole) == 40 and len(cut) == 5
    for a, b in zip(whole[:4], cut[:4], strict=True):
        assert a[1] == b[1] and not any(b[3].values())
    _, rewards, terms, truncs, infos = cut[-1]
    assert truncs == {"controller": True, "attacker": True} and not any(terms.values())
    assert infos["controller"]["outcome"] == "running"
    assert rewards == whole[4][1]  # the step's reward, no outcome bonus


def test_a_game_shorter_than_max_cycles_ends_itself():
    short = {"attack_steps": 2, "recovery_steps": 2}
    whole = _play(vf.parallel_env("rdg", **short), 0, 60)
    capped = _play(vf.parallel_env("rdg", **short, max_cycles=50), 0, 60)
    assert len(whole) == len(capped) == 4
    for a, b in zip(whole, capped, strict=True):
        assert a[1:4] == b[1:4]  # rewards (the budget's -bonus included) and flags
    assert capped[-1][4]["controller"]["outcome"] != "running"
    rbg = _play(vf.parallel_env("rbg", removed=None, m=3, max_cycles=2, start="random_flock"), 1, 9)
    assert len(rbg) == 2 and rbg[-1][4]["attacker"]["t"] == 1  # removal step + 1 move
    assert rbg[-1][3]["attacker"] and rbg[-1][4]["attacker"]["outcome"] == "running"


@pytest.mark.parametrize("bad", [0, -3, 1.5, True, "4"])
def test_bad_max_cycles_is_a_value_error(bad):
    with pytest.raises(ValueError, match="max_cycles must be None or an integer >= 1"):
        vf.parallel_env("rdg", max_cycles=bad)


# ------------------------------------------------------------------ equal action spaces
def test_same_action_spaces_reads_the_scores_from_the_first_b_entries():
    plain = vf.parallel_env("rbg", removed=None, n_remove=2)
    padded = vf.parallel_env("rbg", removed=None, n_remove=2, same_action_spaces=True)
    assert padded.action_space("attacker") == padded.action_space("controller")
    assert plain.action_space("attacker").shape == (B,)
    rng = np.random.default_rng(0)
    for seed in range(5):
        plain.reset(seed=seed)
        padded.reset(seed=seed)
        scores = rng.uniform(-1, 1, B).astype(np.float32)
        tail = rng.uniform(-1, 1, B).astype(np.float32)  # ignored
        ctrl = np.zeros(2 * B, np.float32)
        a = plain.step({"controller": ctrl, "attacker": scores})
        b = padded.step({"controller": ctrl, "attacker": np.concatenate([scores, tail])})
        assert a[1] == b[1]
        np.testing.assert_array_equal(plain.flock_state.alive, padded.flock_state.alive)
    with pytest.raises(ValueError, match=r"attacker's action must have shape \(14,\)"):
        padded.reset(seed=0)
        padded.step({"controller": ctrl, "attacker": scores})
    with pytest.raises(ValueError, match="same_action_spaces=True needs action_mode='normalized'"):
        vf.parallel_env("rbg", removed=None, same_action_spaces=True, action_mode="raw")
    with pytest.raises(ValueError, match="same_action_spaces must be a bool"):
        vf.parallel_env("rbg", removed=None, same_action_spaces="yes")


def test_supersuit_vector_env_needs_and_takes_same_action_spaces():
    ss = pytest.importorskip("supersuit")
    with pytest.raises(AssertionError, match="action spaces not consistent"):
        ss.pettingzoo_env_to_vec_env_v1(vf.parallel_env("rbg", removed=None))
    venv = ss.pettingzoo_env_to_vec_env_v1(
        vf.parallel_env("rbg", removed=None, m=3, same_action_spaces=True)
    )
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (2, VIEW + SIDE_ENTRIES)
    np.testing.assert_array_equal(obs[:, VIEW:], np.eye(2))  # slot 0 controller, 1 attacker
    for _ in range(5):
        obs, rewards, *_ = venv.step(np.zeros((2, 2 * B), np.float32))
        assert rewards[0] == -rewards[1]
    # the displacement games need nothing
    ss.pettingzoo_env_to_vec_env_v1(vf.parallel_env("rdg"))
    # supersuit's padding gives the same game as same_action_spaces=True
    pad = ss.pad_action_space_v0(vf.parallel_env("rbg", removed=None))
    own = vf.parallel_env("rbg", removed=None, same_action_spaces=True)
    pad.reset(seed=3)
    own.reset(seed=3)
    act = {a: np.linspace(-1, 1, 2 * B, dtype=np.float32)[::-1] for a in own.agents}
    assert pad.step(act)[1] == own.step(act)[1]
    np.testing.assert_array_equal(pad.unwrapped.flock_state.alive, own.flock_state.alive)


# ------------------------------------------------------------------ RLlib's render call
class _RLlibLikeWrapper:
    """What ``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv.render`` does
    (ray 2.61.0): ``return self.par_env.render(self.render_mode)``, with the wrapper's
    ``render_mode`` Gymnasium's default None."""

    render_mode = None

    def __init__(self, par_env):
        self.par_env = par_env

    def render(self):
        return self.par_env.render(self.render_mode)


def test_render_takes_the_mode_rllib_passes():
    par = vf.parallel_env("rdg", render_mode="rgb_array")
    par.reset(seed=0)
    frame = _RLlibLikeWrapper(par).render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(par.render("rgb_array"), frame)
    np.testing.assert_array_equal(par.render(), frame)
    plain = vf.parallel_env("rdg")  # no render mode: "rgb_array" still draws a frame
    plain.reset(seed=0)
    np.testing.assert_array_equal(plain.render("rgb_array"), frame)
    with pytest.raises(ValueError, match="render_mode='human' at construction"):
        plain.render("human")
    with pytest.raises(ValueError, match="render"):
        par.render("ansi")


def test_rllib_parallel_pettingzoo_env_renders():
    wrappers = pytest.importorskip("ray.rllib.env.wrappers.pettingzoo_env")
    env = wrappers.ParallelPettingZooEnv(vf.parallel_env("rdg", render_mode="rgb_array"))
    assert env.render().shape == (480, 640, 3)
