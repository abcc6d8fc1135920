"""Frames per second of ``FlockRenderer.draw`` (rgb_array) at the default size.

Run with ``python -m benchmarks.render`` from the repository root. For a 7-bird V
(perturbed, flying on) and a 15-bird random flock it prints the frames per second of
:class:`vformation_env.rendering.FlockRenderer` at 640 x 480 with the default style,
without antialiasing, and without the upwash field, and as the baseline, in the same
run, a plain matplotlib figure per frame drawing the same things (field image,
bodies, wings, velocity arrows, cones) into an Agg canvas. Every frame is a new
state, so the per-frame field cache never helps. Target: >= 20 frames/s.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import vformation_env as vf  # noqa: E402
from vformation_env.rendering import (  # noqa: E402
    DEFAULT_SIZE,
    FlockRenderer,
    FlockStyle,
    flock_heading,
    upwash_field,
)


def _trajectory(kind: str, n_frames: int, rng: np.random.Generator):
    if kind == "v7":
        pos, vel = vf.ideal_v(7, heading=0.4, speed=0.8)
        pos = pos + rng.normal(0, 0.2, pos.shape)
    else:
        pos, vel = vf.random_flock(15, rng, pos_range=(0.0, 8.0))
    states = []
    for k in range(n_frames):
        vel = vel + rng.normal(0, 0.02, vel.shape)
        pos = pos + vel
        disp = np.zeros_like(pos)
        disp[k % len(pos)] = rng.normal(0, 0.4, 2)
        states.append((pos.copy(), vel.copy(), disp, {"t": k, "horizon": 1 + k % 5}))
    return states


def _fps(draw, states, seconds: float) -> float:
    draw(*states[0])  # warm up (compilation, fonts)
    n = 0
    start = time.perf_counter()
    while True:
        draw(*states[n % len(states)])
        n += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and n >= 5:
            return n / elapsed


def _ours(style: FlockStyle):
    r = FlockRenderer(DEFAULT_SIZE, style=style)

    def draw(pos, vel, disp, info):
        return r.draw(pos, vel, disp=disp, info=info)

    return draw


def _matplotlib_baseline():
    """A figure per frame, the obvious way: what ``FlockRenderer`` is measured against."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    width, height = DEFAULT_SIZE
    cfg = vf.FlockConfig()

    def draw(pos, vel, disp, info):
        fig = Figure(figsize=(width / 100, height / 100), dpi=100)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0, 0, 1, 1))
        c = pos.mean(0)
        half = 0.5 * max(np.ptp(pos, axis=0).max() + 6.0, 8.0)
        xs = np.linspace(c[0] - half * width / height, c[0] + half * width / height, 160)
        ys = np.linspace(c[1] - half, c[1] + half, 120)
        grid = np.stack(np.meshgrid(xs, ys), -1)
        field = upwash_field(grid, pos, vel)
        extent = (xs[0], xs[-1], ys[0], ys[-1])
        ax.imshow(field, origin="lower", extent=extent, cmap="cividis", vmin=-1, vmax=1)
        u = vel / np.linalg.norm(vel, axis=1, keepdims=True)
        perp = np.stack([-u[:, 1], u[:, 0]], 1)
        for p, q in zip(pos - perp * cfg.w, pos + perp * cfg.w, strict=True):
            ax.plot([p[0], q[0]], [p[1], q[1]], color="k", lw=2)
        for sign in (-1, 1):
            ang = np.arctan2(u[:, 1], u[:, 0]) + sign * cfg.theta
            end = pos + 3.0 * np.stack([np.cos(ang), np.sin(ang)], 1)
            for p, q in zip(pos, end, strict=True):
                ax.plot([p[0], q[0]], [p[1], q[1]], color="w", ls=":", lw=1)
        ax.quiver(*pos.T, *vel.T, angles="xy", scale_units="xy", scale=0.5)
        ax.scatter(pos[:, 0], pos[:, 1], s=60, color="tab:red", edgecolor="k", zorder=3)
        ax.set_title(f"t {info['t']}  J ...", fontsize=9)
        ax.set_xlim(xs[0], xs[-1])
        ax.set_ylim(ys[0], ys[-1])
        ax.set_axis_off()
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    return draw


def _field_ms(states, repeats: int = 20) -> float:
    pos, vel, _, _ = states[0]
    grid = np.random.default_rng(0).uniform(-10, 10, (120, 160, 2))
    h = flock_heading(vel)
    upwash_field(grid, pos, vel, heading=h)
    start = time.perf_counter()
    for _ in range(repeats):
        upwash_field(grid, pos, vel, heading=h)
    return (time.perf_counter() - start) / repeats * 1e3


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    parser.add_argument("--no-baseline", action="store_true", help="skip the matplotlib baseline")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    variants = [
        ("default", FlockStyle()),
        ("no antialias", FlockStyle(antialias=False)),
        ("no field", FlockStyle(field=False)),
    ]
    try:
        import matplotlib  # noqa: F401

        baseline = not args.no_baseline
    except ImportError:
        baseline = False
    w, h = DEFAULT_SIZE
    print(f"FlockRenderer.draw, rgb_array {w}x{h}, frames per second (one core)")
    header = f"{'flock':10} " + " ".join(f"{name:>14}" for name, _ in variants)
    header += f" {'matplotlib':>14} {'field ms':>9}"
    print(header)
    for kind, label in (("v7", "7-bird V"), ("r15", "15 birds")):
        states = _trajectory(kind, 50, rng)
        row = [_fps(_ours(style), states, args.seconds) for _, style in variants]
        base = _fps(_matplotlib_baseline(), states, args.seconds) if baseline else float("nan")
        cells = " ".join(f"{x:14.1f}" for x in row)
        print(f"{label:10} {cells} {base:14.1f} {_field_ms(states):9.2f}")
    print("target: >= 20 frames/s for the default style; 'field ms' = upwash_field on 160x120")


if __name__ == "__main__":
    main()
