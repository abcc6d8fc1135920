"""``vformation distill``: a neural controller imitating an expert (behaviour cloning + DAgger).

The pipeline is :func:`agents.distill.distill`; this module turns the flags into its
arguments: the game (the flags of ``play``), the expert (``--expert``, a controller
name, AMPC's ``default`` preset unless told otherwise) and the attacker, the label
store (``--db``, resumable) and the model directory written at the end (``--out``,
what ``--controller nn:DIR`` loads). docs/distill.md describes it all.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
from pathlib import Path
from typing import Any

from vformation.argtypes import nonnegative_int, positive_int
from vformation.experiments import Experiment

from .common import key_value, print_json, refuse_existing
from .flags import (
    add_game_arguments,
    add_json_argument,
    add_overwrite_argument,
    experiment_from_args,
)

__all__ = ["add_distill_command", "build_players", "labels_store_path"]


def labels_store_path() -> Path:
    """The default ``--db``: ``$VFORMATION_LABELS_DB`` if set and not empty, else
    ``$XDG_DATA_HOME/vformation/labels.sqlite`` (``~/.local/share/vformation/...``)."""
    explicit = os.environ.get("VFORMATION_LABELS_DB")
    if explicit:
        return Path(explicit)
    data_home = os.environ.get("XDG_DATA_HOME") or os.path.join(Path.home(), ".local", "share")
    return Path(data_home) / "vformation" / "labels.sqlite"


def build_players(config: dict[str, Any]) -> tuple[Any, Any, Any]:
    """``(spec, expert, attacker)`` of an experiment config (picklable with
    :func:`functools.partial`, for the labelling processes)."""
    return Experiment.from_config(config).build()


def _experiment(args: argparse.Namespace) -> Experiment:
    # The expert is the experiment's controller: reuse the game/player flag checks.
    args.controller = args.expert
    args.controller_opt = list(args.expert_opt)
    args.preset = args.h_max = args.horizon = None
    args.label = None
    return experiment_from_args(args)


def _distill(args: argparse.Namespace) -> int:
    refuse_existing(args.out, "--out", args.overwrite)
    exp = _experiment(args)
    from agents.distill import DistillOptions, LabelStore, distill

    options = DistillOptions(
        arch=args.arch,
        labels=args.labels,
        dagger_rounds=args.dagger_rounds,
        dagger_games=args.dagger_games,
        dagger_labels=args.dagger_labels if args.dagger_labels is not None else args.labels,
        keep_lost_expert_games=args.keep_lost_expert_games,
        centred=not args.raw_actions,
        hidden=args.hidden,
        neighbours=args.neighbours,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        workers=args.workers,
        also=tuple(args.also),
    )
    config = exp.to_config()
    players = functools.partial(build_players, config)
    db = Path(args.db) if args.db is not None else labels_store_path()

    def progress(msg: str) -> None:
        if not args.no_progress:
            print(f"vformation distill: {msg}", file=sys.stderr, flush=True)

    args.db = str(db)  # the interrupt message names the store
    with LabelStore(db) as store:
        result = distill(players, config, store, options, out=args.out, progress=progress)
    summary = {**result.to_dict(), "db": str(db), "experiment": config}
    if args.json:
        print_json(summary)
        return 0
    rounds = ", ".join(
        f"round {r['round']}: learner won {r['learner_won']}/{r['games']}" for r in result.rounds
    )
    print(
        f"{args.arch} model written to {result.path}: {sum(result.labels.values())} labels "
        f"({', '.join(f'{k} {v}' for k, v in result.labels.items())}); "
        f"rms error {result.loss[-1]:.4f} of the bound" + (f"; {rounds}" if rounds else "")
    )
    print(f"play it: vformation smc --game {args.game} ... --controller nn:{result.path}")
    return 0


def _finite_positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1], got {text!r}") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1], got {text!r}")
    return value


def add_distill_command(subparsers: argparse._SubParsersAction) -> None:
    """Add ``distill`` to ``subparsers``."""
    parser = subparsers.add_parser(
        "distill",
        help="train a neural controller that imitates an expert (behaviour cloning + DAgger)",
        description="Label states with an expert controller (its own games, then the states "
        "a learner visits: DAgger, lost games first), train a neural policy on them and "
        "save it in --out (what --controller nn:DIR loads). Labels are stored as they are "
        "made in --db: run the same command again to resume after an interruption.",
        epilog="examples:\n"
        "  vformation distill --game rbg --remove 2 --labels 5000 --dagger-rounds 3 \\\n"
        "      --workers 8 --out results/distilled/model\n"
        "  vformation distill --game rbg --remove 2 --arch flat --labels 5000 --out runs/flat\n"
        "  vformation distill --game rbg --remove 2 --expert-opt h_max=1 --labels 300 \\\n"
        "      --dagger-rounds 1 --db /tmp/labels.sqlite --out /tmp/tiny\n"
        "  vformation smc --game rbg --remove 2 --controller nn:runs/flat",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_game_arguments(parser)
    e = parser.add_argument_group("expert and attacker")
    e.add_argument("--expert", default="ampc", help="the expert controller (ampc)")
    e.add_argument(
        "--expert-opt",
        metavar="KEY=VALUE",
        type=key_value,
        action="append",
        default=[],
        help="an expert option (JSON value), e.g. --expert-opt h_max=3 --expert-opt preset=paper",
    )
    e.add_argument("--attacker", help="the attacker (default: the game's own)")
    e.add_argument(
        "--attacker-opt",
        metavar="KEY=VALUE",
        type=key_value,
        action="append",
        default=[],
        help="an attacker option",
    )
    d = parser.add_argument_group("labels and DAgger")
    d.add_argument(
        "--labels", type=positive_int, default=2000, help="labels from the expert's games (2000)"
    )
    d.add_argument("--dagger-rounds", type=nonnegative_int, default=2, help="DAgger rounds (2)")
    d.add_argument(
        "--dagger-games", type=positive_int, default=20, help="learner games per round (20)"
    )
    d.add_argument(
        "--dagger-labels",
        type=positive_int,
        help="most states relabelled per round, lost games first (default: --labels)",
    )
    d.add_argument(
        "--keep-lost-expert-games",
        action="store_true",
        help="train also on the states of the games the expert lost",
    )
    d.add_argument(
        "--also",
        action="append",
        default=[],
        metavar="DATASET",
        help="train also on the labels of this dataset of the same store (its 16-digit id, "
        "printed by its own run; repeatable): one network for several games of the same B",
    )
    d.add_argument("--workers", type=positive_int, default=1, help="labelling processes (1)")
    d.add_argument("--seed", type=nonnegative_int, default=0, help="master seed (0)")
    d.add_argument(
        "--db",
        help="the label store (default $VFORMATION_LABELS_DB, else "
        "$XDG_DATA_HOME/vformation/labels.sqlite)",
    )
    t = parser.add_argument_group("model and training")
    t.add_argument(
        "--arch",
        choices=("per_bird", "flat"),
        default="per_bird",
        help="per_bird (default) or flat",
    )
    t.add_argument(
        "--raw-actions",
        action="store_true",
        help="imitate the raw accelerations (default: relative to the flock's mean one)",
    )
    t.add_argument("--hidden", type=positive_int, help="MLP width (64 per_bird, 256 flat)")
    t.add_argument(
        "--neighbours",
        type=positive_int,
        metavar="K",
        help="per_bird: each bird sees only its K nearest others, so the network flies any "
        "B the same way (docs/distill.md, 'Nearest neighbours'; default: all of them)",
    )
    t.add_argument("--epochs", type=positive_int, default=200, help="epochs per training (200)")
    t.add_argument("--batch-size", type=positive_int, default=256, help="minibatch (256)")
    t.add_argument("--lr", type=_finite_positive, default=1e-3, help="Adam's step size (1e-3)")
    o = parser.add_argument_group("output")
    o.add_argument("--out", required=True, help="the model directory to write")
    add_overwrite_argument(o, "the model directory at --out if it exists")
    o.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    add_json_argument(o)
    parser.set_defaults(handler=_distill)
