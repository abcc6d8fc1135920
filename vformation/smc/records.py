"""What a store holds: one game's outcome (:class:`RunRecord`) and a configuration's identity.

A configuration is identified by :func:`config_id`, the sha256 hex digest of its
:func:`canonical_json`; a game by ``(config_id, game_index)``, and its randomness by
``numpy.random.SeedSequence([master_seed, game_index])``.

Examples
--------
>>> config_id({"b": 1, "a": [2]}) == config_id({"a": [2], "b": 1})
True
>>> canonical_json({"b": 1, "a": [2]})
'{"a":[2],"b":1}'
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from numbers import Integral, Real
from typing import Any

import numpy as np

from vformation_env.trace import GameTrace

__all__ = ["RunRecord", "canonical_json", "config_id"]


@dataclass(frozen=True)
class RunRecord:
    """The outcome of one game.

    Parameters
    ----------
    game_index : int
        The game's index in the sample, ``>= 0``.
    master_seed : int
        The master seed; the game's randomness is
        ``numpy.random.SeedSequence([master_seed, game_index])``.
    won : bool
        Whether the controller won.
    duration : float or None
        Convergence duration in steps (first counted step with ``J < phi``, from the start
        of the counted window); ``None`` when lost.
    mean_horizon : float or None
        Mean planning horizon the controller used.
    steps : int
        Steps played.
    collisions : int
        Collisions counted.
    final_J : float
        Fitness ``J`` at the end of the game.
    wall_time : float
        Seconds the game took. Not part of a record's identity: two records that differ
        only in ``wall_time`` compare equal.
    extra : dict
        Game-specific, JSON-serialisable details.
    trace : GameTrace or None
        The game's per-step signals (:mod:`vformation_env.trace`), of length
        ``steps + 1``; ``None`` for a game stored before traces (or a game function
        that records none). Not part of a record's identity: equality and hashing
        compare the outcome fields only (every field but ``wall_time`` and ``trace``).
        The trace is a function of the seed like the outcome, so a replayed record with
        a trace equals the stored record without one when their outcomes agree; the
        traces themselves are compared on their own (``GameTrace`` equality, e.g. by
        :func:`vformation.replay.differences` when both records have one).
    """

    game_index: int
    master_seed: int
    won: bool
    duration: float | None
    mean_horizon: float | None
    steps: int
    collisions: int
    final_J: float
    wall_time: float = field(default=0.0, compare=False)
    extra: dict[str, Any] = field(default_factory=dict)
    trace: GameTrace | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("game_index", "master_seed", "steps", "collisions"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, Integral) or value < 0:
                raise ValueError(f"RunRecord.{name} must be an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not isinstance(self.won, (bool, np.bool_, Integral)) or self.won not in (0, 1):
            raise ValueError(f"RunRecord.won must be a bool, got {self.won!r}")
        object.__setattr__(self, "won", bool(self.won))
        for name in ("duration", "mean_horizon"):
            value = getattr(self, name)
            if value is not None:
                if isinstance(value, bool) or not isinstance(value, Real) or math.isnan(value):
                    raise ValueError(f"RunRecord.{name} must be a number or None, got {value!r}")
                object.__setattr__(self, name, float(value))
        for name in ("final_J", "wall_time"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, Real):
                raise ValueError(f"RunRecord.{name} must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not isinstance(self.extra, dict):
            raise ValueError(f"RunRecord.extra must be a dict, got {type(self.extra).__name__}")
        try:
            json.dumps(self.extra, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"RunRecord.extra must be JSON-serialisable: {exc}") from None
        if self.trace is not None:
            if not isinstance(self.trace, GameTrace):
                raise ValueError(
                    f"RunRecord.trace must be a GameTrace or None, got {type(self.trace).__name__}"
                )
            if len(self.trace) != self.steps + 1:
                raise ValueError(
                    f"RunRecord.trace must have steps + 1 = {self.steps + 1} rows, "
                    f"got {len(self.trace)}"
                )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RunRecord):
            return NotImplemented
        return _identity(self) == _identity(other)

    def __hash__(self) -> int:
        return hash(_identity(self)[:3])

    def to_dict(self) -> dict[str, Any]:
        """The record as a JSON-serialisable dict (``final_J`` NaN becomes ``None``).

        The trace is left out (:meth:`GameTrace.to_json` gives it as JSON).
        """
        return {
            "game_index": self.game_index,
            "master_seed": self.master_seed,
            "won": self.won,
            "duration": self.duration,
            "mean_horizon": self.mean_horizon,
            "steps": self.steps,
            "collisions": self.collisions,
            "final_J": None if math.isnan(self.final_J) else self.final_J,
            "wall_time": self.wall_time,
            "extra": self.extra,
        }


def _identity(record: RunRecord) -> tuple:
    """Everything that makes two records the same game result (not ``wall_time``)."""
    final_j = "nan" if math.isnan(record.final_J) else record.final_J
    return (
        record.game_index,
        record.master_seed,
        record.won,
        record.duration,
        record.mean_horizon,
        record.steps,
        record.collisions,
        final_j,
        canonical_json(record.extra),
    )


def canonical_json(obj: Any) -> str:
    """Canonical JSON of ``obj``: sorted keys, no whitespace, no NaN or infinity.

    Raises
    ------
    ValueError
        If ``obj`` is not JSON-serialisable (the message names the offending type).
    """
    try:
        return json.dumps(
            obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
        )
    except (TypeError, ValueError) as exc:
        raise ValueError(f"configuration must be JSON-serialisable: {exc}") from None


def config_id(config: dict[str, Any]) -> str:
    """The sha256 hex digest of ``canonical_json(config)``: a configuration's identity."""
    return hashlib.sha256(canonical_json(config).encode("utf-8")).hexdigest()
