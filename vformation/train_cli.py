"""The ``vformation train`` subcommand: Stable-Baselines3 baselines from the command line.

::

    vformation train controller ...   = python -m train.train_controller ...
    vformation train attacker ...     = python -m train.train_attacker ...
    vformation train selfplay ...     = python -m train.selfplay ...

Registered by :func:`add_train_command` (the ``add_NAME_command(subparsers)``
convention of :mod:`vformation.cli`; :func:`add_train_parser` is the same function).
Stable-Baselines3 is an optional dependency (``pip install vformation[rl]``): it is
imported only when the command runs, and its absence is reported as a missing
dependency (exit status 1).
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["add_train_command", "add_train_parser"]

_EXAMPLES = (
    "examples:\n"
    "  vformation train controller --env vformation/RemoveBirds-v0 --timesteps 1000000 \\\n"
    "      --eval-freq 100000 --out results/rl/ppo_rbg_bird2\n"
    "  vformation train controller --env vformation/RandomDisplacement-v0 \\\n"
    "      --env-kwargs '{\"M\": 0.5}' --out results/rl/ppo_rdg_M0.5\n"
    "  vformation train attacker --opponent mpc --env-kwargs '{\"M\": 1.0}' \\\n"
    "      --timesteps 20000 --out results/rl/ppo_attacker_mpc_M1\n"
    "  vformation train selfplay --game ampc_attack --rounds 4 --out runs/selfplay\n"
    "  vformation smc --game rbg --remove 2 --controller sb3:results/rl/ppo_rbg_bird2/model.zip"
)


def _import_train() -> Any:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            "vformation train needs Stable-Baselines3: pip install 'vformation[rl]'"
        ) from None
    import train.common
    import train.selfplay

    return train


def _single(role: str):
    def handler(args: argparse.Namespace) -> int:
        return _import_train().common.run_from_args(args, role)

    return handler


def _selfplay(args: argparse.Namespace) -> int:
    return _import_train().selfplay.run_from_args(args)


def add_train_command(subparsers: argparse._SubParsersAction) -> None:
    """Add ``train`` (with ``controller``, ``attacker`` and ``selfplay``) to ``subparsers``."""
    parser = subparsers.add_parser(
        "train",
        help="train Stable-Baselines3 controllers and attackers (PPO, SAC)",
        description="Train a PPO/SAC controller or attacker on the Gymnasium ids, or both "
        "sides in turn on the two-player game. Each run writes model.zip and config.json "
        "(what `--controller sb3:PATH` / `--attacker sb3:PATH` load).",
        epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sides = parser.add_subparsers(dest="train_command", metavar="SIDE", required=True)
    # the flag definitions live in train.common / train.selfplay, which need SB3 only
    # at import time of their heavy parts; argparse setup itself is cheap
    from train.flags import add_selfplay_arguments, add_train_arguments

    for role in ("controller", "attacker"):
        p = sides.add_parser(
            role,
            help=f"train a {role} against a scripted "
            + ("attacker" if role == "controller" else "controller"),
            description=f"Train a PPO/SAC {role}; saves model.zip + config.json in --out.",
        )
        add_train_arguments(p, role)
        p.set_defaults(handler=_single(role))
    p = sides.add_parser(
        "selfplay",
        help="alternate training of both sides on the two-player game",
        description="Alternate PPO/SAC training of a controller and an attacker (the other "
        "side frozen each round); saves each round's model and selfplay.json in --out.",
    )
    add_selfplay_arguments(p)
    p.set_defaults(handler=_selfplay)


#: The name the issue asked for; the same function.
add_train_parser = add_train_command
