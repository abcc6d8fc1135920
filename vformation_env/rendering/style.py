"""How a frame looks: its default size and pace, colours, line sizes and fonts.

:class:`FlockStyle` holds every choice of colour and size; :func:`require_pillow`
imports the drawing library lazily (the core install stays light) and
:func:`load_font` picks the text font.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled
from numpy.typing import NDArray

from vformation_env.config import check_int, check_real

__all__ = [
    "DEFAULT_SIZE",
    "RENDER_FPS",
    "RENDER_MODES",
    "PIP_RENDER",
    "TEXT_WHITE",
    "Colour",
    "FlockStyle",
    "colour_lut",
    "load_font",
    "require_pillow",
]

#: Frames per second of a rendered episode (one frame per step): ``metadata["render_fps"]``.
RENDER_FPS = 10
#: Default frame size ``(width, height)`` in pixels.
DEFAULT_SIZE = (640, 480)
#: Render modes a flock environment supports: ``metadata["render_modes"]``.
RENDER_MODES = ("human", "rgb_array")

#: The pip command that installs the drawing libraries.
PIP_RENDER = 'pip install "vformation[render]"'
#: The heads-up text, scale bar and colour key (RGBA).
TEXT_WHITE = (255, 255, 255, 235)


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
            f"drawing flock frames needs Pillow: run `{PIP_RENDER}` (or `pip install pillow`)"
        ) from err
    return Image, ImageDraw, ImageFont


def load_font(image_font: Any, px: int):
    """Pillow's default font at ``px`` pixels (``image_font`` is ``PIL.ImageFont``); the
    fixed-size bitmap font when Pillow has no FreeType."""
    try:
        return image_font.load_default(size=px)
    except (TypeError, OSError, ImportError):  # Pillow without FreeType
        return image_font.load_default()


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
    adversary : RGB colour
        Body of the bird the attacker flies (the collision game's ``bird`` channel).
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
    adversary: Colour = (156, 64, 230)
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
            if f.name in ("bird", "wing", "arrow", "attack", "cone", "removed", "adversary"):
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


def colour_lut(stops: tuple[Colour, Colour, Colour]) -> NDArray[np.uint8]:
    """256 RGB colours: ``stops[0]`` at value -1, ``stops[1]`` at 0, ``stops[2]`` at +1."""
    s = np.asarray(stops, dtype=np.float64)
    x = np.linspace(-1.0, 1.0, 256)
    lut = np.stack([np.interp(x, [-1.0, 0.0, 1.0], s[:, k]) for k in range(3)], axis=1)
    return np.rint(lut).astype(np.uint8)
