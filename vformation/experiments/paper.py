"""The paper's tables as data, and their reproduction beside the paper's numbers.

* :data:`TABLES` — the paper's Tables 1-3 (``docs/reproduction.md``) and its "more
  resources" runs: each row an :class:`~vformation.experiments.Experiment` beside the
  paper's numbers (:class:`PaperRow`).
* :func:`reproduce` — runs a table into one SQLite store and compares each row with the
  paper (:class:`RowResult`; the rule is :func:`verdict`'s).

A table beyond the paper (:mod:`vformation.experiments.beyond`) is a
:class:`PaperTable` whose rows have no paper numbers (``paper=None``: no verdict) and
carry :class:`Statistic` columns computed from the stored games.
"""

from __future__ import annotations

import math
import os
import statistics
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from vformation.smc import (
    GameTrace,
    RunOptions,
    RunRecord,
    Store,
    Summary,
    config_id,
    hoeffding_half_width,
    opened,
)
from vformation_env.games import GameSpec

from .experiment import Experiment
from .game import run_experiment

__all__ = [
    "AGREE",
    "COMPATIBLE",
    "DEFAULT_DB",
    "DIFFER",
    "PAPER_DELTA",
    "PAPER_RUNS",
    "TABLES",
    "TABLE_OPTIONS",
    "PaperRow",
    "PaperTable",
    "RowResult",
    "Statistic",
    "TableRow",
    "reproduce",
    "verdict",
]

#: The store committed with the repository, relative to a checkout: the games behind the
#: paper's tables. Runs do not write it unless it is passed explicitly (``db=``,
#: ``--db``); by default they read it, read-only, beside the user store
#: (:func:`vformation.smc.open_store`).
DEFAULT_DB = os.path.join("results", "vformation.sqlite")

#: The paper's sample size per row ("2,000 runs per row").
PAPER_RUNS = 2000

#: The confidence parameter of the paper's additive ``(eps, delta)`` scheme.
PAPER_DELTA = 0.01


# --------------------------------------------------------------------- paper tables
@dataclass(frozen=True)
class PaperRow:
    """The paper's numbers for one row.

    Parameters
    ----------
    success_percent : float
        Success rate in percent, as printed in the paper.
    duration : float or None
        Average convergence duration (steps) over the won runs.
    horizon : float or None
        Average horizon over the won runs.
    """

    success_percent: float
    duration: float | None = None
    horizon: float | None = None

    @property
    def success(self) -> float:
        """The success rate as a fraction in ``[0, 1]``."""
        return round(self.success_percent / 100.0, 12)  # 0.999, not 0.9990000000000001

    def to_dict(self) -> dict[str, Any]:
        """``{"success" (fraction), "success_percent", "duration", "horizon"}``."""
        return {
            "success": self.success,
            "success_percent": self.success_percent,
            "duration": self.duration,
            "horizon": self.horizon,
        }


#: ``per_game(spec, record, trace) -> value``: one game's figure, ``None`` to leave the
#: game out (e.g. no trace stored).
PerGame = Callable[[GameSpec, RunRecord, "GameTrace | None"], "float | None"]


@dataclass(frozen=True)
class Statistic:
    """A column of a table computed from its stored games: the median of a per-game figure.

    Attributes
    ----------
    name : str
        Its key in ``--json`` (``statistics``), e.g. ``"median_energy"``.
    header : str
        Its column header, e.g. ``"median energy"``.
    per_game : callable
        ``(spec, record, trace) -> float or None`` (:data:`PerGame`); ``trace`` is
        ``None`` when the store holds none for the game.
    needs_trace : bool
        Whether ``per_game`` reads the trace (the traces are read only then).
    spec : str
        Its format in the text and Markdown tables.
    """

    name: str
    header: str
    per_game: PerGame
    needs_trace: bool = True
    spec: str = ".2f"

    def compute(
        self, game: GameSpec, records: list[RunRecord], traces: Mapping[int, GameTrace]
    ) -> float | None:
        """The median of ``per_game`` over ``records`` (``None`` when no game has one)."""
        values = [self.per_game(game, r, traces.get(r.game_index)) for r in records]
        kept = [float(v) for v in values if v is not None and math.isfinite(v)]
        return statistics.median(kept) if kept else None


