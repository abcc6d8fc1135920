"""Train a Stable-Baselines3 controller (PPO or SAC) on a V-formation controller id.

The ids: ``vformation/Reach-v0`` (from a random flock, no attacker),
``vformation/RemoveBirds-v0`` (RBG; bird 2 removed by default, ``{"removed": [4]}``
for another), ``vformation/RandomDisplacement-v0`` (RDG; ``{"M": 0.5, "R": 1}`` by
default) and ``vformation/AMPCAttack-v0`` (against the planning AMPC attacker: slow).
The agent learns on the learning view (:data:`agents.sb3.LEARNING_VIEW`); the output
directory gets ``model.zip``, ``config.json``, ``evaluations.json``, ``best_model.zip``
and SB3's ``progress.csv``. Evaluate with ``vformation smc --controller sb3:OUT/model.zip``.

Examples::

    python -m train.train_controller --env vformation/RemoveBirds-v0 --timesteps 1000000 \\
        --eval-freq 100000 --out results/rl/ppo_rbg_bird2
    python -m train.train_controller --algo sac --env vformation/RandomDisplacement-v0 \\
        --env-kwargs '{"M": 0.5}' --n-envs 4 --timesteps 200000 --out runs/sac_rdg
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from train.training import main_for

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of the controller's training (``--help`` for the flags)."""
    return main_for(
        "controller",
        argv,
        "python -m train.train_controller",
        "Train a PPO/SAC controller on a V-formation game; saves model.zip + config.json.",
    )


if __name__ == "__main__":
    sys.exit(main())
