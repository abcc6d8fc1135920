"""Several vector environments of one side stepped as one batch: games mixed in one rollout.

:class:`MixedVectorEnv` puts the flocks of several vector environments (typically
:class:`~vformation_env.vector_env.FlockVectorEnv` of different games, say RBG and RDG,
with the same flock size and view) one after the other in one batch: ``step(actions)``
gives each environment its slice of ``actions`` and returns the concatenated
observations, rewards, flags and info. One learner then learns one policy for all the
games at once (``vformation train controller --mix``), as it would from one game.

The environments must have equal single observation and action spaces and the same
autoreset mode (what a learner relies on). ``info`` is merged key by key: arrays are
concatenated along the batch axis, nested dicts (``final_info``) merged the same way;
a key that only some environments return this step (``final_obs`` where only some
flocks finished) is filled for the others with its empty value (``None`` in object
arrays, ``False`` for masks, zeros otherwise), so every array has ``num_envs`` entries.
Environment ``j`` is reset with ``seed + j``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space

__all__ = ["MixedVectorEnv"]


def _same_space(a: spaces.Space, b: spaces.Space) -> bool:
    if isinstance(a, spaces.Box) and isinstance(b, spaces.Box):
        return (
            a.shape == b.shape
            and a.dtype == b.dtype
            and np.array_equal(a.low, b.low)
            and np.array_equal(a.high, b.high)
        )
    return a == b


def _empty_like(template: Any, n: int) -> Any:
    """``n`` empty entries shaped like ``template``'s (a batched array or dict)."""
    if isinstance(template, dict):
        return {k: _empty_like(v, n) for k, v in template.items()}
    arr = np.asarray(template)
    if arr.dtype == object:
        return np.full((n, *arr.shape[1:]), None, dtype=object)
    return np.zeros((n, *arr.shape[1:]), dtype=arr.dtype)


def _merge(infos: Sequence[dict[str, Any]], sizes: Sequence[int]) -> dict[str, Any]:
    """The infos of the environments as one batched info of ``sum(sizes)`` entries."""
    keys: list[str] = []
    for info in infos:
        keys += [k for k in info if k not in keys]
    out: dict[str, Any] = {}
    for key in keys:
        template = next(info[key] for info in infos if key in info)
        parts = [
            info.get(key, _empty_like(template, n)) for info, n in zip(infos, sizes, strict=True)
        ]
        if isinstance(template, dict):
            out[key] = _merge(parts, sizes)
        else:
            arrays = [np.asarray(p) for p in parts]
            if any(a.dtype == object for a in arrays):
                arrays = [a.astype(object) for a in arrays]
            out[key] = np.concatenate(arrays)
    return out


class MixedVectorEnv(VectorEnv):
    """The flocks of ``envs`` as one vector environment (see the module docstring).

    Parameters
    ----------
    envs : sequence of gymnasium.vector.VectorEnv
        At least one; equal ``single_observation_space`` and ``single_action_space``,
        the same ``metadata["autoreset_mode"]``. The mixed environment owns them
        (``close`` closes them).

    Attributes
    ----------
    parts : list of VectorEnv
        The environments (not ``envs``: that name means one environment per entry in
        Gymnasium's ``SyncVectorEnv``, and adapters look for it).
    slices : list of slice
        The entries of the batch that belong to each environment.
    agent_side : str or None
        ``"controller"`` or ``"attacker"``: the side of every part (they must agree).
    """

    def __init__(self, envs: Sequence[VectorEnv]) -> None:
        envs = list(envs)
        if not envs:
            raise ValueError("envs must hold at least one vector environment")
        first = envs[0]
        for j, env in enumerate(envs[1:], start=1):
            for name in ("single_observation_space", "single_action_space"):
                if not _same_space(getattr(env, name), getattr(first, name)):
                    raise ValueError(
                        f"envs[{j}].{name} is {getattr(env, name)}, envs[0]'s is "
                        f"{getattr(first, name)}: mixed games need the same flock size and view"
                    )
            if getattr(env, "agent_side", None) != getattr(first, "agent_side", None):
                raise ValueError(
                    f"envs[{j}] is the {getattr(env, 'agent_side', None)}'s side, envs[0] the "
                    f"{getattr(first, 'agent_side', None)}'s: mixed games need one side"
                )
            if env.metadata.get("autoreset_mode") != first.metadata.get("autoreset_mode"):
                raise ValueError(
                    f"envs[{j}] resets in {env.metadata.get('autoreset_mode')}, envs[0] in "
                    f"{first.metadata.get('autoreset_mode')}: the autoreset modes must agree"
                )
        self.parts = envs
        #: The side the agent plays in every part (None if the parts do not say).
        self.agent_side = getattr(first, "agent_side", None)
        self.sizes = [int(e.num_envs) for e in envs]
        bounds = np.cumsum([0, *self.sizes])
        self.slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self.num_envs = int(bounds[-1])
        self.metadata = dict(first.metadata)
        self.render_mode = None
        self.single_observation_space = first.single_observation_space
        self.single_action_space = first.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every environment (environment ``j`` with ``seed + j``)."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
            raise ValueError(f"seed must be an integer or None, got {seed!r}")
        results = [
            env.reset(seed=None if seed is None else int(seed) + j, options=options)
            for j, env in enumerate(self.parts)
        ]
        obs = np.concatenate([r[0] for r in results])
        return obs, _merge([r[1] for r in results], self.sizes)

    def step(self, actions: Any) -> tuple[np.ndarray, ...]:
        """Step each environment on its slice of ``actions`` ``(num_envs, ...)``."""
        actions = np.asarray(actions)
        if actions.shape[:1] != (self.num_envs,):
            raise ValueError(
                f"actions must have {self.num_envs} rows (one per flock), got shape {actions.shape}"
            )
        outs = [env.step(actions[s]) for env, s in zip(self.parts, self.slices, strict=True)]
        obs, rewards, terminated, truncated = (
            np.concatenate([o[k] for o in outs]) for k in range(4)
        )
        return obs, rewards, terminated, truncated, _merge([o[4] for o in outs], self.sizes)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.parts:
            env.close(**kwargs)
