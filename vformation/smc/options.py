"""How an SMC sample is run: :class:`RunOptions`, one validated object.

The options that do not change *what* is measured but how the games are played (in how
many processes, where, with a progress bar or not) and how the summary's intervals are
computed travel together from the command line through
:func:`vformation.experiments.reproduce` and :func:`vformation.experiments.run_experiment`
to :func:`vformation.smc.run_smc`::

    from vformation.smc import RunOptions

    options = RunOptions(workers=4, progress=False)
    summary = run_smc(play, config, 200, 0, "games.sqlite", options=options)

:func:`dataclasses.replace` gives a changed copy, validated again.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral

from .stats import SPRT, _check_open_unit

__all__ = ["EXECUTORS", "RunOptions"]

#: The executors :func:`vformation.smc.run_smc` can run games on.
EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class RunOptions:
    """How :func:`~vformation.smc.run_smc` plays a sample and summarises it.

    Parameters
    ----------
    workers : int or None, default 1
        Games in parallel: 1 plays them in the calling process (local executor);
        ``None`` uses every core (local) or every CPU of the Ray cluster.
    executor : {"local", "ray"}, default "local"
        ``"local"``: a process pool (start method ``"spawn"``) when ``workers > 1``;
        ``"ray"``: one Ray task per game, at most ``2 * workers`` in flight.
    ray_address : str, optional
        Passed to ``ray.init(address=...)`` if Ray is not initialised yet (``None``:
        start or find a local cluster).
    progress : bool, default True
        A progress bar (with ETA and runs/s) on stderr.
    sequential : SPRT, optional
        Stop once this test (a fresh copy of it) decides on the outcomes of games
        ``0, 1, 2, ...`` taken in index order.
    delta : float, default 0.01
        Confidence parameter of the Hoeffding half-width, in ``(0, 1)``.
    alpha : float, default 0.05
        One minus the confidence level of the Clopper-Pearson interval, in ``(0, 1)``.

    Raises
    ------
    ValueError
        A value out of range; the message names the field and the range.
    TypeError
        ``delta``/``alpha`` not a real number.

    Examples
    --------
    >>> RunOptions(workers=2, progress=False).workers
    2
    >>> RunOptions(delta=2.0)
    Traceback (most recent call last):
    ...
    ValueError: delta must be in the open interval (0, 1), got 2.0
    """

    workers: int | None = 1
    executor: str = "local"
    ray_address: str | None = None
    progress: bool = True
    sequential: SPRT | None = None
    delta: float = 0.01
    alpha: float = 0.05

    def __post_init__(self) -> None:
        workers = self.workers
        if workers is not None and (
            isinstance(workers, bool) or not isinstance(workers, Integral) or workers < 1
        ):
            raise ValueError(f"workers must be None or an integer >= 1, got {workers!r}")
        if self.executor not in EXECUTORS:
            raise ValueError(f"executor must be one of {EXECUTORS}, got {self.executor!r}")
        if self.ray_address is not None and not isinstance(self.ray_address, str):
            raise ValueError(
                f"ray_address must be a str or None, got {type(self.ray_address).__name__}"
            )
        if not isinstance(self.progress, bool):
            raise ValueError(f"progress must be a bool, got {self.progress!r}")
        if self.sequential is not None and not isinstance(self.sequential, SPRT):
            raise ValueError(
                f"sequential must be an SPRT or None, got {type(self.sequential).__name__}"
            )
        set_ = object.__setattr__
        if workers is not None:
            set_(self, "workers", int(workers))
        set_(self, "delta", _check_open_unit("delta", self.delta))
        set_(self, "alpha", _check_open_unit("alpha", self.alpha))
