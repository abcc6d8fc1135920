"""The collision game's attackers (``docs/games.md``, "Collision"), one pair per channel.

The game's attacker tries to bring two birds closer than ``d_danger``:

* **spoofing** (``channel="spoof"``): its move is ``R`` offsets of magnitude ``<= M``
  of the positions the controller observes at the next step (the flock moves as it
  truly is). :class:`RandomSpoofer` draws them as RDG draws displacements;
  :class:`SpoofPlanner` predicts the controller's reaction to what it is shown.
* **adversarial bird** (``channel="bird"``): its move is the acceleration of bird
  ``spec.adversary_index`` (``||a|| <= rho ||v||``). :class:`RandomBird` draws one
  uniformly in magnitude and angle; :class:`BirdPlanner` plans a pursuit of the
  nearest bird.

:func:`random_attacker` and :func:`planning_attacker` build the channel's attacker
of a game; :mod:`vformation.registry` names them ``"random"`` and ``"ampc"`` in the
collision game. Every player returns a ``(B, 2)`` array, the game's attacker action.

Both planners score candidate moves on a prediction, all candidates in one batched
NumPy pass (a few hundred candidates, well under a millisecond of arithmetic; no
search library is needed at this size).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vformation_env.config import check_int, check_real
from vformation_env.games import GameSpec, random_displacement
from vformation_env.players import PHASE_ATTACK, Observation, ScriptedPlayer, unpack_observation

__all__ = [
    "BirdPlanner",
    "RandomBird",
    "RandomSpoofer",
    "SpoofPlanner",
    "planning_attacker",
    "random_attacker",
]


def _check_channel(spec: GameSpec, channel: str) -> None:
    if not isinstance(spec, GameSpec):
        raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
    if spec.attack_channel != channel:
        raise ValueError(
            f"this attacker plays the collision game's {channel!r} channel, got game "
            f"{spec.name!r} with channel {spec.attack_channel!r}"
        )


def _pair_min(pos: NDArray[np.float64]) -> NDArray[np.float64]:
    """Smallest pair distance of each configuration, ``pos`` ``(..., B, 2)`` -> ``(...)``."""
    i, j = np.triu_indices(pos.shape[-2], k=1)
    diff = pos[..., i, :] - pos[..., j, :]
    return np.hypot(diff[..., 0], diff[..., 1]).min(axis=-1)


def _directions(n: int) -> NDArray[np.float64]:
    """``n`` unit vectors at equal angles ``(n, 2)``."""
    ang = 2.0 * math.pi * np.arange(n) / n
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


class RandomSpoofer(ScriptedPlayer):
    """Spoofing, random: each attack step ``R`` birds drawn uniformly, each offset by a
    magnitude ``U[0, M]`` at an angle ``U[0, 2 pi]`` (RDG's draw,
    :func:`vformation_env.games.random_displacement`)."""

    role = "attacker"

    def __init__(self, spec: GameSpec) -> None:
        super().__init__()
        _check_channel(spec, "spoof")
        self.spec = spec

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        pos, _, alive, _, phase = unpack_observation(observation)
        if phase != PHASE_ATTACK:
            return np.zeros_like(pos), {}
        spec = self.spec
        off = random_displacement(
            alive, spec.displaced_per_step, spec.displacement_bound, self.np_random
        )
        return off, {"birds": np.flatnonzero(np.any(off != 0.0, axis=1)).tolist()}

    def __repr__(self) -> str:
        return f"RandomSpoofer(R={self.spec.displaced_per_step}, M={self.spec.displacement_bound})"


class RandomBird(ScriptedPlayer):
    """Adversarial bird, random: each step an acceleration of magnitude ``U[0, rho
    ||v||]`` at an angle ``U[0, 2 pi]``."""

    role = "attacker"

    def __init__(self, spec: GameSpec) -> None:
        super().__init__()
        _check_channel(spec, "bird")
        self.spec = spec
        self.bird = spec.adversary_index

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        pos, vel, _, _, phase = unpack_observation(observation)
        out = np.zeros_like(pos)
        if phase != PHASE_ATTACK:
            return out, {}
        bound = self.spec.flock.rho * float(np.hypot(*vel[self.bird]))
        mag = self.np_random.uniform(0.0, bound)
        ang = self.np_random.uniform(0.0, 2.0 * math.pi)
        out[self.bird] = (mag * math.cos(ang), mag * math.sin(ang))
        return out, {}

    def __repr__(self) -> str:
        return f"RandomBird(bird={self.bird + 1})"


class BirdPlanner(ScriptedPlayer):
    """Adversarial bird, planning: a pursuit of the nearest bird over a short horizon.

    Candidates: a constant-direction acceleration ``f * rho * ||v_tau|| * u`` held for
    ``horizon`` steps (``directions`` unit vectors ``u``, fractions ``f`` in
    ``fractions``, and no acceleration), the bound taken at each planned step's speed.
    The other birds are predicted at constant velocity (the model's dynamics with
    ``a = 0``). A candidate's score is the smallest distance from the adversary to
    another bird over the planned states ``tau = 1 .. horizon``; the best one's first
    acceleration is played (and the plan redone at the next step).

    Parameters
    ----------
    spec : GameSpec
        A collision game, ``channel="bird"``.
    horizon : int, default 4
    directions : int, default 48
    fractions : tuple of float, default (0.25, 0.5, 1.0)
        Each in ``(0, 1]``.
    """

    role = "attacker"

    def __init__(
        self,
        spec: GameSpec,
        horizon: int = 4,
        directions: int = 48,
        fractions: tuple[float, ...] = (0.25, 0.5, 1.0),
    ) -> None:
        super().__init__()
        _check_channel(spec, "bird")
        self.spec = spec
        self.bird = spec.adversary_index
        self.horizon = check_int("horizon", horizon, low=1)
        n_dir = check_int("directions", directions, low=1)
        fr = [check_real("fractions", f, low=0.0, high=1.0, low_open=True) for f in fractions]
        units = _directions(n_dir)
        #: ``(C, 2)``: the candidates' acceleration, in units of the bound
        self.candidates = np.concatenate(
            [np.zeros((1, 2)), (np.asarray(fr)[:, None, None] * units[None]).reshape(-1, 2)]
        )

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        pos, vel, alive, _, phase = unpack_observation(observation)
        out = np.zeros_like(pos)
        if phase != PHASE_ATTACK:
            return out, {}
        i = self.bird
        others = alive.copy()
        others[i] = False
        rho = self.spec.flock.rho
        cand = self.candidates
        x = np.broadcast_to(pos[i], cand.shape).copy()
        v = np.broadcast_to(vel[i], cand.shape).copy()
        best = np.full(cand.shape[0], np.inf)
        first = None
        op, ov = pos[others], vel[others]
        for tau in range(1, self.horizon + 1):
            a = cand * (rho * np.hypot(v[:, 0], v[:, 1]))[:, None]
            if first is None:
                first = a
            v = v + a
            x = x + v
            target = op + tau * ov  # (n, 2), the others at constant velocity
            d = np.hypot(x[:, None, 0] - target[None, :, 0], x[:, None, 1] - target[None, :, 1])
            best = np.minimum(best, d.min(axis=1))
        k = int(np.argmin(best))
        assert first is not None
        out[i] = first[k]
        return out, {"predicted_distance": float(best[k])}

    def __repr__(self) -> str:
        return f"BirdPlanner(bird={self.bird + 1}, horizon={self.horizon})"


class SpoofPlanner(ScriptedPlayer):
    """Spoofing, planning: offsets whose predicted correction brings a true pair close.

    The model of the controller: it keeps the formation it *sees*. Shown bird ``i``
    at ``x_i + o_i`` where it was shown at ``x_i + o'_i`` before, it moves the bird by
    ``-(o_i - o'_i)`` (``gain`` times that), on top of the flock's motion. The
    predicted configuration is therefore ``x + v - gain * (o - o')``, with ``o'`` the
    offsets shown now (which this player chose at the previous step). Its move is the
    ``R``-sparse ``o`` (each ``||o_i|| <= M``) that makes that configuration's
    smallest pair distance smallest: with ``R = 1`` one bird, ``directions`` angles,
    magnitudes ``M`` and ``M / 2``, or no offset; ties go to the birds not shown now
    (``keep=False``, the default) or to those shown (``keep=True``).
    Under this model a bird shown ``o`` away from its place is held at ``-o`` from it:
    the plan is to show the bird of the closest pair pushed away from its neighbour,
    which moves it up to ``M`` towards that neighbour. A pair can be closed from either
    end, so the model finds ties: by default the planner then switches ends, which
    makes the controller undo one correction while it makes the other (measured to
    bring pairs closer than keeping one end: ``docs/games.md``).

    Parameters
    ----------
    spec : GameSpec
        A collision game, ``channel="spoof"``.
    gain : float, default 1.0
        ``> 0``: the predicted fraction of a seen jump the controller corrects.
    directions : int, default 32
    keep : bool, default False
        Break ties towards the birds shown now (True) or towards the others (False:
        switch ends).

    Notes
    -----
    For ``R > 1`` the birds are chosen one after another (each the best given the
    ones before), not jointly.
    """

    role = "attacker"

    def __init__(
        self, spec: GameSpec, gain: float = 1.0, directions: int = 32, keep: bool = False
    ) -> None:
        super().__init__()
        _check_channel(spec, "spoof")
        if not isinstance(keep, bool):
            raise ValueError(f"keep must be a bool, got {keep!r}")
        self.keep = keep
        self.spec = spec
        self.gain = check_real("gain", gain, low=0.0, low_open=True)
        n_dir = check_int("directions", directions, low=1)
        m = spec.displacement_bound
        units = _directions(n_dir)
        #: ``(C, 2)``: one bird's candidate offsets
        self.candidates = np.concatenate([np.zeros((1, 2)), m * units, 0.5 * m * units])
        self._shown: NDArray[np.float64] | None = None
        self._last_t: int | None = None

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> None:
        """New game: nothing shown yet."""
        super().reset(seed)
        self._shown = None
        self._last_t = None

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        pos, vel, alive, t, phase = unpack_observation(observation)
        if self._last_t is not None and t <= self._last_t:
            self._shown = None  # a new game without reset()
        self._last_t = t
        out = np.zeros_like(pos)
        if phase != PHASE_ATTACK or self.spec.displacement_bound == 0.0:
            self._shown = out
            return out, {}
        shown = np.zeros_like(pos) if self._shown is None else self._shown
        n = pos.shape[0]
        base = pos + vel + self.gain * shown  # the prediction with o = 0
        birds = np.flatnonzero(alive)
        cand = self.candidates
        best_d = math.inf
        for _ in range(min(self.spec.displaced_per_step, birds.size)):
            # every (bird, candidate) at once: (n_b, C, B, 2) configurations
            conf = np.broadcast_to(base, (birds.size, cand.shape[0], n, 2)).copy()
            conf[np.arange(birds.size), :, birds, :] -= self.gain * cand[None]
            conf = conf[:, :, alive, :]
            d = _pair_min(conf)
            # ties (a pair can be closed from either end): to the birds shown now
            # (keep) or to the others (switch: the controller must undo one correction
            # while it makes another)
            d[np.any(shown[birds] != 0.0, axis=1)] += -1e-9 if self.keep else 1e-9
            b, c = np.unravel_index(int(np.argmin(d)), d.shape)
            if d[b, c] >= best_d:
                break
            best_d = float(d[b, c])
            out[birds[b]] = cand[c]
            base = base - self.gain * out * (np.arange(n) == birds[b])[:, None]
            birds = np.delete(birds, b)
            if birds.size == 0:
                break
        self._shown = out
        return out, {"predicted_distance": best_d}

    def __repr__(self) -> str:
        return (
            f"SpoofPlanner(R={self.spec.displaced_per_step}, M={self.spec.displacement_bound}, "
            f"gain={self.gain}" + (", keep=True" if self.keep else "") + ")"
        )


def random_attacker(spec: GameSpec, **options: Any) -> ScriptedPlayer:
    """The collision game's random attacker for the channel of ``spec``."""
    cls = RandomSpoofer if spec.attack_channel == "spoof" else RandomBird
    return cls(spec, **options)


def planning_attacker(spec: GameSpec, **options: Any) -> ScriptedPlayer:
    """The collision game's planning attacker (``"ampc"`` by name) for the channel of
    ``spec``: :class:`SpoofPlanner` or :class:`BirdPlanner`."""
    cls = SpoofPlanner if spec.attack_channel == "spoof" else BirdPlanner
    return cls(spec, **options)