@dataclass(frozen=True)
class TableRow:
    """One row of a table: what to run, what the paper measured (``None`` for a row
    beyond the paper: no verdict) and the columns computed from its games."""

    experiment: Experiment
    paper: PaperRow | None = None
    statistics: tuple[Statistic, ...] = ()

    @property
    def label(self) -> str:
        return self.experiment.label


@dataclass(frozen=True)
class PaperTable:
    """A table of the paper.

    Attributes
    ----------
    name : str
        ``"table1"``, ...
    title : str
    rows : tuple of TableRow
    paper_runs : int
        Runs per row in the paper.
    default_runs : int
        Games per row when none are asked for (the paper's 2,000; fewer beyond it).
    unavailable : tuple of (str, str)
        ``(label, reason)`` of rows this version cannot play (e.g. a game it does not
        have yet): listed, never run.
    """

    name: str
    title: str
    rows: tuple[TableRow, ...]
    paper_runs: int = PAPER_RUNS
    default_runs: int = PAPER_RUNS
    unavailable: tuple[tuple[str, str], ...] = ()

    @property
    def has_paper(self) -> bool:
        """Whether any row has the paper's numbers (a verdict column)."""
        return any(row.paper is not None for row in self.rows)

    def row(self, label: str) -> TableRow:
        """The row called ``label``.

        Raises
        ------
        ValueError
            No such row, or a row of :attr:`unavailable` (the message gives the reason).
        """
        for row in self.rows:
            if row.label == label:
                return row
        for name, reason in self.unavailable:
            if name == label:
                raise ValueError(f"row {label!r} of {self.name} is not available: {reason}")
        labels = [r.label for r in self.rows] + [name for name, _ in self.unavailable]
        raise ValueError(f"{self.name} has no row {label!r}; its rows are {labels}")


_AMPC_DEFAULT = {"preset": "default", "h_max": 5}


def _rbg(removed: tuple[int, ...], m: int, h_max: int = 5) -> Experiment:
    who = ("bird " if len(removed) == 1 else "birds ") + ", ".join(map(str, removed))
    return Experiment(
        "remove_birds",
        {"removed": removed, "m": m},
        controller="ampc",
        controller_options={**_AMPC_DEFAULT, "h_max": h_max},
        label=who,
    )


def _displacement(game: str, M: float, h_max: int = 5) -> Experiment:
    short = "RDG" if game == "random_displacement" else "AMPC"
    attacker_options = {"preset": "default", "h_max": 5} if short == "AMPC" else {}
    return Experiment(
        game,
        {"M": M, "R": 1, "attack_steps": 20, "recovery_steps": 20},
        controller="ampc",
        controller_options={**_AMPC_DEFAULT, "h_max": h_max},
        attacker_options=attacker_options,
        label=f"{short} M={M:.2f}",
    )


