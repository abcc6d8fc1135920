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
keeps what is committed and re-raises :class:`KeyboardInterrupt`.

Examples
--------
A game is written at module level so that worker processes can import it::

    import numpy as np
    from vformation.smc import RunRecord, Store, game_seed_sequence, run_smc

    def coin(config, game_index, master_seed):
        rng = np.random.default_rng(game_seed_sequence(master_seed, game_index))
        won = bool(rng.random() < config["p"])
        return RunRecord(game_index, master_seed, won, duration=1.0 if won else None,
                         mean_horizon=1.0, steps=1, collisions=0, final_J=0.0)

    if __name__ == "__main__":
        with Store("coin.sqlite") as store:
            summary = run_smc(coin, {"p": 0.9}, n_runs=2000, master_seed=7, store=store,
                              workers=None)
        print(summary.to_dict())
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import closing
from dataclasses import asdict, dataclass
from numbers import Integral
from typing import Any

import numpy as np

from .stats import SPRT, _check_open_unit, clopper_pearson, hoeffding_half_width
from .store import RunRecord, Store, StoreError, config_id

__all__ = ["Summary", "game_seed_sequence", "run_smc", "summarize"]

PlayFn = Callable[[dict, int, int], RunRecord]

_EXECUTORS = ("local", "ray")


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
        Games the controller won.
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
        Mean convergence duration over the won games (``None`` if none was won).
    mean_horizon : float or None
        Mean of the games' mean horizons over the won games (``None`` if none was won).
    mean_wall_time : float
        Mean seconds per game.
    collisions : int
        Collisions summed over all games.
    config_id : str or None
        The store's id of the configuration, when known.
    sprt_decision : {None, "accept_h0", "accept_h1"}
        The sequential test's decision, when one was run.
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
    won = [r for r in records if r.won]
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
    )


# ----------------------------------------------------------------------------- progress
def _format_seconds(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes:02d}:{secs:02d}"


