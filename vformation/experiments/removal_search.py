"""The removal that hurts most, found by simulation (Table 5; ``docs/reproduction.md``).

For a flock of ``B`` birds and ``R`` removed, the search looks for the ``R`` birds
whose removal the table's controller repairs least often. ``C(15, 3) = 455`` removals
cannot all be played with a controller that takes seconds a step, so it narrows them
in three moves, each cheaper per removal than the next:

1. **Candidates, up to the mirror.** The ideal V of an odd ``B`` is symmetric about its
   leader and its heading is uniform, so removing birds ``S`` and their mirror
   images ``{B + 1 - k}`` are the same game in law: only the lexicographically lower of
   the two is kept (:func:`canonical`). ``R = 1`` tries every bird up to the mirror;
   ``R > 1`` extends the best ``beam`` removals found for ``R - 1`` by one bird each
   (greedy, :func:`extensions`), not every ``R``-subset.
2. **Probe** (cheap): :attr:`SearchSettings.probe_games` games per candidate with a
   cheap controller (default ``mpc`` with ``horizon = 1``), ranked by win rate
   (lowest first), then the mean steps (most first: a harder repair takes longer),
   then the mean lowest ``J`` of the games (highest first: how far from a V the flock
   stayed when every game is lost), then the lowest bird numbers. Their records also
   give the one-step proxy, ``J`` right after the removal.
3. **Screen** (the table's controller): the first :attr:`SearchSettings.top`
   candidates of the probe, :attr:`SearchSettings.screen_games` games each; the
   lowest win rate is the removal (ties: the higher mean convergence steps, a removal
   never repaired counting highest, then the lowest bird numbers).

Every game is seeded like an SMC game, ``SeedSequence([seed, i])``, with the search's
own master seed (default 1, disjoint from the tables' 0), and stored in an SMC store
beside the search file (:func:`screen_store_path`), so a stopped search resumes
without playing a game twice. The search file (JSON, :func:`load_search`) holds the
settings, the command, the version, and per ``(B, R)`` the removal found with every
candidate's figures; it is written after each ``(B, R)``, and a search with other
settings is refused rather than mixed into it.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from vformation.smc import RunOptions, Store, opened

from .experiment import PLAYER_DEFAULTS, Experiment
from .game import run_experiment

__all__ = [
    "SEARCH_FORMAT",
    "SEARCH_SEED",
    "ROW_STEPS",
    "SearchSettings",
    "canonical",
    "default_search_path",
    "extensions",
    "load_search",
    "removal_experiment",
    "search_removals",
    "screen_store_path",
    "searched_removal",
]

#: Version of the search file's layout.
SEARCH_FORMAT = 1

#: The master seed of the screening games (the tables' games use 0).
SEARCH_SEED = 1

#: The game's step budget ``m`` for ``R`` removed birds: the paper's (Table 1: 40 for
#: one bird, Table 2: 30 for two), 30 beyond. With ``B = 7`` a row is then the same
#: experiment (store key) as the paper's row that removes the same birds.
ROW_STEPS: dict[int, int] = {1: 40, 2: 30, 3: 30}

_AMPC_DEFAULT = PLAYER_DEFAULTS[("controller", "ampc")]


@dataclass(frozen=True)
class SearchSettings:
    """The budget and players of a removal search (see the module docstring).

    Parameters
    ----------
    master_seed : int, default :data:`SEARCH_SEED`
        Of every screening game (keep it apart from the table's seed).
    probe_controller : str, default "mpc"
    probe_options : dict, default ``{"horizon": 1}``
        The cheap controller of the probe and its options.
    probe_games : int, default 4
        Games per candidate in the probe, ``>= 1``.
    top : int, default 3
        Candidates of the probe screened with the table's controller, ``>= 1``.
    screen_games : int, default 10
        Games per screened candidate, ``>= 1``.
    beam : int, default 1
        Removals of ``R - 1`` birds extended to ``R`` (1: greedy), ``1 <= beam <= top``.
    controller : str, default "ampc"
    controller_options : dict, default ``{"preset": "default", "h_max": 5}``
        The table's controller.
    """

    master_seed: int = SEARCH_SEED
    probe_controller: str = "mpc"
    probe_options: Mapping[str, Any] = field(default_factory=lambda: {"horizon": 1})
    probe_games: int = 4
    top: int = 3
    screen_games: int = 10
    beam: int = 1
    controller: str = "ampc"
    controller_options: Mapping[str, Any] = field(default_factory=lambda: dict(_AMPC_DEFAULT))

    def __post_init__(self) -> None:
        for name in ("master_seed", "probe_games", "top", "screen_games", "beam"):
            value = getattr(self, name)
            low = 0 if name == "master_seed" else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.beam > self.top:
            raise ValueError(f"beam must be in [1, top = {self.top}], got {self.beam}")
        # the players' options as their experiments store them (defaults filled in)
        for role, name, options in (
            ("probe", self.probe_controller, self.probe_options),
            ("table", self.controller, self.controller_options),
        ):
            exp = removal_experiment(7, (2,), 40, name, options)
            key = "probe_options" if role == "probe" else "controller_options"
            object.__setattr__(self, key, dict(exp.controller_options))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON (sorted option keys)."""
        out = asdict(self)
        out["probe_options"] = dict(sorted(self.probe_options.items()))
        out["controller_options"] = dict(sorted(self.controller_options.items()))
        return out

    def games_per_removal(self, n_candidates: int) -> tuple[int, int]:
        """``(probe games, screen games)`` of one ``(B, R)`` with ``n_candidates``."""
        return self.probe_games * n_candidates, self.screen_games * min(self.top, n_candidates)


# --------------------------------------------------------------------- candidates
def _check_birds(birds: Iterable[int], n_birds: int) -> tuple[int, ...]:
    out = tuple(sorted(int(b) for b in birds))
    if len(set(out)) != len(out) or any(not 1 <= b <= n_birds for b in out):
        raise ValueError(f"birds must be distinct numbers in 1..{n_birds}, got {list(birds)}")
    return out


def canonical(birds: Iterable[int], n_birds: int) -> tuple[int, ...]:
    """The lower of ``birds`` and its mirror image ``{B + 1 - k}`` (sorted tuples).

    The mirror is a symmetry of the game only for an odd ``B`` (leader in the middle);
    for an even ``B`` the birds are returned sorted, unchanged.
    """
    own = _check_birds(birds, n_birds)
    if n_birds % 2 == 0:
        return own
    return min(own, tuple(sorted(n_birds + 1 - b for b in own)))


def extensions(bases: Sequence[Sequence[int]], n_birds: int) -> list[tuple[int, ...]]:
    """Every removal of one more bird than a base, up to the mirror, lexicographic.

    ``bases=[()]`` gives the single birds ``1 .. ceil(B / 2)`` (odd ``B``). A removal
    leaves at least two birds (``R <= B - 2``).
    """
    found = set()
    for base in bases:
        base = _check_birds(base, n_birds)
        if len(base) + 1 > n_birds - 2:
            raise ValueError(
                f"R must be at most B - 2 = {n_birds - 2} (two birds stay), got {len(base) + 1}"
            )
        for bird in range(1, n_birds + 1):
            if bird not in base:
                found.add(canonical((*base, bird), n_birds))
    return sorted(found)


def removal_experiment(
    n_birds: int,
    removed: Sequence[int],
    m: int,
    controller: str = "ampc",
    controller_options: Mapping[str, Any] | None = None,
    label: str = "",
) -> Experiment:
    """The RBG experiment that removes ``removed`` from a flock of ``n_birds`` (``m`` steps).

    With ``n_birds = 7`` (the paper's flock) the flock is stored as the default, so the
    key is that of the paper's row removing the same birds.
    """
    options = dict(_AMPC_DEFAULT if controller_options is None else controller_options)
    return Experiment(
        "remove_birds",
        {"removed": tuple(removed), "m": m},
        {"n_birds": n_birds},
        controller=controller,
        controller_options=options,
        label=label,
    )


# --------------------------------------------------------------------------- files
def default_search_path() -> Path:
    """The search file when none is given: ``$XDG_DATA_HOME/vformation/removal_search.json``
    (``~/.local/share/vformation/removal_search.json``), beside the user store's default."""
    data_home = os.environ.get("XDG_DATA_HOME")
    base = Path(data_home) if data_home else Path.home() / ".local" / "share"
    return base / "vformation" / "removal_search.json"


def screen_store_path(search_file: str | os.PathLike[str]) -> Path:
    """The SMC store of the screening games: the search file with the suffix ``.sqlite``."""
    return Path(search_file).with_suffix(".sqlite")


def _empty(settings: SearchSettings | None) -> dict[str, Any]:
    return {
        "format": SEARCH_FORMAT,
        "kind": "vformation removal search",
        "settings": None if settings is None else settings.to_dict(),
        "results": {},
    }


def load_search(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The search file at ``path`` (an empty search when there is none).

    Returns
    -------
    dict
        ``{"format", "kind", "settings", "version", "command", "results": {"B=7":
        {"R=1": {"removed", "m", "probe", "screen", ...}}}}``.

    Raises
    ------
    ValueError
        Not a search file, or a newer format.
    """
    path = Path(path)
    if not path.exists():
        return _empty(None)
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read the search file {str(path)!r}: {exc}") from None
    if not isinstance(doc, dict) or doc.get("kind") != "vformation removal search":
        raise ValueError(f"{str(path)!r} is not a removal search file")
    if doc.get("format") != SEARCH_FORMAT:
        raise ValueError(
            f"{str(path)!r} has search format {doc.get('format')!r}; this version reads "
            f"{SEARCH_FORMAT}"
        )
    return doc


def _write(path: Path, doc: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)


def searched_removal(doc: Mapping[str, Any], n_birds: int, n_remove: int) -> tuple[int, ...] | None:
    """The removal the search file ``doc`` found for ``(B, R)`` (``None``: not searched)."""
    entry = doc.get("results", {}).get(f"B={n_birds}", {}).get(f"R={n_remove}")
    return None if entry is None else tuple(entry["removed"])


# -------------------------------------------------------------------------- search
def _figures(store: Store, exp: Experiment, runs: int, seed: int, summary: Any) -> dict[str, Any]:
    """One candidate's screening figures from its stored games."""
    records = [r for r in store.runs(summary.config_id, seed) if r.game_index < runs]

    def mean(values: list[float | None]) -> float | None:
        kept = [v for v in values if v is not None and math.isfinite(v)]
        return math.fsum(kept) / len(kept) if kept else None

    return {
        "removed": list(exp.spec.removed),
        "runs": summary.runs,
        "wins": summary.wins,
        "success_rate": summary.success_rate,
        "mean_duration": summary.mean_duration,
        "mean_steps": mean([float(r.steps) for r in records]),
        "mean_J0": mean([r.extra.get("J0") for r in records]),
        "mean_J_min": mean([r.extra.get("J_min") for r in records]),
        "mean_wall_time": summary.mean_wall_time,
        "config_id": summary.config_id,
    }


def _probe_order(fig: Mapping[str, Any]) -> tuple:
    # Steps tell removals apart when every game is won (a harder repair takes longer),
    # the lowest J when every game is lost (all last m steps).
    j_min = fig["mean_J_min"] if fig["mean_J_min"] is not None else math.inf
    return (fig["success_rate"], -(fig["mean_steps"] or 0.0), -j_min, fig["removed"])


def _screen_order(fig: Mapping[str, Any]) -> tuple:
    duration = fig["mean_duration"] if fig["mean_duration"] is not None else math.inf
    return (fig["success_rate"], -duration, fig["removed"])


def _search_one(
    n_birds: int,
    n_remove: int,
    bases: list[tuple[int, ...]],
    settings: SearchSettings,
    store: Store,
    options: RunOptions,
) -> dict[str, Any]:
    start = time.perf_counter()
    m = ROW_STEPS[n_remove]
    seed = settings.master_seed
    candidates = extensions(bases, n_birds)

    def played(removed: tuple[int, ...], controller: str, opts: Mapping, games: int, stage: str):
        who = ("bird " if len(removed) == 1 else "birds ") + ", ".join(map(str, removed))
        label = f"search B={n_birds} R={n_remove} {stage}: {who}"
        exp = removal_experiment(n_birds, removed, m, controller, opts, label)
        summary = run_experiment(exp, games, seed, store, options=options)
        return _figures(store, exp, games, seed, summary)

    probe = [
        played(c, settings.probe_controller, settings.probe_options, settings.probe_games, "probe")
        for c in candidates
    ]
    probe.sort(key=_probe_order)
    screen = [
        played(
            tuple(fig["removed"]),
            settings.controller,
            settings.controller_options,
            settings.screen_games,
            "screen",
        )
        for fig in probe[: settings.top]
    ]
    screen.sort(key=_screen_order)
    return {
        "B": n_birds,
        "R": n_remove,
        "m": m,
        "removed": screen[0]["removed"],
        "bases": [list(b) for b in bases],
        "candidates": len(candidates),
        "probe": probe,
        "screen": screen,
        "elapsed_s": time.perf_counter() - start,
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def search_removals(
    grid: Iterable[tuple[int, int]],
    path: str | os.PathLike[str],
    settings: SearchSettings | None = None,
    *,
    options: RunOptions | None = None,
    store: Store | str | os.PathLike[str] | None = None,
    command: str = "",
    version: str = "",
) -> dict[str, Any]:
    """Run or resume the removal search for every ``(B, R)`` of ``grid``.

    A ``(B, R)`` already in the file is kept; searching ``R`` needs ``R - 1`` (the greedy
    extension), which is searched first when missing. The file is rewritten after each
    ``(B, R)``.

    Parameters
    ----------
    grid : iterable of (int, int)
        ``(B, R)`` pairs, ``B >= 3``, ``R`` a key of :data:`ROW_STEPS`, ``R <= B - 2``.
    path : path
        The search file (created with its folder if missing).
    settings : SearchSettings, optional
        Default ``SearchSettings()``; must equal the file's settings when it has results.
    options : RunOptions, optional
        How the screening games are played (workers, progress); ``sequential`` is
        ignored. Default: one process, no progress bar.
    store : Store or path, optional
        The screening games' store; default :func:`screen_store_path` of ``path``.
    command, version : str
        Recorded in the file.

    Returns
    -------
    dict
        The search file's content (:func:`load_search`).

    Raises
    ------
    ValueError
        A bad ``(B, R)``, or a file searched with other settings.
    """
    settings = SearchSettings() if settings is None else settings
    options = RunOptions(workers=1, progress=False) if options is None else options
    options = replace(options, sequential=None)
    pairs = sorted({(int(b), int(r)) for b, r in grid})
    for n_birds, n_remove in pairs:
        if n_remove not in ROW_STEPS:
            raise ValueError(f"R must be one of {sorted(ROW_STEPS)}, got {n_remove}")
        if not 3 <= n_birds or n_remove > n_birds - 2:
            raise ValueError(
                f"B must be >= 3 with R <= B - 2 (two birds stay), got B={n_birds}, R={n_remove}"
            )
    path = Path(path)
    doc = load_search(path)
    if doc["results"] and doc["settings"] != settings.to_dict():
        theirs = doc["settings"] or {}
        differ = sorted(k for k, v in settings.to_dict().items() if theirs.get(k) != v)
        raise ValueError(
            f"the search file {str(path)!r} was made with other settings ({', '.join(differ)}"
            f" differ: {', '.join(f'{k}={theirs.get(k)!r}' for k in differ)}); search with "
            "the same settings to resume it, or pass another --search-file"
        )
    doc["settings"] = settings.to_dict()
    doc["version"] = version
    doc["command"] = command
    results = doc["results"]
    store_at = screen_store_path(path) if store is None else store
    with opened(store_at) as db:
        doc["screen_store"] = str(db.path)
        for n_birds, top_r in pairs:
            for n_remove in range(1, top_r + 1):
                found = results.setdefault(f"B={n_birds}", {})
                if f"R={n_remove}" in found:
                    continue
                if n_remove == 1:
                    bases: list[tuple[int, ...]] = [()]
                else:
                    below = found[f"R={n_remove - 1}"]["screen"]
                    bases = [tuple(fig["removed"]) for fig in below[: settings.beam]]
                found[f"R={n_remove}"] = _search_one(
                    n_birds, n_remove, bases, settings, db, options
                )
                _write(path, doc)
    if not path.exists():
        _write(path, doc)
    return doc
