"""Run ``N`` i.i.d. games of one configuration, store each as it finishes, and summarise.

A *game* is any picklable top-level callable

``play(config: dict, game_index: int, master_seed: int) -> RunRecord``

whose randomness comes only from :func:`game_seed_sequence` ``(master_seed, game_index)``.
The outcome of game ``i`` then does not depend on how many workers ran the sample or in
which order, a killed run resumes where it stopped, and the same ``master_seed`` gives the
same table on a laptop and on a Ray cluster.

:func:`run_smc` commits every finished game to a :class:`~vformation.smc.store.Store`
(in the calling process, one transaction per game) and skips the games a previous run of
the same configuration already stored. Ctrl-C stops submitting, cancels what is pending,
keeps what is committed and re-raises :class:`KeyboardInterrupt`; inside
:func:`~vformation.smc.signals.sigterm_as_interrupt` (as the ``vformation`` command
runs), SIGTERM does the same, raising :class:`~vformation.smc.signals.Terminated`. Where
the games are played — in this process, a process pool or on Ray — is
:mod:`vformation.smc.executors`: a worker process that dies (killed, out of memory) is
replaced and the games it had in flight are played again; a death after
:data:`~vformation.smc.executors.MAX_POOL_RESTARTS` restarts in a row without a finished
game stops the run with :class:`~vformation.smc.executors.WorkersLost`, what is
committed kept.

Examples
--------
A game is written at module level so that worker processes can import it::

    import numpy as np
    from vformation.smc import RunOptions, RunRecord, Store, game_seed_sequence, run_smc

    def coin(config, game_index, master_seed):
        rng = np.random.default_rng(game_seed_sequence(master_seed, game_index))
        won = bool(rng.random() < config["p"])
        return RunRecord(game_index, master_seed, won, duration=1.0 if won else None,
                         mean_horizon=1.0, steps=1, collisions=0, final_J=0.0)

    if __name__ == "__main__":
        with Store("coin.sqlite") as store:
            summary = run_smc(coin, {"p": 0.9}, n_runs=2000, master_seed=7, store=store,
                              options=RunOptions(workers=None))
        print(summary.to_dict())
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterable, Iterator, Sequence
from contextlib import closing
from dataclasses import asdict, dataclass
from numbers import Integral
from pathlib import Path
from typing import Any

import numpy as np

from vformation_env.trace import GameTrace

from .errors import StoreError
from .executors import PlayFn, WorkersLost, play_games, prepare_workers
from .locations import open_store
from .options import RunOptions
from .progress import Progress
from .properties import Formula
from .records import RunRecord, config_id
from .stats import _check_open_unit, clopper_pearson, hoeffding_half_width
from .store import Store

__all__ = ["Summary", "game_seed_sequence", "opened", "run_smc", "summarize"]


# ------------------------------------------------------------------------------ seeding
def game_seed_sequence(master_seed: int, game_index: int) -> np.random.SeedSequence:
    """The seed sequence of game ``game_index``: ``SeedSequence([master_seed, game_index])``.

    Parameters
    ----------
    master_seed : int
        The sample's master seed, ``>= 0``.
    game_index : int
        The game's index, ``>= 0``.

    Returns
    -------
    numpy.random.SeedSequence
        Feed it to :func:`numpy.random.default_rng`, or ``.spawn()`` children from it for
        independent streams within the game (e.g. one for the attacker, one for PSO).

    Raises
    ------
    ValueError
        If either argument is not an integer ``>= 0``.

    Examples
    --------
    >>> rng = np.random.default_rng(game_seed_sequence(7, 0))
    >>> float(rng.random()) == float(np.random.default_rng([7, 0]).random())
    True
    """
    for name, value in (("master_seed", master_seed), ("game_index", game_index)):
        if isinstance(value, bool) or not isinstance(value, Integral) or value < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    return np.random.SeedSequence([int(master_seed), int(game_index)])


# ------------------------------------------------------------------------------ summary
@dataclass(frozen=True)
class Summary:
    """One row of an SMC table.

    Attributes
    ----------
    label : str
        The configuration's label.
    runs : int
        Games summarised.
    wins : int
        Successful games: those the controller won, or, when ``property`` is given,
        those whose trace satisfies it.
    success_rate : float
        ``wins / runs``.
    delta : float
        Confidence parameter of ``hoeffding_half_width``.
    hoeffding_half_width : float
        ``sqrt(ln(2/delta) / (2 runs))``.
    alpha : float
        One minus the confidence level of ``clopper_pearson``.
    clopper_pearson : (float, float)
        Exact ``1 - alpha`` interval of the success probability.
    mean_duration : float or None
        Mean convergence duration over the successful games that were won (``None`` if
        none).
    mean_horizon : float or None
        Mean of the games' mean horizons over the successful games (``None`` if none).
    mean_wall_time : float
        Mean seconds per game.
    collisions : int
        Collisions summed over all games.
    config_id : str or None
        The store's id of the configuration, when known.
    sprt_decision : {None, "accept_h0", "accept_h1"}
        The sequential test's decision, when one was run.
    property : str or None
        The formula (canonical text, :mod:`vformation.smc.properties`) that judged each
        game; ``None``: the game's own outcome (``won``), which its default property
        (``GameSpec.default_property``) equals.
    """

    label: str
    runs: int
    wins: int
    success_rate: float
    delta: float
    hoeffding_half_width: float
    alpha: float
    clopper_pearson: tuple[float, float]
    mean_duration: float | None
    mean_horizon: float | None
    mean_wall_time: float
    collisions: int
    config_id: str | None = None
    sprt_decision: str | None = None
    property: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The summary as a JSON-serialisable dict (the interval as a 2-list)."""
        out = asdict(self)
        out["clopper_pearson"] = list(self.clopper_pearson)
        return out


