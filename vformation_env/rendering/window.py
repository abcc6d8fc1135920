"""The window of ``render_mode="human"``: a matplotlib figure that shows frames, paced
to the env's frame rate, and what happens without a display."""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled
from numpy.typing import NDArray

from vformation_env.rendering.style import PIP_RENDER

__all__ = ["HeadlessDisplayError"]


class HeadlessDisplayError(RuntimeError):
    """No window can be opened (no display, or a non-interactive matplotlib backend)."""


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
                f"render_mode='human' needs matplotlib: run `{PIP_RENDER}` "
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
