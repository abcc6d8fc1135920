"""Train a Stable-Baselines3 attacker (PPO or SAC) against a scripted controller.

The id ``vformation/AttackAMPC-v0``: the AMPC game (displace ``R`` birds by at most
``M`` during the 20-step attack window, then the controller has 20 steps to recover)
from the attacker's side. The scripted controller is ``--opponent``: ``mpc``
(fixed-horizon MPC, horizon 1: one PSO search per step; the default, for speed),
``ampc`` (the paper's controller; it too plans with horizon 1 while the flock is a V,
so it costs about the same per step here) or ``zero`` (no control: for smoke tests).
Each step plans, so the environments run in subprocesses by default
(``--vec-env subproc --n-envs 2``). The agent wins when the controller does not reach
a V in its counted window.

Examples::

    python -m train.train_attacker --env-kwargs '{"M": 1.0}' --timesteps 20000 \\
        --out results/rl/ppo_attacker_mpc_M1
    python -m train.train_attacker --opponent ampc --opponent-options '{"h_max": 2}' \\
        --timesteps 5000 --out runs/attacker_ampc
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from train.training import main_for

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of the attacker's training (``--help`` for the flags)."""
    return main_for(
        "attacker",
        argv,
        "python -m train.train_attacker",
        "Train a PPO/SAC attacker against a scripted controller; saves model.zip + config.json.",
    )


if __name__ == "__main__":
    sys.exit(main())