def _mean(values: Sequence[float]) -> float | None:
    return math.fsum(values) / len(values) if values else None


def summarize(
    records: Iterable[RunRecord],
    delta: float = 0.01,
    alpha: float = 0.05,
    label: str = "",
    *,
    config_id: str | None = None,
    sprt_decision: str | None = None,
    successes: Iterable[bool] | None = None,
    property: str | None = None,
) -> Summary:
    """Summarise finished games.

    Parameters
    ----------
    records : iterable of RunRecord
        At least one game.
    delta : float, default 0.01
        Confidence parameter of the Hoeffding half-width, in ``(0, 1)``.
    alpha : float, default 0.05
        One minus the confidence level of the Clopper-Pearson interval, in ``(0, 1)``.
    label : str, default ""
        The row's label.
    config_id, sprt_decision : str or None
        Copied into the summary.
    successes : iterable of bool, optional
        Whether each game (in the order of ``records``) counts as a success; default:
        its ``won``. :func:`run_smc` passes the verdicts of a property here.
    property : str, optional
        The property that gave ``successes``, copied into the summary.

    Returns
    -------
    Summary

    Raises
    ------
    ValueError
        If ``records`` is empty or ``delta``/``alpha`` is outside ``(0, 1)``.
    """
    records = list(records)
    if not records:
        raise ValueError("records must hold at least one RunRecord, got none")
    delta = _check_open_unit("delta", delta)
    alpha = _check_open_unit("alpha", alpha)
    n = len(records)
    if successes is None:
        won = [r for r in records if r.won]
    else:
        verdicts = [bool(v) for v in successes]
        if len(verdicts) != n:
            raise ValueError(
                f"successes must hold one verdict per record ({n}), got {len(verdicts)}"
            )
        won = [r for r, ok in zip(records, verdicts, strict=True) if ok]
    return Summary(
        label=label,
        runs=n,
        wins=len(won),
        success_rate=len(won) / n,
        delta=delta,
        hoeffding_half_width=hoeffding_half_width(n, delta),
        alpha=alpha,
        clopper_pearson=clopper_pearson(len(won), n, alpha),
        mean_duration=_mean([r.duration for r in won if r.duration is not None]),
        mean_horizon=_mean([r.mean_horizon for r in won if r.mean_horizon is not None]),
        mean_wall_time=math.fsum(r.wall_time for r in records) / n,
        collisions=sum(r.collisions for r in records),
        config_id=config_id,
        sprt_decision=sprt_decision,
        property=property,
    )


@contextlib.contextmanager
def opened(store: Store | str | os.PathLike[str] | None) -> Iterator[Store]:
    """``store`` as an open :class:`~vformation.smc.store.Store`, for a ``with`` block.

    An open ``Store`` is used as it is and left open; a path is opened with
    :func:`~vformation.smc.store.open_store` (its missing parent folders created first)
    and ``None`` is the user store over the committed one; either is closed at the end.
    """
    if isinstance(store, Store):
        yield store
        return
    if store is not None:
        Path(store).parent.mkdir(parents=True, exist_ok=True)
    with open_store(store) as db:
        yield db


