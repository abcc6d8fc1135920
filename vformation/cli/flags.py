"""The option groups of the ``vformation`` commands, each flag defined once.

* :func:`add_game_arguments` — ``--game`` and its parameters, the flock constants.
* :func:`add_player_arguments` — the controller and the attacker;
  :func:`add_controller_arguments` — the controller's flags alone, also the "controller
  overrides" of ``reproduce`` and ``plot`` (:func:`controller_options` reads them).
* :func:`add_seed_arguments` — ``--seed`` (and ``--index``): which game of which sample.
* :func:`add_run_arguments` — how ``smc`` and ``reproduce`` run a sample
  (:func:`run_options` turns them into a :class:`~vformation.smc.RunOptions`).
* The output flags: :func:`add_save_argument`, :func:`add_fps_argument`,
  :func:`add_overwrite_argument`, :func:`add_json_argument`, :func:`add_alpha_argument`.
* :func:`experiment_from_args` — the :class:`~vformation.experiments.Experiment` the
  game and player flags describe.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Mapping
from dataclasses import fields
from typing import Any

from vformation.argtypes import nonnegative_int, positive_int
from vformation.experiments import Experiment
from vformation.smc import SPRT, RunOptions
from vformation_env.config import FlockConfig
from vformation_env.games import GAME_ALIASES, GAMES

from .common import (
    DEFAULT_DB,
    UsageError,
    birds,
    finite,
    fps,
    key_value,
    unit_interval,
)

__all__ = [
    "add_alpha_argument",
    "add_controller_arguments",
    "add_fps_argument",
    "add_game_arguments",
    "add_json_argument",
    "add_overwrite_argument",
    "add_player_arguments",
    "add_run_arguments",
    "add_save_argument",
    "add_seed_arguments",
    "controller_options",
    "experiment_from_args",
    "run_options",
]

#: What the help of every flag that takes ``sb3:PATH`` says about loading it.
SB3_TRUST = (
    "sb3:PATH unpickles the zip through Stable-Baselines3, which can run code stored "
    "in it: load only models you trust"
)
_FLOCK_FIELDS = frozenset(f.name for f in fields(FlockConfig))
#: ``--game``: the short names, then the canonical ones (:mod:`vformation_env.games`).
GAME_CHOICES = (*GAME_ALIASES, *GAMES)
_DISPLACEMENT_GAMES = ("random_displacement", "ampc_attack", "energy", "heading", "collision")


# --------------------------------------------------------------------------- game
def add_game_arguments(parser: argparse.ArgumentParser) -> None:
    """``--game`` and its parameters, and the flock constants."""
    g = parser.add_argument_group("game")
    g.add_argument(
        "--game",
        default="rbg",
        choices=GAME_CHOICES,
        help="rbg: remove birds; rdg: random displacements; ampc: AMPC attacker; "
        "energy: displacements against the steps out of V and the energy spent "
        "(docs/games.md); heading: displacements to turn the flock off its mission "
        "heading (docs/games.md); collision: spoofed positions or an adversarial bird "
        "against the distance between birds (--channel, docs/games.md); reach: a V from a "
        "random flock (default: rbg)",
    )
    g.add_argument(
        "--remove",
        metavar="BIRD",
        type=birds,
        action="extend",
        help="RBG: a removed bird, numbered 1..B from the left wing tip; repeat it or give "
        "a list (--remove 2 --remove 3, or --remove 2,3). Default: bird 2, or the "
        "attacker's choice when --R is given",
    )
    g.add_argument(
        "--R",
        type=positive_int,
        help="displacement games: birds displaced per step (default 1); RBG without "
        "--remove: birds the attacker removes",
    )
    g.add_argument("--M", type=finite, help="displacement games: largest displacement (0.5)")
    g.add_argument(
        "--m",
        type=positive_int,
        help="step budget: the game's m in rbg/reach (40); the controller's m in the "
        "displacement games (default: attack + recovery steps)",
    )
    g.add_argument("--attack-steps", type=nonnegative_int, help="displacement games (20)")
    g.add_argument("--recovery-steps", type=nonnegative_int, help="displacement games (20)")
    g.add_argument(
        "--max-out-of-v",
        type=nonnegative_int,
        help="energy: the most counted steps out of V (J >= phi) of a win (30)",
    )
    g.add_argument(
        "--max-energy",
        type=finite,
        help="energy: the largest counted sum(UB - 1) of a win, in bird-steps (15)",
    )
    g.add_argument(
        "--theta-max",
        type=finite,
        help="heading: the heading bound in degrees from the start heading (15)",
    )
    g.add_argument(
        "--heading-weight",
        type=finite,
        help="heading: weight w of the controller's heading term J + w dev^2, dev in radians (1)",
    )
    g.add_argument(
        "--channel",
        choices=("spoof", "bird"),
        help="collision: spoof, the attacker offsets the positions the controller observes "
        "(--M, --R); bird, one bird of the flock obeys the attacker (--adversary) (spoof)",
    )
    g.add_argument(
        "--d-danger",
        type=finite,
        help="collision: a state with two birds closer than this is lost (spoof 1.6, bird 0.25)",
    )
    g.add_argument(
        "--adversary",
        metavar="BIRD",
        type=positive_int,
        help="collision, --channel bird: the bird the attacker flies, 1..B from the left "
        "wing tip (1)",
    )
    g.add_argument("--start", choices=("ideal_v", "random_flock"), help="start state")
    g.add_argument("--n-birds", type=positive_int, help="birds in the flock B (7)")
    g.add_argument("--phi", type=finite, help="V-formation threshold: J < phi (1e-3)")
    g.add_argument(
        "--flock",
        metavar="KEY=VALUE",
        type=key_value,
        action="append",
        default=[],
        help="any FlockConfig field, e.g. --flock rho=0.5 --flock d_min=0.8",
    )


# ------------------------------------------------------------------------ players
#: The help of the controller flags in the "players" group of play, smc, render and
#: plot horizons.
PLAYER_HELP = {
    "controller": "ampc (default), mpc, zero, distilled (the committed neural controller, "
    "docs/distill.md), nn:DIR (a neural controller saved by vformation distill), or "
    f"sb3:PATH (a saved Stable-Baselines3 model; {SB3_TRUST})",
    "preset": "AMPC/MPC search preset: default (one polar + one Cartesian swarm), paper "
    "(the literal search), reference (the authors' C budget, slow)",
    "h_max": "AMPC: largest horizon (5)",
    "horizon": "MPC: the fixed horizon (1)",
    "controller_opt": "any controller option (value parsed as JSON), e.g. --controller-opt "
    "beta=5 --controller-opt warm_start=true",
}


def add_controller_arguments(
    group: argparse._ArgumentGroup, help: Mapping[str, str], default: str | None = None
) -> None:
    """``--controller``, ``--preset``, ``--h-max``, ``--horizon``, ``--controller-opt``.

    ``help`` holds the help of each (keys ``controller``, ``preset``, ``h_max``,
    ``horizon``, ``controller_opt``): as players of a game, or as overrides of a
    table's rows.
    """
    group.add_argument("--controller", default=default, help=help["controller"])
    group.add_argument("--preset", help=help["preset"])
    group.add_argument("--h-max", type=positive_int, help=help["h_max"])
    group.add_argument("--horizon", type=positive_int, help=help["horizon"])
    group.add_argument(
        "--controller-opt",
        metavar="KEY=VALUE",
        type=key_value,
        action="append",
        default=[],
        help=help["controller_opt"],
    )


def add_player_arguments(parser: argparse.ArgumentParser) -> None:
    """``--controller``/``--attacker`` and their options, and ``--label``."""
    p = parser.add_argument_group("players")
    add_controller_arguments(p, PLAYER_HELP, default="ampc")
    p.add_argument(
        "--attacker",
        help="remove, random, ampc, none, learned (the committed learned displacement "
        "attacker, B = 7: docs/rl.md), or sb3:PATH (default: the game's own: none for "
        "rbg with named birds, random for rdg, energy, heading and collision, ampc for "
        "the AMPC game; in the collision game random and ampc are its channel's "
        "attackers; "
        f"{SB3_TRUST})",
    )
    p.add_argument(
        "--attacker-opt",
        metavar="KEY=VALUE",
        type=key_value,
        action="append",
        default=[],
        help="any attacker option, e.g. --attacker-opt strategy=random",
    )
    p.add_argument("--label", help="the experiment's name in the store and the output")


def controller_options(args: argparse.Namespace) -> dict[str, Any]:
    """The controller options of :func:`add_controller_arguments`' flags."""
    options = dict(args.controller_opt)
    for flag, key in (("preset", "preset"), ("h_max", "h_max"), ("horizon", "horizon")):
        value = getattr(args, flag, None)
        if value is not None:
            options[key] = value
    return options


