"""The symmetric per-bird policy behind a Gaussian head, for PPO fine-tuning on the learning view.

:class:`PerBirdActorCriticPolicy` is a Stable-Baselines3 ``ActorCriticPolicy`` whose
action mean is a :class:`~agents.neural.PerBirdPolicy` (``docs/distill.md``): the
distilled network, with its weights, is the actor, so that PPO starts from what
behaviour cloning and DAgger learned instead of from noise (``vformation train
controller --init DIR``, :class:`train.config.TrainConfig` ``init_from``). The critic is
a plain MLP on the same view; the standard deviation is SB3's state-independent
``log_std``.

How the actor reads the learning view (``docs/model.md``; :mod:`vformation_env.spaces`):
the view holds each bird's position relative to the centroid and its velocity, both
in the flock's mean-heading frame, scaled by ``POS_SCALE`` and ``VEL_SCALE``, its
alive flag, then ``t / T`` and the one-hot phase. The per-bird policy is translation-
and rotation-equivariant, so fed the unscaled positions and velocities of that frame it
returns the accelerations in that frame, and ``a_i / (rho ||v_i||)`` is exactly the
normalized action the environment decodes (``a_i = rho ||v_i|| Q^T u_i``). The model
therefore plays with ``action_scale = 1``.

:func:`export_actor` writes the actor as an ordinary model directory
(``model.json`` + ``weights.pt``, :func:`agents.neural.save_policy`): ``--controller
nn:DIR`` plays it at any flock size, through the NumPy copy of the network.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from agents.neural import PerBirdPolicy, load_policy, save_policy
from vformation_env.spaces import POS_SCALE, VEL_SCALE

__all__ = [
    "PerBirdActorCriticPolicy",
    "actor_spec",
    "decode_view",
    "export_actor",
]

#: Keys of the ``actor`` policy keyword: what rebuilds the per-bird network (and,
#: optionally, ``neighbours``: absent in the models saved before it existed).
ACTOR_KEYS = ("hidden", "centred", "normalisation", "rho", "n_birds")


def decode_view(obs: torch.Tensor, n_birds: int) -> tuple[torch.Tensor, ...]:
    """The per-bird policy's inputs from a batch of learning views.

    Parameters
    ----------
    obs : tensor, shape ``(N, 5 B + 4)``
        Relative views (:func:`vformation_env.spaces.relative_observation`).
    n_birds : int
        ``B``.

    Returns
    -------
    pos, vel : tensor ``(N, B, 2)``
        Positions (relative to the centroid) and velocities in the mean-heading
        frame, in world units.
    alive : bool tensor ``(N, B)``
    t_frac : tensor ``(N,)``
        ``t / T``.
    attacking : tensor ``(N,)``
        1 in the attack window (phase 1), else 0.
    """
    birds = obs[:, : 5 * n_birds].reshape(obs.shape[0], n_birds, 5)
    tail = 5 * n_birds
    return (
        birds[..., 0:2] * POS_SCALE,
        birds[..., 2:4] * VEL_SCALE,
        birds[..., 4] > 0.5,
        obs[:, tail],
        obs[:, tail + 2],
    )


class _PerBirdExtractor(nn.Module):
    """SB3's ``mlp_extractor``: the actor's latent *is* the normalized action mean
    ``(N, 2 B)``; the critic's is an MLP's last hidden layer."""

    def __init__(
        self,
        n_birds: int,
        obs_dim: int,
        actor: PerBirdPolicy,
        rho: float,
        critic_arch: list[int],
        activation_fn: type[nn.Module],
    ) -> None:
        super().__init__()
        self.n_birds = n_birds
        self.actor = actor
        self.rho = float(rho)
        layers: list[nn.Module] = []
        last = obs_dim
        for width in critic_arch:
            layers += [nn.Linear(last, width), activation_fn()]
            last = width
        self.critic = nn.Sequential(*layers)
        self.latent_dim_pi = 2 * n_birds
        self.latent_dim_vf = last

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        pos, vel, alive, t_frac, attacking = decode_view(features, self.n_birds)
        acc = self.actor(pos, vel, alive, t_frac, attacking, self.rho)  # float64, (N, B, 2)
        bound = self.rho * torch.linalg.vector_norm(vel.double(), dim=-1, keepdim=True)
        u = torch.where(bound > 0, acc / torch.where(bound > 0, bound, 1.0), 0.0)
        return u.reshape(features.shape[0], -1).to(features.dtype)

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.critic(features)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)


class PerBirdActorCriticPolicy(ActorCriticPolicy):
    """PPO's policy with a :class:`~agents.neural.PerBirdPolicy` as the action mean.

    Parameters
    ----------
    observation_space : gymnasium.spaces.Box
        The learning view, ``(5 B + 4,)``.
    action_space : gymnasium.spaces.Box
        Normalized accelerations, ``(2 B,)``.
    lr_schedule : callable
    actor : mapping
        :func:`actor_spec` of the per-bird network: ``hidden``, ``centred``, its input
        ``normalisation`` (kept here because the network's normalisation buffers are
        not in its ``state_dict``), ``rho`` and ``n_birds`` (trained on, recorded).
    net_arch : list of int, optional
        Hidden widths of the critic, default ``[64, 64]``.
    **kwargs
        The rest of ``ActorCriticPolicy``'s keywords (``log_std_init``, ...).
        ``ortho_init`` defaults to False: it would overwrite the actor's weights only
        if they were loaded before the policy was built, but a critic initialised by
        torch's default learns as well here.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Any,
        actor: Mapping[str, Any],
        net_arch: list[int] | None = None,
        ortho_init: bool = False,
        **kwargs: Any,
    ) -> None:
        if not isinstance(actor, Mapping) or set(ACTOR_KEYS) - set(actor):
            raise ValueError(f"actor must be a mapping with the keys {list(ACTOR_KEYS)}")
        shape = observation_space.shape
        if shape is None or len(shape) != 1 or (shape[0] - 4) % 5 or shape[0] < 14:
            raise ValueError(
                f"the per-bird policy reads the learning view (5 B + 4,), got shape {shape}"
            )
        n_birds = (shape[0] - 4) // 5
        if action_space.shape != (2 * n_birds,):
            raise ValueError(
                f"the per-bird policy gives normalized accelerations (2 B,) = ({2 * n_birds},), "
                f"got action shape {action_space.shape}"
            )
        if isinstance(net_arch, dict) or (
            net_arch is not None and not all(isinstance(w, int) and w > 0 for w in net_arch)
        ):
            raise ValueError(
                f"net_arch is the critic's widths, a list of ints > 0; got {net_arch!r}"
            )
        self.actor_spec = dict(actor)
        self._n_birds = n_birds
        self._critic_arch = [64, 64] if net_arch is None else list(net_arch)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=self._critic_arch,
            ortho_init=ortho_init,
            **kwargs,
        )

    def _build_mlp_extractor(self) -> None:
        spec = self.actor_spec
        actor = PerBirdPolicy(
            spec["hidden"], spec["n_birds"], spec["centred"], spec.get("neighbours")
        )
        actor.load_normalisation(spec["normalisation"])
        self.mlp_extractor = _PerBirdExtractor(
            self._n_birds,
            self.features_dim,
            actor,
            spec["rho"],
            self._critic_arch,
            self.activation_fn,
        )

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        # the actor's output is the mean itself: no linear layer after it
        self.action_net = nn.Identity()
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(actor=self.actor_spec, net_arch=self._critic_arch)
        return data

    @property
    def per_bird(self) -> PerBirdPolicy:
        """The actor network."""
        return self.mlp_extractor.actor


def actor_spec(path: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """``(actor keyword, state_dict)`` of a per-bird model directory (``nn:DIR``).

    Raises
    ------
    ValueError
        If the directory holds no model, or a model of another architecture.
    """
    policy, header = load_policy(path)
    if header["arch"] != "per_bird":
        raise ValueError(
            f"init_from: {path} holds a {header['arch']!r} model; PPO fine-tuning starts "
            f"from a 'per_bird' one (vformation distill --arch per_bird)"
        )
    spec = {
        "hidden": int(header["hidden"]),
        "centred": bool(header.get("centred", False)),
        "normalisation": header["normalisation"],
        "rho": float(header["rho"]),
        "n_birds": header["n_birds"],
        "neighbours": header.get("neighbours"),
    }
    return spec, policy.state_dict()


def export_actor(
    policy: PerBirdActorCriticPolicy,
    path: str | os.PathLike[str],
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write the policy's actor as a model directory (:func:`agents.neural.save_policy`)."""
    return save_policy(policy.per_bird, path, policy.actor_spec["rho"], extra)
