"""Trained Stable-Baselines3 policies as players, and the learning view's conversions.

A model trained by :mod:`train` acts on the environments' *learning view*
(``obs_mode="relative"``, ``action_mode="normalized"``, :mod:`vformation_env.spaces`):
a flat float32 vector of the flock relative to its centroid in its mean-heading frame,
and actions in ``[-1, 1]`` read in that frame. The match loop and the SMC harness give
a player the *full* observation dict and expect actions in world units. The functions
here convert between the two exactly as the environments do, so a model plays the same
game in training and in evaluation:

* :func:`learning_view` — full observation -> ``(view, frame)``: the view the
  environment would have returned (the same compiled kernel, bit for bit) and the unit
  mean heading ``(cos, sin)`` the actions are read in;
* :func:`decode_acceleration` / :func:`encode_acceleration` — normalized controller
  action ``(2 B,)`` <-> accelerations ``(B, 2)``: ``a_i = rho ||v_i|| Q^T u_i``, scaled
  back onto the control bound if ``||u_i|| > 1``;
* :func:`decode_displacement` / :func:`encode_displacement` — normalized attacker
  action ``(2 B,)`` <-> displacements ``(B, 2)``: ``d_i = M Q^T u_i`` (the game then
  keeps the ``R`` largest, each at most ``M``);
* :func:`removal_mask` / :func:`removal_scores` — RBG attacker scores ``(B,)`` <->
  removal mask: the ``R`` birds in the flock with the highest scores (ties: lower
  index first);
* :func:`world_flock` — the inverse of the view's positions and velocities, given the
  centroid and the frame it removed.

Each decode/encode pair is an exact inverse where the encoding is one-to-one: inside
the unit disc per bird (outside it the bound scales the action back), for birds in the
flock with non-zero speed, and for views that were not clipped (``|entry| < 10``).

:class:`SB3Player` loads a saved model (``model.zip`` with the ``config.json``
:mod:`train` writes beside it) and implements the policy API of
:mod:`vformation_env.players`, so ``vformation smc --controller sb3:PATH`` and
``--attacker sb3:PATH`` evaluate it like AMPC.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vformation_env.games import GameSpec
from vformation_env.players import (
    PHASE_REMOVE,
    Observation,
    unpack_batched_observation,
    unpack_observation,
)
from vformation_env.spaces import (
    POS_SCALE,
    VEL_SCALE,
    decode_accelerations,
    decode_accelerations_batch,
    decode_displacements,
    relative_observation_size,
    relative_view_kernel,
    relative_views_kernel,
)

__all__ = [
    "LEARNING_VIEW",
    "LEGACY_VIEW",
    "SB3Player",
    "decode_acceleration",
    "decode_displacement",
    "encode_acceleration",
    "encode_displacement",
    "learning_view",
    "load_config",
    "removal_mask",
    "removal_scores",
    "resolve_model_path",
    "world_flock",
]

#: The environment options every model of this project is trained with: the
#: environments' defaults (:class:`~vformation_env.engine.EnvOptions`), which
#: ``config.json`` records.
LEARNING_VIEW: dict[str, str] = {"obs_mode": "relative", "action_mode": "normalized"}

#: The view a ``config.json`` without ``obs_mode``/``action_mode`` means: the
#: environments' defaults before the learning view became the default.
LEGACY_VIEW: dict[str, str] = {"obs_mode": "full", "action_mode": "normalized"}

#: Name of the training configuration saved beside ``model.zip``.
CONFIG_NAME = "config.json"


# ------------------------------------------------------------------------ the view
def learning_view(
    observation: Observation, max_steps: int
) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """The environments' relative view of a full observation, and its heading frame.

    Parameters
    ----------
    observation : dict
        The players' full observation (``pos``, ``vel`` ``(B, 2)``, ``alive``,
        ``step``, ``phase``).
    max_steps : int
        The game's budget ``T`` (the view holds ``t / T``), ``>= 1``.

    Returns
    -------
    view : ndarray of float32, shape ``(5 B + 4,)``
        Exactly what ``ControllerEnv(..., obs_mode="relative")`` returns in that state.
    frame : ndarray of float64, shape ``(2,)``
        ``(cos, sin)`` of the flock's mean heading (``(1, 0)`` if the mean velocity is
        zero): the rotation ``Q`` of the view and of the normalized actions.
    """
    pos, vel, alive, step, phase = unpack_observation(observation)
    if pos.ndim != 2 or pos.shape[1] != 2 or vel.shape != pos.shape:
        raise ValueError(f"pos and vel must have shape (B, 2), got {pos.shape} and {vel.shape}")
    if alive.shape != pos.shape[:1]:
        raise ValueError(f"alive must have shape ({pos.shape[0]},), got {alive.shape}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if phase not in (0, 1, 2):
        raise ValueError(f"phase must be 0, 1 or 2, got {phase!r}")
    view = np.empty(relative_observation_size(pos.shape[0]), dtype=np.float32)
    frame = np.empty(2)
    relative_view_kernel(
        np.ascontiguousarray(pos),
        np.ascontiguousarray(vel),
        np.ascontiguousarray(alive),
        float(step) / max_steps,
        int(phase),
        view,
        frame,
    )
    return view, frame


def world_flock(
    view: ArrayLike, centroid: ArrayLike, frame: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Positions, velocities and the flock mask back from a relative view.

    Parameters
    ----------
    view : array_like, shape ``(5 B + 4,)``
    centroid : array_like, shape ``(2,)``
        The mean position of the birds in the flock (what the view subtracted).
    frame : array_like, shape ``(2,)``
        ``(cos, sin)`` returned by :func:`learning_view`.

    Returns
    -------
    pos, vel : ndarray, shape ``(B, 2)``
        Zero for removed birds (the view does not keep them).
    alive : bool ndarray, shape ``(B,)``
    """
    v = np.asarray(view, dtype=np.float64)
    if v.ndim != 1 or (v.size - 4) % 5 or v.size < 9:
        raise ValueError(f"view must have shape (5 B + 4,), got {v.shape}")
    birds = v[: v.size - 4].reshape(-1, 5)
    c, s = np.asarray(frame, dtype=np.float64)
    alive = birds[:, 4] > 0.5
    rel_pos = birds[:, 0:2] * POS_SCALE
    rel_vel = birds[:, 2:4] * VEL_SCALE
    pos = _rotate_back(rel_pos, c, s) + np.asarray(centroid, dtype=np.float64)
    vel = _rotate_back(rel_vel, c, s)
    pos[~alive] = 0.0
    vel[~alive] = 0.0
    return pos, vel, alive