# ---------------------------------------------------------------- which game, output
def add_seed_arguments(group: argparse._ArgumentGroup, index: bool = True) -> None:
    """``--seed`` (the master seed) and, if ``index``, ``--index`` (the game in it)."""
    group.add_argument("--seed", type=nonnegative_int, default=0, help="master seed (0)")
    if index:
        group.add_argument(
            "--index", type=nonnegative_int, default=0, help="game index within the sample (0)"
        )


def add_save_argument(group: argparse._ArgumentGroup) -> None:
    group.add_argument(
        "--save", metavar="PATH", help="write an animation (.gif needs Pillow; .mp4 imageio-ffmpeg)"
    )


def add_fps_argument(group: argparse._ArgumentGroup) -> None:
    group.add_argument(
        "--fps", type=fps, default=4.0, help="frames per second of --save, (0, 100] (4)"
    )


def add_overwrite_argument(group: argparse._ArgumentGroup, what: str) -> None:
    """``--overwrite``: replace ``what`` (checked by :func:`~.common.refuse_existing`)."""
    group.add_argument("--overwrite", action="store_true", help=f"replace {what}")


def add_json_argument(group: argparse._ArgumentGroup, help: str = "print JSON on stdout") -> None:
    group.add_argument("--json", action="store_true", help=help)


