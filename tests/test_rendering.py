"""Frames, animations and result plots: shapes, pixels where the birds are, files written."""

from __future__ import annotations

import math
import sys
import warnings

import numpy as np
import pytest

pytest.importorskip("PIL")

from gymnasium.error import DependencyNotInstalled  # noqa: E402
from PIL import Image  # noqa: E402

import vformation_env as vf  # noqa: E402
from vformation_env.animation import EpisodeRecorder, record_episode, save_animation  # noqa: E402
from vformation_env.fitness import fitness  # noqa: E402
from vformation_env.games import Game, make_game_spec, random_displacement  # noqa: E402
from vformation_env.rendering import (  # noqa: E402
    DEFAULT_SIZE,
    RENDER_FPS,
    RENDER_MODES,
    Camera,
    FlockRenderer,
    FlockStyle,
    GameHud,
    HeadlessDisplayError,
    View,
    flock_heading,
    upwash_field,
)

SMALL = (240, 180)
STYLE = FlockStyle()
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _near(pixel, colour, tol=40):
    return int(np.abs(pixel.astype(int) - np.asarray(colour)).max()) <= tol


def _pixel(frame, view, point):
    x, y = view.world_to_pixel(point)
    return frame[int(y), int(x)]


# ----------------------------------------------------------------------------- field
def _oracle_field(g, pos, vel, u, w=1.0, d0=1.0, lam=0.5 - math.pi / 8):
    """The up_ij of docs/model.md ("Fitness") for a virtual bird at g, heading u (loops)."""
    perp = np.array([-u[1], u[0]])
    total = 0.0
    for xj, vj in zip(pos, vel, strict=True):
        r = xj - g
        ahead = float(u @ r) + 0.0
        lat = abs(float(perp @ r))
        sm = math.erf(8 * math.sqrt(2) * (lat - (w - lam)))
        if ahead > 0 and lat >= w - lam:
            cos = float(u @ vj) / float(np.linalg.norm(vj))
            total += (
                cos * sm * math.exp(-0.5 * (5 * (lat - (2 * w - lam)) ** 2 + 5 * (ahead - d0) ** 2))
            )
        elif ahead >= 0 and lat < w - lam:
            total += sm * math.exp(-0.5 * (lat**2 / 0.3 + ahead**2 / 0.7))
    return min(total, 1.0)


def test_upwash_field_matches_the_spec_formula():
    rng = np.random.default_rng(3)
    pos, vel = vf.random_flock(7, rng)
    vel = vel + rng.normal(0, 0.1, vel.shape)
    u = flock_heading(vel)
    pts = rng.uniform(-2, 5, (60, 2))
    # points on the upwash optimum and in the downwash right behind a bird, too
    perp = np.array([-u[1], u[0]])
    pts = np.vstack([pts, pos[0] - u * 1.0 + perp * (2 - (0.5 - math.pi / 8)), pos[1] - 0.4 * u])
    got = upwash_field(pts, pos, vel)
    want = [_oracle_field(g, pos, vel, u) for g in pts]
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert got[-2] > 0.5 and got[-1] < -0.3


def test_upwash_field_is_what_fitness_gives_a_bird_behind_the_flock():
    # A bird behind every other bird gives nothing to them, so adding it changes UB
    # by 1 - um, and um is the field at its position.
    pos, vel = vf.ideal_v(7, heading=0.8, speed=0.7)
    u = vel[0] / np.linalg.norm(vel[0])
    perp = np.array([-u[1], u[0]])
    lat_up = 2.0 - (0.5 - math.pi / 8)
    tail = pos[0]  # bird 1, the left tip, is among the rearmost
    rearmost = float(min(pos @ u))
    cands = [tail - u * 1.0 + perp * lat_up, tail - u * 1.3 + perp * 1.5, pos[3] - u * 3.2]
    cands += [pos[6] - u * (1.0 + 0.1 * k) - perp * (lat_up + 0.1 * k) for k in range(4)]
    ub0 = float(vf.fitness(pos, vel).ub)
    for g in cands:
        assert g @ u < rearmost
        ub1 = float(vf.fitness(np.vstack([pos, g]), np.vstack([vel, vel[:1]])).ub)
        assert upwash_field(g, pos, vel) == pytest.approx(1.0 - (ub1 - ub0), abs=1e-12)
    assert upwash_field(cands[0], pos, vel) == pytest.approx(1.0, abs=1e-9)


