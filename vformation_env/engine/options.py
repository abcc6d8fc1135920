"""An environment's options on top of its game, and the split of its keyword arguments.

The default options are the learning defaults: a flat float32 observation
(``obs_mode="relative"``), float32 actions in ``[-1, 1]`` (``action_mode="normalized"``)
and a reward whose episode returns are of order one (``reward="log_j"``).

Rewards (``reward``; the controller's, the attacker receives the negative):

* ``"log_j"`` (default): ``c * (log(J_t + eps) - log(J_{t+1} + eps))`` per step with
  :data:`LOG_J_EPS` ``eps = 1e-4`` and :data:`LOG_J_SCALE` ``c = 1 / log(1 / eps)``
  (natural logarithms): a potential-based shaping (its sum over a game telescopes to
  ``c * (log(J_0 + eps) - log(J_end + eps))``, so it keeps the optimal policies of the
  undiscounted game), in which each factor of 10 of ``J`` is worth
  ``log(10) / log(1e4) = 0.25`` and the four decades from ``J = 1`` down to
  ``J = eps`` are worth 1. The raw decrease of ``J`` gives the last factor of 10 that
  wins a game (``J`` from ``1e-2`` to ``phi = 1e-3``) ``1e-2`` against ``1e2`` for
  keeping a flock out of chaos; here both factors of 10 weigh the same.
* ``"j"``: the raw decrease ``J_t - J_{t+1}`` (the fitness is of order ``1e2`` for a
  scattered flock, so random returns are of order ``1e2``).

Either way ``+outcome_bonus`` is added at the controller's win and ``-outcome_bonus``
when its budget is spent or a bird stops dead (``J`` undefined: that step's reward is
``-outcome_bonus`` alone). The removal step of a remove-birds game whose attacker
chooses the birds is rewarded by the same rule, with ``J`` before and after the
removal.

Measured returns of a random policy (``env.action_space.sample()``, action seed 0),
20 episodes per id (seeds 0-19), default parameters and observation, mean and
[range]; the same episodes in both columns (``vformation/AttackAMPC-v0``: the
attacker's return against ``fast=True``, which won 18 of the 20 games; the other
ids' random controllers won none):

====================================  ==========================  =====================
id                                    ``reward="j"``              ``"log_j"`` (default)
====================================  ==========================  =====================
``vformation/Reach-v0``               -66.95 [-225.76, 121.92]    -1.02 [-1.08, -0.96]
``vformation/RemoveBirds-v0``         -195.33 [-230.48, -117.20]  -1.57 [-1.59, -1.52]
``vformation/RandomDisplacement-v0``  -376.09 [-443.09, -303.78]  -2.64 [-2.66, -2.62]
``vformation/AMPCAttack-v0``          -375.93 [-436.18, -303.78]  -2.64 [-2.66, -2.62]
``vformation/AttackAMPC-v0``          -0.70 [-1.00, 2.00]         -0.47 [-0.78, 2.00]
====================================  ==========================  =====================

A random controller scatters the flock from ``J ~ 0`` (an ideal V) or ``J ~ 3e2``
(Reach's random flock) to ``J ~ 4e2``: ``-c * log((4e2 + eps) / (J_0 + eps))`` plus the
lost bonus. The AMPC controller in ``vformation/RemoveBirds-v0`` (bird 2; 5 games,
seeds 0-4, won in 4 to 10 steps from ``J_0 ~ 1``) earns 1.77 [1.74, 1.79] with
``"log_j"`` and 2.00 with ``"j"``: with the default reward a win is worth about
``+1.8``, a random controller's loss ``-1.0`` to ``-2.7``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vformation_env.config import FlockConfig, check_real
from vformation_env.engine.reward import LOG_J_EPS, LOG_J_SCALE, REWARD_MODES, j_reward
from vformation_env.games import GameSpec, make_game_spec
from vformation_env.spaces import ACTION_MODES, OBS_MODES

__all__ = [
    "ENV_OPTIONS",
    "LOG_J_EPS",
    "LOG_J_SCALE",
    "REWARD_MODES",
    "EnvOptions",
    "as_action",
    "build_game",
    "j_reward",
]


@dataclass(frozen=True)
class EnvOptions:
    """Options of an environment on top of its game; the defaults are the learning
    defaults.

    Parameters
    ----------
    obs_mode : {"relative", "full"}
        ``"relative"`` (default): the flat float32 learning view ``Box(-10, 10,
        (5 B + 4,))``; ``"full"``: the players' observation dict (see
        :mod:`vformation_env.spaces`).
    action_mode : {"normalized", "raw"}
        How the agents' actions are read (see :mod:`vformation_env.spaces`);
        ``"normalized"`` (default): float32 in ``[-1, 1]``.
    reward : {"log_j", "j"}
        ``"log_j"`` (default): the scaled decrease of ``log(J + 1e-4)``, episode
        returns of order one; ``"j"``: the raw decrease of ``J`` (see the module
        docstring).
    outcome_bonus : float, default 1.0
        Reward added for the winner and subtracted for the loser at the end of a
        game, ``>= 0``.
    """

    obs_mode: str = "relative"
    action_mode: str = "normalized"
    reward: str = "log_j"
    outcome_bonus: float = 1.0

    def __post_init__(self) -> None:
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if not isinstance(self.reward, str) or self.reward not in REWARD_MODES:
            raise ValueError(f"reward must be one of {REWARD_MODES}, got {self.reward!r}")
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
        :class:`EnvOptions` (``obs_mode``, ``action_mode``, ``reward``,
        ``outcome_bonus``).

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