def add_alpha_argument(group: argparse._ArgumentGroup) -> None:
    group.add_argument(
        "--alpha", type=unit_interval, default=0.05, help="Clopper-Pearson 1 - level"
    )


# -------------------------------------------------------------------------- running
def add_run_arguments(parser: argparse.ArgumentParser, markdown: bool = False) -> None:
    """``--seed``, ``--workers``, ``--executor``, ``--address``, ``--db``, ``--alpha``,
    ``--no-progress``, ``--json`` (and ``--markdown`` if asked)."""
    r = parser.add_argument_group("running")
    add_seed_arguments(r, index=False)
    r.add_argument(
        "--workers",
        type=positive_int,
        help="games in parallel (default: every core, or every CPU of the Ray cluster)",
    )
    r.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local processes (default) or Ray tasks",
    )
    r.add_argument("--address", help="Ray cluster address (default: start or find one)")
    r.add_argument(
        "--db",
        help=f"SQLite store of finished games (default: {DEFAULT_DB}); a run that stopped "
        "resumes where it left off",
    )
    add_alpha_argument(r)
    r.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_json_argument(r)
    if markdown:
        r.add_argument("--markdown", action="store_true", help="print the table as GitHub Markdown")


def run_options(args: argparse.Namespace, sequential: SPRT | None = None) -> RunOptions:
    """The :class:`~vformation.smc.RunOptions` of :func:`add_run_arguments`' flags (and
    ``--delta``, which each command defines with its own help)."""
    return RunOptions(
        workers=args.workers,
        executor=args.executor,
        ray_address=args.address,
        progress=not args.no_progress,
        sequential=sequential,
        delta=args.delta,
        alpha=args.alpha,
    )


