"""Where stores live: the user's store, the store committed with the repository, and
:func:`open_store`, which gives a command the store it uses by default."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import StoreError
from .store import Store

__all__ = ["committed_store_path", "open_store", "user_store_path"]


def user_store_path() -> Path:
    """The user's store: where the CLI (and :func:`open_store`) put new games by default.

    ``$VFORMATION_DB`` if set and not empty; else ``$XDG_DATA_HOME/vformation/
    vformation.sqlite``; else ``~/.local/share/vformation/vformation.sqlite``. Read at each
    call, so a changed environment is seen at once.
    """
    explicit = os.environ.get("VFORMATION_DB")
    if explicit:
        return Path(explicit).expanduser()
    data_home = os.environ.get("XDG_DATA_HOME")
    base = Path(data_home) if data_home else Path.home() / ".local" / "share"
    return base / "vformation" / "vformation.sqlite"


def committed_store_path() -> Path | None:
    """The store committed with the repository, when running from a checkout.

    ``results/vformation.sqlite`` beside the ``vformation`` package (the games behind the
    paper's Tables 1-3); ``None`` when it is not there (e.g. an installed wheel).
    """
    path = Path(__file__).resolve().parents[2] / "results" / "vformation.sqlite"
    return path if path.is_file() else None


def open_store(
    path: str | os.PathLike[str] | None = None,
    *,
    read_only: bool = False,
    timeout: float | None = None,
) -> Store:
    """Open the store a command should use.

    Parameters
    ----------
    path : str or os.PathLike, optional
        A store file: that file alone is used (how maintainers extend the committed
        store). ``None``: the user store (:func:`user_store_path`, created with its folder
        if missing), with the committed store (:func:`committed_store_path`), if any,
        as a read-only source of games already played.
    read_only : bool, default False
        Never write. With ``path=None`` and no user store yet, the committed store alone.
    timeout : float, optional
        Seconds to wait for another process's lock (default
        :data:`vformation.smc.store.DEFAULT_TIMEOUT`).

    Returns
    -------
    Store

    Raises
    ------
    StoreError
        If the store cannot be opened (the message says why and what to do).
    """
    if path is not None:
        return Store(path, timeout, read_only=read_only)
    user = user_store_path()
    committed = committed_store_path()
    sources = [] if committed is None else [committed]
    if read_only and not user.exists():
        if committed is None:
            raise StoreError(
                f"no SMC store at {str(user)!r} (the user store): run 'vformation smc' or "
                "'vformation reproduce' first, or pass --db"
            )
        return Store(committed, timeout, read_only=True)
    if not read_only:
        try:
            user.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(
                f"cannot create the folder of the user store {str(user)!r}: {exc.strerror}; "
                "set VFORMATION_DB (or XDG_DATA_HOME) to a writable place, or pass --db"
            ) from None
    return Store(user, timeout, read_only=read_only, sources=sources)
