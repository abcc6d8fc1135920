"""Frames of a flock, drawn like the paper's Figure 2.

:class:`FlockRenderer` turns one state of the flock into an RGB image
(``(H, W, 3)`` uint8) and can show it in a window. What a frame shows:

* the **upwash field** of the flock as the background: at every point, the sum of
  the ``up_ij`` terms of ``SPEC.md`` section 2 that a virtual bird there would feel
  when flying with the flock's mean heading, capped at 1 like ``um_i`` (brighter =
  more upwash, darker = downwash, the middle tone = none; see :func:`upwash_field`);
* each **bird**: a red body, its wings (a bar of span ``2w`` across its heading) and
  its number ``1..B`` (left wing tip to right wing tip for an ideal V);
* its **velocity** as a black arrow from its body (as long as the distance it
  flies in one step);
* its **clear-view cone**, dotted: half-angle ``theta`` about the heading (the cone
  ``[pi/2 - theta, pi/2 + theta]`` measured from the lateral axis);
* the attacker's **displacements** of the step that produced the state, as orange
  arrows that end at the displaced bird;
* **removed** birds faded, without cone, taking no part in the field;
* a **heads-up line**: the step, ``J`` with its parts ``VM``, ``CV`` and ``UB``,
  "V-formation" when ``J < phi``, the horizon the controller used, the mean speed
  and the birds left; and a scale bar and a colour key at the bottom.

The view follows the flock: it is centred on the centroid of the birds in the flock
and keeps its scale (world units per pixel) until the flock grows past the frame or
shrinks to less than half of it (hysteresis), then eases to a new scale; see
:class:`Camera`. The transform of the last frame is :attr:`FlockRenderer.view`, so
callers can find where a bird was drawn (:meth:`View.world_to_pixel`).

Frames are drawn with Pillow: lines, polygons and text over a colour-mapped
background (the field on a grid of 4-pixel cells from a compiled kernel, cached per
state), at twice the size and reduced for smooth edges. That is about 40-50 frames
per second at the default size for a 7-bird V, and 35-50 for 15 birds, on one core
(``python -m benchmarks.render``). The window of :meth:`FlockRenderer.show` uses matplotlib.
Both come with the optional extra ``pip install "vformation[render]"``; they are
imported only when a renderer is built, and a missing one raises
:class:`gymnasium.error.DependencyNotInstalled` naming the pip command.

For environments
----------------
Build the renderer lazily (an env without ``render_mode`` does no drawing work) and
reset its view with the episode::

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def render(self):
        if self._renderer is None:
            self._renderer = FlockRenderer()
        frame = self._renderer.draw(pos, vel, alive, disp=disp, info=info, config=cfg)
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    # in reset(): if self._renderer is not None: self._renderer.reset()
    # in close(): if self._renderer is not None: self._renderer.close()

Without a display (CI, a server), :meth:`FlockRenderer.show` warns once and shows
nothing (``on_headless="warn"``, the default) or raises :class:`HeadlessDisplayError`
(``on_headless="raise"``).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, Literal

import numba
import numpy as np
from gymnasium.error import DependencyNotInstalled
from numpy.typing import ArrayLike, NDArray

from vformation_env.config import FlockConfig, check_int, check_real
from vformation_env.fitness import as_flock_arrays, fitness

__all__ = [
    "DEFAULT_SIZE",
    "RENDER_FPS",
    "RENDER_MODES",
    "Camera",
    "FlockRenderer",
    "FlockStyle",
    "HeadlessDisplayError",
    "View",
    "flock_heading",
    "require_pillow",
    "upwash_field",
]

#: Frames per second of a rendered episode (one frame per step): ``metadata["render_fps"]``.
RENDER_FPS = 10
#: Default frame size ``(width, height)`` in pixels.
DEFAULT_SIZE = (640, 480)
#: Render modes a flock environment supports: ``metadata["render_modes"]``.
RENDER_MODES = ("human", "rgb_array")

_PIP_RENDER = 'pip install "vformation[render]"'
_SQRT2_8 = 8.0 * math.sqrt(2.0)
_EXP_CUTOFF = 40.0  # exp(-q) below 5e-18 for q > 40, as in fitness.py
_ERF_SATURATED = 6.0  # erf(z) == 1.0 in double precision for z >= 6
_WHITE = (255, 255, 255, 235)


class HeadlessDisplayError(RuntimeError):
    """No window can be opened (no display, or a non-interactive matplotlib backend)."""


def require_pillow():
    """Import Pillow's ``Image``, ``ImageDraw`` and ``ImageFont`` modules.

    Raises
    ------
    gymnasium.error.DependencyNotInstalled
        When Pillow is missing, with the pip command that installs it.
    """
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError as err:
        raise DependencyNotInstalled(
            f"drawing flock frames needs Pillow: run `{_PIP_RENDER}` (or `pip install pillow`)"
        ) from err
    return Image, ImageDraw, ImageFont


# ----------------------------------------------------------------------------- the field
@numba.njit(cache=True, nogil=True, error_model="numpy")
def _field_kernel(pt_ahead, pt_lat, bird_ahead, bird_lat, bird_cos, w, d0, lam, out):
    """``out[p] = min(sum_j up_pj, 1)`` for points and birds given in heading coordinates.

    The arithmetic and the negligible-term cut-offs are those of ``state_fitness``.
    """
    lat_up = 2.0 * w - lam
    lat_down = w - lam
    for p in range(pt_ahead.shape[0]):
        total = 0.0
        for j in range(bird_ahead.shape[0]):
            ahead = bird_ahead[j] - pt_ahead[p] + 0.0  # + 0.0 turns -0.0 into +0.0
            if ahead < 0.0:
                continue  # the bird is behind the point: no up/downwash there
            lat = abs(bird_lat[j] - pt_lat[p])
            if lat >= lat_down:
                if ahead > 0.0:
                    dl = lat - lat_up
                    da = ahead - d0
                    q = 2.5 * (dl * dl + da * da)
                    if q < _EXP_CUTOFF:
                        z = _SQRT2_8 * (lat - lat_down)
                        sm = 1.0 if z >= _ERF_SATURATED else math.erf(z)
                        total += bird_cos[j] * sm * math.exp(-q)
            else:
                q = 0.5 * (lat * lat / 0.3 + ahead * ahead / 0.7)
                if q < _EXP_CUTOFF:
                    total += math.erf(_SQRT2_8 * (lat - lat_down)) * math.exp(-q)
        out[p] = min(total, 1.0)


def flock_heading(vel: ArrayLike, alive: ArrayLike | None = None) -> NDArray[np.float64]:
    """The flock's mean heading: the normalised mean of the unit velocities in the flock.

    Parameters
    ----------
    vel : array_like, shape ``(B, 2)``
    alive : array_like of bool, shape ``(B,)``, optional

    Returns
    -------
    ndarray, shape ``(2,)``
        A unit vector; ``(1, 0)`` when the headings cancel out or no bird moves.
    """
    v = np.asarray(vel, dtype=np.float64).reshape(-1, 2)
    m = np.ones(len(v), bool) if alive is None else np.asarray(alive, bool).reshape(-1)
    spd = np.hypot(v[:, 0], v[:, 1])
    ok = m & (spd > 0)
    if not np.any(ok):
        return np.array([1.0, 0.0])
    mean = (v[ok] / spd[ok, None]).mean(axis=0)
    norm = math.hypot(mean[0], mean[1])
    if norm < 1e-9:
        return np.array([1.0, 0.0])
    return mean / norm


def upwash_field(
    xy: ArrayLike,
    pos: ArrayLike,
    vel: ArrayLike,
    alive: ArrayLike | None = None,
    config: FlockConfig | None = None,
    heading: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Upwash felt by a virtual bird at each point, flying with the flock's heading.

    For a virtual bird ``i`` at point ``g`` with unit heading ``u`` this is
    ``min(sum_j up_ij, 1)`` over the birds ``j`` in the flock, with ``up_ij`` the term
    of ``SPEC.md`` section 2 (the formulas of :mod:`vformation_env.fitness`):
    ``ahead = u . (x_j - g)``, ``lat = |u_perp . (x_j - g)|``, a positive upwash
    bump ``cos(u, v_j) erf(8 sqrt2 (lat - (w - lambda))) exp(...)`` when
    ``ahead > 0`` and ``lat >= w - lambda``, a negative downwash bump when
    ``ahead >= 0`` and ``lat < w - lambda``. Values lie in ``[-B, 1]``; a value below
    ``-1`` needs overlapping downwash. Birds with zero speed (no heading) add nothing.

    In a frame this shows each bird's wake as a dark streak right behind it and its
    two upwash slots (``d0`` behind, ``2w - lambda`` to either side) as bright spots;
    a follower sitting in a slot hides the spot's rear half with its own wake.

    Parameters
    ----------
    xy : array_like, shape ``(..., 2)``
        Points (world units).
    pos, vel : array_like, shape ``(B, 2)``
        The flock.
    alive : array_like of bool, shape ``(B,)``, optional
        Birds in the flock (default: all); the others add nothing.
    config : FlockConfig, optional
        Supplies ``w``, ``d0`` and ``lam``.
    heading : array_like, shape ``(2,)``, optional
        Heading of the virtual bird (normalised here); default :func:`flock_heading`.

    Returns
    -------
    ndarray, shape ``xy.shape[:-1]``
    """
    c = config or FlockConfig()
    pos_a, vel_a, alive_a = as_flock_arrays(pos, vel, alive, min_birds=1)
    if pos_a.ndim != 2:
        raise ValueError(f"pos must have shape (B, 2), got {pos_a.shape}")
    pts = np.asarray(xy, dtype=np.float64)
    if pts.shape[-1:] != (2,):
        raise ValueError(f"xy must have shape (..., 2), got {pts.shape}")
    if heading is None:
        u = flock_heading(vel_a, alive_a)
    else:
        u = np.asarray(heading, dtype=np.float64).reshape(-1)
        norm = math.hypot(u[0], u[1]) if u.shape == (2,) else 0.0
        if not math.isfinite(norm) or norm == 0.0:
            raise ValueError(f"heading must be a finite non-zero vector, got {heading!r}")
        u = u / norm
    spd = np.hypot(vel_a[:, 0], vel_a[:, 1])
    birds = alive_a & (spd > 0)
    out_shape = pts.shape[:-1]
    if not np.any(birds):
        return np.zeros(out_shape)
    # coordinates along (ahead) and across (lat) the common heading: the ahead and
    # lat of a pair are differences of the bird's and the point's coordinates
    u_perp = np.array([-u[1], u[0]])
    g = pts.reshape(-1, 2)
    out = np.empty(g.shape[0])
    _field_kernel(
        np.ascontiguousarray(g @ u),
        np.ascontiguousarray(g @ u_perp),
        np.ascontiguousarray(pos_a[birds] @ u),
        np.ascontiguousarray(pos_a[birds] @ u_perp),
        np.ascontiguousarray((vel_a[birds] @ u) / spd[birds]),
        c.w,
        c.d0,
        c.lam,
        out,
    )
    return out.reshape(out_shape)


