"""The game function of an :class:`~vformation.experiments.Experiment`, and its SMC run.

* :func:`play_experiment` — the picklable game function ``(config, game_index,
  master_seed) -> RunRecord`` that :func:`~vformation.smc.run_smc` runs in its workers.
* :func:`record_from_game` — the :class:`~vformation.smc.RunRecord` of a played game.
* :func:`run_experiment` — :func:`~vformation.smc.run_smc` of :func:`play_experiment`.
"""

from __future__ import annotations

import math
import os
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

from vformation.smc import (
    Formula,
    RunOptions,
    RunRecord,
    Store,
    Summary,
    game_seed_sequence,
    run_smc,
)
from vformation.smc.records import canonical_json
from vformation_env.games import GameSpec
from vformation_env.match import GameRecord, play_match
from vformation_env.players import Player

from .experiment import Experiment, check_model_digests

__all__ = ["play_experiment", "record_from_game", "run_experiment"]

# ------------------------------------------------------------------ the game function
_CACHE_SIZE = 8
_PLAYERS: OrderedDict[str, tuple[GameSpec, Player, Player]] = OrderedDict()


def _players(config: Mapping[str, Any]) -> tuple[GameSpec, Player, Player]:
    """The players of ``config``, built once per process (construction may compile)."""
    key = canonical_json(dict(config))
    entry = _PLAYERS.get(key)
    if entry is None:
        check_model_digests(config)
        entry = Experiment.from_config(config).build()
        _PLAYERS[key] = entry
        while len(_PLAYERS) > _CACHE_SIZE:
            _PLAYERS.popitem(last=False)
    else:
        _PLAYERS.move_to_end(key)
    return entry


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def record_from_game(game: GameRecord, game_index: int, master_seed: int) -> RunRecord:
    """The :class:`~vformation.smc.RunRecord` of a played game.

    ``duration`` is the convergence step counted from the start of the counted window
    (``None`` when lost); ``extra`` holds ``removed`` (the removed birds, numbered
    ``1..B`` as in the paper), ``horizons`` (the controller's horizon at each applied
    step), ``J0`` (``J`` at ``t = 0``, after a removal), ``J_min`` (the lowest ``J`` of
    the game) and ``n_J`` (the length of the ``J`` trajectory, ``steps + 1``).
    Everything in it is a function of the seed (no timings), so a replayed game gives an
    equal record. ``trace`` is the game's :class:`~vformation_env.trace.GameTrace`.
    """
    j = [float(x) for x in game.J]
    return RunRecord(
        game_index=game_index,
        master_seed=master_seed,
        won=bool(game.won),
        duration=None if not game.won else float(game.convergence_step),  # type: ignore[arg-type]
        mean_horizon=game.mean_horizon,
        steps=game.steps,
        collisions=game.collisions,
        final_J=float(game.final_J),
        wall_time=game.wall_time,
        extra={
            "removed": [int(b) + 1 for b in game.removed],
            "horizons": [int(h) for h in game.horizons],
            "J0": _finite_or_none(j[0]) if j else None,
            "J_min": _finite_or_none(min(j)) if j else None,
            "n_J": len(j),
        },
        trace=game.trace,
    )


def play_experiment(config: dict[str, Any], game_index: int, master_seed: int) -> RunRecord:
    """Play game ``game_index`` of the experiment ``config`` (the SMC game function).

    Picklable (module level), so :func:`~vformation.smc.run_smc` can run it in worker
    processes or on Ray. The players are built once per process and config; every game
    reseeds them, so a game's outcome depends only on ``(config, master_seed,
    game_index)``.

    Parameters
    ----------
    config : dict
        :meth:`Experiment.to_config` of the experiment.
    game_index : int
        ``>= 0``; the game's place in the sample.
    master_seed : int
        ``>= 0``; the game's randomness is
        ``game_seed_sequence(master_seed, game_index)``, split by
        :func:`~vformation_env.match.play_match` into start state, controller and
        attacker streams.

    Returns
    -------
    RunRecord
        See :func:`record_from_game`.
    """
    spec, controller, attacker = _players(config)
    game = play_match(spec, controller, attacker, game_seed_sequence(master_seed, game_index))
    return record_from_game(game, game_index, master_seed)


def run_experiment(
    experiment: Experiment,
    n_runs: int,
    master_seed: int,
    store: Store | str | os.PathLike[str] | None,
    *,
    options: RunOptions | None = None,
    label: str | None = None,
    property: Formula | None = None,
) -> Summary:
    """:func:`~vformation.smc.run_smc` of :func:`play_experiment` on ``experiment``.

    The config is :meth:`Experiment.to_config` and the label (default) the experiment's;
    ``store``, ``options`` (a :class:`~vformation.smc.RunOptions`) and ``property`` (a
    :class:`~vformation.smc.Formula` that judges the games instead of their ``won``)
    are passed on.

    Examples
    --------
    >>> from vformation.smc import RunOptions
    >>> exp = Experiment("rbg", {"removed": [4]}, controller="zero")
    >>> summary = run_experiment(exp, 10, 0, "games.sqlite",
    ...                          options=RunOptions(progress=False))  # doctest: +SKIP
    """
    if not isinstance(experiment, Experiment):
        raise ValueError(f"experiment must be an Experiment, got {type(experiment).__name__}")
    return run_smc(
        play_experiment, experiment.to_config(), n_runs, master_seed, store,
        label=experiment.label if label is None else label, options=options,
        property=property,
    )  # fmt: skip