def run_smc(
    play: PlayFn,
    config: dict[str, Any],
    n_runs: int,
    master_seed: int,
    store: Store | str | os.PathLike[str] | None,
    *,
    label: str | None = None,
    options: RunOptions | None = None,
    property: Formula | None = None,
) -> Summary:
    """Play ``n_runs`` i.i.d. games of ``config``, committing each, and summarise them.

    Games already in ``store`` for this configuration are not played again, so calling
    this again after an interruption completes the sample; the summary covers game indices
    ``0 .. n_runs - 1`` (or the sequential test's prefix) and does not depend on
    ``options.workers`` or ``options.executor``.

    Parameters
    ----------
    play : callable
        ``play(config, game_index, master_seed) -> RunRecord``; picklable (a module-level
        function) unless ``options.workers == 1`` with the local executor.
    config : dict
        The game's JSON-serialisable configuration; passed to ``play`` unchanged.
    n_runs : int
        Sample size ``>= 1`` (the maximum, in sequential mode).
    master_seed : int
        ``>= 0``; game ``i`` draws from ``game_seed_sequence(master_seed, i)``.
    store : Store, path or None
        Where finished games are committed; a path (or ``None``, the user store) is
        opened and closed here (:func:`opened`).
    label : str, optional
        The configuration's label (default: its stored label, or the first 12 hex digits
        of its ``config_id``).
    options : RunOptions, optional
        How the games are played (``workers``, ``executor``, ``ray_address``,
        ``progress``, ``sequential``) and summarised (``delta``, ``alpha``); default
        ``RunOptions()``: one game after another in this process, with a progress bar.
    property : Formula, optional
        Judge each game by this bounded temporal formula over its trace
        (:func:`vformation.smc.properties.parse` with
        :data:`~vformation_env.trace.TRACE_SIGNALS`) instead of by its ``won``: the
        summary and the sequential test count the games that satisfy it. Stored games
        are judged on their stored traces, without playing them again; a stored game
        without one (stored before traces were kept, here or in a read-only source) is
        replayed first, and its trace stored in ``store`` when the replay gives the
        stored record.

    Returns
    -------
    Summary

    Raises
    ------
    StoreError
        If ``store`` holds runs of this configuration with another master seed, or results
        that differ from what ``play`` returns now; with ``property``, if a stored game
        without a trace replays to another record, or has to be replayed while the
        store is read-only (before anything is played).
        Also if the store is read-only and games are still to play (before any is
        played), or a write fails (full disk, a lock held longer than the store's
        timeout): the games committed before are kept.
    ImportError
        If ``options.executor == "ray"`` and Ray is not installed.
    WorkersLost
        If worker processes died :data:`MAX_POOL_RESTARTS` + 1 times in a row (a dead
        worker is otherwise replaced and its games in flight played again).
    KeyboardInterrupt
        On Ctrl-C (or, inside :func:`sigterm_as_interrupt`, SIGTERM: :class:`Terminated`),
        after the finished games are committed and the workers stopped.
    """
    if not callable(play):
        raise TypeError(f"play must be callable, got {type(play).__name__}")
    if not isinstance(config, dict):
        raise ValueError(f"config must be a dict, got {type(config).__name__}")
    for name, value, minimum in (("n_runs", n_runs, 1), ("master_seed", master_seed, 0)):
        if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    n_runs, master_seed = int(n_runs), int(master_seed)
    if label is not None and not isinstance(label, str):
        raise ValueError(f"label must be a str or None, got {type(label).__name__}")
    if property is not None and not isinstance(property, Formula):
        raise TypeError(
            f"property must be a vformation.smc.properties.Formula or None, got "
            f"{type(property).__name__}"
        )
    if options is None:
        options = RunOptions()
    if not isinstance(options, RunOptions):
        raise TypeError(f"options must be a RunOptions or None, got {type(options).__name__}")
    executor, workers, sequential = options.executor, options.workers, options.sequential
    workers = prepare_workers(play, executor, workers)

    with opened(store) as db:
        cid = config_id(config)
        if label is None:
            label = db.configs().get(cid, cid[:12])
        cid = db.register_config(config, label)
        # The store's own runs fix the seed; its read-only sources only add games of this one.
        db.require_master_seed(cid, master_seed, label)
        results = {r.game_index: r for r in db.runs(cid, master_seed) if r.game_index < n_runs}
        traces: dict[int, GameTrace] = {}
        if property is not None:
            traces = db.traces(cid, master_seed)
            lacking = sorted(i for i in results if results[i].trace is None and i not in traces)
            if lacking:
                traces.update(
                    _trace_stored_games(
                        db, play, config, cid, {i: results[i] for i in lacking}, label,
                        master_seed, workers, executor, options,
                    )
                )  # fmt: skip
        verdicts: dict[int, bool] = {}

        def success(i: int) -> bool:
            if property is None:
                return results[i].won
            if i not in verdicts:
                trace = results[i].trace if results[i].trace is not None else traces[i]
                verdicts[i] = property.evaluate(trace.as_mapping())
            return verdicts[i]

        test = sequential.fresh() if sequential is not None else None
        next_index = 0

        def feed() -> None:
            nonlocal next_index
            while test.decision is None and next_index in results:
                test.update(success(next_index))
                next_index += 1

        if test is not None:
            feed()
        decided = test is not None and test.decision is not None
        todo = [] if decided else [i for i in range(n_runs) if i not in results]

        if todo:
            db.require_writable(f"store the {len(todo)} games of {label!r} still to play")
            bar = Progress(n_runs, n_runs - len(todo), label, options.progress)
            games = play_games(
                play, config, todo, master_seed, workers=workers, executor=executor,
                ray_address=options.ray_address,
            )  # fmt: skip
            try:
                with closing(games):
                    for i, record in games:
                        db.add_run(cid, record)
                        results[i] = record
                        bar.update()
                        if test is not None:
                            feed()
                            if test.decision is not None:
                                break
            except WorkersLost as exc:
                raise WorkersLost(
                    f"{exc}; the {len(results)} finished games of {label!r} are kept in "
                    f"{db.path}: run the same command to resume"
                ) from None
            finally:
                bar.close()

        used = test.n if test is not None and test.decision is not None else n_runs
        return summarize(
            (results[i] for i in range(used)),
            options.delta,
            options.alpha,
            label,
            config_id=cid,
            sprt_decision=None if test is None else test.decision,
            successes=[success(i) for i in range(used)],
            property=None if property is None else str(property),
        )


