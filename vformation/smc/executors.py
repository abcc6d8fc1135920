"""Where the games of a run are played: in this process, in a process pool, or on Ray.

:func:`play_games` is the one entry point: it plays the given game indices and yields
``(game_index, record)`` as each game finishes (in no fixed order); the caller commits
them. Closing the generator (or an exception, Ctrl-C, SIGTERM) stops the workers and
cancels what is pending.

- ``workers == 1`` (local): one game after another in the calling process.
- ``workers > 1`` (local): a :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``"spawn"`` start method, at most ``2 * workers`` games in flight. Its workers ignore
  Ctrl-C (the parent stops them) and exit if the parent dies. A pool whose worker died
  is replaced and the games in flight are played again; a death after
  :data:`MAX_POOL_RESTARTS` restarts in a row without a finished game raises
  :class:`WorkersLost`.
- ``executor="ray"``: one Ray task per game, at most ``2 * workers`` in flight.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import pickle
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from .records import RunRecord
from .signals import interrupts_deferred

__all__ = ["MAX_POOL_RESTARTS", "PlayFn", "WorkersLost", "play_games", "prepare_workers"]

PlayFn = Callable[[dict, int, int], RunRecord]

#: Pool restarts allowed for worker deaths in a row (no game finished between them); the
#: next death stops the run with :class:`WorkersLost`.
MAX_POOL_RESTARTS = 3


class WorkersLost(RuntimeError):
    """Worker processes kept dying: the run stopped, the finished games are committed."""


def prepare_workers(play: PlayFn, executor: str, workers: int | None) -> int | None:
    """Check, before any game is played, that ``play`` can run on ``executor``.

    Parameters
    ----------
    play : callable
        The game.
    executor : {"local", "ray"}
        Where the games will run.
    workers : int or None
        Games in parallel (``None``: every core, or every CPU of the Ray cluster).

    Returns
    -------
    int or None
        ``workers``, with ``None`` made the number of usable cores for the local
        executor (Ray counts its cluster's CPUs when it starts).

    Raises
    ------
    ImportError
        If ``executor == "ray"`` and Ray is not installed.
    TypeError
        If ``play`` must run in other processes and cannot be pickled.
    """
    if executor == "local" and workers is None:
        workers = _default_workers()
    if executor == "ray":
        _import_ray()
    if executor == "ray" or workers != 1:
        try:
            pickle.dumps(play)
        except Exception as exc:
            raise TypeError(
                f"play must be picklable (a function defined at module level of an importable "
                f"module) to run in worker processes, or use workers=1: {exc}"
            ) from None
    return workers


def play_games(
    play: PlayFn,
    config: dict,
    indices: list[int],
    master_seed: int,
    *,
    workers: int | None = 1,
    executor: str = "local",
    ray_address: str | None = None,
) -> Iterator[tuple[int, RunRecord]]:
    """Play the games ``indices`` of ``config`` and yield ``(game_index, record)`` each.

    Parameters
    ----------
    play : callable
        ``play(config, game_index, master_seed) -> RunRecord``.
    config : dict
        Passed to ``play`` unchanged.
    indices : list of int
        The game indices to play (at least one).
    master_seed : int
        Passed to ``play``.
    workers : int or None, default 1
        Games in parallel (see :func:`prepare_workers`; ``None`` only with Ray).
    executor : {"local", "ray"}, default "local"
        Local processes, or Ray tasks.
    ray_address : str, optional
        Passed to ``ray.init(address=...)`` if Ray is not initialised yet.

    Yields
    ------
    (int, RunRecord)
        Each game as it finishes, checked to be the game asked for.

    Raises
    ------
    WorkersLost
        If pool workers died more than :data:`MAX_POOL_RESTARTS` times in a row.
    Exception
        What ``play`` raised, with a note naming the game index.
    """
    if executor == "ray":
        return _run_ray(play, config, indices, master_seed, workers, ray_address)
    if workers == 1:
        return _run_inline(play, config, indices, master_seed)
    return _run_pool(play, config, indices, master_seed, workers)


def _checked(record: Any, game_index: int, master_seed: int) -> RunRecord:
    if not isinstance(record, RunRecord):
        raise TypeError(f"play must return a RunRecord, got {type(record).__name__}")
    if record.game_index != game_index or record.master_seed != master_seed:
        raise ValueError(
            f"play(config, {game_index}, {master_seed}) returned a record of game "
            f"{record.game_index} with master_seed {record.master_seed}"
        )
    return record


def _note(exc: BaseException, game_index: int) -> None:
    exc.add_note(f"(raised by play in game_index={game_index})")


def _run_inline(
    play: PlayFn, config: dict, indices: list[int], master_seed: int
) -> Iterator[tuple[int, RunRecord]]:
    for i in indices:
        try:
            record = play(config, i, master_seed)
        except Exception as exc:
            _note(exc, i)
            raise
        yield i, _checked(record, i, master_seed)


def _exit_when_orphaned(parent_pid: int) -> None:
    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            os._exit(1)


def _worker_init(parent_pid: int) -> None:
    """Worker initializer: leave Ctrl-C to the parent, and exit if the parent dies.

    The parent stops its workers after Ctrl-C; if it is killed outright (SIGKILL), the
    workers would otherwise play on as orphans.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), daemon=True).start()


