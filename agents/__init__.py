"""Players and search algorithms for vformation."""

from agents.ampc import AMPCController, LevelSchedule, MPCController
from agents.attackers import AMPCAttacker, RandomDisplacementAttacker, RemoveBirdsAttacker
from agents.planning import PRESETS, SearchPreset
from agents.pso import PSOOptions, PSOResult, particleswarm

__all__ = [
    "AMPCAttacker",
    "AMPCController",
    "LevelSchedule",
    "MPCController",
    "PRESETS",
    "PSOOptions",
    "PSOResult",
    "RandomDisplacementAttacker",
    "RemoveBirdsAttacker",
    "SearchPreset",
    "particleswarm",
]
