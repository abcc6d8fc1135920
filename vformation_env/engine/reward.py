"""The controller's reward for a change of ``J``: one definition for the compiled step,
the removal step and the training wrappers.

The modes and their constants are described in :mod:`vformation_env.engine.options`
(``reward="log_j"`` or ``"j"``). In the compiled kernels the mode is a number,
``log_scale``: :data:`LOG_J_SCALE` for ``"log_j"``, ``0`` for the raw ``"j"``.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["LOG_J_EPS", "LOG_J_SCALE", "REWARD_MODES", "change_reward", "j_reward", "log_scale"]

#: The reward modes of :class:`~vformation_env.engine.options.EnvOptions`.
REWARD_MODES = ("log_j", "j")
#: ``eps`` of the ``"log_j"`` reward: ``log(J + eps)`` stays finite at ``J = 0``.
LOG_J_EPS = 1e-4
#: ``c`` of the ``"log_j"`` reward, ``1 / log(1 / eps)``: ``J`` from 1 to 0 earns 1.
LOG_J_SCALE = 1.0 / math.log(1.0 / LOG_J_EPS)


def log_scale(mode: str) -> float:
    """The kernels' number for a reward mode: :data:`LOG_J_SCALE` or ``0.0`` (raw)."""
    if mode == "log_j":
        return LOG_J_SCALE
    if mode == "j":
        return 0.0
    raise ValueError(f"reward must be one of {REWARD_MODES}, got {mode!r}")


@numba.njit(cache=True, nogil=True, inline="always")
def change_reward(scale: float, j_old: float, j_new: float) -> float:
    """Reward of ``J`` going from ``j_old`` to ``j_new``, without the outcome bonus:
    ``scale * (log(j_old + eps) - log(j_new + eps))``, or ``j_old - j_new`` when
    ``scale == 0``."""
    if scale == 0.0:
        return j_old - j_new
    return scale * (math.log(j_old + LOG_J_EPS) - math.log(j_new + LOG_J_EPS))


@numba.njit(cache=True, nogil=True)
def _change_rewards(scale, j_before, j_after, out):
    for k in range(out.shape[0]):
        out[k] = change_reward(scale, j_before[k], j_after[k])


def j_reward(
    mode: str, j_before: NDArray[np.float64], j_after: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The controller's reward for ``J`` going from ``j_before`` to ``j_after``, without
    the outcome bonus, exactly as the compiled step computes it.

    Parameters
    ----------
    mode : {"log_j", "j"}
        See :mod:`vformation_env.engine.options`.
    j_before, j_after : ndarray, shape ``(K,)``
        Finite and ``>= 0`` (a step whose ``J`` is undefined is the engine's case).

    Returns
    -------
    ndarray, shape ``(K,)``
        ``LOG_J_SCALE * (log(j_before + eps) - log(j_after + eps))`` or
        ``j_before - j_after``.
    """
    scale = log_scale(mode)
    before = np.ascontiguousarray(j_before, dtype=np.float64).reshape(-1)
    after = np.ascontiguousarray(j_after, dtype=np.float64).reshape(-1)
    if before.shape != after.shape:
        raise ValueError(
            f"j_before and j_after must have the same shape, got {before.shape} and {after.shape}"
        )
    out = np.empty_like(before)
    _change_rewards(scale, before, after, out)
    return out
