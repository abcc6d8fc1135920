"""``vformation reproduce``: the paper's Tables 1-3, each row beside the paper's numbers,
and the tables beyond the paper (``table4``, ``table5``: docs/reproduction.md)."""

from __future__ import annotations

import argparse
import json
import shlex
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from vformation.argtypes import nonnegative_int, positive_int
from vformation.experiments import (
    BEYOND_TABLES,
    PAPER_DELTA,
    PAPER_RUNS,
    TABLES,
    PaperTable,
    RowResult,
    SearchSettings,
    beyond_table,
    reproduce,
    search_removals,
)
from vformation.experiments.beyond import TABLE4_RUNS, TABLE5_B, TABLE5_R, TABLE5_RUNS, table5_grid
from vformation.experiments.removal_search import (
    default_search_path,
    load_search,
    removal_experiment,
    screen_store_path,
)
from vformation.smc import rate_percent

from .common import UsageError, db_text, fmt, key_value, print_json, run_store, unit_interval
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

#: The flags only ``table5`` takes (``dest`` names), and how they read in messages.
_TABLE5_FLAGS = {
    "search": "--search",
    "search_file": "--search-file",
    "B": "--B",
    "R": "--R",
    "search_seed": "--search-seed",
    "probe_games": "--probe-games",
    "probe_controller": "--probe-controller",
    "probe_opt": "--probe-opt",
    "top": "--top",
    "screen_games": "--screen-games",
    "beam": "--beam",
}
_SEARCH_DEFAULTS = SearchSettings()


def _table(args: argparse.Namespace) -> PaperTable:
    """The table ``args`` names; ``table5`` reads the search file."""
    if args.table != "table5":
        given = [flag for dest, flag in _TABLE5_FLAGS.items() if getattr(args, dest) not in
                 (None, False, [])]  # fmt: skip
        if given:
            raise UsageError(f"{', '.join(given)}: only table5 takes these flags")
    if args.table in TABLES:
        return TABLES[args.table]
    if args.table == "table5":
        return beyond_table("table5", search_file=_search_file(args), birds=args.B,
                            removed=args.R)  # fmt: skip
    return beyond_table(args.table)


def _search_file(args: argparse.Namespace) -> str:
    return str(default_search_path() if args.search_file is None else args.search_file)


def _reproduce(args: argparse.Namespace) -> int:
    try:
        table = _table(args)
    except ValueError as exc:
        raise UsageError(_flagged(str(exc))) from exc
    if args.search:
        return _search(args)
    if args.list:
        _print_list(table)
        return 0
    runs = table.default_runs if args.runs is None else args.runs
    if not table.rows:
        label, reason = table.unavailable[0]
        raise UsageError(
            f"{table.name} has no row this version can play ({len(table.unavailable)} rows "
            f"unavailable; the first, {label}: {reason})"
        )
    for label in args.row or []:  # a bad row fails before a store is opened
        table.row(label)
    options = run_options(args)
    with run_store(args) as store:
        results = reproduce(
            table, runs, args.seed, store, options=options, rows=args.row or None,
            controller=args.controller, controller_options=controller_options(args),
            stored_only=args.stored,
        )  # fmt: skip
    if args.stored:  # the rows with no stored game: listed as not run, below the table
        shown = {r.label for r in results}
        asked = args.row or [r.label for r in table.rows]
        not_run = tuple(
            (label, "not run yet: no stored game (run it without --stored)")
            for label in asked
            if label not in shown
        )
        table = replace(table, unavailable=table.unavailable + not_run)
    if args.json:
        out: dict[str, Any] = {
            "table": table.name,
            "title": table.title,
            "runs": runs,
            "master_seed": args.seed,
            "db": args.db,
            "db_sources": args.db_sources,
            "alpha": args.alpha,
            "delta": args.delta,
            "paper_runs": table.paper_runs if table.has_paper else None,
            "verdict_rule": VERDICT_RULE if table.has_paper else None,
            "rows": [r.to_dict() for r in results],
            "unavailable": [{"label": label, "reason": why} for label, why in table.unavailable],
        }
        if table.name == "table5":
            doc = load_search(_search_file(args))
            out["search"] = {"file": _search_file(args)} | {
                key: doc.get(key) for key in ("settings", "version", "command")
            }
        print_json(out)
        return 0
    _print_results(table, results, args, markdown=args.markdown)
    return 0


def _flagged(message: str) -> str:
    """A table5 grid error names its flag (``B must be among ...`` -> ``--B: ...``)."""
    head = message.split(" ", 1)[0]
    return f"--{head}: {message}" if head in ("B", "R") else message


