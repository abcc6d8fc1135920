"""Statistical model checking of games: sample sizes, intervals, a resumable store, a runner.

Game-agnostic: a game is any picklable ``play(config, game_index, master_seed) ->
RunRecord`` (see :mod:`vformation.smc.runner`).

- :mod:`vformation.smc.stats` — sample sizes, Hoeffding, Clopper-Pearson, Wilson, SPRT.
- :mod:`vformation.smc.records` — :class:`RunRecord`, one game's outcome (with its
  :class:`~vformation_env.trace.GameTrace`, re-exported here), and :func:`config_id`, a
  configuration's identity.
- :mod:`vformation.smc.schema` — the store's file format (schema documented there): how
  a store file is created, and checked before it is used.
- :mod:`vformation.smc.store` — :class:`Store`, the SQLite store of finished games:
  configurations, runs and their traces, resume by key, read-only sources.
- :mod:`vformation.smc.errors` — :class:`StoreError`, and SQLite's failures in words.
- :mod:`vformation.smc.locations` — where stores live (:func:`open_store`: the user
  store, with the committed store of a checkout as a read-only source).
- :mod:`vformation.smc.properties` — bounded temporal properties over a game's trace
  (:func:`parse`, :class:`Formula`, :class:`PropertyError`), which :func:`run_smc`
  can judge games by.
- :mod:`vformation.smc.runner` — :func:`run_smc` and :func:`summarize`.
- :mod:`vformation.smc.executors` — where the games are played: this process, a process
  pool (dead workers replaced) or Ray.
- :mod:`vformation.smc.signals` — Ctrl-C and SIGTERM during a run
  (:func:`sigterm_as_interrupt`).
- :mod:`vformation.smc.progress` — the progress bar on stderr.
- :mod:`vformation.smc.options` — :class:`RunOptions`: how a sample is run (workers,
  executor, progress, a sequential test) and summarised (``delta``, ``alpha``).
"""

from vformation_env.trace import TRACE_SIGNALS, GameTrace

from .errors import StoreError
from .executors import MAX_POOL_RESTARTS, WorkersLost
from .locations import committed_store_path, open_store, user_store_path
from .options import RunOptions
from .properties import Formula, PropertyError, parse
from .records import RunRecord, config_id
from .runner import Summary, game_seed_sequence, opened, run_smc, summarize
from .signals import Terminated, sigterm_as_interrupt
from .stats import (
    SPRT,
    additive_sample_size,
    clopper_pearson,
    hoeffding_half_width,
    okamoto_sample_size,
    rate_percent,
    sprt_decide,
    wilson_interval,
)
from .store import Store

__all__ = [
    "MAX_POOL_RESTARTS",
    "PropertyError",
    "SPRT",
    "TRACE_SIGNALS",
    "Formula",
    "GameTrace",
    "RunOptions",
    "RunRecord",
    "Store",
    "StoreError",
    "Summary",
    "Terminated",
    "WorkersLost",
    "additive_sample_size",
    "clopper_pearson",
    "committed_store_path",
    "config_id",
    "game_seed_sequence",
    "hoeffding_half_width",
    "okamoto_sample_size",
    "open_store",
    "opened",
    "parse",
    "rate_percent",
    "run_smc",
    "sigterm_as_interrupt",
    "sprt_decide",
    "summarize",
    "user_store_path",
    "wilson_interval",
]