def test_upwash_field_ignores_removed_birds_and_shapes():
    pos, vel = vf.ideal_v(5)
    alive = np.array([True, True, False, True, True])
    grid = np.random.default_rng(0).uniform(-6, 2, (4, 3, 2))
    got = upwash_field(grid, pos, vel, alive)
    assert got.shape == (4, 3)
    keep = alive.copy()
    np.testing.assert_allclose(got, upwash_field(grid, pos[keep], vel[keep]), atol=1e-15)
    with pytest.raises(ValueError, match="xy"):
        upwash_field(np.zeros(3), pos, vel)
    with pytest.raises(ValueError, match="heading"):
        upwash_field(grid, pos, vel, heading=(0.0, 0.0))


# ----------------------------------------------------------------------------- frames
def test_frame_shape_dtype_and_not_blank():
    pos, vel = vf.ideal_v(7, heading=0.3, speed=0.8)
    r = FlockRenderer()
    frame = r.draw(pos, vel, info={"t": 0, "horizon": 2})
    assert frame.shape == (DEFAULT_SIZE[1], DEFAULT_SIZE[0], 3)
    assert frame.dtype == np.uint8
    assert frame.std() > 10
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 100
    assert r.metadata == {"render_modes": ["human", "rgb_array"], "render_fps": RENDER_FPS}
    assert RENDER_MODES == ("human", "rgb_array")


@pytest.mark.parametrize("heading", [0.0, 1.1, math.pi, -2.0])
def test_birds_are_drawn_where_the_view_projects_them(heading):
    pos, vel = vf.ideal_v(7, heading=heading, speed=0.9, origin=(30.0, -12.0))
    r = FlockRenderer(SMALL)
    frame = r.draw(pos, vel)
    view = r.view
    assert isinstance(view, View)
    for p in pos:
        assert _near(_pixel(frame, view, p), STYLE.bird)
    # the view is centred on the centroid and every bird is inside the frame
    np.testing.assert_allclose(view.world_to_pixel(pos.mean(0)), np.array(SMALL) / 2)
    px = view.world_to_pixel(pos)
    assert np.all((px > 0) & (px < np.array(SMALL)))
    np.testing.assert_allclose(view.pixel_to_world(px), pos, atol=1e-9)
    # a point far from any bird shows the background, not a bird
    corner = view.pixel_to_world(np.array([SMALL[0] * 0.5, SMALL[1] - 40.0]))
    assert not _near(_pixel(frame, view, corner), STYLE.bird)


def test_removing_a_bird_changes_the_frame_there():
    pos, vel = vf.ideal_v(7, heading=0.4)
    alive = np.ones(7, bool)
    f_all = FlockRenderer(SMALL).draw(pos, vel, alive)
    r = FlockRenderer(SMALL)
    alive[2] = False
    f_cut = r.draw(pos, vel, alive)
    px = _pixel(f_cut, r.view, pos[2])
    assert not _near(px, STYLE.bird, tol=60)
    for k in np.flatnonzero(alive):
        assert _near(_pixel(f_cut, r.view, pos[k]), STYLE.bird)
    assert not np.array_equal(f_all, f_cut)


def _count_colour(frame, box, colour, tol=50):
    (x0, y0), (x1, y1) = np.floor(box.min(0) - 3).astype(int), np.ceil(box.max(0) + 3).astype(int)
    patch = frame[max(y0, 0) : y1 + 1, max(x0, 0) : x1 + 1].astype(int)
    return int((np.abs(patch - np.asarray(colour)).max(axis=-1) <= tol).sum())


def test_displacement_arrows_and_hud_are_drawn():
    pos, vel = vf.ideal_v(7)
    disp = np.zeros((7, 2))
    disp[1] = (0.0, -1.0)
    r = FlockRenderer()
    plain = r.draw(pos, vel, info={"t": 5})
    pushed = r.draw(pos, vel, disp=disp, info={"t": 5})
    # the arrow ends at the body and is disp_scale * |disp| long
    back = pos[1] - (STYLE.disp_scale + STYLE.body_radius) * disp[1]
    box = r.view.world_to_pixel(np.array([pos[1], back]))
    assert _count_colour(pushed, box, STYLE.attack) >= 12
    assert _count_colour(plain, box, STYLE.attack) == 0
    later = r.draw(pos, vel, info={"t": 6})
    bar = r._bar_height
    assert not np.array_equal(later[:bar], plain[:bar])
    np.testing.assert_array_equal(later[bar + 2 :], plain[bar + 2 :])