class _Progress:
    """A progress bar on stderr: tqdm if installed, else a plain one-line counter."""

    def __init__(
        self, total: int, initial: int, desc: str, enabled: bool, use_tqdm: bool | None = None
    ):
        self.total, self.n, self.desc, self.enabled = total, initial, desc, enabled
        self._initial = initial
        self._start = self._last = time.monotonic()
        self._bar = None
        if not enabled:
            return
        if use_tqdm is not False:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                if use_tqdm:
                    raise
            else:
                self._bar = tqdm(
                    total=total, initial=initial, desc=desc, unit=" runs", file=sys.stderr
                )
                return
        self._draw()

    def update(self, k: int = 1) -> None:
        self.n += k
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(k)
            return
        now = time.monotonic()
        if now - self._last >= 0.5 or self.n >= self.total:
            self._last = now
            self._draw()

    def _draw(self) -> None:
        elapsed = time.monotonic() - self._start
        done = self.n - self._initial
        rate = done / elapsed if elapsed > 0 and done else 0.0
        eta = (self.total - self.n) / rate if rate > 0 else math.inf
        pct = 100.0 * self.n / self.total if self.total else 100.0
        sys.stderr.write(
            f"\r{self.desc}: {self.n}/{self.total} ({pct:5.1f}%) "
            f"{rate:.2f} runs/s, elapsed {_format_seconds(elapsed)}, ETA {_format_seconds(eta)}"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.close()
        else:
            self._draw()
            sys.stderr.write("\n")
            sys.stderr.flush()
        self.enabled = False


# ---------------------------------------------------------------------------- executors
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


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """Hold back Ctrl-C where it must not interrupt; raise it on leaving.

    ``ProcessPoolExecutor.submit`` holds the pool's shutdown lock (and may spawn a
    worker) while it runs; a KeyboardInterrupt raised inside it would leave the lock
    held, and the ``shutdown`` of the abort path would then wait for it forever. While
    inside, SIGINT only sets a flag (Python runs signal handlers in the main thread,
    whichever thread the signal reached); on leaving, the old handler is back and a
    held-back Ctrl-C is raised as KeyboardInterrupt. Outside the main thread (where no
    handler can be set) this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        if callable(previous):
            previous(signal.SIGINT, None)
        elif previous != signal.SIG_IGN:
            raise KeyboardInterrupt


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


def _run_pool(
    play: PlayFn, config: dict, indices: list[int], master_seed: int, workers: int
) -> Iterator[tuple[int, RunRecord]]:
    # spawn (not forkserver) passes this process's sys.path to the workers, so ``play``
    # imports there exactly as it does here; fork is unsafe with threads (Numba, BLAS).
    context = multiprocessing.get_context("spawn")
    workers = min(workers, len(indices))
    window = 2 * workers
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=context,
        initializer=_worker_init,
        initargs=(os.getpid(),),
    )
    pending: dict = {}
    todo = iter(indices)
    finished = False
    try:
        while True:
            while len(pending) < window:
                i = next(todo, None)
                if i is None:
                    break
                with _sigint_deferred():
                    future = pool.submit(play, config, i, master_seed)
                pending[future] = i
            if not pending:
                break
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=pending.__getitem__):
                i = pending.pop(future)
                try:
                    record = future.result()
                except Exception as exc:
                    _note(exc, i)
                    raise
                yield i, _checked(record, i, master_seed)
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


# ------------------------------------------------------------------------------- run_smc
def _default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return os.cpu_count() or 1


def run_smc(
    play: PlayFn,
    config: dict[str, Any],
    n_runs: int,
    master_seed: int,
    store: Store | str | os.PathLike[str],
    *,
    label: str | None = None,
    workers: int | None = 1,
    executor: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    sequential: SPRT | None = None,
    delta: float = 0.01,
    alpha: float = 0.05,
) -> Summary:
    """Play ``n_runs`` i.i.d. games of ``config``, committing each, and summarise them.

    Games already in ``store`` for this configuration are not played again, so calling
    this again after an interruption completes the sample; the summary covers game indices
    ``0 .. n_runs - 1`` (or the sequential test's prefix) and does not depend on
    ``workers`` or ``executor``.

    Parameters
    ----------
    play : callable
        ``play(config, game_index, master_seed) -> RunRecord``; picklable (a module-level
        function) unless ``workers == 1`` with the local executor.
    config : dict
        The game's JSON-serialisable configuration; passed to ``play`` unchanged.
    n_runs : int
        Sample size ``>= 1`` (the maximum, in sequential mode).
    master_seed : int
        ``>= 0``; game ``i`` draws from ``game_seed_sequence(master_seed, i)``.
    store : Store or path
        Where finished games are committed; a path is opened and closed here.
    label : str, optional
        The configuration's label (default: its stored label, or the first 12 hex digits
        of its ``config_id``).
    workers : int or None, default 1
        Games in parallel: 1 plays them in this process (local executor); ``None`` uses
        every core (local) or every CPU of the Ray cluster.
    executor : {"local", "ray"}, default "local"
        ``"local"``: a :class:`concurrent.futures.ProcessPoolExecutor` (start method
        ``"spawn"``) when ``workers > 1``. ``"ray"``: one Ray task per game, at most
        ``2 * workers`` in flight; ``play``'s module must be importable on the Ray workers.
    ray_address : str, optional
        Passed to ``ray.init(address=...)`` if Ray is not initialised yet (``None``: start
        or find a local cluster; Ray is left running afterwards).
    progress : bool, default True
        Show a progress bar (with ETA and runs/s) on stderr.
    sequential : SPRT, optional
        Stop once this test (a fresh copy of it; the argument is not changed) decides on
        the outcomes of games ``0, 1, 2, ...`` taken in index order.
    delta, alpha : float
        Confidence parameters of the summary (see :func:`summarize`).

    Returns
    -------
    Summary

    Raises
    ------
    StoreError
        If ``store`` holds runs of this configuration with another master seed, or results
        that differ from what ``play`` returns now.
    ImportError
        If ``executor="ray"`` and Ray is not installed.
    KeyboardInterrupt
        On Ctrl-C, after the finished games are committed and the workers stopped.
    """
    if not callable(play):
        raise TypeError(f"play must be callable, got {type(play).__name__}")
    if not isinstance(config, dict):
        raise ValueError(f"config must be a dict, got {type(config).__name__}")
    for name, value, minimum in (("n_runs", n_runs, 1), ("master_seed", master_seed, 0)):
        if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    n_runs, master_seed = int(n_runs), int(master_seed)
    if executor not in _EXECUTORS:
        raise ValueError(f"executor must be one of {_EXECUTORS}, got {executor!r}")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, Integral) or workers < 1
    ):
        raise ValueError(f"workers must be None or an integer >= 1, got {workers!r}")
    if sequential is not None and not isinstance(sequential, SPRT):
        raise ValueError(f"sequential must be an SPRT or None, got {type(sequential).__name__}")
    if label is not None and not isinstance(label, str):
        raise ValueError(f"label must be a str or None, got {type(label).__name__}")
    delta = _check_open_unit("delta", delta)
    alpha = _check_open_unit("alpha", alpha)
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

    if isinstance(store, Store):
        return _run(
            play, config, n_runs, master_seed, store, label, workers, executor,
            ray_address, progress, sequential, delta, alpha,
        )  # fmt: skip
    with Store(store) as opened:
        return _run(
            play, config, n_runs, master_seed, opened, label, workers, executor,
            ray_address, progress, sequential, delta, alpha,
        )  # fmt: skip


def _run(
    play: PlayFn,
    config: dict,
    n_runs: int,
    master_seed: int,
    store: Store,
    label: str | None,
    workers: int | None,
    executor: str,
    ray_address: str | None,
    progress: bool,
    sequential: SPRT | None,
    delta: float,
    alpha: float,
) -> Summary:
    cid = config_id(config)
    if label is None:
        label = store.configs().get(cid, cid[:12])
    cid = store.register_config(config, label)
    stored_seed = store.master_seed(cid)
    if stored_seed is not None and stored_seed != master_seed:
        raise StoreError(
            f"store {store.path!r} holds runs of {label!r} with master_seed {stored_seed}, "
            f"not {master_seed}: resume with master_seed={stored_seed}, or pass another path "
            "(e.g. another --db)"
        )
    results = {r.game_index: r for r in store.runs(cid) if r.game_index < n_runs}

    test = sequential.fresh() if sequential is not None else None
    next_index = 0

    def feed() -> None:
        nonlocal next_index
        while test.decision is None and next_index in results:
            test.update(results[next_index].won)
            next_index += 1

    if test is not None:
        feed()
    decided = test is not None and test.decision is not None
    todo = [] if decided else [i for i in range(n_runs) if i not in results]

    if todo:
        bar = _Progress(n_runs, n_runs - len(todo), label, progress)
        if executor == "ray":
            games = _run_ray(play, config, todo, master_seed, workers, ray_address)
        elif workers == 1:
            games = _run_inline(play, config, todo, master_seed)
        else:
            games = _run_pool(play, config, todo, master_seed, workers)
        try:
            with closing(games):
                for i, record in games:
                    store.add_run(cid, record)
                    results[i] = record
                    bar.update()
                    if test is not None:
                        feed()
                        if test.decision is not None:
                            break
        finally:
            bar.close()

    used = test.n if test is not None and test.decision is not None else n_runs
    return summarize(
        (results[i] for i in range(used)),
        delta,
        alpha,
        label,
        config_id=cid,
        sprt_decision=None if test is None else test.decision,
    )
