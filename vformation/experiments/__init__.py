"""SMC experiments: a game with its players as one config, the game function, the paper's tables.

This is the composition layer between the games (:mod:`vformation_env.games`), the
players (:mod:`vformation.registry`) and the game-agnostic SMC machinery
(:mod:`vformation.smc`), in three modules:

* :mod:`vformation.experiments.experiment` — :class:`Experiment`, a frozen, validated
  description of one row of an SMC table: the game and its parameters, the flock
  constants that differ from the paper's, the controller and the attacker by name with
  their options, and a label. :meth:`Experiment.to_config` is its canonical JSON form
  (the layout is documented there), the key under which the SMC store keeps its games;
  :meth:`Experiment.from_config` reads it back.
* :mod:`vformation.experiments.game` — :func:`play_experiment`, the picklable game
  function ``(config, game_index, master_seed) -> RunRecord`` that
  :func:`~vformation.smc.run_smc` runs in its workers, and :func:`run_experiment`.
* :mod:`vformation.experiments.paper` — :data:`TABLES`, the paper's Tables 1-3
  (``docs/reproduction.md``) as data: each row an :class:`Experiment` beside the paper's
  numbers; :func:`reproduce` runs a table into one SQLite store and compares each row
  with the paper (:class:`RowResult`; the rule is :func:`verdict`'s). A table without
  paper numbers is the same :class:`PaperTable` with ``paper=None`` rows and
  :class:`Statistic` columns.
* :mod:`vformation.experiments.beyond` — the tables beyond the paper (issue 17):
  :func:`table4` (the three attacks) and :func:`table5` (``B`` x ``R`` removals), built
  now from rows as data (:func:`beyond_table`).
* :mod:`vformation.experiments.removal_search` — :func:`search_removals`, the removal
  that hurts most found by simulation (Table 5's rows), resumable, kept as JSON.

How a sample is run (workers, executor, progress, a sequential test, ``delta`` and
``alpha``) is one :class:`vformation.smc.RunOptions`, passed as ``options=``.
"""

from .beyond import BEYOND_TABLES, beyond_table, table4, table5
from .experiment import (
    MODEL_DIGEST_KEY,
    PLAYER_DEFAULTS,
    SCHEMA,
    Experiment,
    check_model_digests,
    default_attacker,
    model_digest,
)
from .game import play_experiment, record_from_game, run_experiment
from .paper import (
    DEFAULT_DB,
    PAPER_DELTA,
    PAPER_RUNS,
    TABLE_OPTIONS,
    TABLES,
    PaperRow,
    PaperTable,
    RowResult,
    Statistic,
    TableRow,
    reproduce,
    verdict,
)
from .removal_search import SearchSettings, load_search, search_removals

__all__ = [
    "BEYOND_TABLES",
    "DEFAULT_DB",
    "MODEL_DIGEST_KEY",
    "PAPER_DELTA",
    "PAPER_RUNS",
    "PLAYER_DEFAULTS",
    "SCHEMA",
    "TABLES",
    "TABLE_OPTIONS",
    "Experiment",
    "PaperRow",
    "PaperTable",
    "RowResult",
    "SearchSettings",
    "Statistic",
    "TableRow",
    "beyond_table",
    "check_model_digests",
    "default_attacker",
    "load_search",
    "model_digest",
    "play_experiment",
    "record_from_game",
    "reproduce",
    "run_experiment",
    "search_removals",
    "table4",
    "table5",
    "verdict",
]