# -------------------------------------------------------------------------- printing
#: A column: (Markdown header, text header, Markdown alignment, cell of a row).
Column = tuple[str, str, str, Callable[[RowResult], str]]


def _columns(table: PaperTable, results: list[RowResult], alpha: float) -> list[Column]:
    """The table's columns: ours, the paper's when it has numbers, then its statistics."""
    level = f"{100 * (1 - alpha):g}%"
    paper = table.has_paper

    def interval(r: RowResult) -> str:
        lo, hi = r.summary.clopper_pearson
        return f"[{100 * lo:.1f}, {100 * hi:.1f}]"

    def beside(ours: float | None, theirs: float | None) -> str:
        return f"{fmt(ours)} ({fmt(theirs)})" if paper else fmt(ours)

    cols: list[Column] = [
        ("row", "row", "---", lambda r: r.label),
        ("runs", "runs", "---:", lambda r: str(r.summary.runs)),
        ("wins", "wins", "---:", lambda r: str(r.summary.wins)),
        ("success", "success", "---:", lambda r: f"{rate_percent(r.summary.success_rate)}%"),
        (f"{level} Clopper-Pearson", f"{level} CP interval", "---:", interval),
    ]
    if paper:
        cols += [
            ("paper", "paper", "---:", lambda r: f"{r.row.paper.success_percent:.1f}%"),
            ("verdict", "verdict", "---", lambda r: r.verdict or "-"),
        ]
    cols += [
        ("convergence steps", "convergence", "---:",
         lambda r: beside(r.summary.mean_duration, r.row.paper and r.row.paper.duration)),
        ("horizon", "horizon", "---:",
         lambda r: beside(r.summary.mean_horizon, r.row.paper and r.row.paper.horizon)),
    ]  # fmt: skip
    seen: dict[str, Any] = {}
    for r in results:
        for stat in r.row.statistics:
            seen.setdefault(stat.name, stat)
    # the per-game figures of the traces first, those of the records (wall time) last
    for name, stat in sorted(seen.items(), key=lambda item: not item[1].needs_trace):

        def cell(r: RowResult, name: str = name, spec: str = stat.spec) -> str:
            return fmt(r.statistics.get(name), spec) if name in r.statistics else "-"

        cols.append((stat.header, stat.header, "---:", cell))
    return cols


def _print_results(
    table: PaperTable, results: list[RowResult], args: argparse.Namespace, markdown: bool
) -> None:
    """The table as text or as GitHub Markdown (what docs/reproduction.md embeds)."""
    cols = _columns(table, results, args.alpha)
    cells = [[col[3](r) for col in cols] for r in results]
    note = "; paper values in parentheses" if table.has_paper else ""
    if markdown:
        print(f"**{table.title}** (master seed {args.seed}{note})\n")
        print("| " + " | ".join(col[0] for col in cols) + " |")
        print("|" + "|".join(col[2] for col in cols) + "|")
        for row in cells:
            print("| " + " | ".join(row) + " |")
    else:
        print(table.title)
        print(f"master seed {args.seed}, db {db_text(args)}" + ("; ours (paper)" if note else ""))
        widths = [max([len(col[1])] + [len(row[i]) for row in cells]) for i, col in enumerate(cols)]
        for line in [[col[1] for col in cols], *cells]:
            print(
                "  ".join(
                    text.ljust(w) if col[2] == "---" else text.rjust(w)
                    for text, w, col in zip(line, widths, cols, strict=True)
                ).rstrip()
            )
        if table.has_paper:
            print(f"verdict: {VERDICT_RULE}")
    for label, reason in table.unavailable:
        print(("\n" if markdown else "") + f"{label}: {reason}")


def _print_list(table: PaperTable) -> None:
    for row in table.rows:
        p = row.paper
        shown = (
            f"paper {p.success_percent:5.1f}%  conv {fmt(p.duration)}  horizon {fmt(p.horizon)}"
            if p is not None
            else "no paper numbers"
        )
        print(f"{row.label:<24} {shown}  {json.dumps(row.experiment.to_config())}")
    for label, reason in table.unavailable:
        print(f"{label:<24} {reason}")


# ---------------------------------------------------------------------------- search
def _settings(args: argparse.Namespace) -> SearchSettings:
    """The search's budget and players from the flags (the table's controller overrides
    included)."""
    table_player = removal_experiment(7, (2,), 40).with_controller(
        args.controller, **controller_options(args)
    )
    probe = args.probe_controller or _SEARCH_DEFAULTS.probe_controller
    if args.probe_opt:
        probe_options = dict(args.probe_opt)
    elif args.probe_controller in (None, _SEARCH_DEFAULTS.probe_controller):
        probe_options = dict(_SEARCH_DEFAULTS.probe_options)
    else:
        probe_options = {}
    given = {
        "master_seed": args.search_seed,
        "probe_games": args.probe_games,
        "top": args.top,
        "screen_games": args.screen_games,
        "beam": args.beam,
    }
    return SearchSettings(
        probe_controller=probe,
        probe_options=probe_options,
        controller=table_player.controller,
        controller_options=dict(table_player.controller_options),
        **{key: value for key, value in given.items() if value is not None},
    )


