"""Flocks to start from: the ideal V and random flocks (``docs/model.md``, "Start states").

Birds are numbered ``1..B`` from the left wing tip to the right wing tip, as in the
paper's Figure 2; array index ``k`` holds bird ``k + 1``. The leader is bird
``ceil(B / 2)`` (bird 4 of 7). The bird ``k`` places behind the leader sits
``k * d0`` behind it along the heading and ``k * (2w - lambda)`` to its side; birds
numbered below the leader fly on the left (counter-clockwise) side of the heading.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.config import FlockConfig, check_int, check_real

__all__ = ["ideal_v", "leader_index", "sample_ideal_v", "random_flock", "as_generator"]

Seed = int | np.random.Generator | np.random.SeedSequence | None


def as_generator(rng: Seed) -> np.random.Generator:
    """A :class:`numpy.random.Generator` from a seed, a SeedSequence or a Generator."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, np.random.SeedSequence):
        return np.random.default_rng(rng)
    if isinstance(rng, int | np.integer) and not isinstance(rng, bool) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise ValueError(f"rng must be a numpy Generator, a SeedSequence or an int >= 0, got {rng!r}")


def leader_index(n_birds: int) -> int:
    """0-based array index of the leader, bird ``ceil(B/2)``."""
    return math.ceil(check_int("n_birds", n_birds, low=2) / 2) - 1


def ideal_v(
    n_birds: int = 7,
    heading: float = 0.0,
    speed: float = 1.0,
    origin: ArrayLike = (0.0, 0.0),
    config: FlockConfig | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The ideal V-formation (``J`` about 0).

    Parameters
    ----------
    n_birds : int
        Number of birds ``B >= 2``.
    heading : float
        Direction of flight (radians, counter-clockwise from the x axis).
    speed : float
        Common speed of all birds, ``> 0``.
    origin : array_like, shape ``(2,)``
        Position of the leader.
    config : FlockConfig, optional
        Supplies ``d0``, ``w`` and ``lam`` (paper defaults when omitted).

    Returns
    -------
    pos, vel : ndarray, shape ``(B, 2)``
        Index ``k`` is bird ``k + 1``; index 0 is the left wing tip.
    """
    n_birds = check_int("n_birds", n_birds, low=2)
    heading = check_real("heading", heading)
    speed = check_real("speed", speed, low=0.0, low_open=True)
    origin_a = np.asarray(origin, dtype=np.float64)
    if origin_a.shape != (2,) or not np.all(np.isfinite(origin_a)):
        raise ValueError(f"origin must be a finite point of shape (2,), got {origin!r}")
    c = config or FlockConfig()
    fwd = np.array([math.cos(heading), math.sin(heading)])
    left = np.array([-fwd[1], fwd[0]])
    lead = leader_index(n_birds)
    offset = np.arange(n_birds) - lead  # < 0: left arm, > 0: right arm
    places = np.abs(offset)[:, None]
    side = -np.sign(offset)[:, None]  # +1 on the left arm
    pos = origin_a - places * c.d0 * fwd + side * places * c.upwash_lateral * left
    vel = np.broadcast_to(speed * fwd, (n_birds, 2)).copy()
    return pos, vel


def sample_ideal_v(
    n_birds: int = 7,
    rng: Seed = None,
    *,
    speed_range: tuple[float, float] = (0.5, 1.0),
    origin_box: tuple[float, float] = (-10.0, 10.0),
    config: FlockConfig | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A random ideal V: uniform heading in ``[0, 2 pi)``, speed and leader position.

    Parameters
    ----------
    n_birds : int
        ``B >= 2``.
    rng : Generator, SeedSequence or int, optional
    speed_range : (float, float)
        Speed drawn uniformly in ``[low, high]``, ``0 < low <= high``.
    origin_box : (float, float)
        Each coordinate of the leader uniform in ``[low, high]``.

    Returns
    -------
    pos, vel : ndarray, shape ``(B, 2)``
    """
    gen = as_generator(rng)
    lo = check_real("speed_range[0]", speed_range[0], low=0.0, low_open=True)
    hi = check_real("speed_range[1]", speed_range[1], low=lo)
    olo = check_real("origin_box[0]", origin_box[0])
    ohi = check_real("origin_box[1]", origin_box[1], low=olo)
    heading = gen.uniform(0.0, 2.0 * math.pi)
    speed = gen.uniform(lo, hi)
    origin = gen.uniform(olo, ohi, size=2)
    return ideal_v(n_birds, heading, speed, origin, config)


def random_flock(
    n_birds: int = 7,
    rng: Seed = None,
    *,
    pos_range: tuple[float, float] = (0.0, 3.0),
    vel_range: tuple[float, float] = (0.25, 0.75),
    d_min: float = 1.0,
    max_tries: int = 10_000,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A random flock (the authors' set-up for reaching a V from scratch).

    Positions are uniform in ``pos_range**2`` and velocity components uniform in
    ``vel_range``. A bird whose position lies closer than ``d_min`` to a bird drawn
    before it is redrawn; if a bird cannot be placed the whole flock is redrawn.

    Parameters
    ----------
    n_birds : int
        ``B >= 2``.
    rng : Generator, SeedSequence or int, optional
    pos_range, vel_range : (float, float)
        Uniform ranges ``[low, high]`` of each coordinate.
    d_min : float
        Smallest allowed distance between two birds, ``>= 0``.
    max_tries : int
        Redraws allowed before giving up with a ValueError (the box is too small).

    Returns
    -------
    pos, vel : ndarray, shape ``(B, 2)``
    """
    n_birds = check_int("n_birds", n_birds, low=2)
    gen = as_generator(rng)
    plo = check_real("pos_range[0]", pos_range[0])
    phi_ = check_real("pos_range[1]", pos_range[1], low=plo)
    vlo = check_real("vel_range[0]", vel_range[0])
    vhi = check_real("vel_range[1]", vel_range[1], low=vlo)
    d_min = check_real("d_min", d_min, low=0.0)
    max_tries = check_int("max_tries", max_tries, low=1)
    tries = 0
    pos = np.empty((n_birds, 2))
    placed = 0
    while placed < n_birds:
        cand = gen.uniform(plo, phi_, size=2)
        tries += 1
        if placed == 0 or np.min(np.linalg.norm(pos[:placed] - cand, axis=1)) >= d_min:
            pos[placed] = cand
            placed += 1
            continue
        if tries % 200 == 0:
            placed = 0  # stuck: start the flock again
        if tries >= max_tries:
            raise ValueError(
                f"random_flock: could not place {n_birds} birds at distance >= d_min={d_min} "
                f"in the box {pos_range!r} after {max_tries} draws; enlarge pos_range"
            )
    vel = gen.uniform(vlo, vhi, size=(n_birds, 2))
    return pos, vel
