"""SMC experiments: a game with its players as one config, the game function, the paper's tables.

This is the composition layer between the games (:mod:`vformation_env.games`), the
players (:mod:`vformation.registry`) and the game-agnostic SMC machinery
(:mod:`vformation.smc`):

* :class:`Experiment` — a frozen, validated description of one row of an SMC table:
  the game and its parameters, the flock constants that differ from the paper's, the
  controller and the attacker by name with their options, and a label.
  :meth:`Experiment.to_config` is its canonical JSON form, the key under which the
  SMC store keeps its games; :meth:`Experiment.from_config` reads it back.
* :func:`play_experiment` — the picklable game function ``(config, game_index,
  master_seed) -> RunRecord`` that :func:`~vformation.smc.run_smc` runs in its workers.
* :data:`TABLES` — the paper's Tables 1-3 (``SPEC.md`` section 8) as data: each row an
  :class:`Experiment` beside the paper's numbers.
* :func:`reproduce` — runs a table into one SQLite store and compares each row with the
  paper (:class:`RowResult`; the verdict rule is in its docstring).

The configuration (schema 1)
----------------------------
``Experiment.to_config()`` returns::

    {
      "schema": 1,
      "game": "remove_birds",             # canonical name (aliases are resolved)
      "params": {"m": 40, "n_remove": 1,  # every field of the game's spec except the
                 "removed": [4],          # flock, as the spec resolved it (defaults
                 "start": "ideal_v"},     # included, lists sorted)
      "flock": {},                        # FlockConfig fields that differ from the
                                          # paper's defaults only
      "controller": {"name": "ampc", "options": {"h_max": 5, "preset": "default"}},
      "attacker": {"name": "none", "options": {}}
    }

Two experiments that play the same games have the same config whatever aliases or
default values they were written with (``game="rbg", params={"removed": (4,)}`` and
``game="remove_birds", params={"removed": [4], "m": 40}`` are one key). Player options
are stored as given (sorted keys), after :data:`PLAYER_DEFAULTS` filled in the
project's defaults (``preset="default"``, ``h_max=5`` for the AMPC players); other
defaults of the players live in :mod:`agents`, so leaving such an option out and giving
its default value are two keys. A preset is stored by name: if a later version changes
what a preset searches, start a new store for it. The ``label`` is not
part of the key: the store keeps labels beside the configs, so a row can be renamed
without losing its games. A saved-model player (``"sb3:PATH"``) also carries
``"model_sha256"``, the SHA-256 of its ``model.zip`` and ``config.json``: a model
retrained at the same path is a new key, and extending the games of a config whose
model has changed since is refused.

``schema`` replaces a package version in the key, so that a new release of vformation
still finds the games an older one stored: the number changes only when the meaning of
a config changes (a field renamed, a default of the games changed); a newer
:meth:`Experiment.from_config` then upgrades older schemas, and refuses a schema newer
than its own.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
from collections import OrderedDict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from vformation.registry import ATTACKERS, CONTROLLERS, SB3_PREFIX, make_player
from vformation.smc import (
    SPRT,
    RunRecord,
    Store,
    Summary,
    game_seed_sequence,
    hoeffding_half_width,
    run_smc,
)
from vformation.smc.store import canonical_json
from vformation_env.config import FlockConfig
from vformation_env.games import GameSpec, make_game_spec
from vformation_env.match import GameRecord, play_match
from vformation_env.players import Player

__all__ = [
    "DEFAULT_DB",
    "PLAYER_DEFAULTS",
    "PAPER_DELTA",
    "PAPER_RUNS",
    "SCHEMA",
    "TABLES",
    "Experiment",
    "PaperRow",
    "PaperTable",
    "RowResult",
    "TableRow",
    "default_attacker",
    "play_experiment",
    "record_from_game",
    "reproduce",
    "run_experiment",
    "verdict",
]

#: Version of the config layout of :meth:`Experiment.to_config` (see the module docstring).
SCHEMA = 1

#: Where :func:`reproduce` and the CLI keep their games unless told otherwise.
DEFAULT_DB = os.path.join("results", "vformation.sqlite")

#: The paper's sample size per row ("2,000 runs per row").
PAPER_RUNS = 2000

#: The confidence parameter of the paper's additive ``(eps, delta)`` scheme.
PAPER_DELTA = 0.01

_FLOCK_DEFAULTS = FlockConfig()
_CONFIG_KEYS = {"schema", "game", "params", "flock", "controller", "attacker"}


# ------------------------------------------------------------------- normalisation
class _FrozenDict(dict):
    """A read-only dict (so that a frozen :class:`Experiment` stays frozen); picklable."""

    def _readonly(self, *args: Any, **kwargs: Any) -> None:
        raise TypeError("Experiment options are read-only; use dataclasses.replace()")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _readonly  # type: ignore[assignment]
    __ior__ = _readonly  # type: ignore[assignment]

    def __reduce__(self) -> tuple:
        return (_FrozenDict, (dict(self),))

    def __hash__(self) -> int:  # type: ignore[override]
        return hash(canonical_json(_thaw(self)))


def _freeze(name: str, value: Any) -> Any:
    """A JSON-compatible copy of ``value`` with lists as tuples and dicts read-only."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        x = float(value)
        if not math.isfinite(x):
            raise ValueError(f"{name} must be finite, got {value!r}")
        return x
    if isinstance(value, Mapping):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise ValueError(f"{name} keys must be strings, got {key!r}")
            out[key] = _freeze(f"{name}[{key!r}]", item)
        return _FrozenDict(out)
    if isinstance(value, list | tuple | np.ndarray):
        return tuple(_freeze(f"{name}[{i}]", item) for i, item in enumerate(value))
    raise ValueError(
        f"{name} must hold JSON values (numbers, strings, booleans, None, lists, dicts), "
        f"got {type(value).__name__}: {value!r}"
    )