def _command(settings: SearchSettings, grid: list[tuple[int, int]]) -> str:
    """The command that runs this search (recorded in the file)."""
    argv = ["vformation", "reproduce", "table5", "--search"]
    argv += ["--B", ",".join(str(b) for b in sorted({b for b, _ in grid}))]
    argv += ["--R", ",".join(str(r) for r in sorted({r for _, r in grid}))]
    argv += ["--search-seed", str(settings.master_seed)]
    argv += ["--probe-controller", settings.probe_controller]
    for key, value in sorted(settings.probe_options.items()):
        argv += ["--probe-opt", f"{key}={json.dumps(value)}"]
    for flag, value in (
        ("--probe-games", settings.probe_games),
        ("--top", settings.top),
        ("--screen-games", settings.screen_games),
        ("--beam", settings.beam),
    ):
        argv += [flag, str(value)]  # fmt: skip
    argv += ["--controller", settings.controller]
    for key, value in sorted(settings.controller_options.items()):
        argv += ["--controller-opt", f"{key}={json.dumps(value)}"]
    return shlex.join(argv)


def _search(args: argparse.Namespace) -> int:
    settings = _settings(args)
    if settings.master_seed == args.seed:
        raise UsageError(
            f"--search-seed {settings.master_seed} is the table's --seed: the screening games "
            "must not be the table's games (choose another --search-seed)"
        )
    try:
        grid = table5_grid(args.B, args.R)
    except ValueError as exc:
        raise UsageError(_flagged(str(exc))) from exc
    path = _search_file(args)
    from .app import _version

    doc = search_removals(
        grid, path, settings, options=run_options(args), command=_command(settings, grid),
        version=_version(),
    )  # fmt: skip
    if args.json:
        print_json({"search_file": path, **doc})
        return 0
    print(f"removal search: {path} (screening games in {screen_store_path(path)})")
    print(doc["command"])
    top_r = {b: max(r for bb, r in grid if bb == b) for b, _ in grid}
    for by_r in doc["results"].values():
        for entry in by_r.values():
            if entry["R"] > top_r.get(entry["B"], 0):
                continue
            best = entry["screen"][0]
            print(
                f"B={entry['B']} R={entry['R']}: birds {entry['removed']} "
                f"({entry['candidates']} candidates; "
                f"screen {best['wins']}/{best['runs']} won, mean convergence "
                f"{fmt(best['mean_duration'])}; {entry['elapsed_s']:.0f} s in its last run)"
            )
            for fig in entry["screen"]:
                print(
                    f"    screen {fig['removed']}: {fig['wins']}/{fig['runs']} won, "
                    f"conv {fmt(fig['mean_duration'])}, lowest J {fmt(fig['mean_J_min'], '.3g')}"
                )
    return 0


def _int_list(text: str) -> list[int]:
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be an integer or a comma-separated list (7,9), got {text!r}"
        ) from None