def test_same_state_gives_the_same_frame_and_the_camera_is_stable():
    pos, vel = vf.ideal_v(7, heading=0.2, speed=1.0)
    r = FlockRenderer(SMALL)
    a = r.draw(pos, vel)
    b = r.draw(pos, vel)
    np.testing.assert_array_equal(a, b)
    upp = r.view.upp
    for k in range(1, 15):  # the flock flies on: same scale, centre follows
        r.draw(pos + k * vel, vel)
        assert r.view.upp == upp
        np.testing.assert_allclose(r.view.center, (pos + k * vel).mean(0))
    r.reset()
    r.draw(pos * 3.0, vel)
    assert r.view.upp > 2.0 * upp


def test_camera_hysteresis_keeps_the_flock_inside():
    cam = Camera(SMALL)
    pos, _ = vf.ideal_v(7)
    v0 = cam.update(pos)
    # small changes keep the scale
    assert cam.update(pos * 1.05).upp == v0.upp
    assert cam.update(pos * 0.8).upp == v0.upp
    # growth past the frame zooms out at once as far as needed, then eases on
    grown = pos * 2.5
    v1 = cam.update(grown)
    assert v1.upp >= cam.need(grown, grown.mean(0)) > v0.upp
    ups = [cam.update(grown).upp for _ in range(30)]
    assert ups[-1] == pytest.approx(cam.headroom * cam.need(grown, grown.mean(0)))
    assert all(b >= a for a, b in zip(ups, ups[1:], strict=False))
    # shrinking to less than half zooms back in
    small = [cam.update(pos).upp for _ in range(30)]
    assert small[-1] == pytest.approx(v0.upp)


def test_odd_states_draw_without_error():
    pos, vel = vf.ideal_v(4)
    vel[1] = 0.0  # a bird that does not move: no heading, J undefined
    frame = FlockRenderer(SMALL, style=FlockStyle(antialias=False)).draw(pos, vel)
    assert frame.shape == (SMALL[1], SMALL[0], 3)
    none_alive = FlockRenderer(SMALL).draw(pos, vel, np.zeros(4, bool))
    assert none_alive.std() > 0
    no_field = FlockRenderer(
        SMALL, style=FlockStyle(field=False, labels=False, hud=False, legend=False, cones=False)
    ).draw(*vf.ideal_v(3))
    assert _near(no_field[5, 5], STYLE.field_stops[1], tol=0)


def test_bad_input_raises_clear_errors():
    pos, vel = vf.ideal_v(3)
    r = FlockRenderer(SMALL)
    with pytest.raises(ValueError, match="size"):
        FlockRenderer((10, 480))
    with pytest.raises(ValueError, match="pos"):
        r.draw(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="disp"):
        r.draw(pos, vel, disp=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="info"):
        r.draw(pos, vel, info=[1, 2])
    with pytest.raises(ValueError, match="bird"):
        FlockStyle(bird=(300, 0, 0))
    with pytest.raises(ValueError, match="on_headless"):
        FlockRenderer(SMALL, on_headless="ignore")
    with pytest.raises(ValueError, match="camera"):
        FlockRenderer(SMALL, camera=Camera((320, 240)))
    with pytest.raises(ValueError, match="frame"):
        r.show(np.zeros((4, 4), np.uint8))


def test_missing_pillow_names_the_pip_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(DependencyNotInstalled, match="pip install"):
        FlockRenderer(SMALL)


def test_human_mode_without_a_display_warns_or_raises():
    mpl = pytest.importorskip("matplotlib")
    mpl.use("Agg")
    pos, vel = vf.ideal_v(3)
    r = FlockRenderer(SMALL)
    with pytest.warns(RuntimeWarning, match="display"):
        r.human(pos, vel)
    r.human(pos, vel)  # warned once; still no crash
    r.close()
    strict = FlockRenderer(SMALL, on_headless="raise")
    with pytest.raises(HeadlessDisplayError, match="rgb_array"):
        strict.show(strict.draw(pos, vel))