def _thaw(value: Any) -> Any:
    """The plain-JSON form of a :func:`_freeze` result (tuples as lists, sorted keys)."""
    if isinstance(value, Mapping):
        return {key: _thaw(value[key]) for key in sorted(value)}
    if isinstance(value, tuple):
        return [_thaw(item) for item in value]
    return value


def _check_mapping(name: str, value: Any) -> Mapping[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a dict, got {type(value).__name__}")
    return value


def _check_player(role: str, name: Any) -> str:
    table = CONTROLLERS if role == "controller" else ATTACKERS
    if not isinstance(name, str) or not (name in table or name.startswith(SB3_PREFIX)):
        raise ValueError(
            f"{role} must be one of {sorted(table)} or 'sb3:PATH' (a saved "
            f"Stable-Baselines3 model), got {name!r}"
        )
    return name


#: Options an :class:`Experiment` fills in when a player of this name is given without
#: them, so that ``controller="ampc"`` and the tables' rows are one key.
PLAYER_DEFAULTS: dict[tuple[str, str], dict[str, Any]] = {
    ("controller", "ampc"): {"preset": "default", "h_max": 5},
    ("controller", "mpc"): {"preset": "default"},
    ("attacker", "ampc"): {"preset": "default", "h_max": 5},
}


#: Key of a player entry holding the SHA-256 of a saved model's files (``sb3:PATH``
#: players): a retrained model at the same path is another experiment in the store.
MODEL_DIGEST_KEY = "model_sha256"


def model_digest(name: str) -> str | None:
    """SHA-256 of the ``model.zip`` and ``config.json`` of an ``"sb3:PATH"`` player.

    ``None`` for other names and when the files are missing (building the player then
    reports what is missing).
    """
    if not name.startswith(SB3_PREFIX):
        return None
    from agents.sb3 import resolve_model_path

    try:
        files = resolve_model_path(name[len(SB3_PREFIX) :])
    except ValueError:
        return None
    stats = tuple((str(f.resolve()), f.stat().st_mtime_ns, f.stat().st_size) for f in files)
    return _digest_files(stats)


@functools.lru_cache(maxsize=64)
def _digest_files(stats: tuple[tuple[str, int, int], ...]) -> str:
    h = hashlib.sha256()
    for path, _, _ in stats:
        h.update(Path(path).read_bytes())
    return h.hexdigest()


def _player_entry(name: str | None, options: Mapping[str, Any]) -> dict[str, Any]:
    entry: dict[str, Any] = {"name": name, "options": _thaw(options)}
    digest = model_digest(name) if name is not None else None
    if digest is not None:
        entry[MODEL_DIGEST_KEY] = digest
    return entry


def check_model_digests(config: Mapping[str, Any]) -> None:
    """Refuse to play a config whose saved model changed since the config was made.

    Raises
    ------
    ValueError
        Naming the player and the path.
    """
    for role in ("controller", "attacker"):
        entry = config.get(role) or {}
        want = entry.get(MODEL_DIGEST_KEY)
        if want is not None and model_digest(entry["name"]) != want:
            raise ValueError(
                f"the {role} model {entry['name']!r} is not the one this experiment was "
                "made with (its files changed): its stored games cannot be extended"
            )


def default_attacker(spec: GameSpec) -> str:
    """The attacker that plays ``spec`` when an :class:`Experiment` names none.

    ``"none"`` in a removal game whose birds are named (the removal is part of the game)
    and in ``reach``; ``"remove"`` in a removal game without named birds; ``"random"``
    in the random displacement game; ``"ampc"`` in the AMPC game.
    """
    if spec.name == "remove_birds":
        return "none" if getattr(spec, "removed", None) is not None else "remove"
    return {"random_displacement": "random", "ampc_attack": "ampc"}.get(spec.name, "none")


def _auto_label(spec: GameSpec) -> str:
    if spec.name == "remove_birds":
        removed = getattr(spec, "removed", None)
        if removed is None:
            who = f"R={spec.n_remove} chosen"  # type: ignore[attr-defined]
        else:
            who = ("bird " if len(removed) == 1 else "birds ") + ", ".join(map(str, removed))
        return f"RBG {who} m={spec.m}"  # type: ignore[attr-defined]
    if spec.name in ("random_displacement", "ampc_attack"):
        short = "RDG" if spec.name == "random_displacement" else "AMPC"
        return f"{short} M={spec.displacement_bound:.2f} R={spec.displaced_per_step}"
    return f"{spec.name} m={spec.max_steps}"


# ---------------------------------------------------------------------- Experiment
@dataclass(frozen=True)
class Experiment:
    """One SMC experiment: a game, its players and their options.

    Parameters
    ----------
    game : str, default "remove_birds"
        A game of :func:`vformation_env.games.make_game_spec`: ``"remove_birds"``
        (``"rbg"``), ``"random_displacement"`` (``"rdg"``), ``"ampc_attack"``
        (``"ampc"``) or ``"reach"``. Stored under its canonical name.
    params : dict, optional
        The game's parameters (``removed``, ``n_remove``, ``m`` for RBG; ``M``, ``R``,
        ``attack_steps``, ``recovery_steps`` for the displacement games; ``start``).
        Stored as the game resolved them: every field, defaults included.
    flock : dict, optional
        :class:`~vformation_env.config.FlockConfig` fields (``n_birds``, ``phi``,
        ``rho``, ...). Stored are only those that differ from the paper's defaults.
    controller : str, default "ampc"
        A name of :data:`vformation.registry.CONTROLLERS` or ``"sb3:PATH"``.
    controller_options : dict, optional
        Keyword arguments of the controller (e.g. ``preset="paper"``, ``h_max=5``,
        ``m=40``); JSON values only. :data:`PLAYER_DEFAULTS` fills in missing ones.
    attacker : str, optional
        A name of :data:`vformation.registry.ATTACKERS` or ``"sb3:PATH"``; when omitted,
        :func:`default_attacker` of the game.
    attacker_options : dict, optional
        Keyword arguments of the attacker.
    label : str, optional
        A human-readable name (default: made from the game, e.g. ``"RBG bird 4 m=40"``);
        not part of :meth:`to_config`.

    Raises
    ------
    ValueError
        An unknown game, parameter or player name, or an invalid value (the message
        names it). Player options are checked when the players are built
        (:meth:`build`).

    Examples
    --------
    >>> exp = Experiment("rbg", {"removed": [4], "m": 40}, controller="zero")
    >>> exp.to_config()["params"]
    {'m': 40, 'n_remove': 1, 'removed': [4], 'start': 'ideal_v'}
    >>> Experiment.from_config(exp.to_config()) == exp
    True
    """

    game: str = "remove_birds"
    params: Mapping[str, Any] = field(default_factory=dict)
    flock: Mapping[str, Any] = field(default_factory=dict)
    controller: str = "ampc"
    controller_options: Mapping[str, Any] = field(default_factory=dict)
    attacker: str | None = None
    attacker_options: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.game, str):
            raise ValueError(f"game must be a str, got {type(self.game).__name__}")
        flock_in = _freeze("flock", _check_mapping("flock", self.flock))
        unknown = set(flock_in) - {f.name for f in fields(FlockConfig)}
        if unknown:
            raise ValueError(
                f"unknown flock field(s) {sorted(unknown)}; allowed: "
                f"{sorted(f.name for f in fields(FlockConfig))}"
            )
        flock_cfg = FlockConfig(**flock_in)
        params_in = _freeze("params", _check_mapping("params", self.params))
        spec = make_game_spec(self.game, flock_cfg, **dict(params_in))
        resolved = {f.name: getattr(spec, f.name) for f in fields(spec) if f.name != "flock"}
        flock_diff = {
            f.name: getattr(flock_cfg, f.name)
            for f in fields(FlockConfig)
            if getattr(flock_cfg, f.name) != getattr(_FLOCK_DEFAULTS, f.name)
        }
        set_(self, "game", spec.name)
        set_(self, "params", _freeze("params", resolved))
        set_(self, "flock", _freeze("flock", flock_diff))
        attacker = default_attacker(spec) if self.attacker is None else self.attacker
        for role, name, options in (
            ("controller", self.controller, self.controller_options),
            ("attacker", attacker, self.attacker_options),
        ):
            set_(self, role, _check_player(role, name))
            given = dict(_check_mapping(f"{role}_options", options))
            filled = {**PLAYER_DEFAULTS.get((role, name), {}), **given}
            set_(self, f"{role}_options", _freeze(f"{role}_options", filled))
        if not isinstance(self.label, str):
            raise ValueError(f"label must be a str, got {type(self.label).__name__}")
        if not self.label:
            set_(self, "label", _auto_label(spec))
        set_(self, "_spec", spec)

    # ------------------------------------------------------------------ config
    def to_config(self) -> dict[str, Any]:
        """The canonical JSON-able config: the SMC store's key (layout in the module
        docstring)."""
        return {
            "schema": SCHEMA,
            "game": self.game,
            "params": _thaw(self.params),
            "flock": _thaw(self.flock),
            "controller": _player_entry(self.controller, self.controller_options),
            "attacker": _player_entry(self.attacker, self.attacker_options),
        }

    @property
    def key(self) -> str:
        """``canonical_json(self.to_config())``: the string the store hashes."""
        return canonical_json(self.to_config())

    def __hash__(self) -> int:
        return hash((self.key, self.label))

    @classmethod
    def from_config(cls, config: Mapping[str, Any], label: str = "") -> Experiment:
        """Read a config of :meth:`to_config` (this schema or an older one).

        Parameters
        ----------
        config : dict
            ``{"schema", "game", "params", "flock", "controller", "attacker"}``.
        label : str, optional
            The experiment's label (not part of the config).

        Raises
        ------
        ValueError
            A missing or unknown key, a schema newer than :data:`SCHEMA`, or an invalid
            value.
        """
        if not isinstance(config, Mapping):
            raise ValueError(f"config must be a dict, got {type(config).__name__}")
        schema = config.get("schema")
        if isinstance(schema, bool) or not isinstance(schema, int) or schema < 1:
            raise ValueError(f"config['schema'] must be an integer >= 1, got {schema!r}")
        if schema > SCHEMA:
            raise ValueError(
                f"config has schema {schema}, newer than this vformation reads ({SCHEMA}): "
                "upgrade vformation to read it"
            )
        missing = {"game", "controller"} - set(config)
        unknown = set(config) - _CONFIG_KEYS
        if missing or unknown:
            raise ValueError(
                f"config must have the keys {sorted(_CONFIG_KEYS)}; missing {sorted(missing)}, "
                f"unknown {sorted(unknown)}"
            )

        def player(role: str) -> tuple[str | None, Mapping[str, Any]]:
            entry = config.get(role)
            if entry is None and role == "attacker":
                return None, {}
            if not isinstance(entry, Mapping) or "name" not in entry:
                raise ValueError(
                    f"config[{role!r}] must be {{'name': ..., 'options': {{...}}}}, got {entry!r}"
                )
            extra = set(entry) - {"name", "options", MODEL_DIGEST_KEY}
            if extra:
                raise ValueError(f"config[{role!r}] has unknown key(s) {sorted(extra)}")
            return entry["name"], _check_mapping(
                f"config[{role!r}]['options']", entry.get("options")
            )

        controller, controller_options = player("controller")
        attacker, attacker_options = player("attacker")
        return cls(
            game=config["game"],
            params=_check_mapping("config['params']", config.get("params")),
            flock=_check_mapping("config['flock']", config.get("flock")),
            controller=controller,  # type: ignore[arg-type]
            controller_options=controller_options,
            attacker=attacker,
            attacker_options=attacker_options,
            label=label,
        )

    # ---------------------------------------------------------------- building
    @property
    def spec(self) -> GameSpec:
        """The game (a validated :class:`~vformation_env.games.GameSpec`)."""
        return self._spec  # type: ignore[attr-defined]

    def build(self) -> tuple[GameSpec, Player, Player]:
        """The game and freshly built players ``(spec, controller, attacker)``.

        Raises
        ------
        ValueError
            An option a player does not accept or an invalid value (from the player).
        """
        spec = self.spec
        controller = _make("controller", self.controller, spec, self.controller_options)
        attacker = _make("attacker", self.attacker, spec, self.attacker_options)  # type: ignore[arg-type]
        return spec, controller, attacker

    def with_controller(self, name: str | None = None, **options: Any) -> Experiment:
        """A copy with another controller and/or some controller options changed.

        A new ``name`` (different from the current one) starts from no options; with the
        same name the given options update the current ones. An option set to ``None``
        is removed (back to its :data:`PLAYER_DEFAULTS` value, if it has one).
        """
        base = {} if name is not None and name != self.controller else dict(self.controller_options)
        base.update(options)
        base = {k: v for k, v in base.items() if v is not None}
        return replace(self, controller=name or self.controller, controller_options=base)


