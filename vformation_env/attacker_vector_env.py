"""A Gymnasium vector environment of the attacker's side: ``K`` flocks against one
batched controller.

:class:`AttackerVectorEnv` is :class:`~vformation_env.gym_envs.AttackerEnv` for ``K``
flocks at once: the agent displaces birds in every flock (its action batched along a
first axis), the controller answers for all ``K`` flocks in one call, and one compiled
call advances them. It is what makes training an attacker cheap: against a planning
controller every step of every flock is a search (seconds), against a neural one the
whole batch costs about a millisecond.

The controller. A *batched controller* is any object with

``act_batch(observation) -> acc``
    ``observation`` the full observations of the ``K`` flocks, batched: ``pos``,
    ``vel`` ``(K, B, 2)`` float64, ``alive`` ``(K, B)`` int8, ``step`` and ``phase``
    ``(K,)`` int64 (in the collision game's spoofing channel ``pos`` is what the
    controller is shown, as for ``AttackerEnv``); ``acc`` the accelerations ``(K, B,
    2)`` in world units (the engine clips them onto ``rho ||v_i||``).

It must be a function of the observation alone (no state between calls, no
randomness): the environment never resets it. :class:`agents.neural.NeuralController`
and a deterministic :class:`agents.sb3.SB3Player` controller are; the composition
layer builds them by name (:func:`vformation.envs.make_attacker_vector_env`,
the ``vector_entry_point`` of the attacker ids: ``gymnasium.make_vec(
"vformation/AttackAMPC-v0", num_envs=K, opponent="distilled")``).

The games: those in which the attacker displaces birds (or, in the collision game's
``channel="bird"``, flies the adversarial bird); not the remove-birds game, whose one
move is better learned by the single environment.

Spaces, rewards (the negative of the controller's), the episode end and ``info`` are
those of :class:`~vformation_env.gym_envs.AttackerEnv` with the same options; autoreset
and rendering as :class:`~vformation_env.vector_env.FlockVectorEnv`. A flock's episode
equals the single environment's from the same start state against the same
controller (``tests/test_attacker_vector_env.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from vformation_env.engine import as_action
from vformation_env.games import GameSpec
from vformation_env.spaces import attacker_action_space
from vformation_env.vector_env import FlockVectorEnv

__all__ = ["AttackerVectorEnv", "check_batched_controller"]


def check_batched_controller(controller: Any) -> None:
    """Raise ValueError unless ``controller`` is a batched controller (module docstring)."""
    if not callable(getattr(controller, "act_batch", None)):
        raise ValueError(
            "controller must be a batched controller, with act_batch(observation) -> "
            f"(K, B, 2) accelerations, got {type(controller).__name__}"
        )
    role = getattr(controller, "role", "controller")
    if role != "controller":
        raise ValueError(f"the controller player has role {role!r}")


class AttackerVectorEnv(FlockVectorEnv):
    """``K`` games of the attacker's side against one batched controller (see the
    module docstring).

    Parameters
    ----------
    num_envs : int
        ``K >= 1``.
    game : str or GameSpec, default "ampc_attack"
        A game in which the attacker displaces birds (``"random_displacement"``,
        ``"ampc_attack"``, ``"energy"``, ``"heading"``, ``"collision"``).
    controller : batched controller
        The controller of every flock (``act_batch``, module docstring).
    render_mode, autoreset_mode, parallel
        As :class:`~vformation_env.vector_env.FlockVectorEnv`.
    **config
        ``obs_mode``, ``action_mode``, ``reward``, ``outcome_bonus``, game parameters
        and flock constants, as for :class:`~vformation_env.gym_envs.AttackerEnv`.

    Notes
    -----
    Actions are ``(K, 2 B)`` (normalized) or ``(K, B, 2)`` (raw); observations the
    true states' views, ``(K, 5 B + 4)`` (relative) or a dict of ``(K, ...)`` arrays.
    A step of a flock past its attack window ignores its action (the controller's
    recovery), as in the single environment.
    """

    agent_side = "attacker"

    def __init__(
        self,
        num_envs: int,
        game: str | GameSpec = "ampc_attack",
        controller: Any = None,
        *,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        parallel: bool = True,
        **config: Any,
    ) -> None:
        if controller is None:
            raise ValueError("AttackerVectorEnv needs a batched controller (controller=)")
        check_batched_controller(controller)
        self.controller = controller
        super().__init__(
            num_envs,
            game,
            render_mode=render_mode,
            autoreset_mode=autoreset_mode,
            parallel=parallel,
            **config,
        )
        self._acc_check = (self.num_envs, self.n_birds, 2)

    def _check_game(self, spec: GameSpec) -> None:
        if spec.removes_birds or attacker_action_space(spec, "raw") is None:
            raise ValueError(
                "the attacker's vector environment plays the games in which the attacker "
                f"displaces birds, not {spec.name!r}: use gymnasium.make for its move"
            )

    def _single_action_space(self) -> Any:
        return attacker_action_space(self.game_spec, self.options.action_mode)

    def _advance(self, actions: np.ndarray, active: np.ndarray | None) -> np.ndarray:
        b = self._batch
        observation = b.full_observations(seen=True)
        acc = as_action(
            "the batched controller's accelerations",
            self.controller.act_batch(observation),
            self._acc_check,
        )
        b.advance(np.ascontiguousarray(acc), actions, active)
        return -b.reward