def add_reproduce_command(subparsers: argparse._SubParsersAction) -> None:
    d = _SEARCH_DEFAULTS
    parser = subparsers.add_parser(
        "reproduce",
        help="reproduce one of the paper's tables, or a table beyond it",
        description="Run every row of one of the paper's tables (docs/reproduction.md) into the "
        "SQLite --db and print each row beside the paper's numbers, with our "
        "Clopper-Pearson interval, the Hoeffding half-width and a verdict. "
        f"Verdict rule: {VERDICT_RULE} Rates in --json are fractions in [0, 1]. "
        "table4 and table5 go beyond the paper (no paper numbers, no verdict): table4, the "
        "energy, heading and collision attacks against the random and the planning attacker "
        f"at M = 0.25, 0.5, 1.0 ({TABLE4_RUNS} runs per row); table5, RBG for B in "
        f"{', '.join(map(str, TABLE5_B))} and R in {', '.join(map(str, TABLE5_R))}, removing "
        f"the birds the removal search found ({TABLE5_RUNS} runs per row). The search "
        "(--search) plays, per (B, R): a probe of --probe-games games per candidate removal "
        "(up to the V's mirror symmetry; R > 1 extends the --beam best of R - 1 by one bird) "
        "with a cheap controller, then --screen-games games with the table's controller for "
        "the --top candidates of the probe, on the master seed --search-seed; the lowest "
        "win rate is the removal. Budget per (B, R): --probe-games x candidates (about B/2 "
        "for R = 1, B for R > 1) cheap games plus --screen-games x --top games of the "
        f"table's controller; the defaults ({d.probe_games}, {d.screen_games} x {d.top}) "
        "play 140 probe and 90 AMPC games for B = 15 over R = 1..3. Measured on a shared "
        "2-core machine: B = 7 and 9 with --probe-games 3 --top 2 --screen-games 3 took 7 "
        "core-minutes; the defaults play 5 times the AMPC games (about 35 core-minutes for "
        "B = 7 and 9), B = 11 about 3 times B = 9, B = 15 several core-hours (a lost B = 15 "
        "AMPC game plays 40 steps of 1-15 s). The result is kept in --search-file and "
        "reused; a stopped search "
        "resumes.",
        epilog="examples:\n"
        "  vformation reproduce table1                 # 2,000 runs per row, as the paper\n"
        "  vformation reproduce table2 --runs 30 --json\n"
        "  vformation reproduce table3 --runs 200 --workers 2 --db results/t3.sqlite\n"
        "  vformation reproduce table1 --preset paper  # the literal search\n"
        "  vformation reproduce table1 --row 'bird 4' --runs 500\n"
        "  vformation reproduce table2 --list          # the rows and their configs\n"
        "  vformation reproduce table4 --markdown      # 200 runs per row\n"
        "  vformation reproduce table4 --row 'Heading random M=0.25' --runs 50\n"
        "  vformation reproduce table5 --search --B 7,9 --workers 2   # find the removals\n"
        "  vformation reproduce table5 --B 7,9 --json  # play the rows found (100 runs each)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("table", choices=[*sorted(TABLES), *BEYOND_TABLES], help="which table")
    parser.add_argument(
        "--runs",
        type=positive_int,
        help=f"games per row ({PAPER_RUNS} for the paper's tables, {TABLE4_RUNS} for "
        f"table4, {TABLE5_RUNS} for table5)",
    )
    parser.add_argument(
        "--row", action="append", metavar="LABEL", help="only this row (repeatable)"
    )
    parser.add_argument("--list", action="store_true", help="list the rows and exit")
    parser.add_argument(
        "--stored",
        action="store_true",
        help="play no game: each row over the games the store already holds from game 0 "
        "(at most --runs); a row with none is listed as not run",
    )
    parser.add_argument(
        "--delta", type=unit_interval, default=PAPER_DELTA, help="Hoeffding delta (0.01)"
    )
    over = parser.add_argument_group("controller overrides (default: each row's AMPC)")
    add_controller_arguments(over, _OVERRIDE_HELP)
    t5 = parser.add_argument_group("table5: the rows and the removal search")
    t5.add_argument(
        "--B",
        type=_int_list,
        action="extend",
        help=f"only these flock sizes, of {', '.join(map(str, TABLE5_B))} (repeat or 7,9)",
    )
    t5.add_argument(
        "--R",
        type=_int_list,
        action="extend",
        help=f"only these numbers of birds removed, of {', '.join(map(str, TABLE5_R))}",
    )
    t5.add_argument(
        "--search",
        action="store_true",
        help="run or resume the removal search for the chosen B and R (every R up to the "
        "largest chosen: the search extends R - 1), write --search-file, and exit",
    )
    t5.add_argument(
        "--search-file",
        metavar="PATH",
        help=f"the search's JSON (default {default_search_path()}); its screening games go "
        "to the same path with the suffix .sqlite",
    )
    t5.add_argument(
        "--search-seed",
        type=nonnegative_int,
        help=f"master seed of the screening games ({d.master_seed}; not the table's --seed)",
    )
    t5.add_argument(
        "--probe-controller",
        help=f"the probe's cheap controller ({d.probe_controller} with "
        + ", ".join(f"{k}={v}" for k, v in d.probe_options.items())
        + ")",
    )
    t5.add_argument(
        "--probe-opt",
        metavar="KEY=VALUE",
        type=key_value,
        action="append",
        default=[],
        help="an option of the probe's controller (replaces the default horizon=1)",
    )
    for flag, text in (
        ("--probe-games", f"probe games per candidate ({d.probe_games})"),
        ("--top", f"candidates screened with the table's controller ({d.top})"),
        (
            "--screen-games",
            f"games per screened candidate, the table's controller ({d.screen_games})",
        ),
        ("--beam", f"removals of R - 1 birds extended to R ({d.beam})"),
    ):
        t5.add_argument(flag, type=positive_int, help=text)
    add_run_arguments(parser, markdown=True)
    parser.set_defaults(handler=_reproduce)