# ----------------------------------------------------------------------------- the view
@dataclass(frozen=True)
class View:
    """A world-to-pixel transform: ``center`` is drawn at the middle of the frame.

    Pixel coordinates are ``(x, y)`` = (column, row), continuous: pixel ``(c, r)``
    covers ``[c, c + 1) x [r, r + 1)``, so ``frame[int(y), int(x)]`` is the pixel
    under a point. World ``y`` points up, pixel ``y`` down.

    Attributes
    ----------
    center : (float, float)
        World point at the centre of the frame.
    upp : float
        World units per pixel.
    size : (int, int)
        Frame ``(width, height)``.
    """

    center: tuple[float, float]
    upp: float
    size: tuple[int, int]

    def world_to_pixel(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Pixel coordinates ``(..., 2)`` of world points ``(..., 2)``."""
        p = np.asarray(xy, dtype=np.float64)
        px = (p[..., 0] - self.center[0]) / self.upp + 0.5 * self.size[0]
        py = 0.5 * self.size[1] - (p[..., 1] - self.center[1]) / self.upp
        return np.stack([px, py], axis=-1)

    def pixel_to_world(self, px: ArrayLike) -> NDArray[np.float64]:
        """World points ``(..., 2)`` of pixel coordinates ``(..., 2)``."""
        q = np.asarray(px, dtype=np.float64)
        x = (q[..., 0] - 0.5 * self.size[0]) * self.upp + self.center[0]
        y = (0.5 * self.size[1] - q[..., 1]) * self.upp + self.center[1]
        return np.stack([x, y], axis=-1)

    @property
    def pixels_per_unit(self) -> float:
        """Pixels per world unit, ``1 / upp``."""
        return 1.0 / self.upp


class Camera:
    """Follows the flock: centred on its centroid, with a stable, smoothed scale.

    The scale (world units per pixel) needed to fit every bird in the flock, plus
    ``pad`` world units around it, inside the frame less ``margin_px`` (and the
    heads-up bar) is ``need``. The first frame uses ``headroom * need``. Later
    frames keep their scale while ``need / upp`` stays in ``[zoom_in_at,
    zoom_out_at]``; outside it the target becomes ``headroom * need`` again and the
    scale moves a fraction ``smoothing`` of the way there each frame, never below
    ``need`` (no bird in the flock leaves the frame).

    Parameters
    ----------
    size : (int, int)
        Frame ``(width, height)`` in pixels.
    min_extent : float, default 8.0
        Smallest world extent shown across the shorter side (so two birds side by
        side are not drawn huge).
    pad : float, default 2.0
        World units kept around the flock (wings, arrows).
    margin_px : (left/right, top, bottom) pixels, default ``(8, 30, 26)``
        Pixels kept free at the edges (the heads-up bar on top, the scale bar below).
    headroom : float, default 1.3
    zoom_out_at, zoom_in_at : float, default 0.95, 0.5
    smoothing : float, default 0.35
    """

    def __init__(
        self,
        size: tuple[int, int] = DEFAULT_SIZE,
        *,
        min_extent: float = 8.0,
        pad: float = 2.0,
        margin_px: tuple[int, int, int] = (8, 30, 26),
        headroom: float = 1.3,
        zoom_out_at: float = 0.95,
        zoom_in_at: float = 0.5,
        smoothing: float = 0.35,
    ) -> None:
        self.size = _check_size(size)
        self.min_extent = check_real("min_extent", min_extent, low=0.0, low_open=True)
        self.pad = check_real("pad", pad, low=0.0)
        if not isinstance(margin_px, tuple | list) or len(margin_px) != 3:
            raise ValueError(f"margin_px must be (side, top, bottom) pixels, got {margin_px!r}")
        self.margin_px = tuple(
            check_int(f"margin_px[{k}]", m, low=0) for k, m in enumerate(margin_px)
        )
        self.headroom = check_real("headroom", headroom, low=1.0)
        self.zoom_out_at = check_real("zoom_out_at", zoom_out_at, low=0.0, high=1.0, low_open=True)
        self.zoom_in_at = check_real(
            "zoom_in_at", zoom_in_at, low=0.0, high=self.zoom_out_at, high_open=True
        )
        self.smoothing = check_real("smoothing", smoothing, low=0.0, high=1.0, low_open=True)
        width, height = self.size
        side, top, bottom = self.margin_px
        if 2 * side >= width or 2 * max(top, bottom) >= height:
            raise ValueError(f"margin_px {margin_px!r} leaves no room in a frame of {self.size}")
        self._upp: float | None = None
        self._target: float | None = None

    def reset(self) -> None:
        """Forget the scale: the next frame chooses it afresh (call on a new episode)."""
        self._upp = None
        self._target = None

    def need(self, points: NDArray[np.float64], center: NDArray[np.float64]) -> float:
        """World units per pixel that fit ``points`` ``(N, 2)`` around ``center``."""
        width, height = self.size
        side, top, bottom = self.margin_px
        half_w = 0.5 * width - side
        half_h = 0.5 * height - max(top, bottom)
        ext = np.abs(points - center).max(axis=0) + self.pad if len(points) else np.zeros(2)
        floor = 0.5 * self.min_extent / min(half_w, half_h)
        return max(float(ext[0]) / half_w, float(ext[1]) / half_h, floor)

    def update(self, points: ArrayLike) -> View:
        """The view for a frame showing ``points`` ``(N, 2)`` (the birds in the flock)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        center = pts.mean(axis=0) if len(pts) else np.zeros(2)
        need = self.need(pts, center)
        if self._upp is None:
            self._upp = self._target = self.headroom * need
        else:
            ratio = need / self._upp
            if ratio > self.zoom_out_at or ratio < self.zoom_in_at:
                self._target = self.headroom * need
            assert self._target is not None
            self._upp += self.smoothing * (self._target - self._upp)
            if abs(self._upp - self._target) < 1e-3 * self._target:
                self._upp = self._target
            self._upp = max(self._upp, need)
        return View((float(center[0]), float(center[1])), float(self._upp), self.size)


# ----------------------------------------------------------------------------- the style
Colour = tuple[int, int, int]


@dataclass(frozen=True)
class FlockStyle:
    """How a frame looks. Lengths in world units unless the name ends in ``_px``.

    Parameters
    ----------
    body_radius : float, default 0.3
        Radius of a bird's body (drawn at least 3 px).
    cone_length : float, default 3.0
        Length of the drawn (dotted) clear-view cone edges.
    arrow_scale : float, default 1.0
        Length of a velocity arrow per unit of speed (1: the distance flown in one
        step). It starts at the edge of the body.
    disp_scale : float, default 2.0
        Length of a displacement arrow per unit of displacement (2: twice the push,
        which is at most ``M <= 1`` in the paper's games). It ends at the edge of
        the body.
    arrow_max : float, default 3.0
        Longest arrow drawn (world units); longer ones are cut to it (the heads-up
        line gives the mean speed).
    field : bool, default True
        Draw the upwash field as the background (else a flat background).
    field_cell_px : int, default 4
        The field is computed on a grid of this many pixels and smoothed up.
    labels, cones, hud, legend : bool, default True
        Bird numbers, clear-view cones, the heads-up line, the scale bar and colour key.
    antialias : bool, default True
        Draw at twice the size and reduce (smooth edges; about 1.5x the time).
    font_px : int or None, default None
        Text size; ``None`` scales it with the frame height.
    bird, wing, arrow, attack, cone, removed : RGB colours
    field_stops : three RGB colours
        Background colour at downwash ``-1``, at ``0`` and at upwash ``+1``.
    removed_alpha : int, default 110
        Opacity (0-255) of removed birds.
    """

    body_radius: float = 0.3
    cone_length: float = 3.0
    arrow_scale: float = 1.0
    disp_scale: float = 2.0
    arrow_max: float = 3.0
    field: bool = True
    field_cell_px: int = 4
    labels: bool = True
    cones: bool = True
    hud: bool = True
    legend: bool = True
    antialias: bool = True
    font_px: int | None = None
    bird: Colour = (214, 39, 40)
    wing: Colour = (25, 25, 30)
    arrow: Colour = (15, 15, 20)
    attack: Colour = (255, 140, 0)
    cone: Colour = (245, 245, 250)
    removed: Colour = (150, 150, 150)
    field_stops: tuple[Colour, Colour, Colour] = ((14, 22, 52), (74, 104, 148), (250, 246, 205))
    removed_alpha: int = 110

    def __post_init__(self) -> None:
        for name in ("body_radius", "cone_length", "arrow_scale", "disp_scale", "arrow_max"):
            check_real(name, getattr(self, name), low=0.0)
        check_int("field_cell_px", self.field_cell_px, low=1, high=64)
        if self.font_px is not None:
            check_int("font_px", self.font_px, low=6, high=200)
        check_int("removed_alpha", self.removed_alpha, low=0, high=255)
        for f in fields(self):
            if f.name in ("bird", "wing", "arrow", "attack", "cone", "removed"):
                _check_colour(f.name, getattr(self, f.name))
        if len(self.field_stops) != 3:
            raise ValueError(f"field_stops must hold 3 colours, got {self.field_stops!r}")
        for k, col in enumerate(self.field_stops):
            _check_colour(f"field_stops[{k}]", col)


def _check_colour(name: str, col: Any) -> None:
    ok = (
        isinstance(col, tuple)
        and len(col) == 3
        and all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 for v in col)
    )
    if not ok:
        raise ValueError(f"{name} must be an RGB tuple of 3 ints in [0, 255], got {col!r}")