def _abort_pool(pool: ProcessPoolExecutor, pending: dict) -> None:
    for future in pending:
        future.cancel()
    processes = list((getattr(pool, "_processes", None) or {}).values())
    if hasattr(pool, "terminate_workers"):  # Python >= 3.14
        pool.terminate_workers()
        return
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5)
        if process.is_alive():  # ignored SIGTERM: do not let it hold the exit up
            process.kill()
            process.join(timeout=5)


def _new_pool(workers: int) -> ProcessPoolExecutor:
    # spawn (not forkserver) passes this process's sys.path to the workers, so ``play``
    # imports there exactly as it does here; fork is unsafe with threads (Numba, BLAS).
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_worker_init,
        initargs=(os.getpid(),),
    )


def _run_pool(
    play: PlayFn, config: dict, indices: list[int], master_seed: int, workers: int
) -> Iterator[tuple[int, RunRecord]]:
    """Play ``indices`` in a process pool; a pool whose worker died is replaced.

    Every game in flight when a worker dies is played again in the new pool (a game's
    result depends only on its seed, so replaying it gives the same record); a game
    that finished before is kept. :class:`WorkersLost` stops the run at the death after
    :data:`MAX_POOL_RESTARTS` restarts in a row with no game finished in between.
    """
    workers = min(workers, len(indices))
    window = 2 * workers
    pool = _new_pool(workers)
    pending: dict = {}
    todo: Iterator[int] = iter(indices)
    deaths = 0
    finished = False
    try:
        while True:
            broken: BrokenProcessPool | None = None
            while len(pending) < window:
                i = next(todo, None)
                if i is None:
                    break
                try:
                    with interrupts_deferred():
                        future = pool.submit(play, config, i, master_seed)
                except BrokenProcessPool as exc:  # a worker died since the last wait
                    todo, broken = itertools.chain([i], todo), exc
                    break
                pending[future] = i
            if not pending and broken is None:
                break
            done = wait(pending, return_when=FIRST_COMPLETED)[0] if pending else set()
            for future in sorted(done, key=pending.__getitem__):
                try:
                    record = future.result()
                except BrokenProcessPool as exc:
                    broken = exc
                    continue
                except Exception as exc:
                    _note(exc, pending.pop(future))
                    raise
                i = pending.pop(future)
                deaths = 0
                yield i, _checked(record, i, master_seed)
            if broken is None:
                continue
            # The pool is broken: stop what is left of it, keep the games that finished,
            # and play the others again in a new one.
            _abort_pool(pool, pending)
            replay = []
            for future, i in sorted(pending.items(), key=lambda item: item[1]):
                ok = future.done() and not future.cancelled() and future.exception() is None
                if ok:
                    deaths = 0
                    yield i, _checked(future.result(), i, master_seed)
                else:
                    replay.append(i)
            pending.clear()
            deaths += 1
            if deaths > MAX_POOL_RESTARTS:
                raise WorkersLost(
                    f"worker processes died {deaths} times in a row without finishing a "
                    f"game (the last time while playing games {replay}: {broken})"
                )
            todo = itertools.chain(replay, todo)
            pool = _new_pool(workers)
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:
            _abort_pool(pool, pending)


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            "executor='ray' needs Ray, which is not installed: pip install 'vformation[ray]' "
            "(or pip install ray)"
        ) from exc
    return ray


def _ray_play(play: PlayFn, config: dict, game_index: int, master_seed: int) -> RunRecord:
    return play(config, game_index, master_seed)


def _run_ray(
    play: PlayFn,
    config: dict,
    indices: list[int],
    master_seed: int,
    workers: int | None,
    ray_address: str | None,
) -> Iterator[tuple[int, RunRecord]]:
    ray = _import_ray()
    if not ray.is_initialized():
        ray.init(address=ray_address, ignore_reinit_error=True)
    if workers is None:
        workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
    remote = ray.remote(num_cpus=1)(_ray_play)
    play_ref, config_ref = ray.put(play), ray.put(config)
    window = 2 * workers
    pending: dict = {}
    todo = iter(indices)
    finished = False
    try:
        while True:
            while len(pending) < window:
                i = next(todo, None)
                if i is None:
                    break
                pending[remote.remote(play_ref, config_ref, i, master_seed)] = i
            if not pending:
                break
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                i = pending.pop(ref)
                try:
                    record = ray.get(ref)
                except Exception as exc:
                    _note(exc, i)
                    if "ModuleNotFoundError" in str(exc):
                        exc.add_note(
                            "play and its module must be importable on the Ray workers: "
                            "install the package there, or ray.init(runtime_env="
                            "{'py_modules': [...]}) / {'env_vars': {'PYTHONPATH': ...}}"
                        )
                    raise
                yield i, _checked(record, i, master_seed)
        finished = True
    finally:
        if not finished:
            for ref in pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - best effort; the task may have ended
                    pass


def _default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return os.cpu_count() or 1
