"""The ``vformation`` command: play one game, run an SMC experiment, reproduce the paper.

Subcommands (``vformation COMMAND --help`` for each, with examples)::

    vformation play       one game, step by step (J and its parts, the horizon)
    vformation smc        N i.i.d. games of one experiment, resumable, with intervals
    vformation reproduce  the paper's Tables 1-3, each row beside the paper's numbers
    vformation render     one game drawn: PNG frames (--out DIR) and/or a GIF/MP4 (--save)
    vformation plot       figures from the SMC store: success, durations, horizons

Adding a subcommand: write ``add_NAME_command(subparsers)`` in your own module — it
calls ``subparsers.add_parser(...)`` and sets ``handler=`` (a function ``args -> int``
exit status) with ``parser.set_defaults`` — and append it to :data:`COMMANDS`. The
shared option groups (:func:`add_game_arguments`, :func:`add_player_arguments`,
:func:`add_run_arguments`) and :func:`experiment_from_args` are public for that.

JSON output (``--json``; rates are fractions in ``[0, 1]``, a missing mean is ``null``):

* ``play``: ``label``, ``experiment`` (the config), ``seed``, ``index``, ``phi``,
  ``counted_from``, the run record (``won``, ``duration``, ``mean_horizon``, ``steps``,
  ``collisions``, ``final_J``, ``wall_time``, ``extra``) and ``trajectory``: one
  ``{t, J, vm, cv, ub, horizon, collisions, displaced}`` per state ``t = 0 .. steps``
  (``displaced``: the birds, numbered from 1, displaced in the step that reached it).
* ``smc``: the summary (``label``, ``runs``, ``wins``, ``success_rate``, ``delta``,
  ``hoeffding_half_width``, ``alpha``, ``clopper_pearson``, ``ci_low``, ``ci_high``,
  ``mean_duration``, ``mean_horizon``, ``mean_wall_time``, ``collisions``,
  ``config_id``, ``sprt_decision``) and ``n_runs``, ``n_runs_from``, ``master_seed``,
  ``new_games``, ``elapsed``, ``games_per_second``, ``db``, ``experiment``, ``sprt``.
* ``reproduce``: ``{"table", "title", "runs", "master_seed", "db", "alpha", "delta",
  "paper_runs", "verdict_rule", "rows": [...]}``, each row
  ``{label, runs, wins, success_rate, ci_low, ci_high, hoeffding_half_width,
  mean_duration, mean_horizon, collisions, mean_wall_time, paper: {success,
  success_percent, duration, horizon}, paper_success, paper_interval, paper_in_ci,
  ours_in_paper_interval, verdict, config_id, experiment}``
  (see :class:`vformation.experiments.RowResult`).
* ``render``: ``label``, ``experiment``, ``seed``, ``index``, the run record, ``frames``
  (states drawn, ``steps + 1``), ``size`` (``[width, height]``), ``out``, ``files`` (the
  PNGs written) and ``saved`` (the animation, or ``null``).
* ``plot``: ``plot`` (the kind) and ``out`` (the figure); ``success``: ``rows`` of
  ``{label, runs, wins, success_rate, ci_low, ci_high, paper_success, config_id}``;
  ``durations``: ``rows`` of ``{label, runs, wins, mean_duration, paper_duration,
  config_id}``; ``horizons``: ``game``, ``horizons`` (one per step shown),
  ``mean_horizon``, ``stopped_steps`` (trailing steps of horizon 0 left out) and ``J``
  (``t = 0 ..``, or ``null`` for a stored game).

Exit status: 0 on success; 2 for bad input (a one-line message, no traceback; ``--debug``
shows it); 1 when something the command needs is missing (Pillow, Ray); 130 when
interrupted (the games finished so far are kept in the store, and the same command
resumes).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from vformation.experiments import (
    DEFAULT_DB,
    PAPER_DELTA,
    PAPER_RUNS,
    TABLES,
    Experiment,
    RowResult,
    reproduce,
    run_experiment,
)
from vformation.smc import (
    SPRT,
    Store,
    additive_sample_size,
    config_id,
    game_seed_sequence,
    rate_percent,
)
from vformation.train_cli import add_train_command

__all__ = [
    "COMMANDS",
    "add_game_arguments",
    "add_player_arguments",
    "add_run_arguments",
    "build_parser",
    "experiment_from_args",
    "main",
]

PROG = "vformation"

_GAMES = ("rbg", "rdg", "ampc", "reach", "remove_birds", "random_displacement", "ampc_attack")


class UsageError(ValueError):
    """Bad input found after parsing (reported like an argparse error, exit status 2)."""


# ------------------------------------------------------------------- argument types
def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def _unit_interval(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), got {text}")
    return value


def _birds(text: str) -> list[int]:
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be a bird number 1..B or a comma-separated list (2,3), got {text!r}"
        ) from None


def _key_value(text: str) -> tuple[str, Any]:
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"must be KEY=VALUE, got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw  # a bare string, e.g. preset=paper
    return key.strip(), value


# ------------------------------------------------------------ shared option groups
def add_game_arguments(parser: argparse.ArgumentParser) -> None:
    """``--game`` and its parameters, and the flock constants."""
    g = parser.add_argument_group("game")
    g.add_argument(
        "--game",
        default="rbg",
        choices=_GAMES,
        help="rbg: remove birds; rdg: random displacements; ampc: AMPC attacker; "
        "reach: a V from a random flock (default: rbg)",
    )
    g.add_argument(
        "--remove",
        metavar="BIRD",
        type=_birds,
        action="extend",
        help="RBG: a removed bird, numbered 1..B from the left wing tip; repeat it or give "
        "a list (--remove 2 --remove 3, or --remove 2,3). Default: bird 2, or the "
        "attacker's choice when --R is given",
    )
    g.add_argument(
        "--R",
        type=_positive_int,
        help="displacement games: birds displaced per step (default 1); RBG without "
        "--remove: birds the attacker removes",
    )
    g.add_argument("--M", type=float, help="displacement games: largest displacement (0.5)")
    g.add_argument(
        "--m",
        type=_positive_int,
        help="step budget: the game's m in rbg/reach (40); the controller's m in the "
        "displacement games (default: attack + recovery steps)",
    )
    g.add_argument("--attack-steps", type=_nonnegative_int, help="displacement games (20)")
    g.add_argument("--recovery-steps", type=_nonnegative_int, help="displacement games (20)")
    g.add_argument("--start", choices=("ideal_v", "random_flock"), help="start state")
    g.add_argument("--n-birds", type=_positive_int, help="birds in the flock B (7)")
    g.add_argument("--phi", type=float, help="V-formation threshold: J < phi (1e-3)")
    g.add_argument(
        "--flock",
        metavar="KEY=VALUE",
        type=_key_value,
        action="append",
        default=[],
        help="any FlockConfig field, e.g. --flock rho=0.5 --flock d_min=0.8",
    )


def add_player_arguments(parser: argparse.ArgumentParser, *, defaults: bool = True) -> None:
    """``--controller``/``--attacker`` and their options."""
    p = parser.add_argument_group("players")
    p.add_argument(
        "--controller",
        default="ampc" if defaults else None,
        help="ampc (default), mpc, zero, or sb3:PATH (a saved Stable-Baselines3 model)",
    )
    p.add_argument(
        "--preset",
        help="AMPC/MPC search preset: default (one polar + one Cartesian swarm), paper "
        "(the literal search), reference (the authors' C budget, slow)",
    )
    p.add_argument("--h-max", type=_positive_int, help="AMPC: largest horizon (5)")
    p.add_argument("--horizon", type=_positive_int, help="MPC: the fixed horizon (1)")
    p.add_argument(
        "--controller-opt",
        metavar="KEY=VALUE",
        type=_key_value,
        action="append",
        default=[],
        help="any controller option (value parsed as JSON), e.g. --controller-opt beta=5 "
        "--controller-opt warm_start=true",
    )
    if not defaults:
        return
    p.add_argument(
        "--attacker",
        help="remove, random, ampc, none, or sb3:PATH (default: the game's own: none for "
        "rbg with named birds, random for rdg, ampc for the AMPC game)",
    )
    p.add_argument(
        "--attacker-opt",
        metavar="KEY=VALUE",
        type=_key_value,
        action="append",
        default=[],
        help="any attacker option, e.g. --attacker-opt strategy=random",
    )
    p.add_argument("--label", help="the experiment's name in the store and the output")


def add_run_arguments(parser: argparse.ArgumentParser, markdown: bool = False) -> None:
    """``--seed``, ``--workers``, ``--executor``, ``--address``, ``--db``, ``--json``
    (and ``--markdown`` if asked)."""
    r = parser.add_argument_group("running")
    r.add_argument("--seed", type=_nonnegative_int, default=0, help="master seed (0)")
    r.add_argument(
        "--workers",
        type=_positive_int,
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
        default=DEFAULT_DB,
        help=f"SQLite store of finished games (default {DEFAULT_DB}); a run that stopped "
        "resumes where it left off",
    )
    r.add_argument("--alpha", type=_unit_interval, default=0.05, help="Clopper-Pearson 1 - level")
    r.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    r.add_argument("--json", action="store_true", help="print JSON on stdout")
    if markdown:
        r.add_argument("--markdown", action="store_true", help="print the table as GitHub Markdown")


def _controller_options(args: argparse.Namespace) -> dict[str, Any]:
    options = dict(args.controller_opt)
    for flag, key in (("preset", "preset"), ("h_max", "h_max"), ("horizon", "horizon")):
        value = getattr(args, flag, None)
        if value is not None:
            options[key] = value
    return options


def experiment_from_args(args: argparse.Namespace) -> Experiment:
    """The :class:`~vformation.experiments.Experiment` the game and player flags describe.

    Raises
    ------
    ValueError
        Bad values (e.g. a bird number out of range), naming the parameter.
    """
    game = args.game
    params: dict[str, Any] = {}
    controller_options = _controller_options(args)
    is_rbg = game in ("rbg", "remove_birds")
    is_displacement = game in ("rdg", "ampc", "random_displacement", "ampc_attack")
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
    if args.m is not None:
        if is_displacement:
            controller_options["m"] = args.m
        else:
            params["m"] = args.m
    if args.start is not None:
        params["start"] = args.start
    flock = dict(args.flock)
    if args.n_birds is not None:
        flock["n_birds"] = args.n_birds
    if args.phi is not None:
        flock["phi"] = args.phi
    return Experiment(
        game,
        params,
        flock,
        controller=args.controller,
        controller_options=controller_options,
        attacker=args.attacker,
        attacker_options=dict(args.attacker_opt),
        label=args.label or "",
    )


# ------------------------------------------------------------------------- output
def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def _describe(exp: Experiment) -> str:
    def options(opts: Any) -> str:
        return json.dumps(dict(opts), sort_keys=True, separators=(",", ":")) if opts else ""

    return (
        f"{exp.label}: controller {exp.controller}{options(exp.controller_options)}, "
        f"attacker {exp.attacker}{options(exp.attacker_options)}"
    )


def _print_json(obj: Any) -> None:
    print(json.dumps(obj, indent=2, allow_nan=False))


# --------------------------------------------------------------------------- play
def _start_state(spec, seed: np.random.SeedSequence, removed: list[int]):
    """The state at ``t = 0`` of the game :func:`play_match` plays with ``seed``."""
    from vformation_env.games import Game
    from vformation_env.match import match_seeds

    game = Game(spec)
    game.reset(np.random.default_rng(match_seeds(seed)[0]))
    if game.removal_pending:
        game.remove(removed)
    return game.state


def _play(args: argparse.Namespace) -> int:
    from vformation.experiments import record_from_game
    from vformation_env.match import play_match

    exp = experiment_from_args(args)
    if args.save is not None:
        from vformation_env.animation import ANIMATION_FORMATS

        if Path(args.save).suffix.lower() not in ANIMATION_FORMATS:
            raise UsageError(
                f"--save must end in {' or '.join(ANIMATION_FORMATS)}, got {args.save}"
            )
    spec, controller, attacker = exp.build()
    steps: list[dict[str, Any]] = []
    frames: list[tuple] = []

    def on_step(outcome, c_info, a_info) -> None:
        steps.append(
            {
                "t": outcome.t,
                "J": outcome.J,
                "vm": outcome.vm,
                "cv": outcome.cv,
                "ub": outcome.ub,
                "horizon": c_info.get("horizon"),
                "collisions": outcome.collisions,
                "displaced": [
                    int(i) + 1 for i in np.flatnonzero(np.any(outcome.displacement != 0, axis=1))
                ],
            }
        )
        if args.save is not None:
            s = outcome.state
            info = {k: steps[-1][k] for k in ("t", "J", "vm", "cv", "ub", "horizon")}
            frames.append((s.pos, s.vel, s.alive, outcome.displacement, info))

    game = play_match(
        spec, controller, attacker, game_seed_sequence(args.seed, args.index), on_step=on_step
    )
    start = _start_state(spec, game_seed_sequence(args.seed, args.index), game.removed)
    terms = start.fitness(spec.flock)
    first = {
        "t": 0,
        "J": float(terms.J),
        "vm": float(terms.vm),
        "cv": float(terms.cv),
        "ub": float(terms.ub),
        "horizon": None,
        "collisions": 0,
        "displaced": [],
    }
    trajectory = [first, *steps]
    record = record_from_game(game, args.index, args.seed)
    saved = None
    if args.save is not None:
        from vformation_env.animation import record_episode

        states = [(start.pos, start.vel, start.alive, None, {k: first[k] for k in ("t", "J")})]
        saved = record_episode(
            states + frames, args.save, fps=args.fps, config=spec.flock, title=exp.label
        )
    phi = spec.flock.phi
    if args.json:
        out = {
            "label": exp.label,
            "experiment": exp.to_config(),
            "seed": args.seed,
            "index": args.index,
            "phi": phi,
            "counted_from": spec.counted_from,
            **record.to_dict(),
            "trajectory": trajectory,
            "saved": None if saved is None else str(saved),
        }
        _print_json(out)
        return 0
    print(_describe(exp))
    print(f"seed {args.seed}, game {args.index}; J counts from t = {spec.counted_from}")
    print(f"{'t':>4} {'J':>11} {'vm':>11} {'cv':>11} {'ub':>11} {'h':>3} {'coll':>4}  displaced")
    for row in trajectory:
        h = "" if row["horizon"] is None else row["horizon"]
        mark = " *" if row["J"] < phi and row["t"] >= spec.counted_from else ""
        print(
            f"{row['t']:>4} {row['J']:>11.4e} {row['vm']:>11.4e} {row['cv']:>11.4e} "
            f"{row['ub']:>11.4e} {h:>3} {row['collisions']:>4}  "
            f"{','.join(map(str, row['displaced']))}{mark}"
        )
    if record.won:
        outcome = (
            f"controller won: J = {record.final_J:.3e} < phi = {phi:g} at t = {game.steps} "
            f"(convergence {record.duration:g} steps after t = {spec.counted_from})"
        )
    else:
        outcome = f"attacker won: J stayed >= phi = {phi:g}; final J = {record.final_J:.3e}"
    print(outcome)
    print(
        f"{record.steps} steps, mean horizon {_fmt(record.mean_horizon)}, "
        f"{record.collisions} collisions, {record.wall_time:.2f} s"
        + (f"; removed birds {record.extra['removed']}" if record.extra["removed"] else "")
    )
    if saved is not None:
        print(f"animation written to {saved}")
    return 0


def add_play_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "play",
        help="play one game and print it step by step",
        description="Play one game and print J (and vm, cv, ub), the controller's horizon, "
        "collisions and the displaced birds at every step, then the outcome. "
        "--seed S --index I replays game I of an SMC sample with master seed S.",
        epilog="examples:\n"
        "  vformation play --game rbg --remove 4 --seed 0\n"
        "  vformation play --game rbg --remove 2,3 --m 30 --preset paper --json\n"
        "  vformation play --game rdg --M 0.75 --seed 3 --save rdg.gif\n"
        "  vformation play --game ampc --M 1.0 --controller mpc --horizon 2\n"
        "  vformation play --game rbg --R 1 --attacker remove --attacker-opt strategy=random",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_game_arguments(parser)
    add_player_arguments(parser)
    o = parser.add_argument_group("output")
    o.add_argument("--seed", type=_nonnegative_int, default=0, help="master seed (0)")
    o.add_argument(
        "--index", type=_nonnegative_int, default=0, help="game index within the sample (0)"
    )
    o.add_argument(
        "--save", metavar="PATH", help="write an animation (.gif needs Pillow; .mp4 imageio-ffmpeg)"
    )
    o.add_argument("--fps", type=float, default=4.0, help="frames per second of --save (4)")
    o.add_argument("--json", action="store_true", help="print JSON on stdout")
    parser.set_defaults(handler=_play)


# ---------------------------------------------------------------------------- smc
def _smc(args: argparse.Namespace) -> int:
    exp = experiment_from_args(args)
    if args.runs is not None:
        n_runs, how = args.runs, "given"
    elif args.eps is not None:
        n_runs = additive_sample_size(args.eps, args.delta)
        how = f"4 ln(2/delta)/eps^2 with eps = {args.eps:g}, delta = {args.delta:g}"
    elif args.sprt is not None:
        n_runs, how = PAPER_RUNS, "SPRT cap"
    else:
        n_runs, how = PAPER_RUNS, "the paper's"
    sequential = None
    if args.sprt is not None:
        sequential = SPRT(args.sprt, args.indiff, args.sprt_alpha, args.sprt_beta)
    exp.build()  # bad player options fail here, before any worker starts
    config = exp.to_config()
    Path(args.db).parent.mkdir(parents=True, exist_ok=True)
    with Store(args.db) as store:
        cid = config_id(config)
        before = len(store.done_indices(cid)) if cid in store.configs() else 0
        start = time.perf_counter()
        summary = run_experiment(
            exp, n_runs, args.seed, store,
            workers=args.workers, executor=args.executor, ray_address=args.address,
            progress=not args.no_progress, sequential=sequential, delta=args.delta,
            alpha=args.alpha,
        )  # fmt: skip
        elapsed = time.perf_counter() - start
        new = len(store.done_indices(cid)) - before
    rate = new / elapsed if new and elapsed > 0 else None
    out = {
        **summary.to_dict(),
        "ci_low": summary.clopper_pearson[0],
        "ci_high": summary.clopper_pearson[1],
        "n_runs": n_runs,
        "n_runs_from": how,
        "master_seed": args.seed,
        "new_games": new,
        "elapsed": elapsed,
        "games_per_second": rate,
        "db": str(args.db),
        "experiment": config,
        "sprt": None
        if sequential is None
        else {
            "theta": sequential.theta,
            "indiff": sequential.indiff,
            "alpha": sequential.alpha,
            "beta": sequential.beta,
            "decision": summary.sprt_decision,
        },
    }
    if args.json:
        _print_json(out)
        return 0
    s = summary
    lo, hi = s.clopper_pearson
    print(_describe(exp))
    print(f"config {s.config_id[:12]}, master seed {args.seed}, db {args.db}")
    lines = [
        ("runs", f"{s.runs} of {n_runs} ({how}); {new} new games played, the rest from the db"),
        ("wins", f"{s.wins}"),
        ("success rate", f"{s.success_rate:.4f} ({rate_percent(s.success_rate, 2)}%)"),
        ("Hoeffding", f"+-{s.hoeffding_half_width:.4f} (delta = {s.delta:g})"),
        ("Clopper-Pearson", f"[{lo:.4f}, {hi:.4f}] ({100 * (1 - s.alpha):g}%)"),
        ("mean duration", f"{_fmt(s.mean_duration)} steps (over wins)"),
        ("mean horizon", f"{_fmt(s.mean_horizon)} (over wins)"),
        ("collisions", f"{s.collisions}"),
        ("wall time", f"{elapsed:.1f} s, {_fmt(rate, '.3f')} games/s; "
         f"{s.mean_wall_time:.3f} s per game"),
    ]  # fmt: skip
    if sequential is not None:
        decided = {
            "accept_h0": f"P >= {sequential.theta:g}",
            "accept_h1": f"P < {sequential.theta:g}",
            None: "undecided (raise --runs)",
        }[s.sprt_decision]
        lines.append(
            ("SPRT", f"{decided} after {s.runs} runs (indifference {sequential.indiff:g})")
        )
    for key, value in lines:
        print(f"{key:<16} {value}")
    return 0


def add_smc_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "smc",
        help="statistical model checking of one experiment",
        description="Play N i.i.d. games of one experiment (game i seeded by "
        "SeedSequence([seed, i])), storing each finished game in the SQLite --db, and "
        "print the success rate with its Hoeffding half-width and exact Clopper-Pearson "
        "interval, and the mean convergence duration and horizon over the won games. "
        "Running the same command again resumes a stopped run; a larger --runs extends it.",
        epilog="examples:\n"
        "  vformation smc --game rbg --remove 4 --runs 100\n"
        "  vformation smc --game rbg --remove 3 --eps 0.1 --delta 0.01   # N = 2120\n"
        "  vformation smc --game rdg --M 1.0 --sprt 0.9 --indiff 0.05 --json\n"
        "  vformation smc --game ampc --M 0.5 --runs 500 --executor ray --address auto\n"
        "  vformation smc --game rbg --remove 2,4 --m 30 --runs 2000 --db results/t2.sqlite",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_game_arguments(parser)
    add_player_arguments(parser)
    n = parser.add_argument_group("sample size (one of --runs / --eps; default 2000 runs)")
    size = n.add_mutually_exclusive_group()
    size.add_argument(
        "--runs", type=_positive_int, help="games to play (with --sprt: the most to play)"
    )
    size.add_argument(
        "--eps",
        type=_unit_interval,
        help="additive error: N = ceil(4 ln(2/delta) / eps^2), the paper's formula",
    )
    n.add_argument(
        "--delta",
        type=_unit_interval,
        default=PAPER_DELTA,
        help="confidence parameter of --eps and of the Hoeffding half-width (0.01)",
    )
    n.add_argument(
        "--sprt",
        metavar="THETA",
        type=_unit_interval,
        help="sequential test of P(win) >= THETA (Wald's SPRT): stop once it decides",
    )
    n.add_argument("--indiff", type=_unit_interval, default=0.05, help="SPRT indifference (0.05)")
    n.add_argument("--sprt-alpha", type=_unit_interval, default=0.05, help="SPRT type I error")
    n.add_argument("--sprt-beta", type=_unit_interval, default=0.05, help="SPRT type II error")
    add_run_arguments(parser)
    parser.set_defaults(handler=_smc)


# ---------------------------------------------------------------------- reproduce
VERDICT_RULE = (
    "A: the paper's success rate lies in our Clopper-Pearson interval; B: our rate lies "
    "in the paper's Hoeffding interval, paper +- sqrt(ln(2/delta) / (2 * paper_runs)) "
    "(+-0.0364 for 2,000 runs, delta = 0.01). agree: A and B; compatible: one of them; "
    "differ: neither."
)


def _reproduce(args: argparse.Namespace) -> int:
    table = TABLES[args.table]
    if args.list:
        for row in table.rows:
            p = row.paper
            print(
                f"{row.label:<24} paper {p.success_percent:5.1f}%  conv {_fmt(p.duration)}  "
                f"horizon {_fmt(p.horizon)}  {json.dumps(row.experiment.to_config())}"
            )
        return 0
    results = reproduce(
        table, args.runs, args.seed, args.db, args.workers, args.executor,
        ray_address=args.address, progress=not args.no_progress, rows=args.row or None,
        controller=args.controller, controller_options=_controller_options(args),
        delta=args.delta, alpha=args.alpha,
    )  # fmt: skip
    if args.json:
        _print_json(
            {
                "table": table.name,
                "title": table.title,
                "runs": args.runs,
                "master_seed": args.seed,
                "db": str(args.db),
                "alpha": args.alpha,
                "delta": args.delta,
                "paper_runs": table.paper_runs,
                "verdict_rule": VERDICT_RULE,
                "rows": [r.to_dict() for r in results],
            }
        )
        return 0
    if args.markdown:
        _print_markdown(table.title, results, args)
        return 0
    _print_table(table.title, results, args)
    return 0


def _print_markdown(title: str, results: list[RowResult], args: argparse.Namespace) -> None:
    """The table as GitHub Markdown (what docs/reproduction.md embeds)."""
    level = f"{100 * (1 - args.alpha):g}%"
    print(f"**{title}** (master seed {args.seed}; paper values in parentheses)\n")
    print(
        f"| row | runs | wins | success | {level} Clopper-Pearson | paper | verdict "
        "| convergence steps | horizon |"
    )
    print("|---|---:|---:|---:|---:|---:|---|---:|---:|")
    for r in results:
        s, p = r.summary, r.row.paper
        lo, hi = s.clopper_pearson
        print(
            f"| {r.label} | {s.runs} | {s.wins} | {rate_percent(s.success_rate)}% "
            f"| [{100 * lo:.1f}, {100 * hi:.1f}] | {p.success_percent:.1f}% | {r.verdict} "
            f"| {_fmt(s.mean_duration)} ({_fmt(p.duration)}) "
            f"| {_fmt(s.mean_horizon)} ({_fmt(p.horizon)}) |"
        )


def _print_table(title: str, results: list[RowResult], args: argparse.Namespace) -> None:
    level = f"{100 * (1 - args.alpha):g}%"
    print(title)
    print(f"master seed {args.seed}, db {args.db}; ours (paper)")
    header = (
        f"{'row':<22} {'runs':>5} {'wins':>5} {'success':>8} {level + ' CP interval':>18} "
        f"{'paper':>7}  {'verdict':<10} {'convergence':>15} {'horizon':>13}"
    )
    print(header)
    for r in results:
        s, p = r.summary, r.row.paper
        lo, hi = s.clopper_pearson
        print(
            f"{r.label:<22} {s.runs:>5} {s.wins:>5} {rate_percent(s.success_rate):>7}% "
            f"{f'[{100 * lo:.1f}, {100 * hi:.1f}]':>18} {p.success_percent:>6.1f}%  "
            f"{r.verdict:<10} {f'{_fmt(s.mean_duration)} ({_fmt(p.duration)})':>15} "
            f"{f'{_fmt(s.mean_horizon)} ({_fmt(p.horizon)})':>13}"
        )
    print(f"verdict: {VERDICT_RULE}")


def add_reproduce_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "reproduce",
        help="reproduce one of the paper's tables",
        description="Run every row of one of the paper's tables (SPEC section 8) into the "
        "SQLite --db and print each row beside the paper's numbers, with our "
        "Clopper-Pearson interval, the Hoeffding half-width and a verdict. "
        f"Verdict rule: {VERDICT_RULE} Rates in --json are fractions in [0, 1].",
        epilog="examples:\n"
        "  vformation reproduce table1                 # 2,000 runs per row, as the paper\n"
        "  vformation reproduce table2 --runs 30 --json\n"
        "  vformation reproduce table3 --runs 200 --workers 2 --db results/t3.sqlite\n"
        "  vformation reproduce table1 --preset paper  # the literal search\n"
        "  vformation reproduce table1 --row 'bird 4' --runs 500\n"
        "  vformation reproduce table2 --list          # the rows and their configs",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("table", choices=sorted(TABLES), help="which table")
    parser.add_argument(
        "--runs", type=_positive_int, default=PAPER_RUNS, help="games per row (2000)"
    )
    parser.add_argument(
        "--row", action="append", metavar="LABEL", help="only this row (repeatable)"
    )
    parser.add_argument("--list", action="store_true", help="list the rows and exit")
    parser.add_argument(
        "--delta", type=_unit_interval, default=PAPER_DELTA, help="Hoeffding delta (0.01)"
    )
    over = parser.add_argument_group("controller overrides (default: each row's AMPC)")
    over.add_argument("--controller", help="play every row with this controller instead")
    over.add_argument("--preset", help="AMPC search preset: default, paper, reference")
    over.add_argument("--h-max", type=_positive_int, help="AMPC largest horizon")
    over.add_argument("--horizon", type=_positive_int, help="MPC fixed horizon")
    over.add_argument(
        "--controller-opt",
        metavar="KEY=VALUE",
        type=_key_value,
        action="append",
        default=[],
        help="any controller option, e.g. --controller-opt beta=5",
    )
    add_run_arguments(parser, markdown=True)
    parser.set_defaults(handler=_reproduce)


# ------------------------------------------------------------------------- render
def _size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    try:
        size = (int(width), int(height))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be WIDTHxHEIGHT, e.g. 640x480, got {text!r}"
        ) from None
    if not sep or not all(64 <= s <= 8192 for s in size):
        raise argparse.ArgumentTypeError(
            f"must be WIDTHxHEIGHT with sides in [64, 8192], got {text!r}"
        )
    return size


def _check_animation_path(path: str | None, flag: str) -> None:
    if path is None:
        return
    from vformation_env.animation import ANIMATION_FORMATS

    if Path(path).suffix.lower() not in ANIMATION_FORMATS:
        raise UsageError(f"{flag} must end in {' or '.join(ANIMATION_FORMATS)}, got {path}")


def _played_states(exp: Experiment, seed: int, index: int):
    """Play game ``index`` of the sample with master seed ``seed``; returns the game and
    its states ``(pos, vel, alive, disp, info)`` at ``t = 0 .. steps``."""
    from vformation_env.animation import EpisodeRecorder
    from vformation_env.match import play_match

    spec, controller, attacker = exp.build()
    recorder = EpisodeRecorder()
    game = play_match(spec, controller, attacker, game_seed_sequence(seed, index), on_step=recorder)
    start = _start_state(spec, game_seed_sequence(seed, index), game.removed)
    terms = start.fitness(spec.flock)
    first = {"t": 0, "J": float(terms.J), "vm": float(terms.vm), "cv": float(terms.cv),
             "ub": float(terms.ub)}  # fmt: skip
    return spec, game, [(start.pos, start.vel, start.alive, None, first), *recorder.states]


def _render(args: argparse.Namespace) -> int:
    from vformation.experiments import record_from_game

    if args.out is None and args.save is None:
        raise UsageError("give --out DIR (one PNG per step) and/or --save PATH (.gif or .mp4)")
    _check_animation_path(args.save, "--save")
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
    from vformation_env.rendering import FlockRenderer, require_pillow

    renderer = FlockRenderer(args.size)  # Pillow is checked before the game is played
    spec, game, states = _played_states(exp, args.seed, args.index)
    title = args.title if args.title is not None else exp.label
    frames = []
    for pos, vel, alive, disp, info in states:
        frames.append(
            renderer.draw(pos, vel, alive, disp=disp, info={**info, "title": title},
                          config=spec.flock)
        )  # fmt: skip
    written: list[str] = []
    if out_dir is not None:
        Image, _, _ = require_pillow()
        out_dir.mkdir(parents=True, exist_ok=True)
        for old_file in out_dir.glob("frame_*.png"):
            old_file.unlink()  # only with --overwrite (checked above)
        digits = max(4, len(str(len(frames) - 1)))
        for t, frame in enumerate(frames):
            path = out_dir / f"frame_{t:0{digits}d}.png"
            Image.fromarray(frame, "RGB").save(path)
            written.append(str(path))
    saved = None if args.save is None else save_animation(frames, args.save, args.fps)
    record = record_from_game(game, args.index, args.seed)
    if args.json:
        _print_json(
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
    print(_describe(exp))
    won = "controller won" if record.won else "attacker won"
    print(
        f"seed {args.seed}, game {args.index}: {won} after {record.steps} steps "
        f"(final J = {record.final_J:.3e}, mean horizon {_fmt(record.mean_horizon)})"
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
    o.add_argument("--seed", type=_nonnegative_int, default=0, help="master seed (0)")
    o.add_argument(
        "--index", type=_nonnegative_int, default=0, help="game index within the sample (0)"
    )
    o.add_argument("--out", metavar="DIR", help="write one PNG per state into this folder")
    o.add_argument(
        "--overwrite", action="store_true", help="replace the frame_*.png files already in --out"
    )
    o.add_argument(
        "--save", metavar="PATH", help="write an animation (.gif needs Pillow; .mp4 imageio-ffmpeg)"
    )
    o.add_argument("--fps", type=float, default=4.0, help="frames per second of --save (4)")
    o.add_argument(
        "--size", type=_size, default=(640, 480), metavar="WxH", help="frame size (640x480)"
    )
    o.add_argument("--title", help="text on the right of the heads-up line (default: the label)")
    o.add_argument("--json", action="store_true", help="print JSON on stdout")
    parser.set_defaults(handler=_render)


# --------------------------------------------------------------------------- plot
_PLOT_KINDS = ("success", "durations", "horizons")


def _open_store(path: str) -> Store:
    if not Path(path).is_file():
        raise UsageError(
            f"no SMC store at {path}: run 'vformation smc' or 'vformation reproduce' first, "
            "or pass --db"
        )
    return Store(path)


def _paper_rows() -> dict[str, Any]:
    """Every paper row by the config_id of its experiment."""
    return {
        config_id(row.experiment.to_config()): row.paper
        for table in TABLES.values()
        for row in table.rows
    }


def _table_selection(args: argparse.Namespace, store: Store) -> list[tuple[str, str, Any]]:
    """``(label, config_id, paper row)`` of the rows of ``--table`` found in the store."""
    table = TABLES[args.table]
    rows = [table.row(label) for label in args.row] if args.row else list(table.rows)
    options = _controller_options(args)
    if args.controller is not None or options:
        rows = [
            replace(r, experiment=r.experiment.with_controller(args.controller, **options))
            for r in rows
        ]
    labels = store.configs()
    stored = {cid for cid in labels if store.done_indices(cid)}
    chosen, missing = [], []
    for r in rows:
        cid = config_id(r.experiment.to_config())
        if cid not in stored:
            same = sorted(c for c in stored if labels[c] == r.label)
            if len(same) > 1:
                raise UsageError(
                    f"row {r.label!r}: the store has {len(same)} configurations with this label "
                    f"({', '.join(c[:12] for c in same)}) and none is the table's own; choose "
                    "with the controller overrides (--controller, --preset, --controller-opt) "
                    "the ones 'vformation reproduce' ran"
                )
            if not same:
                missing.append(r.label)
                continue
            cid = same[0]
            print(f"row {r.label!r}: using configuration {cid[:12]} (same label)", file=sys.stderr)
        chosen.append((r.label, cid, r.paper))
    if missing:
        print(f"not in {args.db}, left out: {', '.join(missing)}", file=sys.stderr)
    if not chosen:
        raise UsageError(
            f"no row of {args.table} has games in {args.db}: run 'vformation reproduce "
            f"{args.table}' (with the same controller overrides) first"
        )
    return chosen


def _store_selection(args: argparse.Namespace, store: Store) -> list[tuple[str, str, Any]]:
    """``(label, config_id, paper row or None)`` of every configuration (or ``--config``)."""
    labels = store.configs()
    paper = _paper_rows()
    wanted = args.config or None
    chosen = []
    for cid, label in labels.items():
        if (
            wanted is not None
            and label not in wanted
            and not any(len(w) >= 6 and cid.startswith(w) for w in wanted)
        ):
            continue
        if store.done_indices(cid):
            chosen.append((label, cid, paper.get(cid)))
    if not chosen:
        which = f" of the configuration(s) {wanted}" if wanted else ""
        raise UsageError(f"{args.db} holds no games{which}; its configurations: "
                         f"{sorted(set(labels.values())) or 'none'}")  # fmt: skip
    counts: dict[str, int] = {}
    for label, _, _ in chosen:
        counts[label] = counts.get(label, 0) + 1
    # one plot entry per configuration: a label used twice gets its config id
    return [(f"{lab} [{cid[:6]}]" if counts[lab] > 1 else lab, cid, p) for lab, cid, p in chosen]


def _plot_selection(args: argparse.Namespace, store: Store) -> list[tuple[str, str, Any]]:
    if args.table is not None:
        if args.config:
            raise UsageError("--config selects configurations without --table; use --row with it")
        return _table_selection(args, store)
    if args.row:
        raise UsageError("--row needs --table")
    return _store_selection(args, store)


def _plot_success(args: argparse.Namespace) -> dict[str, Any]:
    from vformation.plots import plot_success_rates
    from vformation.smc import summarize

    with _open_store(args.db) as store:
        rows = []
        for label, cid, paper in _plot_selection(args, store):
            s = summarize(store.runs(cid), PAPER_DELTA, args.alpha, label, config_id=cid)
            rows.append(
                {
                    "label": label,
                    "runs": s.runs,
                    "wins": s.wins,
                    "success_rate": s.success_rate,
                    "ci_low": s.clopper_pearson[0],
                    "ci_high": s.clopper_pearson[1],
                    "paper_success": None if paper is None else paper.success,
                    "config_id": cid,
                }
            )
    title = args.title if args.title is not None else _plot_title(args, "success rate")
    level = f"{100 * (1 - args.alpha):g}% Clopper-Pearson"
    path = plot_success_rates(rows, args.out, title=title, interval_name=level)
    return {"rows": rows, "out": str(path)}


def _plot_durations(args: argparse.Namespace) -> dict[str, Any]:
    from vformation.plots import plot_durations

    with _open_store(args.db) as store:
        records, paper_means, rows = {}, {}, []
        for label, cid, paper in _plot_selection(args, store):
            runs = store.runs(cid)
            records[label] = runs
            if paper is not None and paper.duration is not None:
                paper_means[label] = paper.duration
            won = [r.duration for r in runs if r.won and r.duration is not None]
            rows.append(
                {
                    "label": label,
                    "runs": len(runs),
                    "wins": len(won),
                    "mean_duration": float(np.mean(won)) if won else None,
                    "paper_duration": paper_means.get(label),
                    "config_id": cid,
                }
            )
    title = args.title if args.title is not None else _plot_title(args, "convergence duration")
    path = plot_durations(records, args.out, paper_means=paper_means, title=title)
    return {"rows": rows, "out": str(path)}


def _plot_title(args: argparse.Namespace, what: str) -> str:
    if args.table is not None:
        return f"{TABLES[args.table].title.split(':')[0]}: {what}"
    return what[0].upper() + what[1:]


def _stored_horizons(args: argparse.Namespace) -> tuple[str, list[int], None, int | None]:
    with _open_store(args.db) as store:
        labels = store.configs()
        wanted = args.config
        hits = [c for c, lab in labels.items() if lab == wanted]
        if not hits and len(wanted) >= 6:
            hits = [c for c in labels if c.startswith(wanted)]
        if not hits:
            raise UsageError(
                f"{args.db} has no configuration labelled {wanted!r}; its labels: "
                f"{sorted(set(labels.values())) or 'none'}"
            )
        if len(hits) > 1:
            raise UsageError(
                f"{len(hits)} configurations are labelled {wanted!r} "
                f"({', '.join(c[:12] for c in hits)}): pass a config id prefix as --config"
            )
        cid = hits[0]
        runs = {r.game_index: r for r in store.runs(cid)}
        config, label = store.config(cid)
    if args.index not in runs:
        raise UsageError(
            f"{label!r} has no stored game {args.index}; stored: "
            f"{min(runs)}..{max(runs)} ({len(runs)} games)"
            if runs
            else f"{label!r} has no stored games"
        )
    horizons = runs[args.index].extra.get("horizons")
    if horizons is None:
        raise UsageError(f"game {args.index} of {label!r} stored no 'horizons' in its extra")
    controller = config.get("controller", {})
    h_max = _h_max(controller.get("name"), controller.get("options", {}))
    return f"{label}, game {args.index}", list(horizons), None, h_max


def _h_max(controller: str | None, options: Any) -> int | None:
    if controller == "ampc":
        return options.get("h_max")
    if controller == "mpc":
        return options.get("horizon", 1)
    return None


def _plot_horizons(args: argparse.Namespace) -> dict[str, Any]:
    from vformation.plots import plot_horizons

    if args.config is not None:
        name, horizons, J, h_max = _stored_horizons(args)
        phi = None
    else:
        exp = experiment_from_args(args)
        from vformation_env.match import play_match

        spec, controller, attacker = exp.build()
        game = play_match(spec, controller, attacker, game_seed_sequence(args.seed, args.index))
        name = f"{exp.label}, seed {args.seed}, game {args.index}"
        horizons, J, phi = list(game.horizons), list(game.J), spec.flock.phi
        h_max = _h_max(exp.controller, exp.controller_options)
    # a stopped AMPC reports horizon 0 (no plan) for the steps after it stopped
    n = len(horizons)
    while n and horizons[n - 1] == 0:
        n -= 1
    if n == 0 or 0 in horizons[:n]:
        raise UsageError(
            f"{name}: the controller reported no planning horizon (horizon 0 at "
            f"{horizons.count(0)} of {len(horizons)} steps); plot horizons needs a planning "
            "controller such as ampc or mpc"
        )
    shown = horizons[:n]
    if J is not None:
        J = J[: n + 1]
    title = args.title if args.title is not None else f"Horizons: {name}"
    path = plot_horizons(shown, args.out, J=J, phi=phi, h_max=h_max, title=title)
    return {
        "game": name,
        "horizons": shown,
        "mean_horizon": float(np.mean(shown)),
        "stopped_steps": len(horizons) - n,
        "J": J,
        "out": str(path),
    }


def _plot(args: argparse.Namespace) -> int:
    if Path(args.out).suffix == "":
        raise UsageError(f"--out needs a file suffix such as .png, got {args.out}")
    handler = {"success": _plot_success, "durations": _plot_durations, "horizons": _plot_horizons}
    out = {"plot": args.kind, **handler[args.kind](args)}
    if args.json:
        _print_json(out)
        return 0
    if "rows" in out:
        for row in out["rows"]:
            print(f"{row['label']}: {row['runs']} runs, {row['wins']} won")
    else:
        print(f"{out['game']}: mean horizon {out['mean_horizon']:.2f} over {len(out['horizons'])} "
              f"steps")  # fmt: skip
    print(f"plot written to {out['out']}")
    return 0


def _add_plot_selection(parser: argparse.ArgumentParser) -> None:
    s = parser.add_argument_group("what to plot")
    s.add_argument(
        "--db", default=DEFAULT_DB, help=f"SQLite store of finished games (default {DEFAULT_DB})"
    )
    s.add_argument(
        "--table",
        choices=sorted(TABLES),
        help="the rows of a paper table, beside the paper's values (default: every "
        "configuration in the store)",
    )
    s.add_argument("--row", action="append", metavar="LABEL", help="with --table: only this row")
    s.add_argument(
        "--config",
        action="append",
        metavar="LABEL",
        help="without --table: only this configuration (its label or a config id prefix of "
        "at least 6 characters); repeatable",
    )
    over = parser.add_argument_group(
        "controller overrides of --table (as given to 'vformation reproduce')"
    )
    over.add_argument("--controller", help="the controller every row was played with")
    over.add_argument("--preset", help="AMPC search preset")
    over.add_argument("--h-max", type=_positive_int, help="AMPC largest horizon")
    over.add_argument("--horizon", type=_positive_int, help="MPC fixed horizon")
    over.add_argument(
        "--controller-opt", metavar="KEY=VALUE", type=_key_value, action="append", default=[],
        help="any controller option",
    )  # fmt: skip


def _add_plot_output(parser: argparse.ArgumentParser) -> None:
    o = parser.add_argument_group("output")
    o.add_argument(
        "--out", required=True, metavar="PATH", help="the figure (.png, .pdf, .svg, ...)"
    )
    o.add_argument("--title", help="the figure's title")
    o.add_argument("--json", action="store_true", help="print what was plotted as JSON")


def add_plot_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "plot",
        help="figures of SMC results: success rates, durations, horizons",
        description="Plot results from the SMC store: 'success' draws each configuration's "
        "success rate with its exact Clopper-Pearson interval beside the paper's value; "
        "'durations' the distribution of the convergence durations of the won games; "
        "'horizons' the horizon the controller used at each step of one game (read from a "
        "stored game with --config, or played from the game flags with --seed/--index).",
        epilog="examples:\n"
        "  vformation plot success --table table1 --out docs/img/table1_success.png\n"
        "  vformation plot success --db results/t3.sqlite --out success.pdf\n"
        "  vformation plot durations --table table2 --out docs/img/table2_durations.png\n"
        "  vformation plot horizons --game rbg --remove 3 --seed 0 --index 5 --out h.png\n"
        "  vformation plot horizons --config 'bird 3' --index 5 --out h.png",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    kinds = parser.add_subparsers(dest="kind", metavar="KIND", required=True)
    for kind, help_text in (
        ("success", "success rate per configuration with its Clopper-Pearson interval"),
        ("durations", "distribution of the convergence durations of the won games"),
    ):
        sub = kinds.add_parser(kind, help=help_text, description=help_text + ".")
        _add_plot_selection(sub)
        sub.add_argument(
            "--alpha", type=_unit_interval, default=0.05, help="Clopper-Pearson 1 - level"
        )
        _add_plot_output(sub)
        sub.set_defaults(handler=_plot)
    sub = kinds.add_parser(
        "horizons",
        help="the horizon used at each step of one game",
        description="The horizon the controller used at each step of one game, with J on a "
        "log axis. With --config: game --index of that configuration in --db (its stored "
        "'horizons'). Otherwise the game and player flags of 'play' describe the game, and "
        "game --index of the sample with master seed --seed is played. Steps after AMPC "
        "stopped (horizon 0) are left out.",
        epilog="examples:\n"
        "  vformation plot horizons --game rbg --remove 4 --seed 0 --out h.png\n"
        "  vformation plot horizons --game ampc --M 1.0 --index 3 --out h.png\n"
        "  vformation plot horizons --db results/vformation.sqlite --config 'bird 4' "
        "--index 12 --out h.png",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_game_arguments(sub)
    add_player_arguments(sub)
    g = sub.add_argument_group("which game")
    g.add_argument("--seed", type=_nonnegative_int, default=0, help="master seed (0)")
    g.add_argument(
        "--index", type=_nonnegative_int, default=0, help="game index within the sample (0)"
    )
    g.add_argument(
        "--config",
        metavar="LABEL",
        help="read game --index of this configuration (label or config id prefix) from --db "
        "instead of playing it; the game and player flags are then not used",
    )
    g.add_argument(
        "--db", default=DEFAULT_DB, help=f"with --config: the SMC store (default {DEFAULT_DB})"
    )
    _add_plot_output(sub)
    sub.set_defaults(handler=_plot)


# ----------------------------------------------------------------------- the parser
#: The subcommands, each registered by one function ``add_NAME_command(subparsers)``.
COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_play_command,
    add_smc_command,
    add_reproduce_command,
    add_render_command,
    add_plot_command,
    add_train_command,
]


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("vformation")
    except Exception:  # noqa: BLE001 - not installed: running from a checkout
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    """The ``vformation`` argument parser with every subcommand of :data:`COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="V-formation games of 'Attacking the V': play games, run statistical "
        "model checking, reproduce the paper's tables.",
        epilog="examples:\n"
        "  vformation play --game rbg --remove 4\n"
        "  vformation smc --game rdg --M 0.75 --runs 200\n"
        "  vformation reproduce table1 --runs 30 --json\n"
        "  vformation render --game rbg --remove 2 --save game.gif\n"
        "  vformation plot success --table table1 --out table1.png\n"
        "  vformation train controller --env vformation/RemoveBirds-v0 --timesteps 200000\n"
        "run 'vformation COMMAND --help' for the options of a command",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS:
        add(subparsers)
    return parser


def _error(command: str | None, message: str) -> None:
    where = PROG if command is None else f"{PROG} {command}"
    print(f"{where}: error: {' '.join(str(message).split())}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``vformation`` command line; returns the exit status.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default: ``sys.argv[1:]``).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error (status 2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    command = args.command
    try:
        return int(args.handler(args))
    except BrokenPipeError:  # e.g. `vformation ... --json | head`: the reader left
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return 1
    except KeyboardInterrupt:
        db = getattr(args, "db", None)
        kept = (
            f"; the finished games are kept in {db}: run the same command to resume" if db else ""
        )
        _error(command, f"interrupted{kept}")
        return 130
    except Exception as exc:
        if args.debug:
            raise
        from gymnasium.error import DependencyNotInstalled

        if isinstance(exc, DependencyNotInstalled | ImportError):
            _error(command, str(exc))
            return 1
        if isinstance(exc, ValueError | OSError):
            _error(command, str(exc))
            return 2
        raise