def _trace_stored_games(
    db: Store,
    play: PlayFn,
    config: dict[str, Any],
    cid: str,
    stored: dict[int, RunRecord],
    label: str,
    master_seed: int,
    workers: int,
    executor: str,
    options: RunOptions,
) -> dict[int, GameTrace]:
    """Replay stored games that have no trace, keep the traces of those that replay equal.

    Each equal replay is committed with :meth:`Store.add_run` at once (a game of this
    store gains its trace; a game of a read-only source is copied into this store with
    it), so an interrupted run keeps them. A game that replays to another record (one
    stored by an older version) cannot be judged by a trace: they are refused together.
    """
    shown = ", ".join(map(str, list(stored)[:8])) + (", ..." if len(stored) > 8 else "")
    if not db.writable:
        raise StoreError(
            f"{len(stored)} stored games of {label!r} have no trace (games {shown}: stored "
            "before traces were kept), and the store is read-only, so they cannot be "
            "replayed for one; pass a writable --db, or fill a copy with `python -m "
            "vformation.replay --fill-traces --db COPY`"
        )
    bar = Progress(len(stored), 0, f"{label} (traces)", options.progress)
    games = play_games(
        play, config, list(stored), master_seed, workers=workers, executor=executor,
        ray_address=options.ray_address,
    )  # fmt: skip
    traces: dict[int, GameTrace] = {}
    differ: list[int] = []
    try:
        with closing(games):
            for i, record in games:
                if record != stored[i] or record.trace is None:
                    differ.append(i)
                else:
                    db.add_run(cid, record)
                    traces[i] = record.trace
                bar.update()
    finally:
        bar.close()
    if differ:
        differ.sort()
        listed = ", ".join(map(str, differ[:8])) + (", ..." if len(differ) > 8 else "")
        raise StoreError(
            f"{len(differ)} stored games of {label!r} replay to another record now (games "
            f"{listed}: stored by an older version), so no trace of theirs can be judged; "
            f"the {len(traces)} that replayed equal keep their traces in {db.path}; use "
            "another --db to judge freshly played games"
        )
    return traces
