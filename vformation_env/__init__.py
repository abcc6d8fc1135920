"""vformation_env: the flock MDP of "Attacking the V", its games and environments.

The model (pure functions): :func:`fitness` (``J`` and its parts), :func:`step`
(the transition), :func:`closest_approach` / :func:`collision_pairs` (collisions),
:func:`ideal_v`, :func:`sample_ideal_v` and :func:`random_flock` (start states), and
:class:`FlockConfig` (the constants, with the paper's defaults).

The environments: :func:`parallel_env` / :func:`env` (the two-player PettingZoo game,
:mod:`vformation_env.parallel_env`), :class:`ControllerEnv` / :class:`AttackerEnv`
(one side against a scripted player, :mod:`vformation_env.gym_envs`) and
:class:`FlockVectorEnv` (``K`` flocks in one call, :mod:`vformation_env.vector_env`;
the attacker's side against one batched controller: :class:`AttackerVectorEnv`).
Importing the package registers the Gymnasium ids
``vformation/Reach-v0``, ``vformation/RemoveBirds-v0``,
``vformation/RandomDisplacement-v0``, ``vformation/AMPCAttack-v0`` and
``vformation/AttackAMPC-v0`` (:mod:`vformation_env.registration`).
"""

from vformation_env.attacker_vector_env import AttackerVectorEnv
from vformation_env.batched_parallel_env import BatchedParallelEnv
from vformation_env.collisions import closest_approach, collision_pairs, count_collisions
from vformation_env.config import FlockConfig
from vformation_env.dynamics import clip_acceleration, step
from vformation_env.fitness import FitnessTerms, fitness
from vformation_env.formations import ideal_v, leader_index, random_flock, sample_ideal_v
from vformation_env.gym_envs import AttackerEnv, ControllerEnv
from vformation_env.parallel_env import VFormationParallelEnv, env, parallel_env
from vformation_env.registration import register_envs
from vformation_env.state import FlockState
from vformation_env.vector_env import FlockVectorEnv

__version__ = "0.1.0"

__all__ = [
    "AttackerEnv",
    "AttackerVectorEnv",
    "BatchedParallelEnv",
    "ControllerEnv",
    "FitnessTerms",
    "FlockConfig",
    "FlockState",
    "FlockVectorEnv",
    "VFormationParallelEnv",
    "clip_acceleration",
    "closest_approach",
    "collision_pairs",
    "count_collisions",
    "env",
    "fitness",
    "ideal_v",
    "leader_index",
    "parallel_env",
    "random_flock",
    "register_envs",
    "sample_ideal_v",
    "step",
]

register_envs()
