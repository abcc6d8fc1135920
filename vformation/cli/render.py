"""``vformation render``: one game drawn, PNG frames (``--out DIR``) and/or a GIF/MP4."""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

from vformation.experiments import Experiment, record_from_game
from vformation.smc import game_seed_sequence

from .common import (
    UsageError,
    check_animation_path,
    describe,
    fmt,
    frame_size,
    print_json,
    progress_bar,
    refuse_existing,
)
from .flags import (
    add_fps_argument,
    add_game_arguments,
    add_json_argument,
    add_overwrite_argument,
    add_player_arguments,
    add_save_argument,
    add_seed_arguments,
    experiment_from_args,
)
from .play import start_state

__all__ = ["add_render_command"]


def _played_states(exp: Experiment, seed: int, index: int, progress: bool = False):
    """Play game ``index`` of the sample with master seed ``seed``; returns the game and
    its states ``(pos, vel, alive, disp, info)`` at ``t = 0 .. steps`` (``progress``: a
    bar of the steps played on stderr)."""
    from vformation_env.animation import EpisodeRecorder
    from vformation_env.match import play_match

    spec, controller, attacker = exp.build()
    recorder = EpisodeRecorder()
    bar = progress_bar("playing", " steps", progress, total=spec.max_steps)

    def on_step(outcome, c_info, a_info) -> None:
        recorder(outcome, c_info, a_info)
        bar.update(1)

    try:
        game = play_match(
            spec, controller, attacker, game_seed_sequence(seed, index), on_step=on_step
        )
        bar.total = bar.n  # a won game stops before its budget: show it complete
        bar.refresh()
    finally:
        bar.close()
    start = start_state(spec, game_seed_sequence(seed, index), game.removed)
    terms = start.fitness(spec.flock)
    first = {"t": 0, "J": float(terms.J), "vm": float(terms.vm), "cv": float(terms.cv),
             "ub": float(terms.ub)}  # fmt: skip
    return spec, game, [(start.pos, start.vel, start.alive, None, first), *recorder.states]


def _render(args: argparse.Namespace) -> int:
    if args.out is None and args.save is None:
        raise UsageError("give --out DIR (one PNG per step) and/or --save PATH (.gif or .mp4)")
    check_animation_path(args.save, "--save")
    refuse_existing(args.save, "--save", args.overwrite)
    if args.save is not None and Path(args.save).suffix.lower() == ".mp4":
        if importlib.util.find_spec("imageio_ffmpeg") is None:  # fail before playing
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                "writing .mp4 needs an encoder: run `pip install imageio-ffmpeg` (or save a "
                ".gif, which needs only Pillow)"
            )
    out_dir = None if args.out is None else Path(args.out)
    if out_dir is not None:
        if out_dir.exists() and not out_dir.is_dir():
            raise UsageError(f"--out must be a folder, but {out_dir} is a file")
        old = sorted(out_dir.glob("frame_*.png")) if out_dir.is_dir() else []
        if old and not args.overwrite:
            raise UsageError(
                f"{out_dir} already holds {len(old)} frame_*.png files: choose another --out "
                "or pass --overwrite to replace them"
            )
    exp = experiment_from_args(args)
    from vformation_env.animation import save_animation
    from vformation_env.rendering import FlockRenderer, GameHud, require_pillow

    renderer = FlockRenderer(args.size)  # Pillow is checked before the game is played
    progress = not args.no_progress
    spec, game, states = _played_states(exp, args.seed, args.index, progress=progress)
    title = args.title if args.title is not None else exp.label
    frames = []
    hud = GameHud(spec)  # the game's own figure (energy, heading, distance) beside J
    with progress_bar("drawing", " frames", progress, total=len(states)) as bar:
        spoofed = spec.attack_channel == "spoof"  # the offsets: ghost birds where seen
        for pos, vel, alive, disp, info in states:
            ghost = pos + disp if spoofed and disp is not None else None
            shown = hud.update(pos, vel, alive, {**info, "title": title})
            frames.append(
                renderer.draw(pos, vel, alive, disp=None if spoofed else disp,
                              info=shown, config=spec.flock, ghost=ghost)
            )  # fmt: skip
            bar.update(1)
    written: list[str] = []
    if out_dir is not None:
        Image, _, _ = require_pillow()
        out_dir.mkdir(parents=True, exist_ok=True)
        for old_file in out_dir.glob("frame_*.png"):
            old_file.unlink()  # only with --overwrite (checked above)
        digits = max(4, len(str(len(frames) - 1)))
        for t, frame in enumerate(frames):
            path = out_dir / f"frame_{t:0{digits}d}.png"
            Image.fromarray(frame).save(path)  # (H, W, 3) uint8: RGB
            written.append(str(path))
    saved = None if args.save is None else save_animation(frames, args.save, args.fps)
    record = record_from_game(game, args.index, args.seed)
    if args.json:
        print_json(
            {
                "label": exp.label,
                "experiment": exp.to_config(),
                "seed": args.seed,
                "index": args.index,
                **record.to_dict(),
                "frames": len(frames),
                "size": list(frames[0].shape[1::-1]),
                "out": None if out_dir is None else str(out_dir),
                "files": written,
                "saved": None if saved is None else str(saved),
            }
        )
        return 0
    print(describe(exp))
    won = "controller won" if record.won else "attacker won"
    print(
        f"seed {args.seed}, game {args.index}: {won} after {record.steps} steps "
        f"(final J = {record.final_J:.3e}, mean horizon {fmt(record.mean_horizon)})"
    )
    if written:
        print(f"{len(written)} frames written to {out_dir}/ ({Path(written[0]).name} .. "
              f"{Path(written[-1]).name})")  # fmt: skip
    if saved is not None:
        print(f"animation of {len(frames)} frames written to {saved}")
    return 0


def add_render_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "render",
        help="play one game and draw it: PNG frames and/or a GIF/MP4",
        description="Play one game (the players and game flags of 'play'; --seed S --index I "
        "replays game I of an SMC sample with master seed S) and draw every state t = 0 .. "
        "steps: the upwash field, the birds (removed ones faded), their velocities and "
        "clear-view cones, the attacker's displacements as orange arrows, and a heads-up "
        "line with t, J and its parts and the controller's horizon. --out writes one PNG "
        "per state (frame_0000.png, ...), --save an animation of all of them.",
        epilog="examples:\n"
        "  vformation render --game rbg --remove 2 --seed 0 --out frames/\n"
        "  vformation render --game rbg --remove 4 --save game.gif\n"
        "  vformation render --game rdg --M 0.75 --seed 3 --index 7 --save rdg.mp4 --fps 8\n"
        "  vformation render --game ampc --M 1.0 --controller mpc --horizon 2 --save ampc.gif\n"
        "  vformation render --game reach --controller zero --size 320x240 --out frames/",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_game_arguments(parser)
    add_player_arguments(parser)
    o = parser.add_argument_group("output")
    add_seed_arguments(o)
    o.add_argument("--out", metavar="DIR", help="write one PNG per state into this folder")
    add_overwrite_argument(o, "the frame_*.png files already in --out and the file at --save")
    add_save_argument(o)
    add_fps_argument(o)
    o.add_argument(
        "--size", type=frame_size, default=(640, 480), metavar="WxH", help="frame size (640x480)"
    )
    o.add_argument("--title", help="text on the right of the heads-up line (default: the label)")
    add_json_argument(o)
    o.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bars on stderr (they show only when stderr is a terminal)",
    )
    parser.set_defaults(handler=_render)
