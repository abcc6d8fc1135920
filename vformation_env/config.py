"""Configuration of the flock model: every constant of the paper's Section 2.

One frozen dataclass, :class:`FlockConfig`, holds the constants of the fitness
function, the control bound and the collision distance, with the defaults of the
paper's authors (see ``docs/model.md``, "Fitness"). Fields are validated on creation;
an invalid value raises a :class:`ValueError` that names the field and its allowed
range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

#: Upwash lateral offset of the paper: ``lambda = 0.5 - pi / 8``.
DEFAULT_LAMBDA = 0.5 - math.pi / 8


def check_real(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Return ``value`` as a float after checking it is finite and within a range.

    Raises
    ------
    ValueError
        Naming ``name`` and the allowed range when the value is not a finite real
        number inside ``[low, high]`` (or the open variants).
    """
    lo_br = "(" if low_open else "["
    hi_br = ")" if high_open else "]"
    rng = f"{lo_br}{'-inf' if low is None else low}, {'inf' if high is None else high}{hi_br}"
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a real number in {rng}, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number in {rng}, got {value!r}") from None
    bad = not math.isfinite(x)
    if low is not None:
        bad |= x <= low if low_open else x < low
    if high is not None:
        bad |= x >= high if high_open else x > high
    if bad:
        raise ValueError(f"{name} must be a finite number in {rng}, got {value!r}")
    return x


def check_int(name: str, value: Any, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int after checking it is an integer within ``[low, high]``."""
    rng = f"[{'-inf' if low is None else low}, {'inf' if high is None else high}]"
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool)
    if not ok or (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be an integer in {rng}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class FlockConfig:
    """Constants of the flock model, with the paper's defaults.

    Parameters
    ----------
    n_birds : int, default 7
        Number of birds ``B`` in the flock, ``B >= 2``.
    w : float, default 1.0
        Wing half-span ``w`` (length units), ``w > 0``.
    d0 : float, default 1.0
        Longitudinal distance of the upwash optimum behind a bird, ``d0 > 0``.
    lam : float, default ``0.5 - pi/8``
        Upwash offset ``lambda``: the lateral upwash optimum sits at ``2w - lambda``
        and the downwash region is ``lat < w - lambda``. ``0 <= lam < w``.
    theta : float, default ``pi/6``
        Half-angle of the clear-view cone (radians), ``0 < theta < pi/2``.
    phi : float, default 1e-3
        V-formation threshold: a state is a V iff ``J < phi``; ``phi > 0``.
    rho : float, default 1.0
        Control bound: ``||a_i|| <= rho * ||v_i||``; ``rho > 0``.
    v_max : float or None, default None
        Optional speed cap applied after each acceleration; ``v_max > 0`` or None.
    d_min : float, default 1.0
        Collision distance for the planning constraint, ``d_min >= 0``.
    """

    n_birds: int = 7
    w: float = 1.0
    d0: float = 1.0
    lam: float = DEFAULT_LAMBDA
    theta: float = math.pi / 6
    phi: float = 1e-3
    rho: float = 1.0
    v_max: float | None = None
    d_min: float = 1.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "n_birds", check_int("n_birds", self.n_birds, low=2))
        set_(self, "w", check_real("w", self.w, low=0.0, low_open=True))
        set_(self, "d0", check_real("d0", self.d0, low=0.0, low_open=True))
        set_(self, "lam", check_real("lam", self.lam, low=0.0, high=self.w, high_open=True))
        set_(
            self,
            "theta",
            check_real(
                "theta", self.theta, low=0.0, high=math.pi / 2, low_open=True, high_open=True
            ),
        )
        set_(self, "phi", check_real("phi", self.phi, low=0.0, low_open=True))
        set_(self, "rho", check_real("rho", self.rho, low=0.0, low_open=True))
        if self.v_max is not None:
            set_(self, "v_max", check_real("v_max", self.v_max, low=0.0, low_open=True))
        set_(self, "d_min", check_real("d_min", self.d_min, low=0.0))

    @property
    def upwash_lateral(self) -> float:
        """Lateral position of the upwash optimum, ``2w - lambda`` (about 1.8927)."""
        return 2.0 * self.w - self.lam

    def replace(self, **changes: Any) -> FlockConfig:
        """Return a copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (JSON-serialisable)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}