#: The paper's Tables 1-3 (docs/reproduction.md) and its "more resources" runs.
#: Every row plays the AMPC controller with the ``"default"`` search preset and
#: ``h_max = 5`` from a random ideal V; the displacement games displace ``R = 1`` bird per
#: step (docs/model.md, "The games") and give the controller ``m = 40`` steps (20 attacked + 20).
TABLES: dict[str, PaperTable] = {
    "table1": PaperTable(
        "table1",
        "Table 1: RBG, one bird removed (R = 1), h_max = 5, m = 40",
        (
            TableRow(_rbg((4,), 40), PaperRow(99.9, 12.75, 3.64)),
            TableRow(_rbg((3,), 40), PaperRow(99.8, 18.98, 4.25)),
            TableRow(_rbg((2,), 40), PaperRow(100.0, 10.82, 3.45)),
        ),
    ),
    "table2": PaperTable(
        "table2",
        "Table 2: RBG, two birds removed (R = 2), h_max = 5, m = 30",
        (
            TableRow(_rbg((2, 3), 30), PaperRow(0.8, 25.18, 4.30)),
            TableRow(_rbg((2, 4), 30), PaperRow(83.1, 11.11, 2.94)),
            TableRow(_rbg((2, 5), 30), PaperRow(80.3, 9.59, 2.83)),
            TableRow(_rbg((2, 6), 30), PaperRow(98.6, 7.02, 2.27)),
            TableRow(_rbg((3, 4), 30), PaperRow(2.0, 22.86, 4.30)),
            TableRow(_rbg((3, 5), 30), PaperRow(92.8, 11.8, 3.43)),
        ),
    ),
    "table3": PaperTable(
        "table3",
        "Table 3: displacement games (RDG, AMPC attacker), R = 1, h_max = 5, m = 40, "
        "attack for 20 steps",
        (
            TableRow(_displacement("random_displacement", 0.50), PaperRow(99.9, 3.33, 1.07)),
            TableRow(_displacement("random_displacement", 0.75), PaperRow(97.9, 3.61, 1.11)),
            TableRow(_displacement("random_displacement", 1.00), PaperRow(92.3, 4.14, 1.18)),
            TableRow(_displacement("ampc_attack", 0.50), PaperRow(97.5, 4.29, 1.09)),
            TableRow(_displacement("ampc_attack", 0.75), PaperRow(63.4, 5.17, 1.23)),
            TableRow(_displacement("ampc_attack", 1.00), PaperRow(20.0, 7.30, 1.47)),
        ),
    ),
    "resources": PaperTable(
        "resources",
        "More resources: h_max = 10, m = 40 (the paper's text, 500 runs each)",
        (
            TableRow(
                replace(_rbg((3, 4), 40, h_max=10), label="birds 3, 4 h_max=10"),
                PaperRow(9.0),
            ),
            TableRow(
                replace(_displacement("ampc_attack", 1.00, h_max=10), label="AMPC M=1.00 h_max=10"),
                PaperRow(30.8),
            ),
        ),
        paper_runs=500,
    ),
}


# ----------------------------------------------------------------------- verdicts
AGREE = "agree"
COMPATIBLE = "compatible"
DIFFER = "differ"


def verdict(
    wins: int,
    runs: int,
    ci: tuple[float, float],
    paper_success: float,
    paper_runs: int = PAPER_RUNS,
    delta: float = PAPER_DELTA,
) -> tuple[str, bool, bool, tuple[float, float]]:
    """Compare a measured success rate with the paper's.

    Two checks:

    * **A** — the paper's rate lies inside our Clopper-Pearson interval ``ci``;
    * **B** — our rate ``wins / runs`` lies inside the paper's own Hoeffding interval,
      ``paper_success +- sqrt(ln(2 / delta) / (2 paper_runs))`` clipped to ``[0, 1]``
      (``+-0.0364`` for 2,000 runs at ``delta = 0.01``: the accuracy the paper's sample
      guarantees).

    The verdict is ``"agree"`` when both hold, ``"compatible"`` when one holds (with few
    runs of ours, A holds and B often fails; with many, B can hold while our narrow
    interval excludes the paper's point estimate), and ``"differ"`` when neither holds.

    Returns
    -------
    verdict : {"agree", "compatible", "differ"}
    paper_in_ci : bool
        Check A.
    ours_in_paper_interval : bool
        Check B.
    paper_interval : (float, float)
        The paper's Hoeffding interval.
    """
    half = hoeffding_half_width(paper_runs, delta)
    lo, hi = max(0.0, paper_success - half), min(1.0, paper_success + half)
    rate = wins / runs
    a = ci[0] <= paper_success <= ci[1]
    b = lo <= rate <= hi
    return (AGREE if a and b else COMPATIBLE if a or b else DIFFER), a, b, (lo, hi)


