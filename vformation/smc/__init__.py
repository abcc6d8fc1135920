"""Statistical model checking of games: sample sizes, intervals, a resumable store, a runner.

Game-agnostic: a game is any picklable ``play(config, game_index, master_seed) ->
RunRecord`` (see :mod:`vformation.smc.runner`).

- :mod:`vformation.smc.stats` — sample sizes, Hoeffding, Clopper-Pearson, Wilson, SPRT.
- :mod:`vformation.smc.store` — the SQLite store of finished games (schema documented
  there).
- :mod:`vformation.smc.runner` — :func:`run_smc` (local processes or Ray) and
  :func:`summarize`.
"""

from .runner import Summary, game_seed_sequence, run_smc, summarize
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
from .store import RunRecord, Store, StoreError, config_id

__all__ = [
    "SPRT",
    "RunRecord",
    "Store",
    "StoreError",
    "Summary",
    "additive_sample_size",
    "clopper_pearson",
    "config_id",
    "game_seed_sequence",
    "hoeffding_half_width",
    "okamoto_sample_size",
    "rate_percent",
    "run_smc",
    "sprt_decide",
    "summarize",
    "wilson_interval",
]
