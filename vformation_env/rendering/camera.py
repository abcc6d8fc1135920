"""Framing: the world-to-pixel transform of a frame (:class:`View`) and the rule that
follows the flock and chooses its zoom (:class:`Camera`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.config import check_int, check_real
from vformation_env.rendering.style import DEFAULT_SIZE

__all__ = ["Camera", "View"]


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


def _check_size(size: Any) -> tuple[int, int]:
    try:
        width, height = size
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height), got {size!r}") from None
    return (
        check_int("size[0] (width)", width, low=64, high=8192),
        check_int("size[1] (height)", height, low=64, high=8192),
    )