@dataclass(frozen=True)
class RowResult:
    """One reproduced row: our summary beside the paper's numbers, and the verdict.

    Attributes
    ----------
    table : str
    row : TableRow
    summary : Summary
        Our runs (Clopper-Pearson at ``summary.alpha``, Hoeffding at ``summary.delta``).
    verdict : {"agree", "compatible", "differ"} or None
        See :func:`verdict`; ``None`` for a row without paper numbers.
    paper_in_ci, ours_in_paper_interval : bool or None
        The two checks of :func:`verdict` (``None`` without paper numbers).
    paper_interval : (float, float) or None
        The paper's Hoeffding interval (``None`` without paper numbers).
    statistics : dict
        ``{Statistic.name: median or None}`` of the row's :attr:`TableRow.statistics`.
    """

    table: str
    row: TableRow
    summary: Summary
    verdict: str | None = None
    paper_in_ci: bool | None = None
    ours_in_paper_interval: bool | None = None
    paper_interval: tuple[float, float] | None = None
    statistics: Mapping[str, float | None] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return self.row.label

    def to_dict(self) -> dict[str, Any]:
        """The row of ``vformation reproduce --json`` (fractions, not percent; the paper's
        fields are ``null`` for a row without paper numbers)."""
        s, paper = self.summary, self.row.paper
        return {
            "label": self.label,
            "runs": s.runs,
            "wins": s.wins,
            "success_rate": s.success_rate,
            "ci_low": s.clopper_pearson[0],
            "ci_high": s.clopper_pearson[1],
            "hoeffding_half_width": s.hoeffding_half_width,
            "mean_duration": s.mean_duration,
            "mean_horizon": s.mean_horizon,
            "collisions": s.collisions,
            "mean_wall_time": s.mean_wall_time,
            "paper": None if paper is None else paper.to_dict(),
            "paper_success": None if paper is None else paper.success,
            "paper_interval": None if self.paper_interval is None else list(self.paper_interval),
            "paper_in_ci": self.paper_in_ci,
            "ours_in_paper_interval": self.ours_in_paper_interval,
            "verdict": self.verdict,
            "statistics": dict(self.statistics),
            "config_id": s.config_id,
            "experiment": self.row.experiment.to_config(),
        }


def _table(table: str | PaperTable) -> PaperTable:
    if isinstance(table, PaperTable):
        return table
    if table not in TABLES:
        raise ValueError(f"table must be one of {sorted(TABLES)}, got {table!r}")
    return TABLES[table]


#: How :func:`reproduce` runs a table when given no options: every core (a table is long).
TABLE_OPTIONS = RunOptions(workers=None)


