"""``vformation reproduce``: the paper's Tables 1-3, each row beside the paper's numbers."""

from __future__ import annotations

import argparse
import json

from vformation.argtypes import positive_int
from vformation.experiments import PAPER_DELTA, PAPER_RUNS, TABLES, RowResult, reproduce
from vformation.smc import rate_percent

from .common import db_text, fmt, print_json, run_store, unit_interval
from .flags import (
    SB3_TRUST,
    add_controller_arguments,
    add_run_arguments,
    controller_options,
    run_options,
)

__all__ = ["VERDICT_RULE", "add_reproduce_command"]

VERDICT_RULE = (
    "A: the paper's success rate lies in our Clopper-Pearson interval; B: our rate lies "
    "in the paper's Hoeffding interval, paper +- sqrt(ln(2/delta) / (2 * paper_runs)) "
    "(+-0.0364 for 2,000 runs, delta = 0.01). agree: A and B; compatible: one of them; "
    "differ: neither."
)

#: The help of the controller overrides of ``reproduce``.
_OVERRIDE_HELP = {
    "controller": f"play every row with this controller instead (as for smc; {SB3_TRUST})",
    "preset": "AMPC search preset: default, paper, reference",
    "h_max": "AMPC largest horizon",
    "horizon": "MPC fixed horizon",
    "controller_opt": "any controller option, e.g. --controller-opt beta=5",
}


def _reproduce(args: argparse.Namespace) -> int:
    table = TABLES[args.table]
    if args.list:
        for row in table.rows:
            p = row.paper
            print(
                f"{row.label:<24} paper {p.success_percent:5.1f}%  conv {fmt(p.duration)}  "
                f"horizon {fmt(p.horizon)}  {json.dumps(row.experiment.to_config())}"
            )
        return 0
    options = run_options(args)
    with run_store(args) as store:
        results = reproduce(
            table, args.runs, args.seed, store, options=options, rows=args.row or None,
            controller=args.controller, controller_options=controller_options(args),
        )  # fmt: skip
    if args.json:
        print_json(
            {
                "table": table.name,
                "title": table.title,
                "runs": args.runs,
                "master_seed": args.seed,
                "db": args.db,
                "db_sources": args.db_sources,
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
            f"| {fmt(s.mean_duration)} ({fmt(p.duration)}) "
            f"| {fmt(s.mean_horizon)} ({fmt(p.horizon)}) |"
        )


def _print_table(title: str, results: list[RowResult], args: argparse.Namespace) -> None:
    level = f"{100 * (1 - args.alpha):g}%"
    print(title)
    print(f"master seed {args.seed}, db {db_text(args)}; ours (paper)")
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
            f"{r.verdict:<10} {f'{fmt(s.mean_duration)} ({fmt(p.duration)})':>15} "
            f"{f'{fmt(s.mean_horizon)} ({fmt(p.horizon)})':>13}"
        )
    print(f"verdict: {VERDICT_RULE}")


def add_reproduce_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "reproduce",
        help="reproduce one of the paper's tables",
        description="Run every row of one of the paper's tables (docs/reproduction.md) into the "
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
        "--runs", type=positive_int, default=PAPER_RUNS, help="games per row (2000)"
    )
    parser.add_argument(
        "--row", action="append", metavar="LABEL", help="only this row (repeatable)"
    )
    parser.add_argument("--list", action="store_true", help="list the rows and exit")
    parser.add_argument(
        "--delta", type=unit_interval, default=PAPER_DELTA, help="Hoeffding delta (0.01)"
    )
    over = parser.add_argument_group("controller overrides (default: each row's AMPC)")
    add_controller_arguments(over, _OVERRIDE_HELP)
    add_run_arguments(parser, markdown=True)
    parser.set_defaults(handler=_reproduce)
