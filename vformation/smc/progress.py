"""The progress bar of a run, on stderr: tqdm if installed, else a plain one-line counter."""

from __future__ import annotations

import math
import sys
import time

__all__ = ["Progress"]


def _format_seconds(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes:02d}:{secs:02d}"


class Progress:
    """A progress bar on stderr: tqdm if installed, else a plain one-line counter.

    Parameters
    ----------
    total : int
        Games in the sample.
    initial : int
        Games already done (stored before); the rate and ETA count only the new ones.
    desc : str
        The bar's label.
    enabled : bool
        ``False``: draw nothing (the counts are still kept).
    use_tqdm : bool or None, default None
        ``None``: tqdm if it is installed; ``True``: tqdm (``ImportError`` if missing);
        ``False``: the plain counter.
    """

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
        """Count ``k`` more finished games (the plain counter redraws at most twice a second)."""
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
        """Draw the last state and end the line (idempotent)."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.close()
        else:
            self._draw()
            sys.stderr.write("\n")
            sys.stderr.flush()
        self.enabled = False
