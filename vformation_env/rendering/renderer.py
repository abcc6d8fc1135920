"""Drawing one frame: the field background, birds with wings, velocity and
displacement arrows, view cones, bird numbers, the heads-up line and the legend.

:class:`FlockRenderer` puts together the pieces of the package: the field
(:mod:`~vformation_env.rendering.field`), the framing
(:mod:`~vformation_env.rendering.camera`), the look
(:mod:`~vformation_env.rendering.style`) and the window
(:mod:`~vformation_env.rendering.window`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.config import FlockConfig, check_real
from vformation_env.fitness import as_flock_arrays, fitness
from vformation_env.rendering.camera import Camera, View, _check_size
from vformation_env.rendering.field import flock_heading, upwash_field
from vformation_env.rendering.style import (
    DEFAULT_SIZE,
    RENDER_FPS,
    RENDER_MODES,
    TEXT_WHITE,
    FlockStyle,
    colour_lut,
    load_font,
    require_pillow,
)
from vformation_env.rendering.window import _Window
from vformation_env.trace import min_pair_distance

__all__ = ["FlockRenderer"]


class FlockRenderer:
    """Draws frames of a flock and shows them in a window.

    Parameters
    ----------
    size : (int, int), default ``(640, 480)``
        Frame ``(width, height)`` in pixels, each in ``[64, 8192]``.
    style : FlockStyle, optional
    camera : Camera, optional
        The view rule; default ``Camera(size)``. Its size must equal ``size``.
    fps : float, default ``RENDER_FPS``
        Pace of the window in :meth:`show`.
    on_headless : {"warn", "raise"}, default "warn"
        What :meth:`show` does when no window can be opened: warn once and show
        nothing, or raise :class:`HeadlessDisplayError`.

    Raises
    ------
    gymnasium.error.DependencyNotInstalled
        When Pillow is missing.

    Examples
    --------
    >>> import vformation_env as vf
    >>> from vformation_env.rendering import FlockRenderer
    >>> pos, vel = vf.ideal_v(7)
    >>> r = FlockRenderer()
    >>> frame = r.draw(pos, vel, info={"t": 0})
    >>> frame.shape, frame.dtype
    ((480, 640, 3), dtype('uint8'))
    >>> px, py = r.view.world_to_pixel(pos[3])  # where bird 4 was drawn
    >>> bool(frame[int(py), int(px), 0] > 150)  # its red body
    True
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(
        self,
        size: tuple[int, int] = DEFAULT_SIZE,
        *,
        style: FlockStyle | None = None,
        camera: Camera | None = None,
        fps: float = RENDER_FPS,
        on_headless: Literal["warn", "raise"] = "warn",
    ) -> None:
        self._Image, self._ImageDraw, self._ImageFont = require_pillow()
        self.size = _check_size(size)
        self.style = style if style is not None else FlockStyle()
        if not isinstance(self.style, FlockStyle):
            raise ValueError(f"style must be a FlockStyle, got {type(style).__name__}")
        font_px = self.style.font_px or max(10, round(self.size[1] / 36))
        self._font = load_font(self._ImageFont, font_px)
        self._bar_height = round(1.7 * font_px)
        if camera is None:
            camera = Camera(self.size, margin_px=(8, self._bar_height + 8, 2 * font_px + 4))
        if not isinstance(camera, Camera) or camera.size != self.size:
            raise ValueError(f"camera must be a Camera of size {self.size}")
        self.camera = camera
        self.fps = check_real("fps", fps, low=0.0, high=1000.0, low_open=True)
        if on_headless not in ("warn", "raise"):
            raise ValueError(f"on_headless must be 'warn' or 'raise', got {on_headless!r}")
        self.on_headless = on_headless
        self.view: View | None = None
        self._lut = colour_lut(self.style.field_stops)
        self._field_key: tuple | None = None
        self._field_image: Any = None
        self._window: _Window | None = None
        self._legend: Any = None

    # ------------------------------------------------------------------ public
    def reset(self) -> None:
        """Start a new episode: the next frame chooses its scale afresh."""
        self.camera.reset()
        self.view = None

    def draw(
        self,
        pos: ArrayLike,
        vel: ArrayLike,
        alive: ArrayLike | None = None,
        *,
        disp: ArrayLike | None = None,
        info: Mapping[str, Any] | None = None,
        config: FlockConfig | None = None,
        ghost: ArrayLike | None = None,
    ) -> NDArray[np.uint8]:
        """Draw one state.

        Parameters
        ----------
        pos, vel : array_like, shape ``(B, 2)``
            Positions and velocities (world units, units per step).
        alive : array_like of bool, shape ``(B,)``, optional
            Birds in the flock; the others are drawn faded. Default: all.
        disp : array_like, shape ``(B, 2)``, optional
            The attacker's displacements applied in the step that produced this
            state: each non-zero one is drawn as an arrow of length
            ``disp_scale * |disp|`` that ends at the edge of the bird's body.
        info : mapping, optional
            Heads-up values, all optional: ``"t"`` (or ``"step"``), ``"J"``,
            ``"vm"``, ``"cv"``, ``"ub"`` (computed from the state when ``J`` is
            absent), ``"horizon"`` (the horizon AMPC used) and ``"title"`` (text).
            The game's own figure (``docs/games.md``), each shown when given:
            ``"out_of_v"`` and ``"max_out_of_v"`` (counted steps with ``J >= phi``
            so far, and the budget ``K``), ``"energy"`` and ``"max_energy"`` (the
            counted ``sum(UB - 1)`` so far, and ``E_max``): the energy game;
            ``"dheading"`` and ``"theta_max"`` (degrees): the heading game;
            ``"mindist"`` (computed from the state when absent and ``"d_danger"`` is
            given) and ``"d_danger"``: the collision game; ``"adversary"`` (bird
            number ``1..B``), drawn in ``style.adversary``. A broken bound shows
            "bound broken" on the right. :class:`~vformation_env.rendering.GameHud`
            keeps these figures over an episode.
        config : FlockConfig, optional
            Model constants (``w`` for the wings, ``theta`` for the cones, the field,
            ``phi``); the paper's defaults when omitted.
        ghost : array_like, shape ``(B, 2)``, optional
            The positions the controller is shown (the collision game's spoofing):
            each bird shown away from where it is gets a hollow outline there, joined
            to its body by a thin line.

        Returns
        -------
        ndarray of uint8, shape ``(H, W, 3)``
        """
        cfg = config if config is not None else FlockConfig()
        if not isinstance(cfg, FlockConfig):
            raise ValueError(f"config must be a FlockConfig, got {type(config).__name__}")
        pos_a, vel_a, alive_a = as_flock_arrays(pos, vel, alive, min_birds=1)
        if pos_a.ndim != 2:
            raise ValueError(f"pos must have shape (B, 2) (one flock), got {pos_a.shape}")
        alive_a = np.ascontiguousarray(alive_a)
        disp_a = None
        if disp is not None:
            disp_a = np.asarray(disp, dtype=np.float64)
            if disp_a.shape != pos_a.shape or not np.all(np.isfinite(disp_a)):
                raise ValueError(f"disp must be a finite array of shape {pos_a.shape}")
        ghost_a = None
        if ghost is not None:
            ghost_a = np.asarray(ghost, dtype=np.float64)
            if ghost_a.shape != pos_a.shape or not np.all(np.isfinite(ghost_a)):
                raise ValueError(f"ghost must be a finite array of shape {pos_a.shape}")
        if info is not None and not isinstance(info, Mapping):
            raise ValueError(f"info must be a mapping (dict), got {type(info).__name__}")
        adversary = _adversary(info or {}, len(pos_a))
        shown = pos_a[alive_a] if np.any(alive_a) else pos_a
        view = self.camera.update(shown)
        self.view = view
        heading = flock_heading(vel_a, alive_a)

        ss = 2 if self.style.antialias else 1
        img = self._background(pos_a, vel_a, alive_a, cfg, view, heading, ss)
        draw = self._ImageDraw.Draw(img, "RGBA")
        self._draw_birds(draw, view, ss, pos_a, vel_a, alive_a, disp_a, cfg, heading, adversary)
        if ghost_a is not None:
            self._draw_ghosts(draw, view, ss, pos_a, alive_a, ghost_a)
        if ss > 1:
            img = img.reduce(ss)
        draw = self._ImageDraw.Draw(img, "RGBA")
        if self.style.labels:
            self._draw_labels(draw, view, pos_a, vel_a, alive_a, heading)
        if self.style.hud:
            self._draw_hud(draw, pos_a, vel_a, alive_a, info or {}, cfg)
        if self.style.legend:
            self._draw_legend(img, draw, view)
        return np.array(img, dtype=np.uint8)  # a writable copy

    def human(self, *args: Any, **kwargs: Any) -> None:
        """Draw a state (same arguments as :meth:`draw`) and show it in the window."""
        self.show(self.draw(*args, **kwargs))

    def show(self, frame: ArrayLike) -> None:
        """Show a frame ``(H, W, 3)`` uint8 in a matplotlib window, paced to ``fps``.

        Without a display this warns once and returns (``on_headless="warn"``) or
        raises :class:`HeadlessDisplayError` (``on_headless="raise"``).
        """
        img = np.asarray(frame)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"frame must be an (H, W, 3) uint8 array, got {img.shape} {img.dtype}")
        if self._window is None:
            self._window = _Window(self.fps, self.on_headless)
        self._window.show(img)

    def close(self) -> None:
        """Close the window, if one is open."""
        if self._window is not None:
            self._window.close()
            self._window = None

    # ------------------------------------------------------------------ drawing
    def _background(self, pos, vel, alive, cfg, view, heading, ss):
        width, height = self.size
        key = (
            pos.tobytes(),
            vel.tobytes(),
            alive.tobytes(),
            view,
            cfg,
            ss,
            self.style.field,
        )
        if key == self._field_key:
            return self._field_image.copy()
        if self.style.field:
            cell = self.style.field_cell_px
            gw, gh = -(-width // cell), -(-height // cell)
            # centres of the grid cells, in pixels of the final frame
            px = (np.arange(gw) + 0.5) * cell
            py = (np.arange(gh) + 0.5) * cell
            grid = np.stack(np.meshgrid(px, py), axis=-1)
            values = upwash_field(view.pixel_to_world(grid), pos, vel, alive, cfg, heading)
            idx = np.clip(np.rint((values + 1.0) * 127.5), 0, 255).astype(np.uint8)
            small = self._Image.fromarray(self._lut[idx])  # (h, w, 3) uint8: RGB
            img = small.resize(
                (width, height),
                self._Image.Resampling.BILINEAR,
                box=(0.0, 0.0, width / cell, height / cell),
            )
            if ss > 1:  # the field is smooth: doubling its pixels loses nothing
                img = img.resize((width * ss, height * ss), self._Image.Resampling.NEAREST)
        else:
            img = self._Image.new("RGB", (width * ss, height * ss), self.style.field_stops[1])
        self._field_key = key
        self._field_image = img.copy()
        return img

    def _draw_birds(self, draw, view, ss, pos, vel, alive, disp, cfg, heading, adversary=-1):
        st = self.style
        ppu = ss / view.upp  # pixels per world unit on the drawing canvas
        pix = view.world_to_pixel(pos) * ss
        spd = np.hypot(vel[:, 0], vel[:, 1])
        u = np.where(spd[:, None] > 0, vel / np.where(spd > 0, spd, 1.0)[:, None], heading)
        perp = np.stack([-u[:, 1], u[:, 0]], axis=1)
        # pixel directions: world y up, pixel y down
        u_px = u * np.array([1.0, -1.0])
        perp_px = perp * np.array([1.0, -1.0])
        r_body = max(st.body_radius * ppu, 3.0 * ss)
        wing_w = max(1, round(2.2 * ss))
        arrow_w = max(1, round(1.6 * ss))

        order = np.concatenate([np.flatnonzero(~alive), np.flatnonzero(alive)])
        if st.cones:
            length = st.cone_length * ppu
            edge = (*st.cone, 190)
            for i in np.flatnonzero(alive):
                ang = math.atan2(u_px[i, 1], u_px[i, 0])
                for side in (-1.0, 1.0):
                    a = ang + side * cfg.theta
                    end = pix[i] + length * np.array([math.cos(a), math.sin(a)])
                    _dashed(draw, pix[i], end, edge, max(1, ss), 3.0 * ss, 3.0 * ss)
        if disp is not None:
            mag = np.hypot(disp[:, 0], disp[:, 1])
            for i in np.flatnonzero((mag > 1e-9) & alive):
                d_hat = disp[i] * np.array([1.0, -1.0]) / mag[i]
                d_px = d_hat * min(mag[i] * st.disp_scale, st.arrow_max) * ppu
                tip = pix[i] - d_hat * (r_body + ss)
                _arrow(draw, tip - d_px, tip, (*st.attack, 255), max(2, round(3.0 * ss)), 6.5 * ss)
        for i in order:
            a = 255 if alive[i] else st.removed_alpha
            body = st.bird if alive[i] else st.removed
            if i == adversary:
                body = st.adversary
            wing = st.wing if alive[i] else st.removed
            arrow = st.arrow if alive[i] else st.removed
            p0 = pix[i]
            span = cfg.w * ppu * perp_px[i]
            draw.line([tuple(p0 - span), tuple(p0 + span)], fill=(*wing, a), width=wing_w)
            if spd[i] > 0 and st.arrow_scale > 0:
                start = p0 + u_px[i] * r_body
                tip = start + u_px[i] * min(spd[i] * st.arrow_scale, st.arrow_max) * ppu
                _arrow(draw, start, tip, (*arrow, a), arrow_w, 4.5 * ss)
            box = [p0[0] - r_body, p0[1] - r_body, p0[0] + r_body, p0[1] + r_body]
            draw.ellipse(box, fill=(*body, a), outline=(*st.wing, a), width=max(1, ss))

    def _draw_ghosts(self, draw, view, ss, pos, alive, ghost):
        """Hollow outlines where the controller sees the birds it is shown elsewhere."""
        st = self.style
        r_body = max(st.body_radius * ss / view.upp, 3.0 * ss)
        pix = view.world_to_pixel(pos) * ss
        seen = view.world_to_pixel(ghost) * ss
        away = alive & (np.hypot(*(ghost - pos).T) > 1e-9)
        for i in np.flatnonzero(away):
            draw.line([tuple(pix[i]), tuple(seen[i])], fill=(*st.attack, 200), width=max(1, ss))
            box = [seen[i][0] - r_body, seen[i][1] - r_body, seen[i][0] + r_body,
                   seen[i][1] + r_body]  # fmt: skip
            draw.ellipse(box, outline=(*st.attack, 255), width=max(2, 2 * ss))

    def _draw_labels(self, draw, view, pos, vel, alive, heading):
        st = self.style
        pix = view.world_to_pixel(pos)
        spd = np.hypot(vel[:, 0], vel[:, 1])
        u = np.where(spd[:, None] > 0, vel / np.where(spd > 0, spd, 1.0)[:, None], heading)
        back = -u * np.array([1.0, -1.0])
        offset = max(st.body_radius / view.upp, 3.0) + 0.6 * self._font.size
        for i in range(len(pos)):
            x, y = pix[i] + offset * back[i]
            a = 255 if alive[i] else st.removed_alpha + 40
            text = str(i + 1)
            draw.text((x + 1, y + 1), text, font=self._font, fill=(0, 0, 0, a), anchor="mm")
            draw.text((x, y), text, font=self._font, fill=(255, 255, 255, a), anchor="mm")

    def _hud_text(self, pos, vel, alive, info, cfg) -> tuple[list[str], bool, bool]:
        """The heads-up line from longest to shortest form, whether ``J < phi`` and
        whether a bound of the game is broken."""
        j_val = info.get("J")
        parts3 = [info.get("vm"), info.get("cv"), info.get("ub")]
        if j_val is None:
            try:
                terms = fitness(pos, vel, alive, cfg)
            except ValueError:  # a bird in the flock at zero speed
                terms = None
            if terms is not None:
                j_val = float(terms.J)
                parts3 = [float(terms.vm), float(terms.cv), float(terms.ub)]
        head = []
        t = info.get("t", info.get("step"))
        if t is not None:
            head.append(f"t {t}")
        tail = []
        h = info.get("horizon")
        if h is not None:
            tail.append(f"h {h}")
        spd = np.hypot(vel[alive, 0], vel[alive, 1])
        if spd.size:
            tail.append(f"speed {float(spd.mean()):.2f}")
        tail.append(f"birds {int(alive.sum())}/{len(alive)}")
        j_txt = [] if j_val is None else [f"J {_fmt(j_val)}"]
        sub = [
            f"{n} {_fmt(v)}"
            for n, v in zip(("VM", "CV", "UB"), parts3, strict=True)
            if v is not None
        ]
        long_j = [j_txt[0] + "  (" + "  ".join(sub) + ")"] if j_txt and sub else j_txt
        game, broken = _game_text(info, pos, alive)
        sep = "   "
        is_v = j_val is not None and math.isfinite(j_val) and j_val < cfg.phi
        forms = [head + long_j + game + tail, head + j_txt + game + tail, head + j_txt + game]
        return [sep.join(f) for f in forms], is_v, broken

    def _draw_hud(self, draw, pos, vel, alive, info, cfg):
        width, _ = self.size
        font = self._font
        forms, is_v, broken = self._hud_text(pos, vel, alive, info, cfg)
        bar_h = self._bar_height
        mid = bar_h / 2
        draw.rectangle([0, 0, width, bar_h], fill=(0, 0, 0, 150))
        right = width - 8
        for flag, text, colour in (
            (broken, "bound broken", (255, 110, 90, 255)),
            (is_v, "V-formation", (120, 230, 120, 255)),
        ):
            if flag:
                draw.text((right, mid), text, font=font, fill=colour, anchor="rm")
                right -= draw.textlength(text, font=font) + 12
        title = info.get("title")
        room = right - 8
        line = next((f for f in forms if draw.textlength(f, font=font) <= room), forms[-1])
        draw.text((8, mid), line, font=font, fill=TEXT_WHITE, anchor="lm")
        if title:
            room -= draw.textlength(line, font=font) + 16
            text = str(title)
            if room > 0 and draw.textlength(text, font=font) <= room:
                draw.text((right, mid), text, font=font, fill=(220, 220, 220, 255), anchor="rm")

    def _draw_legend(self, img, draw, view):
        width, height = self.size
        font = self._font
        y = height - max(10, round(0.8 * font.size))
        # scale bar: a round length of at most 80 px
        length = _nice_length(80.0 * view.upp)
        x0, x1 = 10, 10 + length / view.upp
        draw.line([(x0, y), (x1, y)], fill=TEXT_WHITE, width=2)
        for x in (x0, x1):
            draw.line([(x, y - 4), (x, y + 4)], fill=TEXT_WHITE, width=2)
        draw.text((x1 + 6, y), f"{length:g} units", font=font, fill=TEXT_WHITE, anchor="lm")
        if not self.style.field:
            return
        # colour key of the field, from downwash -1 to upwash +1
        key_w, key_h = 90, 8
        if self._legend is None:
            ramp = np.repeat(self._lut[np.linspace(0, 255, key_w).astype(np.uint8)][None], key_h, 0)
            self._legend = self._Image.fromarray(ramp)  # (h, w, 3) uint8: RGB
        kx = int(width - 16 - draw.textlength("upwash", font=font) - key_w)
        ky = int(y - key_h / 2)
        img.paste(self._legend, (kx, ky))
        draw.rectangle([kx - 1, ky - 1, kx + key_w, ky + key_h], outline=(255, 255, 255, 160))
        draw.text((kx - 6, y), "downwash", font=font, fill=TEXT_WHITE, anchor="rm")
        draw.text((kx + key_w + 6, y), "upwash", font=font, fill=TEXT_WHITE, anchor="lm")


def _adversary(info: Mapping[str, Any], n_birds: int) -> int:
    """The 0-based index of ``info["adversary"]`` (bird number ``1..B``); -1 when absent."""
    number = info.get("adversary")
    if number is None:
        return -1
    if isinstance(number, bool) or not isinstance(number, int | np.integer):
        raise ValueError(f"info['adversary'] must be a bird number in 1..{n_birds}, got {number!r}")
    if not 1 <= number <= n_birds:
        raise ValueError(f"info['adversary'] must be in 1..{n_birds}, got {number}")
    return int(number) - 1


def _game_text(info: Mapping[str, Any], pos: NDArray, alive: NDArray) -> tuple[list[str], bool]:
    """The game's figure on the heads-up line, and whether one of its bounds is broken."""
    parts: list[str] = []
    broken = False
    out, k_max = info.get("out_of_v"), info.get("max_out_of_v")
    if out is not None or k_max is not None:
        parts.append(f"out of V {_fmt_int(out)}/{_fmt_int(k_max)}")
        broken |= out is not None and k_max is not None and out > k_max
    energy, e_max = info.get("energy"), info.get("max_energy")
    if energy is not None or e_max is not None:
        parts.append(f"E {_fmt_short(energy)}/{_fmt_short(e_max)}")
        broken |= energy is not None and e_max is not None and energy > e_max
    dh, theta = info.get("dheading"), info.get("theta_max")
    if dh is not None or theta is not None:
        dh_txt = "-" if dh is None else f"{float(dh):+.1f}"
        parts.append(f"dheading {dh_txt}/{_fmt_short(theta)} deg")
        broken |= dh is not None and theta is not None and abs(dh) > theta
    d_min, d_danger = info.get("mindist"), info.get("d_danger")
    if d_min is None and d_danger is not None:
        d_min = float(min_pair_distance(pos, alive))  # NaN with fewer than two birds
    if d_min is not None or d_danger is not None:
        parts.append(f"dmin {_fmt_short(d_min)}/{_fmt_short(d_danger)}")
        broken |= d_min is not None and d_danger is not None and d_min < d_danger
    if info.get("adversary") is not None:
        parts.append(f"adversary {info['adversary']}")
    return (["  ".join(parts)] if parts else []), bool(broken)


def _fmt_int(x: Any) -> str:
    return "-" if x is None else str(int(x))


def _fmt_short(x: Any) -> str:
    if x is None:
        return "-"
    x = float(x)
    return f"{x:.3g}" if math.isfinite(x) and abs(x) < 1e4 else str(x)


def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    if x != 0 and (abs(x) < 1e-2 or abs(x) >= 1e4):
        return f"{x:.3e}"
    return f"{x:.3f}"


def _nice_length(x: float) -> float:
    """The largest of 1, 2, 5 times a power of ten not above ``x``."""
    p = 10.0 ** math.floor(math.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * p <= x:
            return m * p
    return p


def _arrow(draw, start, tip, colour, width, head):
    start = np.asarray(start, dtype=np.float64)
    tip = np.asarray(tip, dtype=np.float64)
    d = tip - start
    n = math.hypot(d[0], d[1])
    if n < 1e-9:
        return
    d /= n
    head = min(head, 0.6 * n)
    base = tip - d * head
    nrm = np.array([-d[1], d[0]]) * head * 0.55
    draw.line([tuple(start), tuple(base)], fill=colour, width=width)
    draw.polygon([tuple(tip), tuple(base + nrm), tuple(base - nrm)], fill=colour)


def _dashed(draw, p0, p1, colour, width, dash, gap):
    d = np.asarray(p1, dtype=np.float64) - np.asarray(p0, dtype=np.float64)
    n = math.hypot(d[0], d[1])
    if n < 1e-9:
        return
    starts = np.arange(0.0, n, dash + gap)
    ends = np.minimum(starts + dash, n)
    a = np.asarray(p0) + np.outer(starts / n, d)
    b = np.asarray(p0) + np.outer(ends / n, d)
    for s, e in zip(a, b, strict=True):
        draw.line([tuple(s), tuple(e)], fill=colour, width=width)