def test_window_shows_frames_when_a_backend_is_interactive(monkeypatch):
    mpl = pytest.importorskip("matplotlib")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    import vformation_env.rendering.window as window

    # pretend Agg can open a window: the code path of a desktop session, headless
    monkeypatch.setattr(window, "_interactive_backend", lambda backend: True)
    pos, vel = vf.ideal_v(3)
    r = FlockRenderer(SMALL, fps=1000)
    first = r.draw(pos, vel)
    second = r.draw(pos + vel, vel)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "FigureCanvasAgg is non-interactive"
        r.show(first)
        r.show(second)
        np.testing.assert_array_equal(np.asarray(r._window._im.get_array()), second)
        plt.close(r._window._fig)  # the user closes the window: the next frame reopens it
        r.show(first)
        fig = r._window._fig
        assert plt.fignum_exists(fig.number)
    r.close()
    assert not plt.fignum_exists(fig.number)


# ----------------------------------------------------------------------------- animations
def _frames(n, size=SMALL):
    pos, vel = vf.ideal_v(5, heading=0.5)
    r = FlockRenderer(size)
    return [r.draw(pos + k * vel, vel, info={"t": k}) for k in range(n)]


def test_gif_has_one_frame_per_step(tmp_path):
    frames = _frames(6)
    out = save_animation(frames, tmp_path / "sub" / "a.gif", fps=10)
    assert out.exists()
    with Image.open(out) as im:
        assert im.n_frames == 6
        assert im.size == SMALL
        assert im.info["duration"] == 100
        im.seek(3)
        back = np.asarray(im.convert("RGB"), dtype=float)
    assert np.abs(back - frames[3]).mean() < 6  # a 256-colour palette per frame


def test_save_animation_rejects_bad_input(tmp_path):
    frames = _frames(2)
    with pytest.raises(ValueError, match="suffix|end in"):
        save_animation(frames, tmp_path / "a.avi")
    with pytest.raises(ValueError, match="empty"):
        save_animation([], tmp_path / "a.gif")
    with pytest.raises(ValueError, match="shape"):
        save_animation([frames[0], frames[1][:-1]], tmp_path / "a.gif")
    with pytest.raises(ValueError, match="uint8"):
        save_animation([frames[0].astype(float)], tmp_path / "a.gif")
    with pytest.raises(ValueError, match="fps"):
        save_animation(frames, tmp_path / "a.gif", fps=0)


