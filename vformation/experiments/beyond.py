"""The tables beyond the paper (issue 17; ``docs/reproduction.md``, "Beyond the paper").

* **Table 4** (:func:`table4`) — the three attacks of ``docs/games.md`` (energy,
  heading, and collision when this version has that game), each against the random
  and the planning (``ampc``) attacker, at ``M`` in :data:`TABLE4_M`; the collision
  game's ``bird`` channel has no ``M``. The rows are data (:data:`TABLE4_PLANS`): a row
  whose game this version cannot build is listed as unavailable, never run.
* **Table 5** (:func:`table5`) — RBG for ``B`` in :data:`TABLE5_B` and ``R`` in
  :data:`TABLE5_R`, each row removing the birds the removal search found
  (:mod:`vformation.experiments.removal_search`); a ``(B, R)`` not searched yet is
  listed as unavailable.

Every row plays the AMPC controller as Tables 1-3 do (``preset="default"``,
``h_max=5``), and is the very experiment ``vformation smc`` builds from the same flags
(e.g. ``vformation smc --game heading --M 0.25 --attacker random``), so the games
either command played count for both. No paper numbers exist: a row's columns are its
runs, wins, rate and Clopper-Pearson interval, plus the medians of per-game figures
read from the stored games (:class:`~vformation.experiments.paper.Statistic`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vformation.smc import GameTrace, RunRecord
from vformation_env.games import GameSpec

from .experiment import PLAYER_DEFAULTS, Experiment
from .paper import PaperTable, Statistic, TableRow
from .removal_search import ROW_STEPS, default_search_path, load_search, removal_experiment

__all__ = [
    "BEYOND_TABLES",
    "TABLE4_ATTACKERS",
    "TABLE4_M",
    "TABLE4_PLANS",
    "TABLE4_RUNS",
    "TABLE5_B",
    "TABLE5_R",
    "TABLE5_RUNS",
    "RowPlan",
    "beyond_table",
    "table4",
    "table5",
    "table5_grid",
    "table5_label",
]

#: The names of the tables beyond the paper.
BEYOND_TABLES = ("table4", "table5")
#: Table 4: games per row by default, attack budgets and attackers.
TABLE4_RUNS = 200
TABLE4_M = (0.25, 0.5, 1.0)
TABLE4_ATTACKERS = ("random", "ampc")
#: Table 5: games per row by default, flock sizes and birds removed.
TABLE5_RUNS = 100
TABLE5_B = (7, 9, 11, 15)
TABLE5_R = (1, 2, 3)

_AMPC_DEFAULT = PLAYER_DEFAULTS[("controller", "ampc")]


# ------------------------------------------------------------------- statistics
def _counted(spec: GameSpec, trace: GameTrace, signal: str) -> np.ndarray:
    """``signal`` at the counted steps ``t >= counted_from`` of the trace."""
    return np.asarray(getattr(trace, signal))[np.asarray(trace.t) >= spec.counted_from]


def _out_of_v(spec: GameSpec, record: RunRecord, trace: GameTrace | None) -> float | None:
    if trace is None:
        return None
    return float(np.count_nonzero(_counted(spec, trace, "J") >= spec.flock.phi))


def _energy(spec: GameSpec, record: RunRecord, trace: GameTrace | None) -> float | None:
    if trace is None:
        return None
    return math.fsum((_counted(spec, trace, "UB") - 1.0).tolist())


def _max_dheading(spec: GameSpec, record: RunRecord, trace: GameTrace | None) -> float | None:
    if trace is None:
        return None
    return float(np.max(np.abs(np.asarray(trace.dheading, dtype=np.float64))))


def _min_distance(spec: GameSpec, record: RunRecord, trace: GameTrace | None) -> float | None:
    if trace is None:
        return None
    d = np.asarray(trace.mindist, dtype=np.float64)
    return float(np.nanmin(d)) if np.any(np.isfinite(d)) else None


def _wall_time(spec: GameSpec, record: RunRecord, trace: GameTrace | None) -> float:
    return float(record.wall_time)


WALL_TIME = Statistic("median_wall_time", "median s/game", _wall_time, needs_trace=False)
#: The per-game figures of each game's rows (medians over the row's games).
GAME_STATISTICS: dict[str, tuple[Statistic, ...]] = {
    "energy": (
        Statistic("median_out_of_v", "median steps out of V", _out_of_v, spec=".1f"),
        Statistic("median_energy", "median energy", _energy),
    ),
    "heading": (Statistic("median_max_dheading", "median max abs(dheading)", _max_dheading),),
    "collision": (
        Statistic("median_min_distance", "median min distance", _min_distance, spec=".3f"),
    ),
    "remove_birds": (),
}


# ------------------------------------------------------------------------- Table 4
@dataclass(frozen=True)
class RowPlan:
    """A row as data, before it is built: the game, its parameters and the attacker.

    Attributes
    ----------
    label : str
    game : str
        A game name of :func:`vformation_env.games.make_game_spec`.
    params : dict
        Its parameters (e.g. ``{"M": 0.25}``; ``{"channel": "bird"}``).
    attacker : str
    """

    label: str
    game: str
    params: Mapping[str, Any] = field(default_factory=dict)
    attacker: str = "random"

    def build(self) -> TableRow:
        """The row: AMPC (``preset="default"``, ``h_max=5``) against the attacker.

        Raises
        ------
        ValueError
            The game, a parameter or the attacker is not known to this version.
        """
        exp = Experiment(
            self.game,
            dict(self.params),
            controller="ampc",
            controller_options=dict(_AMPC_DEFAULT),
            attacker=self.attacker,
            label=self.label,
        )
        return TableRow(exp, None, (*GAME_STATISTICS.get(exp.game, ()), WALL_TIME))


def _table4_plans() -> tuple[RowPlan, ...]:
    plans = []
    names = {"random": "random", "ampc": "AMPC"}
    for game, title, extra in (
        ("energy", "Energy", {}),
        ("heading", "Heading", {}),
        ("collision", "Collision spoof", {"channel": "spoof"}),
    ):
        for attacker in TABLE4_ATTACKERS:
            for m in TABLE4_M:
                label = f"{title} {names[attacker]} M={m:.2f}"
                plans.append(RowPlan(label, game, {**extra, "M": m}, attacker))
    for attacker in TABLE4_ATTACKERS:
        plans.append(
            RowPlan(f"Collision bird {names[attacker]}", "collision", {"channel": "bird"}, attacker)
        )
    return tuple(plans)


#: Table 4's rows: game x attacker x ``M`` (the collision game's ``bird`` channel has no ``M``).
TABLE4_PLANS = _table4_plans()


def _build(plans: Iterable[RowPlan]) -> tuple[tuple[TableRow, ...], tuple[tuple[str, str], ...]]:
    """The rows this version can build, and ``(label, reason)`` of the others."""
    rows, unavailable = [], []
    for plan in plans:
        try:
            rows.append(plan.build())
        except ValueError as exc:
            message = " ".join(str(exc).split())
            if message.startswith("game must be one of"):
                reason = f"not available in this version (it has no game {plan.game!r})"
            else:
                reason = f"not available in this version ({message})"
            unavailable.append((plan.label, reason))
    return tuple(rows), tuple(unavailable)


def table4() -> PaperTable:
    """Table 4, built now from :data:`TABLE4_PLANS` (a game this version lacks is listed
    in :attr:`PaperTable.unavailable`)."""
    rows, unavailable = _build(TABLE4_PLANS)
    return PaperTable(
        "table4",
        "Table 4: the three attacks (energy, heading, collision) against the random and "
        "the planning attacker, AMPC controller (default preset, h_max = 5)",
        rows,
        default_runs=TABLE4_RUNS,
        unavailable=unavailable,
    )


# ------------------------------------------------------------------------- Table 5
def table5_label(n_birds: int, n_remove: int, removed: Iterable[int] | None = None) -> str:
    """``"B=9 R=2: birds 3, 4"`` (``"B=9 R=2"`` when the removal is not known)."""
    head = f"B={n_birds} R={n_remove}"
    if removed is None:
        return head
    removed = list(removed)
    return f"{head}: {'bird' if len(removed) == 1 else 'birds'} {', '.join(map(str, removed))}"


def _check_subset(name: str, values: Iterable[int] | None, allowed: tuple[int, ...]) -> list[int]:
    if values is None:
        return list(allowed)
    chosen = sorted({int(v) for v in values})
    bad = [v for v in chosen if v not in allowed]
    if bad:
        raise ValueError(
            f"{name} must be among {', '.join(map(str, allowed))}, got {', '.join(map(str, bad))}"
        )
    return chosen


def table5_grid(
    birds: Iterable[int] | None = None, removed: Iterable[int] | None = None
) -> list[tuple[int, int]]:
    """The ``(B, R)`` of Table 5, or of the given subsets of :data:`TABLE5_B`, :data:`TABLE5_R`.

    Raises
    ------
    ValueError
        A ``B`` or ``R`` outside the table's.
    """
    bs = _check_subset("B", birds, TABLE5_B)
    rs = _check_subset("R", removed, TABLE5_R)
    return [(b, r) for b in bs for r in rs]


def table5(
    search_file: str | os.PathLike[str] | None = None,
    birds: Iterable[int] | None = None,
    removed: Iterable[int] | None = None,
) -> PaperTable:
    """Table 5 from the removal search file (default
    :func:`~vformation.experiments.removal_search.default_search_path`).

    Parameters
    ----------
    search_file : path, optional
    birds, removed : iterable of int, optional
        Only these ``B`` (of :data:`TABLE5_B`) and ``R`` (of :data:`TABLE5_R`).

    Returns
    -------
    PaperTable
        A row per searched ``(B, R)``, removing the birds found, with ``m`` of
        :data:`~vformation.experiments.removal_search.ROW_STEPS`; the others in
        :attr:`PaperTable.unavailable`.
    """
    path = default_search_path() if search_file is None else search_file
    doc = load_search(path)
    rows, unavailable = [], []
    for n_birds, n_remove in table5_grid(birds, removed):
        entry = doc["results"].get(f"B={n_birds}", {}).get(f"R={n_remove}")
        if entry is None:
            unavailable.append(
                (
                    table5_label(n_birds, n_remove),
                    f"not searched yet in {str(path)!r}: run `vformation reproduce table5 "
                    f"--search --B {n_birds} --R {n_remove}`",
                )
            )
            continue
        birds_out = tuple(entry["removed"])
        exp = removal_experiment(
            n_birds,
            birds_out,
            ROW_STEPS[n_remove],
            label=table5_label(n_birds, n_remove, birds_out),
        )
        rows.append(TableRow(exp, None, (WALL_TIME,)))
    return PaperTable(
        "table5",
        "Table 5: RBG, B birds, the R removed that hurt most (found by simulation), "
        "AMPC controller (default preset, h_max = 5), m = 40 for R = 1, 30 for R > 1",
        tuple(rows),
        default_runs=TABLE5_RUNS,
        unavailable=tuple(unavailable),
    )


def beyond_table(name: str, **options: Any) -> PaperTable:
    """``table4()`` or ``table5(**options)`` by name.

    Raises
    ------
    ValueError
        ``name`` not in :data:`BEYOND_TABLES`.
    """
    if name == "table4":
        if options:
            raise ValueError(f"table4 takes no options, got {sorted(options)}")
        return table4()
    if name == "table5":
        return table5(**options)
    raise ValueError(f"name must be one of {list(BEYOND_TABLES)}, got {name!r}")
