"""Animations of episodes: GIF (Pillow) and MP4 (imageio-ffmpeg), one frame per step.

* :func:`save_animation` writes a list of frames (``(H, W, 3)`` uint8, e.g. from
  :meth:`~vformation_env.rendering.FlockRenderer.draw` or an env's
  ``render()``) to ``.gif`` or ``.mp4``.
* :func:`record_episode` draws and writes a whole episode given as a list of states
  ``(pos, vel, alive, disp, info)``.
* :class:`EpisodeRecorder` collects those states while a game runs: pass it as
  ``on_step`` to :func:`~vformation_env.match.play_match`, or call :meth:`~EpisodeRecorder.add`.

GIFs need Pillow, MP4 the encoder of ``imageio-ffmpeg`` (it ships an ``ffmpeg``
binary); the ``[render]`` extra installs both (and moviepy, which
``gymnasium.wrappers.RecordVideo`` needs). A missing one raises
:class:`gymnasium.error.DependencyNotInstalled` with the command that installs it.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled
from numpy.typing import ArrayLike, NDArray

from vformation_env.config import FlockConfig, check_real
from vformation_env.games import GameSpec
from vformation_env.rendering import (
    DEFAULT_SIZE,
    RENDER_FPS,
    FlockRenderer,
    GameHud,
    require_pillow,
)

__all__ = ["EpisodeRecorder", "record_episode", "save_animation", "ANIMATION_FORMATS"]

#: File suffixes :func:`save_animation` writes.
ANIMATION_FORMATS = (".gif", ".mp4")

State = tuple[Any, ...]


def _check_frames(frames: Iterable[ArrayLike]) -> list[NDArray[np.uint8]]:
    out: list[NDArray[np.uint8]] = []
    shape = None
    for k, f in enumerate(frames):
        arr = np.asarray(f)
        if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
            raise ValueError(
                f"frames[{k}] must be an (H, W, 3) uint8 array, got shape {arr.shape} "
                f"dtype {arr.dtype}"
            )
        if shape is None:
            shape = arr.shape
        elif arr.shape != shape:
            raise ValueError(f"frames[{k}] has shape {arr.shape}, the first frame {shape}")
        out.append(np.ascontiguousarray(arr))
    if not out:
        raise ValueError("frames is empty: an animation needs at least one frame")
    return out


def save_animation(
    frames: Iterable[ArrayLike],
    path: str | os.PathLike[str],
    fps: float = RENDER_FPS,
    *,
    loop: int = 0,
) -> Path:
    """Write frames to a GIF or an MP4, one frame each.

    Parameters
    ----------
    frames : iterable of array_like, each ``(H, W, 3)`` uint8
        All of the same shape; at least one.
    path : str or PathLike
        Ends in ``.gif`` or ``.mp4``; missing parent folders are created.
    fps : float, default ``RENDER_FPS``
        Frames per second, in ``(0, 100]``. A GIF stores each frame's duration in
        hundredths of a second, so it plays at ``100 / round(100 / fps)`` frames/s.
    loop : int, default 0
        GIF only: how many times to play (0 = for ever).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        Bad frames, ``fps`` or suffix.
    gymnasium.error.DependencyNotInstalled
        Pillow (GIF) or imageio-ffmpeg (MP4) missing.

    Notes
    -----
    Pillow stores a frame that is identical to the one before it by lengthening the
    earlier frame (the playing time is the same). Frames of
    :func:`record_episode` carry the step number, so they always differ.
    """
    fps = check_real("fps", fps, low=0.0, high=100.0, low_open=True)
    if isinstance(loop, bool) or not isinstance(loop, int) or loop < 0:
        raise ValueError(f"loop must be an int >= 0, got {loop!r}")
    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in ANIMATION_FORMATS:
        raise ValueError(
            f"path must end in one of {', '.join(ANIMATION_FORMATS)}, got {str(path)!r}"
        )
    checked = _check_frames(frames)
    if suffix == ".mp4":
        writer = _require_ffmpeg()
    else:
        Image, _, _ = require_pillow()
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        _write_gif(Image, checked, out, fps, loop)
    else:
        _write_mp4(writer, checked, out, fps)
    return out


def _write_gif(Image: Any, frames: list[NDArray[np.uint8]], path: Path, fps: float, loop: int):
    # Each frame gets its own 256-colour palette (fast octree); the frame's
    # smooth background needs it more than a shared palette would save space.
    images = [
        Image.fromarray(f).quantize(colors=256, method=Image.Quantize.FASTOCTREE) for f in frames
    ]
    duration = max(10, int(round(100.0 / fps)) * 10)  # ms, a multiple of 10
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=duration,
        loop=loop,
        disposal=1,
        optimize=False,
    )


def _require_ffmpeg() -> Any:
    try:
        import imageio_ffmpeg
    except ImportError as err:
        raise DependencyNotInstalled(
            "writing .mp4 needs an encoder: run `pip install imageio-ffmpeg` "
            "(or save a .gif, which needs only Pillow)"
        ) from err
    return imageio_ffmpeg


def _write_mp4(imageio_ffmpeg: Any, frames: list[NDArray[np.uint8]], path: Path, fps: float):
    height, width = frames[0].shape[:2]
    # yuv420p (what players expect) needs even sides: pad by repeating the edge
    pad_h, pad_w = height % 2, width % 2
    gen = imageio_ffmpeg.write_frames(
        str(path),
        (width + pad_w, height + pad_h),
        fps=fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        macro_block_size=1,
        quality=7,
    )
    gen.send(None)
    try:
        for f in frames:
            if pad_h or pad_w:
                f = np.pad(f, ((0, pad_h), (0, pad_w), (0, 0)), mode="edge")
            gen.send(np.ascontiguousarray(f))
    finally:
        gen.close()


def _unpack(state: Any, k: int) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
    if isinstance(state, Mapping):
        try:
            pos, vel = state["pos"], state["vel"]
        except KeyError:
            raise ValueError(f"states[{k}] must have keys 'pos' and 'vel'") from None
        alive, disp, info = state.get("alive"), state.get("disp"), state.get("info")
    else:
        try:
            items = tuple(state)
        except TypeError:
            raise ValueError(
                f"states[{k}] must be a tuple (pos, vel, alive, disp, info), got "
                f"{type(state).__name__}"
            ) from None
        if not 2 <= len(items) <= 5:
            raise ValueError(
                f"states[{k}] must be (pos, vel[, alive[, disp[, info]]]), got {len(items)} items"
            )
        pos, vel, alive, disp, info = items + (None,) * (5 - len(items))
    if info is not None and not isinstance(info, Mapping):
        raise ValueError(f"states[{k}]: info must be a mapping, got {type(info).__name__}")
    info_d = dict(info or {})
    if "t" not in info_d and "step" not in info_d:
        info_d["t"] = k
    return pos, vel, alive, disp, info_d


def record_episode(
    states: Iterable[State | Mapping[str, Any]],
    path: str | os.PathLike[str],
    *,
    fps: float = RENDER_FPS,
    renderer: FlockRenderer | None = None,
    size: tuple[int, int] = DEFAULT_SIZE,
    config: FlockConfig | None = None,
    title: str | None = None,
    game: GameSpec | None = None,
) -> Path:
    """Draw an episode, one frame per state, and write it to ``path``.

    Parameters
    ----------
    states : iterable
        Each a tuple ``(pos, vel, alive, disp, info)`` (trailing items may be left
        out) or a mapping with those keys: ``pos``, ``vel`` ``(B, 2)``; ``alive``
        ``(B,)`` bool or None; ``disp`` ``(B, 2)`` (the displacement that produced
        the state) or None; ``info`` a dict for the heads-up line (see
        :meth:`FlockRenderer.draw`). A state without ``"t"`` is numbered by its index.
    path : str or PathLike
        ``.gif`` or ``.mp4`` (see :func:`save_animation`).
    fps : float, default ``RENDER_FPS``
    renderer : FlockRenderer, optional
        Used (after :meth:`~FlockRenderer.reset`) instead of a new one of ``size``.
    size : (int, int), default ``(640, 480)``
    config : FlockConfig, optional
        Model constants for every frame.
    title : str, optional
        Shown on the right of the heads-up line (unless a state's info has one).
    game : GameSpec, optional
        The game played: its own figure joins the heads-up line (the energy, heading
        or collision game's; :class:`~vformation_env.rendering.GameHud`), and its
        flock constants are the default ``config``.

    Returns
    -------
    Path
    """
    r = renderer if renderer is not None else FlockRenderer(size)
    r.reset()
    hud = None if game is None else GameHud(game)
    if config is None and game is not None:
        config = game.flock
    frames = []
    for k, state in enumerate(states):
        pos, vel, alive, disp, info = _unpack(state, k)
        if hud is not None:
            info = hud.update(pos, vel, alive, info)
        if title is not None:
            info.setdefault("title", title)
        frames.append(r.draw(pos, vel, alive, disp=disp, info=info, config=config))
    if not frames:
        raise ValueError("states is empty: an episode needs at least one state")
    return save_animation(frames, path, fps)


class EpisodeRecorder:
    """Collects the states of an episode for :func:`record_episode`.

    Use it as the ``on_step`` callback of :func:`~vformation_env.match.play_match`
    (it records the state each step reached, the displacement that was applied, ``J``
    and its parts, and the controller's ``"horizon"``), or call :meth:`add` yourself,
    e.g. for the start state.

    Examples
    --------
    >>> import vformation_env as vf
    >>> from vformation_env.animation import EpisodeRecorder
    >>> rec = EpisodeRecorder()
    >>> pos, vel = vf.ideal_v(7)
    >>> rec.add(pos, vel, info={"t": 0})
    >>> len(rec.states)
    1
    """

    def __init__(self) -> None:
        self.states: list[tuple[Any, Any, Any, Any, dict[str, Any]]] = []

    def add(
        self,
        pos: ArrayLike,
        vel: ArrayLike,
        alive: ArrayLike | None = None,
        disp: ArrayLike | None = None,
        info: Mapping[str, Any] | None = None,
    ) -> None:
        """Append one state (arrays are copied)."""
        self.states.append(
            (
                np.array(pos, dtype=np.float64),
                np.array(vel, dtype=np.float64),
                None if alive is None else np.array(alive, dtype=bool),
                None if disp is None else np.array(disp, dtype=np.float64),
                dict(info or {}),
            )
        )

    def __call__(
        self,
        outcome: Any,
        controller_info: Mapping[str, Any] | None = None,
        attacker_info: Mapping[str, Any] | None = None,
    ) -> None:
        """Record a :class:`~vformation_env.games.StepOutcome` (the ``on_step`` signature)."""
        s = outcome.state
        info: dict[str, Any] = {
            "t": outcome.t,
            "J": outcome.J,
            "vm": outcome.vm,
            "cv": outcome.cv,
            "ub": outcome.ub,
        }
        if controller_info and "horizon" in controller_info:
            info["horizon"] = controller_info["horizon"]
        self.add(s.pos, s.vel, s.alive, outcome.displacement, info)

    def save(self, path: str | os.PathLike[str], **kwargs: Any) -> Path:
        """:func:`record_episode` of the recorded states (keyword arguments passed on)."""
        return record_episode(self.states, path, **kwargs)

    def __len__(self) -> int:
        return len(self.states)