# ----------------------------------------------------------------------- experiment
def experiment_from_args(args: argparse.Namespace) -> Experiment:
    """The :class:`~vformation.experiments.Experiment` the game and player flags describe.

    Raises
    ------
    ValueError
        Bad values (e.g. a bird number out of range), naming the parameter.
    """
    game = args.game
    canonical = GAME_ALIASES.get(game, game)
    params: dict[str, Any] = {}
    options = controller_options(args)
    is_rbg = canonical == "remove_birds"
    is_displacement = canonical in _DISPLACEMENT_GAMES
    if args.remove and not is_rbg:
        raise UsageError(f"--remove is for --game rbg, not {game}")
    if is_rbg:
        if args.remove:
            params["removed"] = tuple(args.remove)
            if args.R is not None and args.R != len(args.remove):
                raise UsageError(
                    f"--R {args.R} disagrees with --remove {args.remove} ({len(args.remove)} birds)"
                )
        elif args.R is not None:
            params["removed"] = None
            params["n_remove"] = args.R
    elif args.R is not None:
        if not is_displacement:
            raise UsageError(f"--R is for the rbg and displacement games, not {game}")
        params["R"] = args.R
    for flag, key in (
        ("M", "M"),
        ("attack_steps", "attack_steps"),
        ("recovery_steps", "recovery_steps"),
    ):
        value = getattr(args, flag)
        if value is not None:
            if not is_displacement:
                raise UsageError(f"--{flag.replace('_', '-')} is for the displacement games")
            params[key] = value
    for flag, key in (("max_out_of_v", "max_out_of_v"), ("max_energy", "max_energy")):
        value = getattr(args, flag, None)
        if value is not None:
            if canonical != "energy":
                raise UsageError(f"--{flag.replace('_', '-')} is for --game energy, not {game}")
            params[key] = value
    for flag in ("theta_max", "heading_weight"):
        value = getattr(args, flag, None)
        if value is not None:
            if canonical != "heading":
                raise UsageError(f"--{flag.replace('_', '-')} is for --game heading, not {game}")
            params[flag] = value
    for flag in ("channel", "d_danger", "adversary"):
        value = getattr(args, flag, None)
        if value is not None:
            if canonical != "collision":
                raise UsageError(f"--{flag.replace('_', '-')} is for --game collision, not {game}")
            params[flag] = value
    if canonical == "collision":
        bird = params.get("channel", "spoof") == "bird"
        if bird and (args.M is not None or args.R is not None):
            raise UsageError("--M and --R are for --channel spoof (the bird has no budget)")
        if not bird and "adversary" in params:
            raise UsageError("--adversary is for --channel bird")
    if args.m is not None:
        if is_displacement:
            options["m"] = args.m
        else:
            params["m"] = args.m
    if args.start is not None:
        params["start"] = args.start
    flock = dict(args.flock)
    if args.n_birds is not None:
        flock["n_birds"] = args.n_birds
    if args.phi is not None:
        flock["phi"] = args.phi
    if args.remove:
        _check_removed(args.remove, flock.get("n_birds", FlockConfig.n_birds))
    try:
        return Experiment(
            game,
            params,
            flock,
            controller=args.controller,
            controller_options=options,
            attacker=args.attacker,
            attacker_options=dict(args.attacker_opt),
            label=args.label or "",
        )
    except ValueError as exc:
        raise UsageError(_name_the_flag(str(exc), args)) from exc


#: The flag that sets each game parameter or player an :class:`Experiment` checks, so
#: that the model's ``R must be an integer in [1, 7], got 9`` reads ``--R: R must ...``.
_FLAG_OF = {
    "removed": "--remove",
    "n_remove": "--R",
    "R": "--R",
    "M": "--M",
    "m": "--m",
    "attack_steps": "--attack-steps",
    "recovery_steps": "--recovery-steps",
    "max_out_of_v": "--max-out-of-v",
    "max_energy": "--max-energy",
    "theta_max": "--theta-max",
    "heading_weight": "--heading-weight",
    "channel": "--channel",
    "d_danger": "--d-danger",
    "adversary": "--adversary",
    "start": "--start",
    "n_birds": "--n-birds",
    "phi": "--phi",
    "controller": "--controller",
    "attacker": "--attacker",
}


def _name_the_flag(message: str, args: argparse.Namespace) -> str:
    """``message`` (an error naming a parameter first) prefixed with the flag that set it."""
    head = message.split(" ", 1)[0]
    key = re.fullmatch(r"(?:params|flock)\['(\w+)'\]", head)  # e.g. params['M'] (a NaN)
    name = key.group(1) if key else head.split("=", 1)[0]
    if name == "n_remove" and args.remove:
        flag = "--remove"
    elif name in _FLOCK_FIELDS and getattr(args, name, None) is None:
        flag = f"--flock {name}"  # a FlockConfig field given as --flock KEY=VALUE
    else:
        flag = _FLAG_OF.get(name)
    return message if flag is None else f"{flag}: {message}"


def _check_removed(removed: list[int], n_birds: Any) -> None:
    """Check the birds of ``--remove`` are in a flock of ``n_birds`` and named once."""
    if isinstance(n_birds, bool) or not isinstance(n_birds, int) or n_birds < 1:
        return  # a bad flock size: the model's error names it
    for bird in removed:
        if not 1 <= bird <= n_birds:
            raise UsageError(
                f"--remove: bird {bird} is not in the flock (birds are numbered 1..{n_birds})"
            )
    twice = sorted({bird for bird in removed if removed.count(bird) > 1})
    if twice:
        raise UsageError(f"--remove: bird {twice[0]} is named more than once")