def _make(role: str, name: str, spec: GameSpec, options: Mapping[str, Any]) -> Player:
    kwargs = {key: _thaw(value) for key, value in options.items()}
    try:
        return make_player(role, name, spec, **kwargs)
    except TypeError as exc:
        # an unexpected keyword: a user error, reported like any bad option
        raise ValueError(f"{role} {name!r} does not accept the options {kwargs}: {exc}") from None


# ------------------------------------------------------------------ the game function
_CACHE_SIZE = 8
_PLAYERS: OrderedDict[str, tuple[GameSpec, Player, Player]] = OrderedDict()


def _players(config: Mapping[str, Any]) -> tuple[GameSpec, Player, Player]:
    """The players of ``config``, built once per process (construction may compile)."""
    key = canonical_json(dict(config))
    entry = _PLAYERS.get(key)
    if entry is None:
        check_model_digests(config)
        entry = Experiment.from_config(config).build()
        _PLAYERS[key] = entry
        while len(_PLAYERS) > _CACHE_SIZE:
            _PLAYERS.popitem(last=False)
    else:
        _PLAYERS.move_to_end(key)
    return entry


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def record_from_game(game: GameRecord, game_index: int, master_seed: int) -> RunRecord:
    """The :class:`~vformation.smc.RunRecord` of a played game.

    ``duration`` is the convergence step counted from the start of the counted window
    (``None`` when lost); ``extra`` holds ``removed`` (the removed birds, numbered
    ``1..B`` as in the paper), ``horizons`` (the controller's horizon at each applied
    step), ``J0`` (``J`` at ``t = 0``, after a removal), ``J_min`` (the lowest ``J`` of
    the game) and ``n_J`` (the length of the ``J`` trajectory, ``steps + 1``).
    Everything in it is a function of the seed (no timings), so a replayed game gives an
    equal record.
    """
    j = [float(x) for x in game.J]
    return RunRecord(
        game_index=game_index,
        master_seed=master_seed,
        won=bool(game.won),
        duration=None if not game.won else float(game.convergence_step),  # type: ignore[arg-type]
        mean_horizon=game.mean_horizon,
        steps=game.steps,
        collisions=game.collisions,
        final_J=float(game.final_J),
        wall_time=game.wall_time,
        extra={
            "removed": [int(b) + 1 for b in game.removed],
            "horizons": [int(h) for h in game.horizons],
            "J0": _finite_or_none(j[0]) if j else None,
            "J_min": _finite_or_none(min(j)) if j else None,
            "n_J": len(j),
        },
    )


