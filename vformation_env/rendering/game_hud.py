"""The game's own figure on the heads-up line, kept over an episode (``docs/games.md``).

:class:`GameHud` turns the states of one game, fed in order, into the ``info`` keys
:meth:`FlockRenderer.draw` shows beside ``J``: the energy game's steps out of a V and
energy so far against their budgets, the heading game's ``dheading`` against
``theta_max``, the collision game's closest pair against ``d_danger`` and the adversary
bird. The figures are those of the game's trace (:mod:`vformation_env.trace`): counted
from ``spec.counted_from``, ``dheading`` from the heading at the first state. The
environments' ``render()`` shows the same figures read from the engine, which keeps
them per flock (:meth:`~vformation_env.engine.FlockBatch.game_figures`); a test holds
the two equal over whole episodes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from vformation_env.config import FlockConfig
from vformation_env.fitness import fitness
from vformation_env.games import GameSpec
from vformation_env.trace import flock_heading, min_pair_distance, wrap_degrees

__all__ = ["GameHud"]


class GameHud:
    """Running figures of one game for the heads-up line.

    Parameters
    ----------
    spec : GameSpec
        The game; one without a figure of its own (RBG, RDG, ...) adds nothing.

    Notes
    -----
    Feed the states of an episode in order, from ``t = 0``; :meth:`reset` starts the
    next. ``J`` and ``UB`` are read from the state's ``info`` (``"J"``, ``"ub"``) and
    computed (one fitness call, whose terms are then added to the info so the renderer
    does not compute them again) only when an energy game's state lacks them.

    Examples
    --------
    >>> import vformation_env as vf
    >>> from vformation_env.games import make_game_spec
    >>> hud = GameHud(make_game_spec("heading"))
    >>> pos, vel = vf.ideal_v(7)
    >>> hud.update(pos, vel, info={"t": 0})["dheading"]
    0.0
    """

    def __init__(self, spec: GameSpec) -> None:
        if not isinstance(spec, GameSpec):
            raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
        self.spec = spec
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self._out = 0
        self._energy = 0.0
        self._heading0: float | None = None

    def update(
        self,
        pos: ArrayLike,
        vel: ArrayLike,
        alive: ArrayLike | None = None,
        info: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        """The next state's info, with the game's figure added.

        Parameters
        ----------
        pos, vel : array_like, shape ``(B, 2)``
        alive : array_like of bool, shape ``(B,)``, optional
        info : mapping, optional
            The state's heads-up values (``"t"``, ``"J"``, ``"ub"``, ...); a key
            already there is kept.

        Returns
        -------
        dict
            ``info`` and the game's keys (see :meth:`FlockRenderer.draw`).
        """
        spec = self.spec
        out = dict(info or {})
        pos_a = np.asarray(pos, dtype=np.float64)
        vel_a = np.asarray(vel, dtype=np.float64)
        alive_a = np.ones(pos_a.shape[0], dtype=bool) if alive is None else np.asarray(alive, bool)
        t = out.get("t", out.get("step"))
        counted = t is None or int(t) >= spec.counted_from
        if spec.outcome_rule == "budget":
            if out.get("J") is None or out.get("ub") is None:
                terms = fitness(pos_a, vel_a, alive_a, spec.flock)
                out.update(J=float(terms.J), vm=float(terms.vm), cv=float(terms.cv),
                           ub=float(terms.ub))  # fmt: skip
            if counted:
                self._out += int(out["J"] >= spec.flock.phi)
                self._energy += float(out["ub"]) - 1.0
            out.setdefault("out_of_v", self._out)
            out.setdefault("max_out_of_v", spec.out_of_v_budget)
            out.setdefault("energy", self._energy)
            out.setdefault("max_energy", spec.energy_budget)
        elif spec.outcome_rule == "heading":
            heading = float(flock_heading(vel_a, alive_a))
            if self._heading0 is None:
                self._heading0 = heading
            out.setdefault("dheading", float(wrap_degrees(heading - self._heading0)))
            out.setdefault("theta_max", spec.heading_bound)
        elif spec.outcome_rule == "collision":
            out.setdefault("mindist", float(min_pair_distance(pos_a, alive_a)))
            out.setdefault("d_danger", spec.danger_distance)
        if spec.adversary_index >= 0:
            out.setdefault("adversary", spec.adversary_index + 1)
        return out

    @property
    def config(self) -> FlockConfig:
        """The game's flock constants (for :meth:`FlockRenderer.draw`)."""
        return self.spec.flock
