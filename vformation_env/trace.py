"""Per-step signals of one game (:class:`GameTrace`), and their compact byte form.

A trace has one 1-D array per signal of :data:`TRACE_SIGNALS`, all of length
``steps + 1``: row ``t`` describes the state ``s_t`` (``t = 0 .. steps``) and the step
into it. Row 0 is the start state, after an RBG removal (its ``J`` is
``GameRecord.J[0]``). :meth:`GameTrace.as_mapping` gives the ``{signal: ndarray}``
mapping a property is evaluated on.

Signals
-------
``t``
    The time index, ``0 .. steps``.
``J``, ``VM``, ``CV``, ``UB``
    Fitness of ``s_t`` and its parts (``docs/model.md``).
``mindist``
    Smallest distance between two birds in the flock (alive); NaN with fewer than two.
``heading``
    Direction of the alive birds' mean velocity, in degrees, ``atan2(vy, vx)`` in the
    world frame, in ``(-180, 180]``.
``dheading``
    ``heading`` minus the heading at ``t = 0``, wrapped to ``(-180, 180]``.
``disp``
    Sum over birds of the norm of the displacement applied in the step into ``t``
    (after the budget's projection); 0 at ``t = 0``.
``collisions``
    Pairs closer than ``d_min`` during the step into ``t``; 0 at ``t = 0``.
``horizon``
    The horizon the controller reported for the step into ``t``; NaN at ``t = 0`` and
    where it reported none.

Byte form (format :data:`TRACE_FORMAT` = 1)
-------------------------------------------
A 10-byte header ``b"VFTR"``, the format (``uint16``) and ``n`` (``uint32``), all
little-endian, then the zlib compression of the signals' arrays, concatenated in the
order of :data:`TRACE_SIGNALS`, each in its wire type (:data:`WIRE_DTYPES`): ``J``,
``VM``, ``CV`` and ``UB`` as ``float64``, so the paper's decision ``J < phi`` on a
stored trace is the one the game made; ``mindist``, ``heading``, ``dheading``, ``disp``
and ``horizon`` as ``float32`` (diagnostics; seven significant digits, and horizons
are small integers, exact); ``t`` and ``collisions`` as ``int32``. A :class:`GameTrace`
holds its values already rounded to the wire types, so a trace read back from bytes
equals the one written, and a replayed game's trace equals the stored one. A row takes
about 45 bytes compressed (an AMPC game of 22 rows: 1 kB).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TRACE_FORMAT",
    "TRACE_SIGNALS",
    "WIRE_DTYPES",
    "GameTrace",
    "flock_heading",
    "min_pair_distance",
    "wrap_degrees",
]

#: The signals of a trace, in the order of the byte form.
TRACE_SIGNALS = (
    "t", "J", "VM", "CV", "UB", "mindist", "heading", "dheading", "disp", "collisions",
    "horizon",
)  # fmt: skip

#: The version of the byte form written by :meth:`GameTrace.to_bytes`.
TRACE_FORMAT = 1

#: Each signal's type in the byte form (little-endian).
WIRE_DTYPES: dict[str, np.dtype] = {
    name: np.dtype(code)
    for name, code in zip(
        TRACE_SIGNALS,
        ("<i4", "<f8", "<f8", "<f8", "<f8", "<f4", "<f4", "<f4", "<f4", "<i4", "<f4"),
        strict=True,
    )
}

_MAGIC = b"VFTR"
_HEADER = struct.Struct("<4sHI")


# ------------------------------------------------------------------ batched helpers
def min_pair_distance(pos: ArrayLike, alive: ArrayLike) -> NDArray[np.float64]:
    """Smallest distance between two alive birds.

    Parameters
    ----------
    pos : array_like, shape ``(..., B, 2)``
        Positions.
    alive : array_like of bool, shape ``(..., B)``
        Birds in the flock.

    Returns
    -------
    ndarray, shape ``(...)``
        The distance (position units); NaN where fewer than two birds are alive.
    """
    p = np.asarray(pos, dtype=np.float64)
    a = np.asarray(alive, dtype=bool)
    if p.ndim < 2 or p.shape[-1] != 2 or a.shape != p.shape[:-1]:
        raise ValueError(
            f"pos must have shape (..., B, 2) and alive (..., B), got {p.shape} and {a.shape}"
        )
    n_birds = p.shape[-2]
    i, j = np.triu_indices(n_birds, k=1)
    d = np.hypot(p[..., i, 0] - p[..., j, 0], p[..., i, 1] - p[..., j, 1])
    d = np.where(a[..., i] & a[..., j], d, np.inf)
    out = d.min(axis=-1, initial=np.inf)
    return np.where(np.isfinite(out), out, np.nan)


def wrap_degrees(angle: ArrayLike) -> NDArray[np.float64]:
    """Angles in degrees wrapped to ``(-180, 180]`` (same shape; NaN stays NaN)."""
    x = np.asarray(angle, dtype=np.float64)
    y = np.mod(x + 180.0, 360.0) - 180.0  # [-180, 180)
    return np.where(y <= -180.0, 180.0, y)


def flock_heading(vel: ArrayLike, alive: ArrayLike) -> NDArray[np.float64]:
    """Direction of the alive birds' mean velocity, in degrees.

    Parameters
    ----------
    vel : array_like, shape ``(..., B, 2)``
        Velocities.
    alive : array_like of bool, shape ``(..., B)``
        Birds in the flock.

    Returns
    -------
    ndarray, shape ``(...)``
        ``atan2(vy, vx)`` of the mean velocity in the world frame, in ``(-180, 180]``;
        NaN where no bird is alive.
    """
    v = np.asarray(vel, dtype=np.float64)
    a = np.asarray(alive, dtype=bool)
    if v.ndim < 2 or v.shape[-1] != 2 or a.shape != v.shape[:-1]:
        raise ValueError(
            f"vel must have shape (..., B, 2) and alive (..., B), got {v.shape} and {a.shape}"
        )
    total = np.where(a[..., None], v, 0.0).sum(axis=-2)
    deg = np.degrees(np.arctan2(total[..., 1], total[..., 0]))
    return np.where(a.any(axis=-1), wrap_degrees(deg), np.nan)


# ------------------------------------------------------------------ the trace
@dataclass(frozen=True, eq=False)
class GameTrace:
    """The per-step signals of one game (module docstring: their definitions).

    Every field is a read-only 1-D ``float64`` array of length ``n = steps + 1``,
    rounded to its wire type (:data:`WIRE_DTYPES`). Two traces are equal when every
    signal has the same values (NaN equals NaN).

    Raises
    ------
    ValueError
        If a signal is not 1-D, the lengths differ, ``n < 1``, or an integer signal
        (``t``, ``collisions``) holds a non-integer.
    """

    t: NDArray[np.float64]
    J: NDArray[np.float64]
    VM: NDArray[np.float64]
    CV: NDArray[np.float64]
    UB: NDArray[np.float64]
    mindist: NDArray[np.float64]
    heading: NDArray[np.float64]
    dheading: NDArray[np.float64]
    disp: NDArray[np.float64]
    collisions: NDArray[np.float64]
    horizon: NDArray[np.float64]

    def __post_init__(self) -> None:
        n = None
        for name in TRACE_SIGNALS:
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.ndim != 1:
                raise ValueError(f"trace signal {name!r} must be 1-D, got shape {arr.shape}")
            n = arr.size if n is None else n
            if arr.size != n:
                raise ValueError(
                    f"trace signals must have one length: {name!r} has {arr.size}, "
                    f"{TRACE_SIGNALS[0]!r} has {n}"
                )
            wire = WIRE_DTYPES[name]
            if wire.kind == "i" and not np.all(np.isfinite(arr) & (arr == np.round(arr))):
                raise ValueError(f"trace signal {name!r} must hold integers")
            arr = arr.astype(wire).astype(np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if not n:
            raise ValueError("a trace needs at least one row (t = 0)")

    @classmethod
    def from_mapping(cls, signals: Mapping[str, ArrayLike]) -> GameTrace:
        """A trace from ``{signal: 1-D array}`` with exactly the keys of :data:`TRACE_SIGNALS`."""
        if set(signals) != set(TRACE_SIGNALS):
            raise ValueError(
                f"signals must have the keys {list(TRACE_SIGNALS)}, got {sorted(signals)}"
            )
        return cls(**{name: signals[name] for name in TRACE_SIGNALS})

    @classmethod
    def from_states(
        cls,
        pos: ArrayLike,
        vel: ArrayLike,
        alive: ArrayLike,
        fitness: ArrayLike,
        displacement: ArrayLike,
        collisions: ArrayLike,
        horizon: ArrayLike,
    ) -> GameTrace:
        """The trace of a game from its states and steps, in one batched pass.

        Parameters
        ----------
        pos, vel : array_like, shape ``(n, B, 2)``
            Positions and velocities of ``s_0 .. s_{n-1}``.
        alive : array_like of bool, shape ``(n, B)``
        fitness : array_like, shape ``(n, 4)``
            ``J, VM, CV, UB`` of each state.
        displacement : array_like, shape ``(n, B, 2)``
            The displacement applied in the step into ``t`` (row 0: zeros).
        collisions : array_like, shape ``(n,)``
            Colliding pairs in the step into ``t`` (row 0: 0).
        horizon : array_like, shape ``(n,)``
            The controller's horizon for the step into ``t`` (NaN: none; row 0: NaN).
        """
        fit = np.asarray(fitness, dtype=np.float64)
        if fit.ndim != 2 or fit.shape[1] != 4:
            raise ValueError(f"fitness must have shape (n, 4), got {fit.shape}")
        heading = flock_heading(vel, alive)
        d = np.asarray(displacement, dtype=np.float64)
        return cls(
            t=np.arange(fit.shape[0]),
            J=fit[:, 0],
            VM=fit[:, 1],
            CV=fit[:, 2],
            UB=fit[:, 3],
            mindist=min_pair_distance(pos, alive),
            heading=heading,
            dheading=wrap_degrees(heading - heading[0]),
            disp=np.hypot(d[..., 0], d[..., 1]).sum(axis=-1),
            collisions=collisions,
            horizon=horizon,
        )

    def __len__(self) -> int:
        return int(self.t.size)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GameTrace):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name), equal_nan=True)
            for f in fields(self)
        )

    __hash__ = None  # type: ignore[assignment]  # arrays: equal by value, not hashable

    def as_mapping(self) -> dict[str, NDArray[np.float64]]:
        """``{signal: 1-D float64 array of length n}`` for every signal (read-only arrays)."""
        return {name: getattr(self, name) for name in TRACE_SIGNALS}

    def to_json(self) -> dict[str, list[Any]]:
        """``{signal: list}`` with NaN as ``None`` (strict JSON)."""
        return {
            name: [None if np.isnan(x) else x for x in getattr(self, name).tolist()]
            for name in TRACE_SIGNALS
        }

    def to_bytes(self) -> bytes:
        """The byte form (module docstring): header, then zlib of the arrays."""
        body = b"".join(
            getattr(self, name).astype(WIRE_DTYPES[name]).tobytes() for name in TRACE_SIGNALS
        )
        return _HEADER.pack(_MAGIC, TRACE_FORMAT, len(self)) + zlib.compress(body, 6)

    @classmethod
    def from_bytes(cls, data: bytes) -> GameTrace:
        """Read the byte form written by :meth:`to_bytes`.

        Raises
        ------
        ValueError
            If ``data`` is not a trace of format :data:`TRACE_FORMAT` or is damaged.
        """
        raw = bytes(data)
        if len(raw) < _HEADER.size:
            raise ValueError(f"data is not a game trace: {len(raw)} bytes, fewer than a header")
        magic, version, n = _HEADER.unpack_from(raw)
        if magic != _MAGIC:
            raise ValueError(f"data is not a game trace (starts with {magic!r}, not {_MAGIC!r})")
        if version != TRACE_FORMAT:
            raise ValueError(
                f"trace format {version} is not readable here (this code reads {TRACE_FORMAT})"
            )
        try:
            body = zlib.decompress(raw[_HEADER.size :])
        except zlib.error as exc:
            raise ValueError(f"damaged game trace: {exc}") from None
        expected = n * sum(WIRE_DTYPES[name].itemsize for name in TRACE_SIGNALS)
        if len(body) != expected:
            raise ValueError(
                f"damaged game trace: {len(body)} bytes of signals, {expected} for n = {n}"
            )
        signals, offset = {}, 0
        for name in TRACE_SIGNALS:
            dtype = WIRE_DTYPES[name]
            signals[name] = np.frombuffer(body, dtype=dtype, count=n, offset=offset)
            offset += n * dtype.itemsize
        return cls(**signals)
