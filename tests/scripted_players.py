"""Small seeded players and helpers shared by the tests of the games beyond the paper."""

from __future__ import annotations

import warnings

from vformation_env.games import random_displacement
from vformation_env.players import ScriptedPlayer, unpack_observation


class Steer(ScriptedPlayer):
    """Steers every bird towards the mean velocity, with seeded noise: the flock drifts."""

    role = "controller"

    def act(self, observation):
        _, vel, alive, _, _ = unpack_observation(observation)
        acc = 0.3 * (vel[alive].mean(axis=0) - vel) + self.np_random.normal(0, 0.05, vel.shape)
        return acc, {"horizon": 1}


class Push(ScriptedPlayer):
    """The RDG attacker's move, seeded: R random birds, magnitude U[0, M]."""

    role = "attacker"

    def __init__(self, spec) -> None:
        super().__init__()
        self.spec = spec

    def act(self, observation):
        _, _, alive, _, _ = unpack_observation(observation)
        s = self.spec
        return random_displacement(alive, s.R, s.M, self.np_random), {}


def quiet(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` with warnings silenced (the checkers' advice on spaces)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)