def _check_size(size: Any) -> tuple[int, int]:
    try:
        width, height = size
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height), got {size!r}") from None
    return (
        check_int("size[0] (width)", width, low=64, high=8192),
        check_int("size[1] (height)", height, low=64, high=8192),
    )


# ----------------------------------------------------------------------------- renderer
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
        self._font = self._load_font(font_px)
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
        self._lut = _colour_lut(self.style.field_stops)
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
        config : FlockConfig, optional
            Model constants (``w`` for the wings, ``theta`` for the cones, the field,
            ``phi``); the paper's defaults when omitted.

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
        if info is not None and not isinstance(info, Mapping):
            raise ValueError(f"info must be a mapping (dict), got {type(info).__name__}")
        shown = pos_a[alive_a] if np.any(alive_a) else pos_a
        view = self.camera.update(shown)
        self.view = view
        heading = flock_heading(vel_a, alive_a)

        ss = 2 if self.style.antialias else 1
        img = self._background(pos_a, vel_a, alive_a, cfg, view, heading, ss)
        draw = self._ImageDraw.Draw(img, "RGBA")
        self._draw_birds(draw, view, ss, pos_a, vel_a, alive_a, disp_a, cfg, heading)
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
    def _load_font(self, px: int):
        try:
            return self._ImageFont.load_default(size=px)
        except (TypeError, OSError, ImportError):  # Pillow without FreeType
            return self._ImageFont.load_default()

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
            small = self._Image.fromarray(self._lut[idx], "RGB")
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

    def _draw_birds(self, draw, view, ss, pos, vel, alive, disp, cfg, heading):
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

    def _hud_text(self, pos, vel, alive, info, cfg) -> tuple[str, str, bool]:
        """The heads-up line in a long and a short form, and whether ``J < phi``."""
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
        sep = "   "
        is_v = j_val is not None and math.isfinite(j_val) and j_val < cfg.phi
        return sep.join(head + long_j + tail), sep.join(head + j_txt + tail), is_v

    def _draw_hud(self, draw, pos, vel, alive, info, cfg):
        width, _ = self.size
        font = self._font
        long_line, short_line, is_v = self._hud_text(pos, vel, alive, info, cfg)
        bar_h = self._bar_height
        mid = bar_h / 2
        draw.rectangle([0, 0, width, bar_h], fill=(0, 0, 0, 150))
        right = width - 8
        if is_v:
            draw.text(
                (right, mid), "V-formation", font=font, fill=(120, 230, 120, 255), anchor="rm"
            )
            right -= draw.textlength("V-formation", font=font) + 12
        title = info.get("title")
        room = right - 8
        line = long_line if draw.textlength(long_line, font=font) <= room else short_line
        draw.text((8, mid), line, font=font, fill=_WHITE, anchor="lm")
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
        draw.line([(x0, y), (x1, y)], fill=_WHITE, width=2)
        for x in (x0, x1):
            draw.line([(x, y - 4), (x, y + 4)], fill=_WHITE, width=2)
        draw.text((x1 + 6, y), f"{length:g} units", font=font, fill=_WHITE, anchor="lm")
        if not self.style.field:
            return
        # colour key of the field, from downwash -1 to upwash +1
        key_w, key_h = 90, 8
        if self._legend is None:
            ramp = np.repeat(self._lut[np.linspace(0, 255, key_w).astype(np.uint8)][None], key_h, 0)
            self._legend = self._Image.fromarray(ramp, "RGB")
        kx = int(width - 16 - draw.textlength("upwash", font=font) - key_w)
        ky = int(y - key_h / 2)
        img.paste(self._legend, (kx, ky))
        draw.rectangle([kx - 1, ky - 1, kx + key_w, ky + key_h], outline=(255, 255, 255, 160))
        draw.text((kx - 6, y), "downwash", font=font, fill=_WHITE, anchor="rm")
        draw.text((kx + key_w + 6, y), "upwash", font=font, fill=_WHITE, anchor="lm")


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


