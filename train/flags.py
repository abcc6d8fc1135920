"""Command-line flags of the training scripts (importable without Stable-Baselines3).

:func:`add_train_arguments` (single-agent runs, :mod:`train.train_controller`,
:mod:`train.train_attacker`) and :func:`add_selfplay_arguments` (:mod:`train.selfplay`)
are shared with ``vformation train`` (:mod:`train.cli`), so that
``vformation --help`` works where SB3 is not installed.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from vformation.argtypes import nonnegative_int, positive_int

__all__ = [
    "ALGOS",
    "ATTACKER_IDS",
    "LEARNERS",
    "CONTROLLER_IDS",
    "REWARDS",
    "SELFPLAY_GAMES",
    "VEC_ENVS",
    "add_selfplay_arguments",
    "add_train_arguments",
]

ALGOS = ("ppo", "sac")
VEC_ENVS = ("auto", "dummy", "subproc", "sync", "vector")
REWARDS = ("log_j", "env")
#: Who runs PPO's loop (:class:`train.config.TrainConfig` ``learner``).
LEARNERS = ("sb3", "batched")
#: How the end of a game's budget reaches the learner (:class:`train.config.TrainConfig`).
BUDGET_ENDS = ("terminal", "bootstrap")
CONTROLLER_IDS = (
    "vformation/Reach-v0",
    "vformation/RemoveBirds-v0",
    "vformation/RandomDisplacement-v0",
    "vformation/AMPCAttack-v0",
)
ATTACKER_IDS = ("vformation/AttackAMPC-v0",)
SELFPLAY_GAMES = ("random_displacement", "ampc_attack")


def _json_of(text: str, kind: type, what: str) -> Any:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"not JSON: {err}") from None
    if not isinstance(value, kind):
        raise argparse.ArgumentTypeError(f"must be {what}")
    return value


def _json_object(text: str) -> dict[str, Any]:
    return _json_of(text, dict, "a JSON object, e.g. '{\"M\": 1.0}'")


def _json_list(text: str) -> list[Any]:
    return _json_of(text, list, "a JSON list, e.g. '[{\"env_id\": ...}]'")


def add_train_arguments(parser: argparse.ArgumentParser, role: str) -> None:
    """The flags of a single-agent training run for ``role`` (defaults per side)."""
    ids = CONTROLLER_IDS if role == "controller" else ATTACKER_IDS
    default_id = "vformation/RemoveBirds-v0" if role == "controller" else ATTACKER_IDS[0]
    parser.add_argument("--algo", choices=ALGOS, default="ppo", help="ppo (default) or sac")
    parser.add_argument("--env", choices=ids, default=default_id, help=f"id (default {default_id})")
    parser.add_argument(
        "--timesteps", type=positive_int, default=100_000, help="environment steps (100000)"
    )
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed (0)")
    parser.add_argument(
        "--env-kwargs",
        type=_json_object,
        default={},
        metavar="JSON",
        help="gymnasium.make keyword arguments, e.g. '{\"removed\": [4]}', '{\"M\": 1.0}'",
    )
    if role == "attacker":
        parser.add_argument(
            "--opponent",
            default="mpc",
            help="the scripted controller: mpc (default: fixed horizon 1, the cheaper), "
            "ampc, zero, or sb3:PATH (a saved model: unpickled by Stable-Baselines3, which "
            "can run code stored in it, so load only models you trust)",
        )
        parser.add_argument(
            "--opponent-options",
            type=_json_object,
            default={},
            metavar="JSON",
            help="its options, e.g. '{\"h_max\": 2}' or '{\"beta\": 5}'",
        )
    parser.add_argument(
        "--n-envs",
        type=positive_int,
        default=None,
        help="environments stepped together (default: 1024 for PPO on the vector path, else "
        + ("8)" if role == "controller" else "2)"),
    )
    parser.add_argument(
        "--vec-env",
        choices=VEC_ENVS,
        default="auto" if role == "controller" else None,
        help="dummy, subproc (one process each), sync (Gymnasium SyncVectorEnv), vector "
        "(the id's own vector env: all flocks in one compiled call, with its own PPO "
        "preset), auto (vector for the ids that have one, else dummy); default "
        + (
            "auto"
            if role == "controller"
            else "vector against a batched controller (--opponent distilled or nn:PATH), "
            "else subproc (a planning controller runs in a process per environment)"
        ),
    )
    parser.add_argument(
        "--hyperparams",
        type=_json_object,
        default={},
        metavar="JSON",
        help="SB3 algorithm keyword arguments, e.g. '{\"learning_rate\": 1e-4}'",
    )
    parser.add_argument(
        "--policy-kwargs",
        type=_json_object,
        default={},
        metavar="JSON",
        help="SB3 policy_kwargs, e.g. '{\"net_arch\": [128, 128]}'",
    )
    parser.add_argument("--out", required=True, help="output directory (model.zip, config.json)")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a model already saved in --out (otherwise that is an error)",
    )
    parser.add_argument("--progress-bar", action="store_true", help="a progress bar on stderr")
    parser.add_argument("--tensorboard", metavar="DIR", help="also log for TensorBoard here")
    parser.add_argument(
        "--eval-freq",
        type=nonnegative_int,
        default=0,
        help="evaluate every N timesteps (0: only at the end)",
    )
    parser.add_argument(
        "--eval-episodes",
        type=nonnegative_int,
        default=50 if role == "controller" else 10,
        help="episodes per evaluation (controller 50, attacker 10)",
    )
    parser.add_argument(
        "--reward",
        choices=REWARDS,
        default="env",
        help="training reward: env (default: the environment's, decrease of J plus the "
        "outcome bonus) or log_j (decrease of log(J + eps) plus the bonus)",
    )
    parser.add_argument(
        "--reward-eps", type=float, default=1e-4, help="eps of the log_j reward (1e-4)"
    )
    parser.add_argument(
        "--action-scale",
        type=float,
        default=1.0,
        help="the environment receives action_scale * u for the model's u in [-1, 1] "
        "(e.g. 0.2: at most 20%% of the control bound per step); (0, 1], default 1",
    )
    parser.add_argument(
        "--budget-end",
        choices=BUDGET_ENDS,
        default="terminal",
        help="the end of a game's budget as a terminal state (default: the game is "
        "decided there, nothing is bootstrapped) or SB3's bootstrap of a truncation",
    )
    parser.add_argument(
        "--learner",
        choices=LEARNERS,
        default="sb3",
        help="sb3 (default): SB3's learn loop; batched: the same PPO on the vector "
        "environment's arrays (train.batched_ppo; PPO, --vec-env vector or auto, "
        "--reward env), 1.3 to 1.4 times faster (docs/rl.md)",
    )
    parser.add_argument(
        "--mix",
        type=_json_list,
        default=[],
        metavar="JSON",
        help="more games in the same rollouts (--learner batched): a JSON list of "
        '{"env_id": ..., "env_kwargs": {...}, "n_envs": N}, e.g. '
        + (
            '\'[{"env_id": "vformation/RandomDisplacement-v0", "env_kwargs": '
            '{"M": 0.75}, "n_envs": 128}]\''
            if role == "controller"
            else '\'[{"env_id": "vformation/AttackAMPC-v0", "env_kwargs": {"M": 1.0, '
            '"opponent": "nn:PATH"}, "n_envs": 128}]\' (other batched controllers)'
        )
        + "; evaluations play --env's game",
    )
    if role == "controller":
        parser.add_argument(
            "--init",
            dest="init_from",
            default=None,
            metavar="DIR",
            help="start PPO from a distilled per-bird model directory (vformation distill "
            "--arch per_bird): the policy's action mean is that network, the critic a fresh "
            "MLP; the fine-tuned network is also saved as DIR-format OUT/actor (nn:OUT/actor "
            "plays it at any flock size). Use --action-scale 1",
        )
    parser.add_argument(
        "--resume",
        dest="resume_from",
        default=None,
        metavar="PATH",
        help="continue a model saved by `vformation train` (its directory or model.zip): "
        "its network, optimiser state and hyper-parameters (--hyperparams override them), "
        "for --timesteps more steps; the same side, --algo and --action-scale, no "
        "--policy-kwargs. --out gets the continued model (it may be PATH's directory "
        "with --overwrite)",
    )
    parser.add_argument(
        "--max-wall-time",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop learning after this many seconds (evaluations included), then save "
        "and evaluate as at the end; --timesteps stays the upper bound",
    )
    parser.add_argument("--device", default="cpu", help="torch device (cpu)")
    parser.add_argument(
        "--torch-threads",
        type=positive_int,
        default=1,
        help="torch threads while training (1; with more, set OMP_WAIT_POLICY=passive)",
    )
    parser.add_argument("--quiet", action="store_true", help="no logger tables on stdout")


def add_selfplay_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of :func:`selfplay`."""
    parser.add_argument("--game", choices=SELFPLAY_GAMES, default="ampc_attack")
    parser.add_argument(
        "--env-kwargs", type=_json_object, default={}, metavar="JSON", help="e.g. '{\"M\": 1.0}'"
    )
    parser.add_argument("--algo", choices=ALGOS, default="ppo")
    parser.add_argument("--rounds", type=positive_int, default=4, help="training rounds (4)")
    parser.add_argument(
        "--round-steps", type=positive_int, default=50_000, help="timesteps per round (50000)"
    )
    parser.add_argument("--n-envs", type=positive_int, default=8, help="games stepped together")
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    parser.add_argument(
        "--first", choices=("controller", "attacker"), default="controller", help="round 0's side"
    )
    parser.add_argument(
        "--scripted-controller", default="mpc", help="starter/evaluation controller (mpc)"
    )
    parser.add_argument(
        "--scripted-attacker", default="random", help="starter/evaluation attacker (random)"
    )
    parser.add_argument(
        "--eval-episodes", type=nonnegative_int, default=20, help="games per evaluation (20)"
    )
    parser.add_argument("--hyperparams", type=_json_object, default={}, metavar="JSON")
    parser.add_argument("--reward", choices=REWARDS, default="env", help="as for train (env)")
    parser.add_argument(
        "--action-scale", type=float, default=1.0, help="as for train, both sides (1)"
    )
    parser.add_argument("--policy-kwargs", type=_json_object, default={}, metavar="JSON")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a self-play run already saved in --out (otherwise that is an error)",
    )
