"""vformation_env: the flock MDP of "Attacking the V", its games and environments.

The model (pure functions): :func:`fitness` (``J`` and its parts), :func:`step`
(the transition), :func:`closest_approach` / :func:`collision_pairs` (collisions),
:func:`ideal_v`, :func:`sample_ideal_v` and :func:`random_flock` (start states), and
:class:`FlockConfig` (the constants, with the paper's defaults).
"""

from vformation_env.collisions import closest_approach, collision_pairs, count_collisions
from vformation_env.config import FlockConfig
from vformation_env.dynamics import clip_acceleration, step
from vformation_env.fitness import FitnessTerms, fitness
from vformation_env.formations import ideal_v, leader_index, random_flock, sample_ideal_v
from vformation_env.state import FlockState

__version__ = "0.1.0"

__all__ = [
    "FitnessTerms",
    "FlockConfig",
    "FlockState",
    "clip_acceleration",
    "closest_approach",
    "collision_pairs",
    "count_collisions",
    "fitness",
    "ideal_v",
    "leader_index",
    "random_flock",
    "sample_ideal_v",
    "step",
]