def play_experiment(config: dict[str, Any], game_index: int, master_seed: int) -> RunRecord:
    """Play game ``game_index`` of the experiment ``config`` (the SMC game function).

    Picklable (module level), so :func:`~vformation.smc.run_smc` can run it in worker
    processes or on Ray. The players are built once per process and config; every game
    reseeds them, so a game's outcome depends only on ``(config, master_seed,
    game_index)``.

    Parameters
    ----------
    config : dict
        :meth:`Experiment.to_config` of the experiment.
    game_index : int
        ``>= 0``; the game's place in the sample.
    master_seed : int
        ``>= 0``; the game's randomness is
        ``game_seed_sequence(master_seed, game_index)``, split by
        :func:`~vformation_env.match.play_match` into start state, controller and
        attacker streams.

    Returns
    -------
    RunRecord
        See :func:`record_from_game`.
    """
    spec, controller, attacker = _players(config)
    game = play_match(spec, controller, attacker, game_seed_sequence(master_seed, game_index))
    return record_from_game(game, game_index, master_seed)


def run_experiment(
    experiment: Experiment,
    n_runs: int,
    master_seed: int,
    store: Store | str | os.PathLike[str],
    **kwargs: Any,
) -> Summary:
    """:func:`~vformation.smc.run_smc` of :func:`play_experiment` on ``experiment``.

    The config is :meth:`Experiment.to_config` and the label the experiment's; other
    keyword arguments (``workers``, ``executor``, ``ray_address``, ``progress``,
    ``sequential``, ``delta``, ``alpha``) are passed on.
    """
    if not isinstance(experiment, Experiment):
        raise ValueError(f"experiment must be an Experiment, got {type(experiment).__name__}")
    kwargs.setdefault("label", experiment.label)
    return run_smc(play_experiment, experiment.to_config(), n_runs, master_seed, store, **kwargs)


