"""One SMC experiment: a game with its players, as one frozen, validated config.

:class:`Experiment` describes one row of an SMC table: the game and its parameters, the
flock constants that differ from the paper's, the controller and the attacker by name
with their options, and a label. :meth:`Experiment.to_config` is its canonical JSON
form, the key under which the SMC store keeps its games; :meth:`Experiment.from_config`
reads it back. A saved-model player's files are digested (:func:`model_digest`) so that
a retrained model is another key (:func:`check_model_digests`).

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
project's defaults (``preset="default"``, ``h_max=5`` for the AMPC players, and
``objective="energy"`` for the energy game's AMPC attacker); other
defaults of the players live in :mod:`agents`, so leaving such an option out and giving
its default value are two keys. A preset is stored by name: if a later version changes
what a preset searches, start a new store for it. The ``label`` is not
part of the key: the store keeps labels beside the configs, so a row can be renamed
without losing its games. A saved-model player (``"sb3:PATH"``, ``"nn:PATH"``,
``"distilled"``, ``"learned"``) also carries ``"model_sha256"``, the SHA-256 of its
files (:func:`model_digest`): a model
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
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from vformation import registry as _registry
from vformation.registry import (
    ATTACKERS,
    CONTROLLERS,
    NN_PREFIX,
    PLAYER_PREFIXES,
    SB3_PREFIX,
    make_player,
)
from vformation.smc.records import canonical_json
from vformation_env.config import FlockConfig
from vformation_env.games import GameSpec, make_game_spec
from vformation_env.players import Player

__all__ = [
    "MODEL_DIGEST_KEY",
    "PLAYER_DEFAULTS",
    "SCHEMA",
    "Experiment",
    "check_model_digests",
    "default_attacker",
    "model_digest",
]

#: Version of the config layout of :meth:`Experiment.to_config` (see the module docstring).
SCHEMA = 1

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
    prefixes = PLAYER_PREFIXES if role == "controller" else (SB3_PREFIX,)
    if not isinstance(name, str) or not (name in table or name.startswith(prefixes)):
        neural = " or 'nn:PATH' (a saved neural controller)" if role == "controller" else ""
        raise ValueError(
            f"{role} must be one of {sorted(table)}, 'sb3:PATH' (a saved "
            f"Stable-Baselines3 model){neural}, got {name!r}"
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


def _neural_model_files(name: str) -> list[Path] | None:
    """The files of a neural controller (``"nn:DIR"``, ``"distilled"``, or ``"sb3:DIR"``
    holding one), or ``None`` when ``name`` names none."""
    if name == "distilled":
        folder = _registry.DISTILLED_MODEL
    elif name.startswith(NN_PREFIX):
        folder = Path(name[len(NN_PREFIX) :])
    elif name.startswith(SB3_PREFIX):
        folder = Path(name[len(SB3_PREFIX) :])
        if (folder / "model.zip").exists() or not (folder / "model.json").is_file():
            return None
    else:
        return None
    files = [folder / "model.json", folder / "weights.pt"]
    return files if all(f.is_file() for f in files) else None


def model_digest(name: str) -> str | None:
    """SHA-256 of a saved model's files: ``model.zip`` and ``config.json`` of an
    ``"sb3:PATH"`` player and of ``"learned"``, ``model.json`` and ``weights.pt`` of a
    neural controller (``"nn:DIR"``, ``"distilled"``).

    ``None`` for other names and when the files are missing (building the player then
    reports what is missing).
    """
    if name == "learned":  # the committed SB3 attacker: digested as its sb3:PATH
        name = SB3_PREFIX + str(_registry.LEARNED_ATTACKER)
    files: list[Path] | None = _neural_model_files(name)
    if files is None:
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
    in the random displacement game and in the energy, heading and collision games
    (their planning attacker, ``"ampc"``, is chosen by name: ``docs/games.md``);
    ``"ampc"`` in the AMPC game.
    """
    if spec.removal_by_attacker:
        return "remove"
    defaults = {
        "random_displacement": "random",
        "ampc_attack": "ampc",
        "energy": "random",
        "heading": "random",
        "collision": "random",
    }
    return defaults.get(spec.name, "none")


def _auto_label(spec: GameSpec) -> str:
    if spec.name == "remove_birds":
        removed = spec.removed
        if removed is None:
            who = f"R={spec.removal_count} chosen"
        else:
            who = ("bird " if len(removed) == 1 else "birds ") + ", ".join(map(str, removed))
        return f"RBG {who} m={spec.m}"  # type: ignore[attr-defined]
    if spec.name in ("random_displacement", "ampc_attack"):
        short = "RDG" if spec.name == "random_displacement" else "AMPC"
        return f"{short} M={spec.displacement_bound:.2f} R={spec.displaced_per_step}"
    if spec.name == "energy":
        return (
            f"Energy M={spec.displacement_bound:.2f} R={spec.displaced_per_step} "
            f"K={spec.out_of_v_budget} E={spec.energy_budget:g}"
        )
    if spec.name == "heading":
        return (
            f"Heading M={spec.displacement_bound:.2f} R={spec.displaced_per_step} "
            f"theta={spec.heading_bound:g} w={spec.heading_penalty:g}"
        )
    if spec.name == "collision":
        if spec.attack_channel == "bird":
            return f"Collision bird {spec.adversary_index + 1} d={spec.danger_distance:g}"
        return (
            f"Collision spoof M={spec.displacement_bound:.2f} R={spec.displaced_per_step} "
            f"d={spec.danger_distance:g}"
        )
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
        (``"ampc"``), ``"energy"``, ``"heading"`` or ``"reach"``. Stored under its
        canonical name.
    params : dict, optional
        The game's parameters (``removed``, ``n_remove``, ``m`` for RBG; ``M``, ``R``,
        ``attack_steps``, ``recovery_steps`` for the displacement games, and
        ``max_out_of_v``, ``max_energy`` for the energy game, ``theta_max``,
        ``heading_weight`` for the heading game; ``start``).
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
            # the collision game's "ampc" is its own planner (agents.collision_attack),
            # which takes none of the AMPC attacker's options
            own = role == "attacker" and spec.outcome_rule == "collision"
            defaults = {} if own else dict(PLAYER_DEFAULTS.get((role, name), {}))
            if role == "attacker" and name == "ampc" and spec.outcome_rule == "budget":
                # the energy game's planner plans its own objective (docs/games.md): kept
                # in the key, so that games of the J-maximising attack stay apart
                defaults["objective"] = "energy"
            filled = {**defaults, **given}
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
