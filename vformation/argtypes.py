"""argparse types for whole numbers, shared by every command line of the project.

Each raises :class:`argparse.ArgumentTypeError` with the allowed range, so argparse
reports ``argument --runs: must be an integer >= 1, got '0'`` and exits with status 2.
This module imports only the standard library: ``train``'s flags load it without numpy.
"""

from __future__ import annotations

import argparse

__all__ = ["integer_at_least", "nonnegative_int", "positive_int"]


def integer_at_least(text: str, minimum: int) -> int:
    """``text`` as an integer ``>= minimum``.

    Raises
    ------
    argparse.ArgumentTypeError
        If ``text`` is not an integer, or it is below ``minimum``.
    """
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {value}")
    return value


def positive_int(text: str) -> int:
    """``text`` as an integer ``>= 1``."""
    return integer_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    """``text`` as an integer ``>= 0``."""
    return integer_at_least(text, 0)