def test_mp4_needs_an_encoder(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(DependencyNotInstalled, match="pip install imageio-ffmpeg"):
        save_animation(_frames(2), tmp_path / "a.mp4")


def test_mp4_is_written_when_an_encoder_is_installed(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    out = save_animation(_frames(4, size=(161, 121)), tmp_path / "a.mp4", fps=5)
    assert out.stat().st_size > 1000


def test_record_episode_and_recorder(tmp_path):
    spec = make_game_spec("rdg", M=0.8, attack_steps=4, recovery_steps=1)
    game = Game(spec)
    rng = np.random.default_rng(7)
    s = game.reset(rng)
    rec = EpisodeRecorder()
    rec.add(s.pos, s.vel, s.alive, info={"t": 0})
    while not game.done:
        disp = random_displacement(game.state.alive, spec.R, spec.M, rng)
        rec(game.step(None, disp), {"horizon": 1}, {})
    assert len(rec) == 6
    assert rec.states[1][4]["horizon"] == 1 and rec.states[1][3].any()
    with Image.open(rec.save(tmp_path / "rec.gif", size=SMALL, title="RDG")) as im:
        assert im.n_frames == 6
    # plain tuples, short or full
    pos, vel = vf.ideal_v(4)
    states = [(pos + k * vel, vel) for k in range(3)] + [(pos, vel, None, None, {"J": 0.5})]
    with Image.open(record_episode(states, tmp_path / "e.gif", size=SMALL)) as im:
        assert im.n_frames == 4
    with pytest.raises(ValueError, match="states"):
        record_episode([(pos,)], tmp_path / "bad.gif", size=SMALL)


# ----------------------------------------------------------------------- game figures
def _rotate(vel, degrees):
    a = math.radians(degrees)
    rot = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
    return vel @ rot  # rows rotated by +degrees


def test_energy_figure_counts_steps_out_of_v_and_energy_so_far():
    spec = make_game_spec("energy", M=0.8, attack_steps=4, recovery_steps=2, max_out_of_v=3)
    game = Game(spec)
    rng = np.random.default_rng(3)
    states = [game.reset(rng)]
    while not game.done:
        disp = random_displacement(game.state.alive, spec.R, spec.M, rng)
        states.append(game.step(None, disp).state)
    hud = GameHud(spec)
    out, energy = 0, 0.0
    for t, s in enumerate(states):
        info = hud.update(s.pos, s.vel, s.alive, {"t": t})
        terms = fitness(s.pos, s.vel, s.alive, spec.flock)
        out += int(terms.J >= spec.flock.phi)
        energy += float(terms.ub) - 1.0
        assert info["J"] == float(terms.J) and info["ub"] == float(terms.ub)
        assert info["out_of_v"] == out and info["energy"] == pytest.approx(energy, abs=1e-12)
    assert out > 3 and (info["max_out_of_v"], info["max_energy"]) == (3, 15.0)
    lines, _, broken = FlockRenderer()._hud_text(s.pos, s.vel, s.alive, info, spec.flock)
    assert f"out of V {out}/3" in lines[0] and f"E {energy:.3g}/15" in lines[-1] and broken
    hud.reset()
    assert hud.update(states[0].pos, states[0].vel, info={"t": 0})["out_of_v"] == 0


def test_heading_figure_is_dheading_from_the_first_state():
    spec = make_game_spec("heading", theta_max=15.0)
    pos, vel = vf.ideal_v(7, heading=0.4)
    hud = GameHud(spec)
    assert hud.update(pos, vel, info={"t": 0})["dheading"] == pytest.approx(0.0, abs=1e-9)
    info = hud.update(pos, _rotate(vel, 10.0), info={"t": 1})
    assert info["dheading"] == pytest.approx(10.0) and info["theta_max"] == 15.0
    r = FlockRenderer()
    lines, _, broken = r._hud_text(pos, vel, np.ones(7, bool), info, spec.flock)
    assert "dheading +10.0/15 deg" in lines[-1] and not broken
    info = hud.update(pos, _rotate(vel, -20.0), info={"t": 2})
    assert info["dheading"] == pytest.approx(-20.0)
    assert r._hud_text(pos, vel, np.ones(7, bool), info, spec.flock)[2]  # |dheading| > 15
    # the bar shows it: the frame differs from one without the figure only there
    plain, shown = r.draw(pos, vel, info={"t": 2}), r.draw(pos, vel, info=info)
    bar = r._bar_height
    assert not np.array_equal(plain[:bar], shown[:bar])
    np.testing.assert_array_equal(plain[bar + 2 :], shown[bar + 2 :])


def test_collision_figure_closest_pair_and_the_adversary_drawn_apart():
    spec = make_game_spec("collision", channel="bird", adversary=3)
    pos, vel = vf.ideal_v(7)
    pos[5] = pos[6] + (0.1, 0.05)  # birds 6 and 7 closer than d_danger = 0.25
    info = GameHud(spec).update(pos, vel, info={"t": 0})
    pairs = np.hypot(*(pos[:, None] - pos[None]).transpose(2, 0, 1))
    closest = pairs[np.triu_indices(7, 1)].min()
    assert info["mindist"] == pytest.approx(closest) and info["d_danger"] == 0.25
    assert info["adversary"] == 3
    r = FlockRenderer()
    lines, _, broken = r._hud_text(pos, vel, np.ones(7, bool), info, spec.flock)
    assert f"dmin {closest:.3g}/0.25" in lines[-1] and "adversary 3" in lines[-1] and broken
    # mindist from the state when only d_danger is given (no fitness call needed)
    lines, _, _ = r._hud_text(pos, vel, np.ones(7, bool), {"J": 1.0, "d_danger": 0.25}, spec.flock)
    assert f"dmin {closest:.3g}/0.25" in lines[-1]
    pos2, vel2 = vf.ideal_v(7)
    frame = r.draw(pos2, vel2, info={"adversary": 3})
    assert _near(_pixel(frame, r.view, pos2[2]), STYLE.adversary)
    assert _near(_pixel(frame, r.view, pos2[1]), STYLE.bird)
    for bad in (0, 8, 2.0, True):
        with pytest.raises(ValueError, match="adversary"):
            r.draw(pos2, vel2, info={"adversary": bad})
    with pytest.raises(ValueError, match="spec"):
        GameHud("collision")
    # a game without a figure adds nothing
    assert GameHud(make_game_spec("rdg")).update(pos2, vel2, info={"t": 0}) == {"t": 0}


def test_record_episode_with_the_game_figure(tmp_path):
    spec = make_game_spec("heading", attack_steps=2, recovery_steps=1)
    pos, vel = vf.ideal_v(7)
    states = [(pos + k * vel, _rotate(vel, 8.0 * k)) for k in range(3)]
    seen = []

    class Spy(FlockRenderer):
        def draw(self, *args, **kwargs):
            seen.append(kwargs["info"])
            return super().draw(*args, **kwargs)

    path = record_episode(states, tmp_path / "h.gif", renderer=Spy(SMALL), game=spec)
    with Image.open(path) as im:
        assert im.n_frames == 3
    assert [round(i["dheading"], 6) for i in seen] == [0.0, 8.0, 16.0]


# ----------------------------------------------------------------------------- plots
def _png_ok(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 5000
    with Image.open(path) as im:
        assert im.size[0] > 200 and im.size[1] > 200
        assert np.asarray(im.convert("L")).std() > 5


def test_plots_write_png_files(tmp_path):
    pytest.importorskip("matplotlib")
    from vformation.plots import plot_durations, plot_horizons, plot_success_rates

    rows = [
        {"label": "bird 4", "success_rate": 0.98, "ci_low": 0.95, "ci_high": 0.995,
         "paper_success": 0.999, "runs": 200},
        {"label": "birds 3,4", "success_rate": 0.1, "clopper_pearson": (0.05, 0.18),
         "paper_success": 0.02},
        {"label": "energy attack", "success_rate": 0.5, "ci_low": 0.4, "ci_high": 0.6,
         "paper_success": None},
    ]  # fmt: skip
    _png_ok(plot_success_rates(rows, tmp_path / "plots" / "s.png", title="t"))
    records = {
        "bird 4": [{"won": True, "duration": d} for d in (3, 5, 6, 9)] + [{"won": False}],
        "bird 2": [2.0, 4.0, None],
        "birds 2,3": [{"won": False, "duration": None}],
    }
    _png_ok(plot_durations(records, tmp_path / "d.png", paper_means={"bird 4": 12.75}))
    j_trace = [4, 2, 1, 0.3, 0.01, 2e-3, 5e-4]
    _png_ok(plot_horizons([1, 2, 3, 5, 2, 1], tmp_path / "h.png", J=j_trace, phi=1e-3, h_max=5))
    _png_ok(plot_horizons([1, 1, 2], tmp_path / "h2.png"))


def test_plots_reject_bad_rows(tmp_path):
    pytest.importorskip("matplotlib")
    from vformation.plots import plot_durations, plot_horizons, plot_success_rates

    row = {"label": "x", "success_rate": 99.0, "ci_low": 98.0, "ci_high": 100.0}
    with pytest.raises(ValueError, match="fractions, not percent"):
        plot_success_rates([row], tmp_path / "s.png")
    row = {"label": "x", "success_rate": 0.5, "ci_low": 0.6, "ci_high": 0.7}
    with pytest.raises(ValueError, match="ci_low <= success_rate"):
        plot_success_rates([row], tmp_path / "s.png")
    with pytest.raises(ValueError, match="empty"):
        plot_success_rates([], tmp_path / "s.png")
    with pytest.raises(ValueError, match="paper_means"):
        plot_durations({"a": [1.0]}, tmp_path / "d.png", paper_means={"b": 2.0})
    with pytest.raises(ValueError, match="duration"):
        plot_durations({"a": [{"won": True}]}, tmp_path / "d.png")
    with pytest.raises(ValueError, match=">= 1"):
        plot_horizons([0, 1], tmp_path / "h.png")
    with pytest.raises(ValueError, match="J must have"):
        plot_horizons([1, 2], tmp_path / "h.png", J=[1.0])


def test_plots_without_matplotlib_name_the_pip_command(tmp_path, monkeypatch):
    from vformation.plots import plot_horizons

    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(DependencyNotInstalled, match="pip install"):
        plot_horizons([1, 2], tmp_path / "h.png")
