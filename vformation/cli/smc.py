"""``vformation smc``: N i.i.d. games of one experiment, resumable, with intervals."""

from __future__ import annotations

import argparse
import sys
import time

from vformation.argtypes import positive_int
from vformation.experiments import PAPER_DELTA, PAPER_RUNS, run_experiment
from vformation.smc import (
    SPRT,
    TRACE_SIGNALS,
    Formula,
    PropertyError,
    additive_sample_size,
    config_id,
    parse,
    rate_percent,
)

from .common import db_text, describe, fmt, print_json, run_store, unit_interval
from .flags import (
    add_game_arguments,
    add_player_arguments,
    add_run_arguments,
    experiment_from_args,
    run_options,
)

__all__ = ["add_smc_command"]


def property_formula(text: str) -> Formula:
    """``--property``: a bounded temporal formula over the trace signals (docs/smc.md)."""
    try:
        return parse(text, TRACE_SIGNALS)
    except PropertyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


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
    options = run_options(args, sequential)
    spec, _, _ = exp.build()  # bad player options fail here, before any worker starts
    formula = args.property
    if formula is not None and formula.horizon > spec.max_steps:
        print(
            f"note: the property looks up to step {formula.horizon}, but a game lasts at "
            f"most {spec.max_steps} steps: its windows are cut at the end of each game's "
            "trace (docs/smc.md, 'Properties over traces')",
            file=sys.stderr,
        )
    config = exp.to_config()
    with run_store(args) as store:
        cid = config_id(config)
        before = len(store.done_indices(cid, args.seed)) if cid in store.configs() else 0
        start = time.perf_counter()
        summary = run_experiment(exp, n_runs, args.seed, store, options=options, property=formula)
        elapsed = time.perf_counter() - start
        new = len(store.done_indices(cid, args.seed)) - before
    rate = new / elapsed if new and elapsed > 0 else None
    out = {
        **summary.to_dict(),
        "ci_low": summary.clopper_pearson[0],
        "ci_high": summary.clopper_pearson[1],
        "property": spec.default_property if formula is None else str(formula),
        "property_is_default": formula is None,
        "n_runs": n_runs,
        "n_runs_from": how,
        "master_seed": args.seed,
        "new_games": new,
        "elapsed": elapsed,
        "games_per_second": rate,
        "db": args.db,
        "db_sources": args.db_sources,
        "experiment": config,
        "sprt": None
        if sequential is None
        else {
            "theta": sequential.theta,
            "indiff": sequential.indiff,
            "p0": sequential.p0,
            "p1": sequential.p1,
            "alpha": sequential.alpha,
            "beta": sequential.beta,
            "decision": summary.sprt_decision,
        },
    }
    if args.json:
        print_json(out)
        return 0
    s = summary
    lo, hi = s.clopper_pearson
    over = "wins" if formula is None else "satisfying games that were won"
    print(describe(exp))
    print(f"config {s.config_id[:12]}, master seed {args.seed}, db {db_text(args)}")
    judged = f"{spec.default_property} (the game's outcome)" if formula is None else str(formula)
    lines = [
        ("property", judged),
        ("runs", f"{s.runs} of {n_runs} ({how}); {new} new games played, the rest from the db"),
        ("wins" if formula is None else "satisfied", f"{s.wins}"),
        ("success rate", f"{s.success_rate:.4f} ({rate_percent(s.success_rate, 2)}%)"),
        ("Hoeffding", f"+-{s.hoeffding_half_width:.4f} (delta = {s.delta:g})"),
        ("Clopper-Pearson", f"[{lo:.4f}, {hi:.4f}] ({100 * (1 - s.alpha):g}%)"),
        ("mean duration", f"{fmt(s.mean_duration)} steps (over {over})"),
        ("mean horizon", f"{fmt(s.mean_horizon)} (over {over})"),
        ("collisions", f"{s.collisions}"),
        ("wall time", f"{elapsed:.1f} s, {fmt(rate, '.3f')} games/s; "
         f"{s.mean_wall_time:.3f} s per game"),
    ]  # fmt: skip
    if sequential is not None:
        decided = {
            "accept_h0": f"P >= {sequential.theta:g}",
            "accept_h1": f"P < {sequential.theta:g}",
            None: "undecided (raise --runs)",
        }[s.sprt_decision]
        region = f"[{sequential.p1:.4g}, {sequential.p0:.4g}]"
        lines.append(("SPRT", f"{decided} after {s.runs} runs (indifference region {region})"))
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
        "A game succeeds when the controller wins (the game's default property, "
        "F[counted window] J < phi), or, with --property, when its trace satisfies the "
        "formula; stored games are judged on their stored traces without playing them "
        "again. Running the same command again resumes a stopped run; a larger --runs "
        "extends it.",
        epilog="examples:\n"
        "  vformation smc --game rbg --remove 4 --runs 100\n"
        "  vformation smc --game rbg --remove 3 --eps 0.1 --delta 0.01   # N = 2120\n"
        "  vformation smc --game rdg --M 1.0 --sprt 0.9 --indiff 0.05 --json\n"
        "  vformation smc --game rdg --M 0.5 --runs 200 --property 'G[0,40] mindist >= 1'\n"
        "  vformation smc --game rbg --remove 2 --property 'count[0,40](J >= 1e-3) <= 20'\n"
        "  vformation smc --game ampc --M 0.5 --runs 500 --executor ray --address auto\n"
        "  vformation smc --game rbg --remove 2,4 --m 30 --runs 2000 --db results/t2.sqlite",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_game_arguments(parser)
    add_player_arguments(parser)
    n = parser.add_argument_group("sample size (one of --runs / --eps; default 2000 runs)")
    size = n.add_mutually_exclusive_group()
    size.add_argument(
        "--runs", type=positive_int, help="games to play (with --sprt: the most to play)"
    )
    size.add_argument(
        "--eps",
        type=unit_interval,
        help="additive error: N = ceil(4 ln(2/delta) / eps^2), the paper's formula",
    )
    n.add_argument(
        "--delta",
        type=unit_interval,
        default=PAPER_DELTA,
        help="confidence parameter of --eps and of the Hoeffding half-width (0.01)",
    )
    n.add_argument(
        "--sprt",
        metavar="THETA",
        type=unit_interval,
        help="sequential test of P(win) >= THETA (Wald's SPRT): stop once it decides",
    )
    n.add_argument(
        "--indiff",
        type=unit_interval,
        default=0.05,
        help="SPRT indifference half-width: the test weighs THETA + INDIFF against THETA - "
        "INDIFF, each side clamped to half the distance from THETA to 0 or 1 (0.05)",
    )
    n.add_argument("--sprt-alpha", type=unit_interval, default=0.05, help="SPRT type I error")
    n.add_argument("--sprt-beta", type=unit_interval, default=0.05, help="SPRT type II error")
    p = parser.add_argument_group("property (docs/smc.md, 'Properties over traces')")
    p.add_argument(
        "--property",
        metavar="FORMULA",
        type=property_formula,
        help="judge each game by this bounded temporal formula over its trace instead of "
        "by the win, e.g. 'G[0,40] mindist >= 1 and F[20,40] J < 1e-3'; operators F[a,b], "
        "G[a,b], U[a,b], and/or/not/->, count/sum/min/max/mean[a,b](...), abs/min/max; "
        f"signals {', '.join(TRACE_SIGNALS)}",
    )
    add_run_arguments(parser)
    parser.set_defaults(handler=_smc)