# --------------------------------------------------------------------- paper tables
@dataclass(frozen=True)
class PaperRow:
    """The paper's numbers for one row.

    Parameters
    ----------
    success_percent : float
        Success rate in percent, as printed in the paper.
    duration : float or None
        Average convergence duration (steps) over the won runs.
    horizon : float or None
        Average horizon over the won runs.
    """

    success_percent: float
    duration: float | None = None
    horizon: float | None = None

    @property
    def success(self) -> float:
        """The success rate as a fraction in ``[0, 1]``."""
        return round(self.success_percent / 100.0, 12)  # 0.999, not 0.9990000000000001

    def to_dict(self) -> dict[str, Any]:
        """``{"success" (fraction), "success_percent", "duration", "horizon"}``."""
        return {
            "success": self.success,
            "success_percent": self.success_percent,
            "duration": self.duration,
            "horizon": self.horizon,
        }


@dataclass(frozen=True)
class TableRow:
    """One row of a paper table: what to run and what the paper measured."""

    experiment: Experiment
    paper: PaperRow

    @property
    def label(self) -> str:
        return self.experiment.label


@dataclass(frozen=True)
class PaperTable:
    """A table of the paper.

    Attributes
    ----------
    name : str
        ``"table1"``, ...
    title : str
    rows : tuple of TableRow
    paper_runs : int
        Runs per row in the paper.
    """

    name: str
    title: str
    rows: tuple[TableRow, ...]
    paper_runs: int = PAPER_RUNS

    def row(self, label: str) -> TableRow:
        """The row called ``label``."""
        for row in self.rows:
            if row.label == label:
                return row
        raise ValueError(
            f"{self.name} has no row {label!r}; its rows are {[r.label for r in self.rows]}"
        )