def _colour_lut(stops: tuple[Colour, Colour, Colour]) -> NDArray[np.uint8]:
    """256 RGB colours: ``stops[0]`` at value -1, ``stops[1]`` at 0, ``stops[2]`` at +1."""
    s = np.asarray(stops, dtype=np.float64)
    x = np.linspace(-1.0, 1.0, 256)
    lut = np.stack([np.interp(x, [-1.0, 0.0, 1.0], s[:, k]) for k in range(3)], axis=1)
    return np.rint(lut).astype(np.uint8)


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


# ----------------------------------------------------------------------------- window
def _interactive_backend(backend: str) -> bool:
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        return backend.lower() in backend_registry.list_builtin(BackendFilter.INTERACTIVE)
    except ImportError:  # matplotlib < 3.9
        non_interactive = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}
        return backend.lower() not in non_interactive and not backend.lower().startswith(
            "module://matplotlib_inline"
        )


class _Window:
    """A matplotlib figure that shows frames, paced to ``fps``."""

    def __init__(self, fps: float, on_headless: str) -> None:
        self.fps = fps
        self.on_headless = on_headless
        self._plt: Any = None
        self._fig: Any = None
        self._im: Any = None
        self._last = 0.0
        self._disabled = False

    def _open(self, frame: NDArray[np.uint8]) -> bool:
        try:
            import matplotlib
            import matplotlib.pyplot as plt
        except ImportError as err:
            raise DependencyNotInstalled(
                f"render_mode='human' needs matplotlib: run `{_PIP_RENDER}` "
                "(or `pip install matplotlib`)"
            ) from err
        backend = matplotlib.get_backend()
        if not _interactive_backend(backend):
            msg = (
                f"render_mode='human' needs a display, but matplotlib's backend is "
                f"{backend!r} (non-interactive; no DISPLAY?); use render_mode='rgb_array' "
                "and save the frames with vformation_env.animation.save_animation"
            )
            if self.on_headless == "raise":
                raise HeadlessDisplayError(msg)
            warnings.warn(msg + "; nothing will be shown", RuntimeWarning, stacklevel=4)
            self._disabled = True
            return False
        height, width = frame.shape[:2]
        dpi = 100
        fig = plt.figure("vformation", figsize=(width / dpi, height / dpi), dpi=dpi)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        self._im = ax.imshow(frame, interpolation="nearest")
        self._plt, self._fig = plt, fig
        plt.show(block=False)
        return True

    def show(self, frame: NDArray[np.uint8]) -> None:
        if self._disabled:
            return
        if self._fig is not None and not self._plt.fignum_exists(self._fig.number):
            self._fig = None  # the user closed the window: open a new one
        if self._fig is None:
            if not self._open(frame):
                return
        else:
            self._im.set_data(frame)
        self._fig.canvas.draw_idle()
        wait = 1.0 / self.fps - (time.perf_counter() - self._last)
        self._plt.pause(max(wait, 1e-3))
        self._last = time.perf_counter()

    def close(self) -> None:
        if self._fig is not None:
            self._plt.close(self._fig)
            self._fig = None
