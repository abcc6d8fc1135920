"""Rendering wired into the environments and the CLI: frames of every env id, the
Gymnasium and PettingZoo render checks, the lazy renderer, headless human mode, GIFs of
episodes, and ``vformation render`` / ``vformation plot``."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("PIL")
mpl = pytest.importorskip("matplotlib")
mpl.use("Agg")  # never open a window, even on a desktop

import gymnasium as gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import render_test  # noqa: E402
from PIL import Image  # noqa: E402

import vformation_env as vf  # noqa: E402
from vformation.cli import main  # noqa: E402
from vformation.experiments import Experiment, reproduce, run_experiment  # noqa: E402
from vformation.smc import RunOptions, Store  # noqa: E402
from vformation_env import rendering  # noqa: E402
from vformation_env.animation import save_animation  # noqa: E402
from vformation_env.players import ScriptedPlayer, unpack_observation  # noqa: E402
from vformation_env.registration import ENV_IDS  # noqa: E402
from vformation_env.rendering import DEFAULT_SIZE, RENDER_FPS, RENDER_MODES  # noqa: E402

SHAPE = (DEFAULT_SIZE[1], DEFAULT_SIZE[0], 3)
ORANGE = (255, 140, 0)  # FlockStyle.attack: the displacement arrows
BIRD_RED = (214, 39, 40)  # FlockStyle.bird
# cheap opponents for the ids whose default opponent plans (AMPC)
CHEAP = {"vformation/AMPCAttack-v0": {"opponent": "random"},
         "vformation/AttackAMPC-v0": {"opponent": "zero"}}  # fmt: skip
VECTOR_IDS = sorted(k for k, (_, vec) in ENV_IDS.items() if vec is not None)
GAMES = ["reach", "remove_birds", "random_displacement", "ampc_attack"]
# a cheap AMPC controller (one small polar swarm per horizon) for games with horizons
CHEAP_AMPC = {"preset": "paper", "beta": 1, "h_max": 2}


class PushFirstBird(ScriptedPlayer):
    """Pushes bird 1 by (M, 0) at every step of the attack window."""

    role = "attacker"

    def __init__(self, spec=None, magnitude: float = 0.5) -> None:
        super().__init__()
        self.magnitude = magnitude

    def act(self, observation):
        pos, _, _, _, _ = unpack_observation(observation)
        disp = np.zeros_like(pos)
        disp[0, 0] = self.magnitude
        return disp, {}


class HorizonController(ScriptedPlayer):
    """Does nothing and reports a horizon that counts the steps: 1, 2, 3, ..."""

    role = "controller"

    def act(self, observation):
        pos, _, _, step, _ = unpack_observation(observation)
        return np.zeros_like(pos), {"horizon": step + 1}


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def _near(frame, colour, tol=30):
    """Mask of the pixels within ``tol`` of ``colour`` in every channel."""
    return np.all(np.abs(frame.astype(int) - np.asarray(colour)) <= tol, axis=-1)


def _not_blank(frame):
    assert frame.shape == SHAPE and frame.dtype == np.uint8
    packed = (frame[..., 0].astype(np.int32) << 16) | (frame[..., 1].astype(np.int32) << 8)
    assert frame.std() > 5 and np.unique(packed | frame[..., 2]).size > 50  # many colours
    assert _near(frame, BIRD_RED, 40).sum() > 50  # the birds' bodies


# ------------------------------------------------------------------- metadata and frames
def test_every_env_declares_its_render_modes_and_fps():
    classes = [vf.ControllerEnv, vf.AttackerEnv, vf.VFormationParallelEnv, vf.FlockVectorEnv]
    for cls in classes:
        assert cls.metadata["render_modes"] == list(RENDER_MODES) == ["human", "rgb_array"]
        assert cls.metadata["render_fps"] == RENDER_FPS > 0
    assert vf.env("reach").metadata["render_modes"] == list(RENDER_MODES)  # AEC wrapper
    for bad in ("ansi", "rgb_array_list", 1):
        with pytest.raises(ValueError, match="render_mode must be None or one of"):
            vf.ControllerEnv("reach", render_mode=bad)
        with pytest.raises(ValueError, match="render_mode"):
            vf.FlockVectorEnv(2, render_mode=bad)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_rgb_array_frame_of_every_registered_id(env_id):
    env = _quiet(gym.make, env_id, render_mode="rgb_array", **CHEAP.get(env_id, {}))
    assert env.render_mode == "rgb_array"
    env.reset(seed=0)
    first = env.render()
    _not_blank(first)
    env.step(env.action_space.sample())
    second = env.render()
    _not_blank(second)
    assert not np.array_equal(first, second)  # the step number, the flock moved
    env.close()


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_gymnasium_check_env_with_render_modes(env_id):
    # check_env renders this env, then re-creates it via env.spec.make(render_mode=...)
    # for each declared mode (human: headless here, so one warning and nothing shown)
    env = _quiet(gym.make, env_id, render_mode="rgb_array", **CHEAP.get(env_id, {}))
    _quiet(check_env, env.unwrapped)


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_vector_env_renders_one_frame_per_flock(env_id):
    # the attacker ids' vector envs play a batched controller
    extra = {"opponent": "distilled"} if env_id.startswith("vformation/Attack") else {}
    venv = gym.make_vec(env_id, num_envs=3, render_mode="rgb_array", **extra)
    with pytest.raises(RuntimeError, match="reset"):
        venv.render()
    venv.reset(seed=1)
    frames = venv.render()
    assert isinstance(frames, tuple) and len(frames) == 3
    for frame in frames:
        _not_blank(frame)
    assert not np.array_equal(frames[0], frames[1])  # different flocks
    np.testing.assert_array_equal(venv.unwrapped.render_flock(1), frames[1])
    venv.step(venv.action_space.sample())
    assert len(venv.render()) == 3
    with pytest.raises(ValueError, match="flock index"):
        venv.unwrapped.render_flock(3)
    venv.close()


def test_vector_env_human_mode_shows_flock_0_headless():
    venv = vf.FlockVectorEnv(2, "reach", render_mode="human", parallel=False)
    with pytest.warns(RuntimeWarning, match="display"):
        venv.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once: no more warnings
        venv.step(np.zeros((2, 14)))
        assert venv.render() is None
    assert venv._frames.renderer(0) is not None and venv._frames.renderer(1) is None
    venv.close()


# -------------------------------------------------------------------------- PettingZoo
@pytest.mark.parametrize("game", GAMES)
def test_pettingzoo_render_test(game):
    short = {"m": 6} if game in ("reach", "remove_birds") else {"attack_steps": 3}
    _quiet(render_test, lambda render_mode: vf.env(game, render_mode=render_mode, **short))


def test_parallel_env_frames_and_removal():
    par = vf.parallel_env("remove_birds", removed=None, render_mode="rgb_array")
    par.reset(seed=3)
    before = par.render()
    _not_blank(before)
    scores = np.zeros(7, dtype=np.float32)
    scores[3] = 1.0  # remove bird 4
    par.step({"controller": np.zeros(14, np.float32), "attacker": scores})
    after = par.render()
    assert not par.flock_state.alive[3]
    assert not np.array_equal(before, after)
    par.close()


# ------------------------------------------------------------------------ what is drawn
def test_removing_a_bird_fades_it_in_the_frame():
    env = vf.AttackerEnv("remove_birds", HorizonController(), removed=None, render_mode="rgb_array")
    env.reset(seed=0)
    pos = env.flock_state.pos
    before = env.render()
    x, y = env.renderer.view.world_to_pixel(pos[3]).astype(int)
    assert _near(before[y - 1 : y + 2, x - 1 : x + 2], BIRD_RED, 40).all()  # bird 4's body
    scores = -np.ones(7, dtype=np.float32)
    scores[3] = 1.0
    env.step(scores)  # the removal of bird 4: no move
    assert not env.flock_state.alive[3]
    after = env.render()
    x, y = env.renderer.view.world_to_pixel(pos[3]).astype(int)
    assert not _near(after[y - 1 : y + 2, x - 1 : x + 2], BIRD_RED, 40).any()  # faded
    assert not np.array_equal(before, after)


def test_displacements_of_the_step_are_drawn_as_arrows():
    env = vf.ControllerEnv("random_displacement", PushFirstBird(), render_mode="rgb_array")
    env.reset(seed=0)
    assert _near(env.render(), ORANGE).sum() == 0
    env.step(np.zeros(14, np.float32))
    frame = env.render()
    orange = _near(frame, ORANGE)
    assert orange.sum() > 20
    # the arrow ends at bird 1's body
    x, y = env.renderer.view.world_to_pixel(env.flock_state.pos[0])
    rows, cols = np.nonzero(orange)
    assert np.hypot(cols - x, rows - y).min() < 15


def test_env_frame_is_the_renderers_drawing_of_the_state():
    env = vf.ControllerEnv("random_displacement", PushFirstBird(), render_mode="rgb_array")
    env.reset(seed=4)
    _, _, _, _, info = env.step(np.zeros(14, np.float32))
    s = env.flock_state
    disp = np.zeros((7, 2))
    disp[0, 0] = 0.5
    hud = {k: info[k] for k in ("t", "J", "vm", "cv", "ub")}
    want = rendering.FlockRenderer().draw(
        s.pos, s.vel, s.alive, disp=disp, info={**hud, "title": "RDG M=0.5 R=1"},
        config=env.game_spec.flock,
    )  # fmt: skip
    np.testing.assert_array_equal(env.render(), want)


def _record_frame_infos(monkeypatch) -> list[dict]:
    """The ``info`` of every frame the environments draw from now on, in order."""
    infos = []

    class Recording(rendering.FlockRenderer):
        def draw(self, *args, **kwargs):
            infos.append(dict(kwargs["info"]))
            return super().draw(*args, **kwargs)

    monkeypatch.setattr(rendering, "FlockRenderer", Recording)
    return infos


def test_attacker_env_passes_the_controllers_horizon_to_the_frame(monkeypatch):
    infos = _record_frame_infos(monkeypatch)
    env = vf.AttackerEnv("random_displacement", HorizonController(), render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    for _ in range(2):
        _, _, _, _, info = env.step(env.action_space.sample())
        env.render()
    assert "horizon" not in infos[0]  # no step yet
    assert [i["horizon"] for i in infos[1:]] == [1, 2]
    assert [i["t"] for i in infos] == [0, 1, 2]
    assert infos[-1]["J"] == info["J"] and {"vm", "cv", "ub", "title"} <= set(infos[-1])
    assert infos[-1]["title"] == "RDG M=0.5 R=1"


def test_gif_of_an_n_step_episode_has_n_plus_1_frames(tmp_path):
    n = 5
    env = vf.ControllerEnv("reach", m=n, render_mode="rgb_array")
    env.reset(seed=2)
    frames = [env.render()]
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(14, np.float32))
        frames.append(env.render())
        done = terminated or truncated
    assert len(frames) == n + 1
    path = save_animation(frames, tmp_path / "episode.gif", fps=RENDER_FPS)
    with Image.open(path) as gif:
        assert gif.n_frames == n + 1
        assert gif.size == DEFAULT_SIZE


def test_record_video_writes_an_mp4_of_a_registered_env(tmp_path):
    # gymnasium's RecordVideo needs moviepy (the [render] extra); it encodes with the
    # ffmpeg binary of imageio-ffmpeg
    pytest.importorskip("moviepy")
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    from gymnasium.wrappers import RecordVideo

    n = 3
    env = gym.make("vformation/Reach-v0", m=n, render_mode="rgb_array")
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: True)
    env.reset(seed=0)
    done, steps = False, 0
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape, np.float32))
        done, steps = terminated or truncated, steps + 1
    env.close()
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == ["rl-video-episode-0.mp4"] and steps == n
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(videos[0]))
    assert frames == n + 1  # the reset frame and one per step


# ----------------------------------------------------------------------- laziness
class _Forbidden:
    def __init__(self, *args, **kwargs):
        raise AssertionError("a renderer was built")


def _play_a_few_steps(render_mode):
    """Construct every kind of env with ``render_mode``, reset and step it."""
    envs = []
    env = vf.ControllerEnv("random_displacement", PushFirstBird(), render_mode=render_mode)
    env.reset(seed=0)
    env.step(np.zeros(14, np.float32))
    envs.append(env)
    env = vf.AttackerEnv("random_displacement", HorizonController(), render_mode=render_mode)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    envs.append(env)
    par = vf.parallel_env("rdg", render_mode=render_mode)
    par.reset(seed=0)
    par.step({a: par.action_space(a).sample() for a in par.agents})
    envs.append(par)
    aec = vf.env("rdg", render_mode=render_mode)
    aec.reset(seed=0)
    for agent in aec.agent_iter(4):
        aec.step(aec.action_space(agent).sample())
    envs.append(aec)
    venv = vf.FlockVectorEnv(2, "random_displacement", render_mode=render_mode, parallel=False)
    venv.reset(seed=0)
    venv.step(venv.action_space.sample())
    envs.append(venv)
    return envs


def test_no_render_mode_builds_no_renderer(monkeypatch):
    monkeypatch.setattr(rendering, "FlockRenderer", _Forbidden)
    for env in _play_a_few_steps(None):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert env.render() is None  # Gymnasium's warning, no frame
        assert any("render_mode" in str(w.message) for w in caught)
        env.close()


def test_rgb_array_builds_the_renderer_on_the_first_render_only(monkeypatch):
    monkeypatch.setattr(rendering, "FlockRenderer", _Forbidden)
    envs = _play_a_few_steps("rgb_array")  # stepping draws nothing
    for env in envs:
        with pytest.raises(AssertionError, match="a renderer was built"):
            env.render()


def test_no_render_mode_imports_no_drawing_library():
    code = (
        "import sys, numpy as np, vformation_env as vf\n"
        "for game in ('reach', 'rdg'):\n"
        "    p = vf.parallel_env(game); p.reset(seed=0)\n"
        "    p.step({a: p.action_space(a).sample() for a in p.agents})\n"
        "v = vf.FlockVectorEnv(2, parallel=False); v.reset(seed=0); v.step(np.zeros((2, 14)))\n"
        "print(sorted(m for m in ('PIL', 'matplotlib') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_human_mode_headless_warns_once_and_returns_none():
    env = vf.ControllerEnv("reach", render_mode="human")
    with pytest.warns(RuntimeWarning, match="display"):
        env.reset(seed=0)  # human mode draws on reset and step
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.step(np.zeros(14, np.float32))
        assert env.render() is None
    assert env.renderer is not None
    env.close()
    par = vf.parallel_env("reach", render_mode="human")
    with pytest.warns(RuntimeWarning, match="display"):
        par.reset(seed=0)
    assert par.render() is None
    par.close()


def test_reset_starts_the_camera_afresh():
    env = vf.ControllerEnv("reach", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(3):
        env.step(np.zeros(14, np.float32))
        env.render()
    env.reset(seed=0)
    np.testing.assert_array_equal(env.render(), first)


# ---------------------------------------------------------------------------- the CLI
def _run(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


# the zero controller against 2 steps of random displacements of at most 0.1
COIN = ["--game", "rdg", "--M", "0.1", "--attack-steps", "2", "--recovery-steps", "2",
        "--controller", "zero"]  # fmt: skip


def test_render_command_writes_a_gif_and_png_frames(capsys, tmp_path):
    gif = tmp_path / "game.gif"
    status, out, err = _run(
        capsys, "render", "--game", "rbg", "--remove", "2", "--m", "4", "--controller", "zero",
        "--seed", "0", "--save", gif, "--out", tmp_path / "frames", "--size", "320x240", "--json",
    )  # fmt: skip
    assert status == 0, err
    result = json.loads(out)
    assert result["steps"] == 4 and result["frames"] == 5 and result["size"] == [320, 240]
    with Image.open(gif) as im:
        assert im.n_frames == 5 and im.size == (320, 240)
    pngs = sorted((tmp_path / "frames").glob("frame_*.png"))
    assert [p.name for p in pngs] == [f"frame_{t:04d}.png" for t in range(5)]
    assert pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the folder now holds frames: refused without --overwrite
    status, _, err = _run(capsys, "render", *COIN, "--out", tmp_path / "frames")
    assert status == 2 and "--overwrite" in err
    argv = ["render", *COIN, "--out", tmp_path / "frames", "--overwrite", "--json"]
    status, out, err = _run(capsys, *argv)
    assert status == 0, err
    result = json.loads(out)
    # the old frames are replaced by this game's, t = 0 .. steps
    assert len(list((tmp_path / "frames").glob("frame_*.png"))) == result["steps"] + 1
    assert len(result["files"]) == result["frames"] == result["steps"] + 1


def test_render_command_bad_input(capsys, tmp_path):
    status, _, err = _run(capsys, "render", *COIN)
    assert status == 2 and "--out DIR" in err
    status, _, err = _run(capsys, "render", *COIN, "--save", tmp_path / "a.txt")
    assert status == 2 and "--save must end in" in err
    status, _, err = _run(capsys, "render", *COIN, "--size", "10x10", "--save", "x.gif")
    assert status == 2 and "WIDTHxHEIGHT" in err


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    """A small store: Table 1 with the zero controller, a coin-flip RDG, a cheap AMPC game."""
    path = tmp_path_factory.mktemp("smc") / "vformation.sqlite"
    with Store(path) as store:
        reproduce(
            "table1", 4, 0, store, options=RunOptions(workers=1, progress=False), controller="zero"
        )
        coin = Experiment(
            "rdg", {"M": 0.1, "attack_steps": 2, "recovery_steps": 2}, controller="zero"
        )
        run_experiment(coin, 8, 0, store, options=RunOptions(workers=1, progress=False))
        ampc = Experiment(
            "rbg", {"removed": [2], "m": 3}, controller="ampc", controller_options=CHEAP_AMPC,
            label="cheap ampc",
        )  # fmt: skip
        run_experiment(ampc, 1, 0, store, options=RunOptions(workers=1, progress=False))
    return path


def _png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    with Image.open(path) as im:
        assert im.size[0] > 300 and im.size[1] > 200


def test_plot_success_from_the_store(capsys, tmp_path, store_path):
    out = tmp_path / "img" / "success.png"
    status, text, err = _run(
        capsys, "plot", "success", "--db", store_path, "--table", "table1",
        "--controller", "zero", "--out", out, "--json",
    )  # fmt: skip
    assert status == 0, err
    _png(out)
    rows = json.loads(text)["rows"]
    assert [r["label"] for r in rows] == ["bird 4", "bird 3", "bird 2"]
    assert [r["paper_success"] for r in rows] == [0.999, 0.998, 1.0]
    for r in rows:
        assert r["runs"] == 4 and r["ci_low"] <= r["success_rate"] <= r["ci_high"]
    # every configuration of the store, without a table
    out2 = tmp_path / "all.png"
    status, text, err = _run(capsys, "plot", "success", "--db", store_path, "--out", out2)
    assert status == 0, err
    _png(out2)
    assert "RDG M=0.10 R=1: 8 runs" in text and "cheap ampc: 1 runs" in text


# every won coin-flip game converges at once (duration 0): matplotlib's layout warns
@pytest.mark.filterwarnings("ignore:constrained_layout not applied:UserWarning")
def test_plot_durations_from_the_store(capsys, tmp_path, store_path):
    out = tmp_path / "durations.png"
    status, text, err = _run(
        capsys, "plot", "durations", "--db", store_path, "--config", "RDG M=0.10 R=1",
        "--config", "bird 4", "--out", out, "--json",
    )  # fmt: skip
    assert status == 0, err
    _png(out)
    rows = {r["label"]: r for r in json.loads(text)["rows"]}
    assert set(rows) == {"RDG M=0.10 R=1", "bird 4"} and rows["RDG M=0.10 R=1"]["runs"] == 8
    out2 = tmp_path / "t1.png"
    status, _, err = _run(capsys, "plot", "durations", "--db", store_path, "--table", "table1",
                          "--controller", "zero", "--out", out2)  # fmt: skip
    assert status == 0, err
    _png(out2)


def test_plot_horizons_played_and_stored(capsys, tmp_path, store_path):
    played = tmp_path / "played.png"
    flags = ["--game", "rbg", "--remove", "2", "--m", "3", "--controller", "ampc",
             "--preset", "paper", "--h-max", "2", "--controller-opt", "beta=1"]  # fmt: skip
    status, text, err = _run(capsys, "plot", "horizons", *flags, "--out", played, "--json")
    assert status == 0, err
    _png(played)
    result = json.loads(text)
    assert len(result["horizons"]) == 3 and set(result["horizons"]) <= {1, 2}
    assert len(result["J"]) == 4
    stored = tmp_path / "stored.png"
    status, text, err = _run(
        capsys, "plot", "horizons", "--db", store_path, "--config", "cheap ampc", "--index", "0",
        "--out", stored, "--json",
    )  # fmt: skip
    assert status == 0, err
    _png(stored)
    assert json.loads(text)["horizons"] == result["horizons"]  # the same game, replayed
    # the zero controller never plans: a clear error
    status, _, err = _run(capsys, "plot", "horizons", "--db", store_path, "--config", "bird 4",
                          "--out", tmp_path / "zero.png")  # fmt: skip
    assert status == 2 and "no planning horizon" in err


def test_plot_bad_input(capsys, tmp_path, store_path):
    status, _, err = _run(capsys, "plot", "success", "--db", tmp_path / "none.sqlite",
                          "--out", tmp_path / "x.png")  # fmt: skip
    assert status == 2 and "no SMC store" in err
    assert not (tmp_path / "none.sqlite").exists()
    status, _, err = _run(capsys, "plot", "success", "--db", store_path, "--table", "table2",
                          "--out", tmp_path / "x.png")  # fmt: skip
    assert status == 2 and "no row of table2" in err
    status, _, err = _run(capsys, "plot", "success", "--db", store_path, "--out", tmp_path / "x")
    assert status == 2 and "suffix" in err
    status, _, err = _run(capsys, "plot", "durations", "--db", store_path, "--config", "nope",
                          "--out", tmp_path / "x.png")  # fmt: skip
    assert status == 2 and "holds no games" in err
    status, _, _ = _run(capsys, "plot", "pie", "--out", tmp_path / "x.png")
    assert status == 2


@pytest.mark.parametrize(
    ("game", "options"),
    [
        ("energy", {}),
        ("heading", {}),
        ("collision", {"channel": "spoof"}),
        ("collision", {"channel": "bird"}),
    ],
)
def test_env_frames_show_the_games_figure_as_the_recorded_animations(monkeypatch, game, options):
    from vformation_env.rendering import GameHud

    infos = _record_frame_infos(monkeypatch)
    env = vf.ControllerEnv(game, PushFirstBird(magnitude=0.3), render_mode="rgb_array", **options)
    env.reset(seed=1)
    states = [env.flock_state]
    env.render()
    for _ in range(30):
        _, _, terminated, truncated, _ = env.step(np.zeros(14, np.float32))
        env.render()
        states.append(env.flock_state)
        if terminated or truncated:
            break
    hud = GameHud(env.game_spec)
    keys = None
    for info, state in zip(infos, states, strict=True):
        want = hud.update(state.pos, state.vel, state.alive, {"t": info["t"]})
        keys = set(want) - {"t", "J", "vm", "cv", "ub"}
        assert keys and keys <= set(info)
        for key in keys:
            assert info[key] == pytest.approx(want[key], abs=1e-9), (key, info["t"])
    assert ("adversary" in keys) == (options.get("channel") == "bird")