def _rotate_back(u: NDArray[np.float64], c: float, s: float) -> NDArray[np.float64]:
    """``Q^T u`` row by row (heading frame -> world)."""
    return np.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], axis=1)


def _rotate(u: NDArray[np.float64], c: float, s: float) -> NDArray[np.float64]:
    """``Q u`` row by row (world -> heading frame)."""
    return np.stack([c * u[:, 0] + s * u[:, 1], c * u[:, 1] - s * u[:, 0]], axis=1)


def _pairs(name: str, action: ArrayLike, n_birds: int) -> NDArray[np.float64]:
    u = np.asarray(action, dtype=np.float64)
    if u.size != 2 * n_birds:
        raise ValueError(f"{name} must have 2 B = {2 * n_birds} entries, got shape {u.shape}")
    u = u.reshape(n_birds, 2)
    if not np.all(np.isfinite(u)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return u


# ---------------------------------------------------------------- the controller
def decode_acceleration(
    action: ArrayLike, vel: ArrayLike, alive: ArrayLike, frame: ArrayLike, rho: float
) -> NDArray[np.float64]:
    """Accelerations from a normalized controller action, as the environments read it.

    Parameters
    ----------
    action : array_like, shape ``(2 B,)``
        ``u``; bird ``i``'s pair is entries ``2 i, 2 i + 1``, in the heading frame.
    vel : array_like, shape ``(B, 2)``
        Velocities at the decision (length per step).
    alive : array_like of bool, shape ``(B,)``
    frame : array_like, shape ``(2,)``
        ``(cos, sin)`` of :func:`learning_view`.
    rho : float
        Control bound factor.

    Returns
    -------
    ndarray, shape ``(B, 2)``
        ``a_i = rho ||v_i|| Q^T u_i``, scaled back onto ``||a_i|| <= rho ||v_i||``;
        zero for removed birds.
    """
    vel_a = np.ascontiguousarray(vel, dtype=np.float64)
    u = np.ascontiguousarray(_pairs("action", action, vel_a.shape[0]))
    c, s = np.asarray(frame, dtype=np.float64)
    acc = np.empty_like(u)
    alive_a = np.ascontiguousarray(alive, dtype=bool)
    decode_accelerations(u, vel_a, alive_a, float(c), float(s), float(rho), acc)
    return acc


def encode_acceleration(
    acc: ArrayLike, vel: ArrayLike, alive: ArrayLike, frame: ArrayLike, rho: float
) -> NDArray[np.float32]:
    """The normalized controller action that :func:`decode_acceleration` maps to ``acc``.

    Parameters
    ----------
    acc, vel : array_like, shape ``(B, 2)``
    alive : array_like of bool, shape ``(B,)``
    frame : array_like, shape ``(2,)``
    rho : float

    Returns
    -------
    ndarray of float32, shape ``(2 B,)``
        ``u_i = Q a_i / (rho ||v_i||)``, clipped into ``[-1, 1]``; zero for removed
        birds and birds at zero speed. Exact inverse for accelerations within the bound
        whose ``u_i`` lies in the box.
    """
    vel_a = np.asarray(vel, dtype=np.float64)
    acc_a = np.asarray(acc, dtype=np.float64).reshape(vel_a.shape)
    c, s = np.asarray(frame, dtype=np.float64)
    bound = rho * np.sqrt(vel_a[:, 0] * vel_a[:, 0] + vel_a[:, 1] * vel_a[:, 1])
    ok = np.asarray(alive, dtype=bool) & (bound > 0.0)
    u = np.zeros_like(acc_a)
    u[ok] = _rotate(acc_a[ok], c, s) / bound[ok, None]
    return np.clip(u, -1.0, 1.0).astype(np.float32).reshape(-1)


# ---------------------------------------------------------------- the attacker
def decode_displacement(action: ArrayLike, frame: ArrayLike, M: float) -> NDArray[np.float64]:
    """Displacements ``d_i = M Q^T u_i`` from a normalized attacker action ``(2 B,)``.

    The projection onto the attacker's budget (the ``R`` largest, each at most ``M``;
    :func:`~vformation_env.games.project_displacement`) is the game's, as in the
    environments. Returns ``(B, 2)``.
    """
    u = np.asarray(action, dtype=np.float64)
    u = np.ascontiguousarray(_pairs("action", u, u.size // 2))
    c, s = np.asarray(frame, dtype=np.float64)
    out = np.empty_like(u)
    decode_displacements(u, float(c), float(s), float(M), out)
    return out


def encode_displacement(disp: ArrayLike, frame: ArrayLike, M: float) -> NDArray[np.float32]:
    """The normalized attacker action ``(2 B,)`` that :func:`decode_displacement` maps to
    ``disp`` (clipped into ``[-1, 1]``; zero if ``M = 0``)."""
    d = np.asarray(disp, dtype=np.float64).reshape(-1, 2)
    c, s = np.asarray(frame, dtype=np.float64)
    if M <= 0.0:
        return np.zeros(d.size, dtype=np.float32)
    return np.clip(_rotate(d, c, s) / M, -1.0, 1.0).astype(np.float32).reshape(-1)


def removal_mask(scores: ArrayLike, alive: ArrayLike, n_remove: int) -> NDArray[np.int8]:
    """The RBG removal of the environments: the ``n_remove`` birds in the flock with the
    highest scores (ties: lower index first), as a 0/1 mask ``(B,)``."""
    sc = np.asarray(scores, dtype=np.float64).reshape(-1)
    alive_a = np.asarray(alive, dtype=bool).reshape(-1)
    if sc.shape != alive_a.shape:
        raise ValueError(f"scores must have shape {alive_a.shape}, got {sc.shape}")
    if not np.all(np.isfinite(sc)):
        raise ValueError("scores contain NaN or infinite values")
    masked = np.where(alive_a, sc, -np.inf)
    mask = np.zeros(sc.size, dtype=np.int8)
    mask[np.argsort(-masked, kind="stable")[:n_remove]] = 1
    return mask


def removal_scores(mask: ArrayLike) -> NDArray[np.float32]:
    """Scores ``(B,)`` in ``[-1, 1]`` whose :func:`removal_mask` is ``mask``: ``2 mask - 1``."""
    return (2.0 * (np.asarray(mask).reshape(-1) > 0) - 1.0).astype(np.float32)


# ------------------------------------------------------------------ saved models
def resolve_model_path(path: str | os.PathLike[str]) -> tuple[Path, Path]:
    """``(model.zip, config.json)`` of a saved model.

    ``path`` is the zip (with or without ``.zip``) or the directory holding
    ``model.zip``; the config is ``config.json`` in the same directory.

    Raises
    ------
    ValueError
        When either file is missing.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "model.zip"
    elif p.suffix != ".zip" and not p.exists():
        p = p.with_name(p.name + ".zip")
    if not p.is_file():
        raise ValueError(f"no saved model at {str(path)!r} (looked for {str(p)!r})")
    config = p.parent / CONFIG_NAME
    if not config.is_file():
        raise ValueError(
            f"the model {str(p)!r} has no {CONFIG_NAME} beside it (written by "
            "`vformation train`); it holds the algorithm and the game the model learned"
        )
    return p, config


def load_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The training configuration saved beside a model (see :func:`resolve_model_path`)."""
    _, config = resolve_model_path(path)
    with open(config, encoding="utf-8") as fh:
        return json.load(fh)


def _algorithm(name: str) -> type:
    from stable_baselines3 import PPO, SAC

    algos = {"ppo": PPO, "sac": SAC}
    if name not in algos:
        raise ValueError(f"config algo must be one of {sorted(algos)}, got {name!r}")
    return algos[name]


def _torch_seed(seed: int | np.random.SeedSequence) -> int:
    if isinstance(seed, np.random.SeedSequence):
        return int(seed.generate_state(1, dtype=np.uint32)[0])
    return int(seed) % (2**32)


class SB3Player:
    """A saved Stable-Baselines3 model (PPO or SAC) playing through the policy API.

    Parameters
    ----------
    path : str or path-like
        ``model.zip`` (or its directory) saved by :mod:`train`, with ``config.json``
        beside it.
    spec : GameSpec
        The game the player is about to play. Its number of birds must be the model's;
        its budget ``T``, ``rho`` and ``M`` are used for the view and the actions (as an
        environment of that game would), so a model may be evaluated on other game
        parameters than it learned (e.g. another removed bird).
    role : {"controller", "attacker"}
        Must be the side the model learned.
    deterministic : bool, default True
        Act with the policy's mode (mean action); ``False`` samples, seeded by
        :meth:`reset` through torch's global generator.
    device : str, default "cpu"
        Torch device of the policy.

    Notes
    -----
    ``act`` returns accelerations ``(B, 2)`` (controller), displacements ``(B, 2)``
    (attacker in a displacement game, projected by the game) or a 0/1 removal mask
    ``(B,)`` (attacker in an RBG, ``phase == 0``), and an info dict with ``horizon``
    0 (no planning). :meth:`predict` with a full observation dict returns the same
    action; with the learning view (an array, as a ``relative`` environment gives it)
    it returns the model's action in the environment's normalized units (times the
    model's ``action_scale``), for the environment to decode.

    Raises
    ------
    ValueError
        A missing file, a role, bird count, view or game kind that does not match the
        model. The view is ``config.json``'s ``obs_mode`` and ``action_mode``; a
        ``config.json`` without them means the environments' old defaults
        (:data:`LEGACY_VIEW`, the full observation), which SB3Player does not play.

    Examples
    --------
    >>> from vformation_env.games import make_game_spec  # doctest: +SKIP
    >>> spec = make_game_spec("rbg", removed=(2,))  # doctest: +SKIP
    >>> player = SB3Player("results/rl/ppo_rbg_bird2/model.zip", spec)  # doctest: +SKIP
    >>> play_match(spec, player, seed=0).won  # doctest: +SKIP
    True
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        spec: GameSpec,
        role: str = "controller",
        deterministic: bool = True,
        device: str = "cpu",
    ) -> None:
        if role not in ("controller", "attacker"):
            raise ValueError(f"role must be 'controller' or 'attacker', got {role!r}")
        if not isinstance(spec, GameSpec):
            raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
        model_path, config_path = resolve_model_path(path)
        with open(config_path, encoding="utf-8") as fh:
            config = json.load(fh)
        self.path = model_path
        self.config: Mapping[str, Any] = config
        trained_role = config.get("role")
        if trained_role != role:
            raise ValueError(
                f"the model {str(model_path)!r} was trained as the {trained_role}; "
                f"it cannot play the {role}"
            )
        for key, value in LEARNING_VIEW.items():
            learned = config.get(key, LEGACY_VIEW[key])
            if learned != value:
                where = "" if key in config else f" (config.json names no {key}: the old default)"
                raise ValueError(
                    f"the model learned with {key}={learned!r}{where}; SB3Player plays models "
                    f"of the learning view, {key}={value!r}"
                )
        n_birds = spec.flock.n_birds
        if config.get("n_birds") != n_birds:
            raise ValueError(
                f"the model learned a flock of {config.get('n_birds')} birds; the game has "
                f"{n_birds}"
            )
        self.role = role
        self.spec = spec
        self.n_birds = n_birds
        self.deterministic = bool(deterministic)
        self.removes = role == "attacker" and spec.removes_birds
        if role == "attacker" and not self.removes and spec.displaced_per_step == 0:
            raise ValueError(f"the attacker has no move in game {spec.name!r}")
        trained_removes = bool(config.get("game", {}).get("game") == "remove_birds")
        if role == "attacker" and self.removes != trained_removes:
            kind = "a removal (RBG)" if trained_removes else "a displacement"
            raise ValueError(f"the model learned {kind} attack; game {spec.name!r} is not one")
        self.model = _algorithm(config.get("algo", "")).load(str(model_path), device=device)
        obs_shape = (relative_observation_size(n_birds),)
        act_shape = (n_birds,) if self.removes else (2 * n_birds,)
        if tuple(self.model.observation_space.shape) != obs_shape:
            raise ValueError(
                f"the model observes shape {self.model.observation_space.shape}, "
                f"the view of {n_birds} birds is {obs_shape}"
            )
        if tuple(self.model.action_space.shape) != act_shape:
            raise ValueError(
                f"the model acts with shape {self.model.action_space.shape}, the {role} "
                f"of game {spec.name!r} needs {act_shape}"
            )
        scale = config.get("action_scale", 1.0)
        if not (isinstance(scale, int | float) and 0 < scale <= 1):
            raise ValueError(f"the model's action_scale must be in (0, 1], got {scale!r}")
        #: The model's action ``u`` enters the game as ``action_scale * u``.
        self.action_scale = np.float32(scale)
        self._max_steps = spec.max_steps
        self._rho = spec.flock.rho
        self._M = spec.displacement_bound
        self._n_remove = spec.removal_count

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> None:
        """New game; with ``deterministic=False`` seeds torch's generator from ``seed``."""
        if seed is not None and not self.deterministic:
            import torch

            torch.manual_seed(_torch_seed(seed))

    def _model_action(self, view: NDArray[np.float32], deterministic: bool) -> NDArray:
        action, _ = self.model.predict(view, deterministic=deterministic)
        return np.asarray(action * self.action_scale, dtype=np.float64).reshape(-1)

    def _act(self, observation: Observation, deterministic: bool) -> NDArray[Any]:
        view, frame = learning_view(observation, self._max_steps)
        _, vel, alive, _, phase = unpack_observation(observation)
        if vel.shape[0] != self.n_birds:
            raise ValueError(f"the observation has {vel.shape[0]} birds, the model {self.n_birds}")
        if self.role == "controller":
            u = self._model_action(view, deterministic)
            return decode_acceleration(u, vel, alive, frame, self._rho)
        if self.removes:
            if phase != PHASE_REMOVE:
                return np.zeros_like(vel)  # the removal was the attacker's only move
            return removal_mask(self._model_action(view, deterministic), alive, self._n_remove)
        return decode_displacement(self._model_action(view, deterministic), frame, self._M)

    def act(self, observation: Observation) -> tuple[NDArray[Any], dict[str, Any]]:
        """The player's action for a full observation, and ``{"horizon": 0}``."""
        return self._act(observation, self.deterministic), {"horizon": 0}

    def act_batch(self, observation: Mapping[str, Any]) -> NDArray[np.float64]:
        """Accelerations ``(K, B, 2)`` of a deterministic controller for ``K`` flocks in
        one policy call: what :meth:`act` gives each (a batched controller of
        :class:`~vformation_env.attacker_vector_env.AttackerVectorEnv`).

        ``observation`` holds the batched full observations of ``K`` flocks of the
        model's ``B`` (:func:`~vformation_env.players.unpack_batched_observation`).

        Raises
        ------
        ValueError
            Not a deterministic controller (a sampling policy would need a generator per
            flock), or observations of the wrong shapes.
        """
        if self.role != "controller" or not self.deterministic:
            raise ValueError(
                "act_batch plays a deterministic controller (role='controller', "
                f"deterministic=True); this player is a {self.role} with "
                f"deterministic={self.deterministic}"
            )
        pos, vel, alive, step, phase = unpack_batched_observation(observation, self.n_birds)
        k, b = alive.shape
        views = np.empty((k, relative_observation_size(b)), dtype=np.float32)
        frames = np.empty((k, 2))
        relative_views_kernel(pos, vel, alive, step / self._max_steps, phase, views, frames)
        action, _ = self.model.predict(views, deterministic=True)
        u = np.ascontiguousarray((action * self.action_scale).astype(np.float64).reshape(k, b, 2))
        acc = np.empty_like(u)
        decode_accelerations_batch(u, vel, alive, frames, float(self._rho), acc)
        return acc

    def predict(
        self,
        observation: Observation | NDArray[np.float32],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool | None = None,
    ) -> tuple[NDArray[Any], Any]:
        """SB3-style ``predict``.

        A full observation dict gives the player's action (as :meth:`act`); an array
        (the learning view, one ``(5 B + 4,)`` or a batch) gives the model's action in
        the environment's normalized units. ``deterministic=None`` uses the player's
        setting.
        """
        det = self.deterministic if deterministic is None else bool(deterministic)
        if isinstance(observation, Mapping):
            return self._act(observation, det), state
        action, state = self.model.predict(
            np.asarray(observation, dtype=np.float32), state, episode_start, det
        )
        return action * self.action_scale, state

    def __repr__(self) -> str:
        algo = self.config.get("algo")
        return f"SB3Player({str(self.path)!r}, algo={algo!r}, role={self.role!r})"
