"""What every ``vformation`` command shares: argument types, checks, output, the store.

* Argument types (``type=`` of :meth:`argparse.ArgumentParser.add_argument`): they raise
  :class:`argparse.ArgumentTypeError`, which argparse reports as a usage error.
* :class:`UsageError` — bad input found after parsing, reported like an argparse error
  (exit status 2) by :func:`vformation.cli.main`.
* Output helpers (:func:`fmt`, :func:`describe`, :func:`print_json`, :func:`progress_bar`)
  and the checks of the files a command writes (:func:`refuse_existing`,
  :func:`check_animation_path`).
* :func:`run_store` — the store ``smc`` and ``reproduce`` write to.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from vformation.experiments import Experiment
from vformation.smc import Store, opened

PROG = "vformation"

#: What ``--db`` is when not given (see :func:`vformation.smc.open_store`).
DEFAULT_DB = (
    "the user store, $VFORMATION_DB or else $XDG_DATA_HOME/vformation/vformation.sqlite "
    "(~/.local/share/vformation/vformation.sqlite), which also reads the games committed in "
    "the checkout's results/vformation.sqlite"
)


class UsageError(ValueError):
    """Bad input found after parsing (reported like an argparse error, exit status 2)."""


# ------------------------------------------------------------------- argument types
def unit_interval(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), got {text}")
    return value


def finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def fps(text: str) -> float:
    """``--fps``: checked when parsed, so a bad value fails before the game is played
    (the bound is :func:`vformation_env.animation.save_animation`'s: a GIF counts in
    hundredths of a second)."""
    value = finite(text)
    if not 0.0 < value <= 100.0:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 100], got {text!r}")
    return value


def birds(text: str) -> list[int]:
    try:
        return [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be a bird number 1..B or a comma-separated list (2,3), got {text!r}"
        ) from None


def key_value(text: str) -> tuple[str, Any]:
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"must be KEY=VALUE, got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw  # a bare string, e.g. preset=paper
    return key.strip(), value


def frame_size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    try:
        size = (int(width), int(height))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be WIDTHxHEIGHT, e.g. 640x480, got {text!r}"
        ) from None
    if not sep or not all(64 <= s <= 8192 for s in size):
        raise argparse.ArgumentTypeError(
            f"must be WIDTHxHEIGHT with sides in [64, 8192], got {text!r}"
        )
    return size


# --------------------------------------------------------------- files written
def refuse_existing(path: str | os.PathLike[str] | None, flag: str, overwrite: bool) -> None:
    """Refuse to write over ``path`` unless ``--overwrite`` was given.

    Every command that writes a file checks its target with this before it plays or
    reads anything, so that a long run never ends by silently replacing a file.

    Raises
    ------
    UsageError
        If ``path`` exists and ``overwrite`` is false; the message names ``flag``,
        the path and ``--overwrite``.
    """
    if path is not None and not overwrite and Path(path).exists():
        what = "a folder" if Path(path).is_dir() else "a file"
        raise UsageError(
            f"{flag} {path} already exists ({what}): choose another path or pass --overwrite "
            "to replace it"
        )


def check_animation_path(path: str | None, flag: str) -> None:
    """Refuse an animation path whose suffix no writer knows (before the game is played)."""
    if path is None:
        return
    from vformation_env.animation import ANIMATION_FORMATS

    if Path(path).suffix.lower() not in ANIMATION_FORMATS:
        raise UsageError(f"{flag} must end in {' or '.join(ANIMATION_FORMATS)}, got {path}")


# ------------------------------------------------------------------------- output
def fmt(x: float | None, spec: str = ".2f") -> str:
    """``x`` formatted, or ``-`` for a missing mean."""
    return "-" if x is None else format(x, spec)


def describe(exp: Experiment) -> str:
    """The first line of a command's text output: the label and the players."""

    def options(opts: Any) -> str:
        return json.dumps(dict(opts), sort_keys=True, separators=(",", ":")) if opts else ""

    return (
        f"{exp.label}: controller {exp.controller}{options(exp.controller_options)}, "
        f"attacker {exp.attacker}{options(exp.attacker_options)}"
    )


def print_json(obj: Any) -> None:
    print(json.dumps(obj, indent=2, allow_nan=False))


def progress_bar(desc: str, unit: str, enabled: bool, total: int | None = None) -> Any:
    """A tqdm bar on stderr; it draws nothing unless ``enabled`` and stderr is a terminal."""
    from tqdm.auto import tqdm

    shown = enabled and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not shown)


# -------------------------------------------------------------------------- store
@contextlib.contextmanager
def run_store(args: argparse.Namespace) -> Iterator[Store]:
    """The store of ``smc``/``reproduce``: ``--db``, or the user store over the committed one.

    ``args.db`` becomes the path of the store new games go to (the interrupt message names
    it), ``args.db_sources`` the paths of the read-only stores also read.
    """
    with opened(args.db) as store:
        args.db, args.db_sources = store.path, [source.path for source in store.sources]
        yield store


def db_text(args: argparse.Namespace) -> str:
    """``args.db``, and the read-only stores read with it."""
    if not args.db_sources:
        return str(args.db)
    return f"{args.db} (new games), reading also {', '.join(args.db_sources)} (read-only)"
