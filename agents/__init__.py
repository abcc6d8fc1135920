"""Players and search algorithms for vformation."""

from agents.pso import PSOOptions, PSOResult, particleswarm

__all__ = ["PSOOptions", "PSOResult", "particleswarm"]