_AMPC_DEFAULT = {"preset": "default", "h_max": 5}


def _rbg(removed: tuple[int, ...], m: int, h_max: int = 5) -> Experiment:
    who = ("bird " if len(removed) == 1 else "birds ") + ", ".join(map(str, removed))
    return Experiment(
        "remove_birds",
        {"removed": removed, "m": m},
        controller="ampc",
        controller_options={**_AMPC_DEFAULT, "h_max": h_max},
        label=who,
    )


def _displacement(game: str, M: float, h_max: int = 5) -> Experiment:
    short = "RDG" if game == "random_displacement" else "AMPC"
    attacker_options = {"preset": "default", "h_max": 5} if short == "AMPC" else {}
    return Experiment(
        game,
        {"M": M, "R": 1, "attack_steps": 20, "recovery_steps": 20},
        controller="ampc",
        controller_options={**_AMPC_DEFAULT, "h_max": h_max},
        attacker_options=attacker_options,
        label=f"{short} M={M:.2f}",
    )


#: The paper's Tables 1-3 (SPEC section 8) and its "more resources" runs.
#: Every row plays the AMPC controller with the ``"default"`` search preset and
#: ``h_max = 5`` from a random ideal V; the displacement games displace ``R = 1`` bird per
#: step (SPEC section 6) and give the controller ``m = 40`` steps (20 attacked + 20).
TABLES: dict[str, PaperTable] = {
    "table1": PaperTable(
        "table1",
        "Table 1: RBG, one bird removed (R = 1), h_max = 5, m = 40",
        (
            TableRow(_rbg((4,), 40), PaperRow(99.9, 12.75, 3.64)),
            TableRow(_rbg((3,), 40), PaperRow(99.8, 18.98, 4.25)),
            TableRow(_rbg((2,), 40), PaperRow(100.0, 10.82, 3.45)),
        ),
    ),
    "table2": PaperTable(
        "table2",
        "Table 2: RBG, two birds removed (R = 2), h_max = 5, m = 30",
        (
            TableRow(_rbg((2, 3), 30), PaperRow(0.8, 25.18, 4.30)),
            TableRow(_rbg((2, 4), 30), PaperRow(83.1, 11.11, 2.94)),
            TableRow(_rbg((2, 5), 30), PaperRow(80.3, 9.59, 2.83)),
            TableRow(_rbg((2, 6), 30), PaperRow(98.6, 7.02, 2.27)),
            TableRow(_rbg((3, 4), 30), PaperRow(2.0, 22.86, 4.30)),
            TableRow(_rbg((3, 5), 30), PaperRow(92.8, 11.8, 3.43)),
        ),
    ),
    "table3": PaperTable(
        "table3",
        "Table 3: displacement games (RDG, AMPC attacker), R = 1, h_max = 5, m = 40, "
        "attack for 20 steps",
        (
            TableRow(_displacement("random_displacement", 0.50), PaperRow(99.9, 3.33, 1.07)),
            TableRow(_displacement("random_displacement", 0.75), PaperRow(97.9, 3.61, 1.11)),
            TableRow(_displacement("random_displacement", 1.00), PaperRow(92.3, 4.14, 1.18)),
            TableRow(_displacement("ampc_attack", 0.50), PaperRow(97.5, 4.29, 1.09)),
            TableRow(_displacement("ampc_attack", 0.75), PaperRow(63.4, 5.17, 1.23)),
            TableRow(_displacement("ampc_attack", 1.00), PaperRow(20.0, 7.30, 1.47)),
        ),
    ),
    "resources": PaperTable(
        "resources",
        "More resources: h_max = 10, m = 40 (the paper's text, 500 runs each)",
        (
            TableRow(
                replace(_rbg((3, 4), 40, h_max=10), label="birds 3, 4 h_max=10"),
                PaperRow(9.0),
            ),
            TableRow(
                replace(_displacement("ampc_attack", 1.00, h_max=10), label="AMPC M=1.00 h_max=10"),
                PaperRow(30.8),
            ),
        ),
        paper_runs=500,
    ),
}