def reproduce(
    table: str | PaperTable,
    runs: int | None = None,
    master_seed: int = 0,
    db: Store | str | os.PathLike[str] | None = None,
    *,
    options: RunOptions | None = None,
    rows: Iterable[str] | None = None,
    controller: str | None = None,
    controller_options: Mapping[str, Any] | None = None,
    stored_only: bool = False,
) -> list[RowResult]:
    """Run every row of a table into one store and compare it with the paper.

    Parameters
    ----------
    table : {"table1", "table2", "table3", "resources"} or PaperTable
        A paper table by name, or any :class:`PaperTable` (the tables beyond the paper:
        :func:`vformation.experiments.beyond.beyond_table`).
    runs : int, optional
        Games per row; default the table's :attr:`~PaperTable.default_runs` (the
        paper's 2,000 for its tables).
    master_seed : int, default 0
        The same for every row: game ``i`` of each row starts from the same ideal V.
        A store keeps one master seed per row; resume with the seed it was started with.
    db : Store or path, optional
        Games already stored are not played again (a stopped run resumes); missing
        parent folders are created. ``None``: :func:`vformation.smc.open_store` — new
        games go to the user store, and the games committed in a checkout's
        ``results/vformation.sqlite`` are read, read-only, so the paper's rows are not
        played again.
    options : RunOptions, optional
        How each row is run (:class:`~vformation.smc.RunOptions`: ``workers``,
        ``executor``, ``ray_address``, ``progress`` — a bar per row —, ``sequential`` —
        stop each row once the test decides —, ``delta`` — of the Hoeffding
        half-widths, ours and the paper's — and ``alpha`` — of our Clopper-Pearson
        intervals). Default :data:`TABLE_OPTIONS`: ``RunOptions(workers=None)``, every
        core.
    rows : iterable of str, optional
        Only these rows (labels); default all (but the table's
        :attr:`~PaperTable.unavailable` ones, which are never run).
    controller : str, optional
        Play every row with this controller instead (e.g. ``"zero"`` for a smoke test);
        see :meth:`Experiment.with_controller`.
    controller_options : dict, optional
        Options merged into (or, with another ``controller``, replacing) each row's
        controller options, e.g. ``{"preset": "paper"}``.
    stored_only : bool, default False
        Play no game: each row is summarised over its games ``0 .. n - 1`` already in
        the store (``n`` at most ``runs``), and a row with no such game is left out of
        the result.

    Returns
    -------
    list of RowResult
        In the table's order; a row without paper numbers has no verdict.
    """
    tab = _table(table)
    runs = tab.default_runs if runs is None else runs
    options = TABLE_OPTIONS if options is None else options
    if not isinstance(options, RunOptions):
        raise TypeError(f"options must be a RunOptions or None, got {type(options).__name__}")
    chosen = list(tab.rows)
    if rows is not None:
        chosen = [tab.row(label) for label in rows]
    if controller is not None or controller_options:
        chosen = [
            replace(
                r,
                experiment=r.experiment.with_controller(
                    controller, **dict(controller_options or {})
                ),
            )
            for r in chosen
        ]
    for r in chosen:  # bad player options fail here, before any game is played
        r.experiment.build()
    results = []
    with opened(db) as store:
        for r in chosen:
            n = stored_prefix(store, r.experiment, master_seed, runs) if stored_only else runs
            if n == 0:
                continue
            summary = run_experiment(r.experiment, n, master_seed, store, options=options)
            found = _statistics(r, store, summary, master_seed)
            if r.paper is None:
                results.append(RowResult(tab.name, r, summary, statistics=found))
                continue
            word, a, b, interval = verdict(
                summary.wins, summary.runs, summary.clopper_pearson, r.paper.success,
                tab.paper_runs, options.delta,
            )  # fmt: skip
            results.append(RowResult(tab.name, r, summary, word, a, b, interval, found))
    return results


def stored_prefix(store: Store, experiment: Experiment, master_seed: int, runs: int) -> int:
    """How many of the games ``0 .. runs - 1`` of ``experiment`` the store holds in a row
    from game 0 (its own and its sources' games of ``master_seed``)."""
    done = store.done_indices(config_id(experiment.to_config()), master_seed)
    n = 0
    while n < runs and n in done:
        n += 1
    return n


def _statistics(
    row: TableRow, store: Store, summary: Summary, master_seed: int
) -> dict[str, float | None]:
    """The row's :class:`Statistic` columns over the games ``summary`` counts."""
    if not row.statistics or summary.config_id is None:
        return {}
    cid = summary.config_id
    records = [r for r in store.runs(cid, master_seed) if r.game_index < summary.runs]
    traces: Mapping[int, GameTrace] = {}
    if any(stat.needs_trace for stat in row.statistics):
        traces = {r.game_index: r.trace for r in records if r.trace is not None}
        traces = {**store.traces(cid, master_seed), **traces}
    spec = row.experiment.spec
    return {stat.name: stat.compute(spec, records, traces) for stat in row.statistics}
