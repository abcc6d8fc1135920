"""Ctrl-C and SIGTERM during a run: SIGTERM as an interrupt, and both held back where
they must not land.

:func:`sigterm_as_interrupt` (as the ``vformation`` command runs) makes SIGTERM raise
:class:`Terminated`, a :class:`KeyboardInterrupt`, so ``kill PID`` stops a run as Ctrl-C
does; :func:`interrupts_deferred` holds both back around a call that an exception must
not cut in half (the process pool's ``submit``).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "interrupts_deferred", "sigterm_as_interrupt"]


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's :class:`KeyboardInterrupt` (see
    :func:`sigterm_as_interrupt`)."""

    signum = signal.SIGTERM


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread.

    So ``kill PID`` (or a scheduler's stop) shuts a run down as Ctrl-C does: the workers
    are stopped, the committed games are kept and the same call resumes. A second SIGTERM
    while the first one is handled is ignored. Outside the main thread this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    raised = False

    def handler(signum: int, frame: object) -> None:
        nonlocal raised
        if not raised:
            raised = True
            raise Terminated("terminated by SIGTERM")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold back Ctrl-C (and SIGTERM) where it must not interrupt; raise it on leaving.

    ``ProcessPoolExecutor.submit`` holds the pool's shutdown lock (and may spawn a
    worker) while it runs; a KeyboardInterrupt raised inside it would leave the lock
    held, and the ``shutdown`` of the abort path would then wait for it forever. While
    inside, SIGINT only sets a flag (Python runs signal handlers in the main thread,
    whichever thread the signal reached); on leaving, the old handler is back and a
    held-back Ctrl-C is raised as KeyboardInterrupt. SIGTERM is held back the same way
    and handed on leaving to its own handler (e.g. :func:`sigterm_as_interrupt`'s), or
    re-raised with its default action. Outside the main thread (where no handler can be
    set) this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    signums = (signal.SIGINT, signal.SIGTERM)
    previous = {
        signum: signal.signal(signum, lambda signum, frame: caught.append(signum))
        for signum in signums
    }
    try:
        yield
    finally:
        for signum in signums:
            signal.signal(signum, previous[signum])
    for signum in signums:
        if signum not in caught:
            continue
        handler = previous[signum]
        if callable(handler):
            handler(signum, None)
        elif handler == signal.SIG_IGN:
            continue
        elif signum == signal.SIGINT:
            raise KeyboardInterrupt
        else:
            signal.raise_signal(signum)