# ----------------------------------------------------------------------- verdicts
AGREE = "agree"
COMPATIBLE = "compatible"
DIFFER = "differ"


def verdict(
    wins: int,
    runs: int,
    ci: tuple[float, float],
    paper_success: float,
    paper_runs: int = PAPER_RUNS,
    delta: float = PAPER_DELTA,
) -> tuple[str, bool, bool, tuple[float, float]]:
    """Compare a measured success rate with the paper's.

    Two checks:

    * **A** — the paper's rate lies inside our Clopper-Pearson interval ``ci``;
    * **B** — our rate ``wins / runs`` lies inside the paper's own Hoeffding interval,
      ``paper_success +- sqrt(ln(2 / delta) / (2 paper_runs))`` clipped to ``[0, 1]``
      (``+-0.0364`` for 2,000 runs at ``delta = 0.01``: the accuracy the paper's sample
      guarantees).

    The verdict is ``"agree"`` when both hold, ``"compatible"`` when one holds (with few
    runs of ours, A holds and B often fails; with many, B can hold while our narrow
    interval excludes the paper's point estimate), and ``"differ"`` when neither holds.

    Returns
    -------
    verdict : {"agree", "compatible", "differ"}
    paper_in_ci : bool
        Check A.
    ours_in_paper_interval : bool
        Check B.
    paper_interval : (float, float)
        The paper's Hoeffding interval.
    """
    half = hoeffding_half_width(paper_runs, delta)
    lo, hi = max(0.0, paper_success - half), min(1.0, paper_success + half)
    rate = wins / runs
    a = ci[0] <= paper_success <= ci[1]
    b = lo <= rate <= hi
    return (AGREE if a and b else COMPATIBLE if a or b else DIFFER), a, b, (lo, hi)


@dataclass(frozen=True)
class RowResult:
    """One reproduced row: our summary beside the paper's numbers, and the verdict.

    Attributes
    ----------
    table : str
    row : TableRow
    summary : Summary
        Our runs (Clopper-Pearson at ``summary.alpha``, Hoeffding at ``summary.delta``).
    verdict : {"agree", "compatible", "differ"}
        See :func:`verdict`.
    paper_in_ci, ours_in_paper_interval : bool
        The two checks of :func:`verdict`.
    paper_interval : (float, float)
        The paper's Hoeffding interval.
    """

    table: str
    row: TableRow
    summary: Summary
    verdict: str
    paper_in_ci: bool
    ours_in_paper_interval: bool
    paper_interval: tuple[float, float]

    @property
    def label(self) -> str:
        return self.row.label

    def to_dict(self) -> dict[str, Any]:
        """The row of ``vformation reproduce --json`` (fractions, not percent)."""
        s = self.summary
        return {
            "label": self.label,
            "runs": s.runs,
            "wins": s.wins,
            "success_rate": s.success_rate,
            "ci_low": s.clopper_pearson[0],
            "ci_high": s.clopper_pearson[1],
            "hoeffding_half_width": s.hoeffding_half_width,
            "mean_duration": s.mean_duration,
            "mean_horizon": s.mean_horizon,
            "collisions": s.collisions,
            "mean_wall_time": s.mean_wall_time,
            "paper": self.row.paper.to_dict(),
            "paper_success": self.row.paper.success,
            "paper_interval": list(self.paper_interval),
            "paper_in_ci": self.paper_in_ci,
            "ours_in_paper_interval": self.ours_in_paper_interval,
            "verdict": self.verdict,
            "config_id": s.config_id,
            "experiment": self.row.experiment.to_config(),
        }


