"""``vformation plot``: figures from the SMC store (success, durations) or of one game
(horizons)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from vformation.experiments import BEYOND_TABLES, PAPER_DELTA, TABLES, PaperTable, beyond_table
from vformation.experiments.beyond import TABLE4_PLANS, table5_grid, table5_label
from vformation.experiments.removal_search import default_search_path
from vformation.smc import Store, config_id, game_seed_sequence, open_store

from .common import DEFAULT_DB, UsageError, print_json, refuse_existing
from .flags import (
    add_alpha_argument,
    add_controller_arguments,
    add_game_arguments,
    add_json_argument,
    add_overwrite_argument,
    add_player_arguments,
    add_seed_arguments,
    controller_options,
    experiment_from_args,
)

__all__ = ["add_plot_command"]

#: The help of the controller overrides of ``plot success``/``plot durations --table``.
_OVERRIDE_HELP = {
    "controller": "the controller every row was played with",
    "preset": "AMPC search preset",
    "h_max": "AMPC largest horizon",
    "horizon": "MPC fixed horizon",
    "controller_opt": "any controller option",
}
_PLOT_KINDS = ("success", "durations", "horizons")


def _open_store(args: argparse.Namespace) -> Store:
    """The store ``plot`` reads, opened read-only; ``args.db`` becomes its path."""
    if args.db is not None and not Path(args.db).is_file():
        raise UsageError(
            f"no SMC store at {args.db}: run 'vformation smc' or 'vformation reproduce' "
            "first, or pass another --db"
        )
    store = open_store(args.db, read_only=True)
    args.db, args.db_sources = store.path, [source.path for source in store.sources]
    return store


def _paper_rows() -> dict[str, Any]:
    """Every paper row by the config_id of its experiment."""
    return {
        config_id(row.experiment.to_config()): row.paper
        for table in TABLES.values()
        for row in table.rows
    }


def _table(args: argparse.Namespace) -> PaperTable:
    """The table ``--table`` names; ``table5`` is read from ``--search-file``."""
    search_file = getattr(args, "search_file", None)
    if search_file is not None and args.table != "table5":
        raise UsageError("--search-file: only --table table5 takes it")
    if args.table in TABLES:
        return TABLES[args.table]
    if args.table == "table5":
        path = default_search_path() if search_file is None else search_file
        try:
            return beyond_table("table5", search_file=path)
        except ValueError as exc:
            raise UsageError(f"--search-file: {exc}") from None
    return beyond_table(args.table)


def _beyond_layout(table: PaperTable) -> dict[str, tuple[str, str, str]]:
    """``label -> (panel, series, x)`` of every row of a table beyond the paper, the
    unavailable ones included: Table 4 a panel per game (and collision channel), the
    attackers as series, ``M`` left to right; Table 5 one panel, ``B`` left to right,
    a series per ``R``."""
    if table.name == "table4":
        attackers = {"random": "random attacker", "ampc": "AMPC attacker"}
        games = {"energy": "Energy", "heading": "Heading"}
        layout = {}
        for plan in TABLE4_PLANS:
            params = dict(plan.params)
            panel = games.get(plan.game) or f"Collision {params.get('channel', 'spoof')}"
            x = f"M={params['M']:g}" if "M" in params else "(no M)"
            layout[plan.label] = (panel, attackers.get(plan.attacker, plan.attacker), x)
        return layout
    labels = [r.label for r in table.rows] + [name for name, _ in table.unavailable]
    layout = {}
    for b, r in table5_grid():
        head = table5_label(b, r)
        for label in labels:
            if label == head or label.startswith(head + ":"):
                layout[label] = ("RBG, the R removed that hurt most", f"R={r}", str(b))
    return layout


def _table_selection(args: argparse.Namespace, store: Store) -> list[tuple[str, str, Any]]:
    """``(label, config_id, paper row)`` of the rows of ``--table`` found in the store."""
    table = _table(args)
    try:
        rows = [table.row(label) for label in args.row] if args.row else list(table.rows)
    except ValueError as exc:
        raise UsageError(f"--row: {exc}") from None
    options = controller_options(args)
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
    if args.table in BEYOND_TABLES:
        return _plot_success_beyond(args)
    from vformation.plots import plot_success_rates
    from vformation.smc import summarize

    with _open_store(args) as store:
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


def _plot_success_beyond(args: argparse.Namespace) -> dict[str, Any]:
    """``plot success --table table4|table5``: panels of series (no paper values); a row
    with no stored games is drawn as "not run"."""
    from vformation.plots import plot_success_panels
    from vformation.smc import summarize

    table = _table(args)
    layout = _beyond_layout(table)
    wanted = set(args.row) if args.row else None
    with _open_store(args) as store:
        found = {label: cid for label, cid, _ in _table_selection(args, store)}
        rows = []
        for label, (panel, series, x) in layout.items():
            if wanted is not None and label not in wanted:
                continue
            row: dict[str, Any] = {"label": label, "panel": panel, "series": series, "x": x}
            cid = found.get(label)
            if cid is None:
                row.update(runs=0, wins=0, success_rate=None, ci_low=None, ci_high=None)
            else:
                s = summarize(store.runs(cid), PAPER_DELTA, args.alpha, label, config_id=cid)
                row.update(runs=s.runs, wins=s.wins, success_rate=s.success_rate,
                           ci_low=s.clopper_pearson[0], ci_high=s.clopper_pearson[1])  # fmt: skip
            rows.append({**row, "config_id": cid})
    title = args.title if args.title is not None else _plot_title(args, "success rate")
    level = f"{100 * (1 - args.alpha):g}% Clopper-Pearson"
    x_label = "attack budget M" if table.name == "table4" else "B (birds in the flock)"
    path = plot_success_panels(rows, args.out, title=title, interval_name=level, x_label=x_label)
    return {"rows": rows, "out": str(path)}


def _plot_durations(args: argparse.Namespace) -> dict[str, Any]:
    from vformation.plots import plot_durations

    with _open_store(args) as store:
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
        return f"{_table(args).title.split(':')[0]}: {what}"
    return what[0].upper() + what[1:]


def _stored_horizons(args: argparse.Namespace) -> tuple[str, list[int], None, int | None]:
    with _open_store(args) as store:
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
    refuse_existing(args.out, "--out", args.overwrite)
    handler = {"success": _plot_success, "durations": _plot_durations, "horizons": _plot_horizons}
    out = {"plot": args.kind, **handler[args.kind](args)}
    if args.json:
        print_json(out)
        return 0
    if "rows" in out:
        for row in out["rows"]:
            print(f"{row['label']}: {row['runs']} runs, {row['wins']} won")
    else:
        print(f"{out['game']}: mean horizon {out['mean_horizon']:.2f} over {len(out['horizons'])} "
              f"steps")  # fmt: skip
    if getattr(args, "db_sources", None) is not None:  # read from a store
        print(f"games from {', '.join([args.db, *args.db_sources])}")
    print(f"plot written to {out['out']}")
    return 0


def _add_plot_selection(parser: argparse.ArgumentParser) -> None:
    s = parser.add_argument_group("what to plot")
    s.add_argument("--db", help=f"SQLite store of finished games (default: {DEFAULT_DB})")
    s.add_argument(
        "--table",
        choices=sorted({*TABLES, *BEYOND_TABLES}),
        help="the rows of a table, beside the paper's values (table4 and table5, beyond "
        "the paper, have none: 'success' draws them as panels of series, a row without "
        "stored games as 'not run'; default: every configuration in the store)",
    )
    s.add_argument(
        "--search-file",
        metavar="PATH",
        help="with --table table5: the removal search's JSON, as 'vformation reproduce "
        f"table5' takes it (default {default_search_path()})",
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
    add_controller_arguments(over, _OVERRIDE_HELP)


def _add_plot_output(parser: argparse.ArgumentParser) -> None:
    o = parser.add_argument_group("output")
    o.add_argument(
        "--out", required=True, metavar="PATH", help="the figure (.png, .pdf, .svg, ...)"
    )
    add_overwrite_argument(o, "the file at --out if it exists")
    o.add_argument("--title", help="the figure's title")
    add_json_argument(o, help="print what was plotted as JSON")


_PLOT_EXAMPLES = {
    "success": "examples:\n"
    "  vformation plot success --table table1 --out docs/img/table1_success.png\n"
    "  vformation plot success --table table3 --row 'AMPC M=1.00' --out m1.png --overwrite\n"
    "  vformation plot success --db results/t3.sqlite --config 'RDG M=0.75' --out rdg.pdf\n"
    "  vformation plot success --table table4 --db results/beyond.sqlite --out table4.png\n"
    "  vformation plot success --table table5 --search-file search.json --out table5.png",
    "durations": "examples:\n"
    "  vformation plot durations --table table2 --out docs/img/table2_durations.png\n"
    "  vformation plot durations --table table1 --row 'bird 3' --out bird3.svg\n"
    "  vformation plot durations --db results/t3.sqlite --out durations.png --json",
}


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
        sub = kinds.add_parser(
            kind,
            help=help_text,
            description=help_text + ".",
            epilog=_PLOT_EXAMPLES[kind],
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        _add_plot_selection(sub)
        add_alpha_argument(sub)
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
    add_seed_arguments(g)
    g.add_argument(
        "--config",
        metavar="LABEL",
        help="read game --index of this configuration (label or config id prefix) from --db "
        "instead of playing it; the game and player flags are then not used",
    )
    g.add_argument("--db", help=f"with --config: the SMC store (default: {DEFAULT_DB})")
    _add_plot_output(sub)
    sub.set_defaults(handler=_plot)
