"""An environment's options on top of its game, and the split of its keyword arguments."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vformation_env.config import FlockConfig, check_real
from vformation_env.games import GameSpec, make_game_spec
from vformation_env.spaces import ACTION_MODES, OBS_MODES

__all__ = ["ENV_OPTIONS", "EnvOptions", "as_action", "build_game"]


@dataclass(frozen=True)
class EnvOptions:
    """Options of an environment on top of its game.

    Parameters
    ----------
    obs_mode : {"full", "relative"}
        ``"full"``: the players' observation dict; ``"relative"``: the flat learning
        view (see :mod:`vformation_env.spaces`).
    action_mode : {"normalized", "raw"}
        How the agents' actions are read (see :mod:`vformation_env.spaces`).
    outcome_bonus : float, default 1.0
        Reward added for the winner and subtracted for the loser at the end of a
        game, ``>= 0``.
    """

    obs_mode: str = "full"
    action_mode: str = "normalized"
    outcome_bonus: float = 1.0

    def __post_init__(self) -> None:
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        bonus = check_real("outcome_bonus", self.outcome_bonus, low=0.0)
        object.__setattr__(self, "outcome_bonus", bonus)


ENV_OPTIONS = tuple(f.name for f in fields(EnvOptions))
FLOCK_FIELDS = tuple(f.name for f in fields(FlockConfig))


def build_game(
    game: str | GameSpec = "reach",
    flock: FlockConfig | Mapping[str, Any] | None = None,
    **config: Any,
) -> tuple[GameSpec, EnvOptions]:
    """Split an environment's keyword arguments into its game and its options.

    Parameters
    ----------
    game : str or GameSpec
        A game name of :func:`~vformation_env.games.make_game_spec` (``"reach"``,
        ``"remove_birds"``, ``"random_displacement"``, ``"ampc_attack"`` and their
        aliases) or a ready spec (then no other game or flock parameter is allowed).
    flock : FlockConfig or dict, optional
        Model constants; the fields of :class:`~vformation_env.config.FlockConfig`
        (``n_birds``, ``phi``, ``rho``, ...) may also be passed directly.
    **config
        Game parameters (``m``, ``removed``, ``n_remove``, ``M``, ``R``,
        ``attack_steps``, ``recovery_steps``, ``start``), flock fields and the
        :class:`EnvOptions` (``obs_mode``, ``action_mode``, ``outcome_bonus``).

    Returns
    -------
    spec : GameSpec
    options : EnvOptions

    Raises
    ------
    ValueError
        An unknown or invalid parameter (the message names it).
    """
    options = {k: config.pop(k) for k in list(config) if k in ENV_OPTIONS}
    flock_kw = {k: config.pop(k) for k in list(config) if k in FLOCK_FIELDS}
    if isinstance(game, GameSpec):
        extra = sorted(config) + sorted(flock_kw) + (["flock"] if flock is not None else [])
        if extra:
            raise ValueError(
                f"game is a ready GameSpec; game/flock parameters {extra} are not allowed "
                "with it (put them in the spec)"
            )
        spec = game
    elif isinstance(game, str):
        if flock is None:
            flock_cfg = FlockConfig(**flock_kw)
        elif isinstance(flock, FlockConfig):
            flock_cfg = flock.replace(**flock_kw) if flock_kw else flock
        elif isinstance(flock, Mapping):
            unknown = set(flock) - set(FLOCK_FIELDS)
            if unknown:
                raise ValueError(
                    f"unknown flock field(s) {sorted(unknown)}; allowed: {list(FLOCK_FIELDS)}"
                )
            flock_cfg = FlockConfig(**{**flock, **flock_kw})
        else:
            raise ValueError(f"flock must be a FlockConfig or a dict, got {type(flock).__name__}")
        try:
            spec = make_game_spec(game, flock_cfg, **config)
        except ValueError as err:
            if "unknown parameter" not in str(err):
                raise
            raise ValueError(
                f"{err}; environment options: {list(ENV_OPTIONS)}; flock fields: "
                f"{list(FLOCK_FIELDS)}"
            ) from None
    else:
        raise ValueError(f"game must be a game name or a GameSpec, got {type(game).__name__}")
    return spec, EnvOptions(**options)


def as_action(name: str, value: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """``value`` as a C-contiguous float64 array of ``shape``.

    Raises
    ------
    ValueError
        Naming ``name`` when ``value`` is None, not real-valued (booleans, integers
        and floats are; strings, complex numbers and objects are not) or has another
        shape (NaN and infinite values are caught by the compiled step).
    """
    if type(value) is np.ndarray and value.shape == shape and value.dtype.kind == "f":
        return value.astype(np.float64)  # the common case: a fresh C-contiguous copy
    if value is None:
        raise ValueError(f"{name} is None; it must be a numeric array of shape {shape}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):  # e.g. a ragged list
        raw = None
    if raw is None or raw.dtype.kind not in "biuf":
        got = type(value).__name__ if raw is None else f"dtype {raw.dtype}"
        raise ValueError(f"{name} must be a real-valued numeric array of shape {shape}, got {got}")
    if raw.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {raw.shape}")
    return np.ascontiguousarray(raw, dtype=np.float64)