def _table(table: str | PaperTable) -> PaperTable:
    if isinstance(table, PaperTable):
        return table
    if table not in TABLES:
        raise ValueError(f"table must be one of {sorted(TABLES)}, got {table!r}")
    return TABLES[table]


def reproduce(
    table: str | PaperTable,
    runs: int = PAPER_RUNS,
    master_seed: int = 0,
    db: Store | str | os.PathLike[str] = DEFAULT_DB,
    workers: int | None = None,
    executor: str = "local",
    *,
    ray_address: str | None = None,
    progress: bool = True,
    rows: Iterable[str] | None = None,
    controller: str | None = None,
    controller_options: Mapping[str, Any] | None = None,
    sequential: SPRT | None = None,
    delta: float = PAPER_DELTA,
    alpha: float = 0.05,
) -> list[RowResult]:
    """Run every row of a paper table into one store and compare it with the paper.

    Parameters
    ----------
    table : {"table1", "table2", "table3", "resources"} or PaperTable
    runs : int, default 2000
        Games per row (the paper's 2,000).
    master_seed : int, default 0
        The same for every row: game ``i`` of each row starts from the same ideal V.
        A store keeps one master seed per row; resume with the seed it was started with.
    db : Store or path, default ``results/vformation.sqlite``
        Games already stored are not played again (a stopped run resumes); missing
        parent folders are created.
    workers : int or None, default None
        Games in parallel (``None``: every core / every CPU of the Ray cluster).
    executor : {"local", "ray"}, default "local"
    ray_address : str, optional
    progress : bool, default True
        A progress bar per row on stderr.
    rows : iterable of str, optional
        Only these rows (labels); default all.
    controller : str, optional
        Play every row with this controller instead (e.g. ``"zero"`` for a smoke test);
        see :meth:`Experiment.with_controller`.
    controller_options : dict, optional
        Options merged into (or, with another ``controller``, replacing) each row's
        controller options, e.g. ``{"preset": "paper"}``.
    sequential : SPRT, optional
        Stop each row once this test decides.
    delta : float, default 0.01
        Confidence parameter of the Hoeffding half-widths (ours and the paper's).
    alpha : float, default 0.05
        One minus the confidence level of our Clopper-Pearson intervals.

    Returns
    -------
    list of RowResult
        In the table's order.
    """
    tab = _table(table)
    chosen = list(tab.rows)
    if rows is not None:
        chosen = [tab.row(label) for label in rows]
    if controller is not None or controller_options:
        chosen = [
            TableRow(
                r.experiment.with_controller(controller, **dict(controller_options or {})), r.paper
            )
            for r in chosen
        ]
    for r in chosen:  # bad player options fail here, before any game is played
        r.experiment.build()
    if isinstance(db, Store):
        return _reproduce_rows(tab, chosen, runs, master_seed, db, workers, executor,
                               ray_address, progress, sequential, delta, alpha)  # fmt: skip
    Path(db).parent.mkdir(parents=True, exist_ok=True)
    with Store(db) as store:
        return _reproduce_rows(tab, chosen, runs, master_seed, store, workers, executor,
                               ray_address, progress, sequential, delta, alpha)  # fmt: skip


def _reproduce_rows(
    tab: PaperTable,
    chosen: list[TableRow],
    runs: int,
    master_seed: int,
    store: Store,
    workers: int | None,
    executor: str,
    ray_address: str | None,
    progress: bool,
    sequential: SPRT | None,
    delta: float,
    alpha: float,
) -> list[RowResult]:
    results = []
    for r in chosen:
        summary = run_experiment(
            r.experiment, runs, master_seed, store,
            workers=workers, executor=executor, ray_address=ray_address,
            progress=progress, sequential=sequential, delta=delta, alpha=alpha,
        )  # fmt: skip
        word, a, b, interval = verdict(
            summary.wins, summary.runs, summary.clopper_pearson, r.paper.success,
            tab.paper_runs, delta,
        )  # fmt: skip
        results.append(RowResult(tab.name, r, summary, word, a, b, interval))
    return results
