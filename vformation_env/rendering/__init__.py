"""Frames of a flock, drawn like the paper's Figure 2.

:class:`FlockRenderer` turns one state of the flock into an RGB image
(``(H, W, 3)`` uint8) and can show it in a window. The package, one job a module:

============================================  =============================================
:mod:`~vformation_env.rendering.field`        the upwash field raster (compiled kernel)
:mod:`~vformation_env.rendering.camera`       world-to-pixel framing, zoom, following
:mod:`~vformation_env.rendering.style`        colours, sizes, fonts, the lazy Pillow import
:mod:`~vformation_env.rendering.renderer`     :class:`FlockRenderer`: draws a frame
:mod:`~vformation_env.rendering.window`       the ``render_mode="human"`` window
:mod:`~vformation_env.rendering.game_hud`     :class:`GameHud`: a game's figure over an episode
============================================  =============================================

What a frame shows:

* the **upwash field** of the flock as the background: at every point, the sum of
  the upwash terms of ``docs/model.md`` ("Fitness") that a virtual bird there would feel
  when flying with the flock's mean heading, capped at 1 like ``um_i`` (brighter =
  more upwash, darker = downwash, the middle tone = none; see :func:`upwash_field`;
  the term is :func:`vformation_env.wash.wash`);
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
  and the birds left; for the games of ``docs/games.md`` their own figure: energy,
  the steps out of a V and the energy so far against their budgets; heading,
  ``dheading`` against ``theta_max``; collision, the closest pair's distance against
  ``d_danger`` (and the adversary bird, drawn in ``style.adversary``), with "bound
  broken" once a bound is (see :class:`GameHud`); and a scale bar and a colour key at
  the bottom.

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

from vformation_env.rendering.camera import Camera, View
from vformation_env.rendering.field import flock_heading, upwash_field
from vformation_env.rendering.game_hud import GameHud
from vformation_env.rendering.renderer import FlockRenderer
from vformation_env.rendering.style import (
    DEFAULT_SIZE,
    RENDER_FPS,
    RENDER_MODES,
    FlockStyle,
    require_pillow,
)
from vformation_env.rendering.window import HeadlessDisplayError

__all__ = [
    "DEFAULT_SIZE",
    "RENDER_FPS",
    "RENDER_MODES",
    "Camera",
    "FlockRenderer",
    "FlockStyle",
    "GameHud",
    "HeadlessDisplayError",
    "View",
    "flock_heading",
    "require_pillow",
    "upwash_field",
]
