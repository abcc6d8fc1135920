"""The store's one error, :class:`StoreError`, and SQLite's failures told in words."""

from __future__ import annotations

import sqlite3

__all__ = ["StoreError", "sqlite_cause"]


class StoreError(ValueError):
    """The store file cannot be used as asked: what is wrong, and how to fix it."""


def sqlite_cause(exc: sqlite3.Error, timeout: float) -> tuple[str, str]:
    """``(cause, what to do)`` of an SQLite error, in words.

    Parameters
    ----------
    exc : sqlite3.Error
        What SQLite raised.
    timeout : float
        The seconds the connection waited for a lock (named when the cause is a lock).
    """
    name = getattr(exc, "sqlite_errorname", "") or ""
    text = str(exc)
    if name.startswith("SQLITE_FULL") or "disk is full" in text:
        return "the disk is full", "free some space and run the same command again"
    if name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")) or "locked" in text:
        return (
            f"another process held its lock for more than {timeout:g} s",
            "wait for the other vformation command to finish and run this one again, or "
            "pass another --db",
        )
    if name.startswith("SQLITE_READONLY") or "readonly" in text:
        return "the file is read-only", "make it writable, or pass another --db"
    if "no such table" in text or "no such column" in text or "has no column" in text:
        return (
            "its schema was changed outside vformation",
            "restore the file from a backup, or pass another --db",
        )
    if name.startswith(("SQLITE_CORRUPT", "SQLITE_NOTADB")):
        return "the file is corrupt", "restore it from a backup, or pass another --db"
    if name.startswith(("SQLITE_IOERR", "SQLITE_CANTOPEN")):
        return "the operating system refused the access", "check the file and its folder"
    return "SQLite failed", "check the file, or pass another --db"
