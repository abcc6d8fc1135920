"""The ``vformation train`` subcommand: Stable-Baselines3 baselines from the command line.

::

    vformation train controller ...   = python -m train.train_controller ...
    vformation train attacker ...     = python -m train.train_attacker ...
    vformation train selfplay ...     = python -m train.selfplay ...

The :mod:`train` package contributes this command to ``vformation``:
:func:`add_train_command` follows the ``add_NAME_command(subparsers)`` convention of
:mod:`vformation.cli` and is declared in ``pyproject.toml`` under the entry-point
group ``vformation.commands``, which :func:`vformation.cli.build_parser` reads. So
:mod:`train` imports :mod:`vformation` (it is a consumer of the composition layer)
and :mod:`vformation` never imports :mod:`train`. Stable-Baselines3 is an optional
dependency (``pip install vformation[rl]``): it is imported only when the command
runs, and its absence is reported as a missing dependency (exit status 1).
"""

from __future__ import annotations

import argparse
from typing import Any

from train.flags import add_selfplay_arguments, add_train_arguments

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

#: The examples of ``vformation train SIDE --help``, one block per side.
_SIDE_EXAMPLES = {
    "controller": "examples:\n"
    "  vformation train controller --env vformation/RemoveBirds-v0 \\\n"
    "      --env-kwargs '{\"removed\": [2]}' --timesteps 200000 --out runs/ppo\n"
    "  vformation train controller --algo sac --env vformation/RandomDisplacement-v0 \\\n"
    "      --env-kwargs '{\"M\": 0.5}' --reward log_j --action-scale 0.02 --out runs/sac_rdg\n"
    "  vformation smc --game rbg --remove 2 --controller sb3:runs/ppo/model.zip  # evaluate it",
    "attacker": "examples:\n"
    "  vformation train attacker --opponent mpc --env-kwargs '{\"M\": 1.0}' \\\n"
    "      --timesteps 20000 --out runs/attacker_mpc_M1\n"
    "  vformation train attacker --opponent ampc --opponent-options '{\"h_max\": 2}' \\\n"
    "      --timesteps 5000 --out runs/attacker_ampc\n"
    "  vformation smc --game ampc --M 1.0 --attacker sb3:runs/attacker_mpc_M1/model.zip",
    "selfplay": "examples:\n"
    "  vformation train selfplay --game ampc_attack --env-kwargs '{\"M\": 1.0}' --rounds 4 \\\n"
    "      --round-steps 50000 --out runs/selfplay\n"
    "  vformation train selfplay --game random_displacement --first attacker --rounds 2 \\\n"
    "      --round-steps 10000 --out runs/selfplay_rdg --overwrite",
}


def _import_train() -> Any:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            "vformation train needs Stable-Baselines3: pip install 'vformation[rl]'"
        ) from None
    import train.selfplay
    import train.training

    return train


def _single(role: str):
    def handler(args: argparse.Namespace) -> int:
        return _import_train().training.run_from_args(args, role)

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
    for role in ("controller", "attacker"):
        p = sides.add_parser(
            role,
            help=f"train a {role} against a scripted "
            + ("attacker" if role == "controller" else "controller"),
            description=f"Train a PPO/SAC {role}; saves model.zip + config.json in --out.",
            epilog=_SIDE_EXAMPLES[role],
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        add_train_arguments(p, role)
        p.set_defaults(handler=_single(role))
    p = sides.add_parser(
        "selfplay",
        help="alternate training of both sides on the two-player game",
        description="Alternate PPO/SAC training of a controller and an attacker (the other "
        "side frozen each round); saves each round's model and selfplay.json in --out.",
        epilog=_SIDE_EXAMPLES["selfplay"],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_selfplay_arguments(p)
    p.set_defaults(handler=_selfplay)


#: The name the issue asked for; the same function.
add_train_parser = add_train_command
