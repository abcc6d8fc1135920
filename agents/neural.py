"""Neural controllers: a symmetric per-bird policy, a flat MLP, and the player that loads them.

Both policies map a batch of flock states to accelerations in world units, always
inside the control bound ``||a_i|| <= rho ||v_i||`` of ``docs/model.md`` ("State,
actions and the control bound"): the network's raw output ``z_i`` (2 numbers per bird)
is squashed into the unit disc, ``u_i = tanh(||z_i||) z_i / ||z_i||``, read in a frame
and scaled by ``rho ||v_i||``. Removed birds get zero.

* :class:`PerBirdPolicy` — one set of weights for every bird and any ``B``. Bird ``i``
  sees each other bird ``j`` of the flock *in its own frame* (``x`` along its heading
  ``v_i / ||v_i||``, ``y`` to its left): ``j``'s relative position, relative velocity
  and distance. The fitness ``J`` is a sum over pairs of functions of exactly these
  quantities (the clear view and the upwash are read in ``i``'s heading frame,
  docs/model.md "Fitness"), so the own frame makes the policy translation- and
  rotation-equivariant by construction and keeps each bird's view local, as in the
  distributed controllers of Roy et al. (2020). A pair encoder (an MLP) embeds each
  ``(i, j)``; a masked mean and a masked max over ``j`` pool them (permutation
  invariant); a head MLP reads the pooled vector with bird ``i``'s own features
  (speed, ``t / T``, attack window) and gives ``u_i`` in ``i``'s frame. With
  ``neighbours = k`` bird ``i`` pools only its ``k`` nearest birds
  (:func:`neighbour_mask`): every bird sees the same number of others whatever ``B``,
  which is what lets a network trained on 7 birds fly 9 (docs/distill.md, "Nearest
  neighbours").
* :class:`FlatPolicy` — the baseline on the same labels: one MLP on the flattened view
  of the whole flock in its mean-heading frame (relative to the centroid; positions,
  velocities, alive flags, ``t / T``, attack window), ``2 B`` outputs read in that
  frame. Its input size fixes ``B``.
* :class:`NeuralController` — a saved model (:func:`save_policy`) as a
  :class:`~vformation_env.players.Player` (``vformation smc --controller nn:DIR``).

A saved model is a directory with ``model.json`` (the header: :data:`MODEL_FORMAT`,
:data:`MODEL_VERSION`, ``arch``, ``n_birds`` trained on, ``hidden``, the input
``normalisation`` (mean and standard deviation per feature), ``rho`` and the training
record) and ``weights.pt`` (the ``state_dict``, read with ``weights_only=True``, so
loading runs no pickled code). docs/distill.md describes the format and the training.

torch is an optional dependency (``pip install 'vformation[rl]'``); this module is
imported only when a neural player is used.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

try:
    import torch
    from torch import nn
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "the neural controllers need torch: pip install 'vformation[rl]' (or the CPU wheel of "
        "torch)"
    ) from exc

from agents.neural_kernel import NEIGHBOUR_TIE
from agents.neural_numpy import PolicyInference, compile_policy
from agents.neural_numpy import neighbour_mask as numpy_neighbour_mask
from agents.settle import settle
from vformation_env.config import check_real
from vformation_env.games import GameSpec
from vformation_env.players import (
    PHASE_ATTACK,
    PHASE_REMOVE,
    Observation,
    ScriptedPlayer,
    unpack_batched_observation,
    unpack_observation,
)

__all__ = [
    "ARCHITECTURES",
    "FlatPolicy",
    "MODEL_FORMAT",
    "MODEL_VERSION",
    "NeuralController",
    "PerBirdPolicy",
    "act_policy",
    "as_tensors",
    "build_policy",
    "load_policy",
    "neighbour_mask",
    "save_policy",
]

MODEL_FORMAT = "vformation-neural-controller"
MODEL_VERSION = 2
#: Header versions :func:`read_header` reads: 1 has no ``neighbours`` (every bird sees all).
READABLE_VERSIONS = (1, 2)
HEADER_NAME = "model.json"
WEIGHTS_NAME = "weights.pt"

#: Features of one pair ``(i, j)`` (bird ``i``'s frame) and of one bird.
PAIR_FEATURES = ("ahead", "left", "dv_ahead", "dv_left", "distance")
OWN_FEATURES = ("speed", "t_over_T", "attacking")


def _check_hidden(hidden: Any) -> int:
    if isinstance(hidden, bool) or not isinstance(hidden, int) or not 4 <= hidden <= 4096:
        raise ValueError(f"hidden must be an integer in [4, 4096], got {hidden!r}")
    return hidden


def _check_neighbours(neighbours: Any) -> int | None:
    if neighbours is None:
        return None
    if (
        isinstance(neighbours, bool)
        or not isinstance(neighbours, int)
        or not 1 <= neighbours <= 1024
    ):
        raise ValueError(f"neighbours must be None or an integer in [1, 1024], got {neighbours!r}")
    return neighbours


def neighbour_mask(distance: torch.Tensor, mask: torch.Tensor, k: int) -> torch.Tensor:
    """``mask`` kept only for each bird's ``k`` nearest others.

    Bird ``l`` comes before bird ``j`` (for bird ``i``) when it is nearer by more than
    :data:`NEIGHBOUR_TIE`, or as near within it and of a lower index: so a flock with
    mirror-image wings (the ideal V) picks the same neighbours for torch (this function,
    through :func:`agents.neural_numpy.neighbour_mask`) and the compiled kernel in
    :mod:`agents.neural_kernel`.

    Parameters
    ----------
    distance : tensor ``(N, B, B)``
        ``[i, j]``: distance from bird ``i`` to bird ``j``.
    mask : bool tensor ``(N, B, B)``
        The pairs that count (both in the flock, ``i != j``).
    k : int

    Returns
    -------
    bool tensor ``(N, B, B)``
    """
    # a mask carries no gradient: the rule is computed once, in NumPy
    near = numpy_neighbour_mask(
        distance.detach().cpu().numpy(), mask.cpu().numpy(), k, NEIGHBOUR_TIE
    )
    return torch.from_numpy(near).to(mask.device)


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(n_in, hidden),
        nn.SiLU(),
        nn.Linear(hidden, hidden),
        nn.SiLU(),
        nn.Linear(hidden, n_out),
    )


def _squash(z: torch.Tensor) -> torch.Tensor:
    """``tanh(||z||) z / ||z||`` on the last axis (size 2): into the open unit disc."""
    r = torch.linalg.vector_norm(z, dim=-1, keepdim=True)
    safe = torch.where(r > 1e-12, r, torch.ones_like(r))
    return torch.where(r > 1e-12, torch.tanh(safe) / safe, torch.ones_like(r)) * z


def _headings(vel: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit headings ``(..., 2)`` (``(1, 0)`` at zero speed) and speeds ``(...)``."""
    speed = torch.linalg.vector_norm(vel, dim=-1)
    ok = speed > 0
    u = torch.where(ok[..., None], vel / torch.where(ok, speed, 1.0)[..., None], 0.0)
    u = u + torch.stack([(~ok).to(vel.dtype), torch.zeros_like(speed)], dim=-1)
    return u, speed


def _in_frame(r: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """``r`` read in the frame of heading ``u``: ``(u . r, u x r)`` on the last axis."""
    return torch.stack(
        [
            u[..., 0] * r[..., 0] + u[..., 1] * r[..., 1],
            u[..., 0] * r[..., 1] - u[..., 1] * r[..., 0],
        ],
        dim=-1,
    )


def _to_world(a: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`_in_frame`: ``a_x u + a_y perp(u)``, ``perp(u) = (-u_y, u_x)``."""
    return torch.stack(
        [
            a[..., 0] * u[..., 0] - a[..., 1] * u[..., 1],
            a[..., 0] * u[..., 1] + a[..., 1] * u[..., 0],
        ],
        dim=-1,
    )


def as_tensors(
    pos: ArrayLike,
    vel: ArrayLike,
    alive: ArrayLike,
    t_frac: ArrayLike,
    attacking: ArrayLike,
) -> tuple[torch.Tensor, ...]:
    """The policies' inputs as float64/bool tensors.

    Parameters
    ----------
    pos, vel : array_like, shape ``(N, B, 2)``
        Positions and velocities (world units; velocity = distance per step).
    alive : array_like, shape ``(N, B)``
        Birds in the flock.
    t_frac : array_like, shape ``(N,)``
        ``t / T`` (the time index over the game's budget).
    attacking : array_like, shape ``(N,)``
        1 inside the attack window (``phase == 1``), else 0.
    """
    p = torch.as_tensor(np.asarray(pos, dtype=np.float64))
    v = torch.as_tensor(np.asarray(vel, dtype=np.float64))
    a = torch.as_tensor(np.asarray(alive).astype(bool))
    if p.ndim != 3 or p.shape[-1] != 2 or v.shape != p.shape or a.shape != p.shape[:2]:
        raise ValueError(
            f"pos, vel must have shape (N, B, 2) and alive (N, B); got {tuple(p.shape)}, "
            f"{tuple(v.shape)}, {tuple(a.shape)}"
        )
    t = torch.as_tensor(np.asarray(t_frac, dtype=np.float64).reshape(-1))
    k = torch.as_tensor(np.asarray(attacking, dtype=np.float64).reshape(-1))
    if t.shape != p.shape[:1] or k.shape != p.shape[:1]:
        raise ValueError(f"t_frac and attacking must have shape ({p.shape[0]},)")
    return p, v, a, t, k


class _Policy(nn.Module):
    """What both architectures share: the output map, normalisation, the header."""

    arch = ""

    def __init__(self, hidden: int, n_birds: int | None, centred: bool) -> None:
        super().__init__()
        self.hidden = _check_hidden(hidden)
        self.n_birds = n_birds
        if not isinstance(centred, bool):
            raise ValueError(f"centred must be True or False, got {centred!r}")
        self.centred = centred

    def _finish(self, acc: torch.Tensor, alive: torch.Tensor, bound: torch.Tensor) -> torch.Tensor:
        """Zero for removed birds; with :attr:`centred`, minus the flock's mean acceleration
        and shortened onto the bound ``(N, B)`` where that took it outside."""
        w = alive[..., None].to(acc.dtype)
        acc = acc * w
        if self.centred:
            mean = acc.sum(1, keepdim=True) / w.sum(1, keepdim=True).clamp(min=1)
            acc = (acc - mean) * w
            norm = torch.linalg.vector_norm(acc, dim=-1)
            over = norm > bound
            scale = torch.where(over, bound / torch.where(over, norm, 1.0), 1.0)
            acc = acc * scale[..., None]
        return acc

    # Normalisation buffers are not persistent: the header's JSON is their one copy.
    def _set_norm(self, name: str, mean: ArrayLike, std: ArrayLike) -> None:
        m = torch.as_tensor(np.asarray(mean, dtype=np.float32))
        s = torch.as_tensor(np.maximum(np.asarray(std, dtype=np.float32), 1e-6))
        self.register_buffer(f"{name}_mean", m, persistent=False)
        self.register_buffer(f"{name}_std", s, persistent=False)

    def _norm(self, name: str, x: torch.Tensor) -> torch.Tensor:
        return (x.float() - getattr(self, f"{name}_mean")) / getattr(self, f"{name}_std")

    def normalisation(self) -> dict[str, dict[str, list[float]]]:
        out = {}
        for name in self._norm_names:
            out[name] = {
                "mean": getattr(self, f"{name}_mean").tolist(),
                "std": getattr(self, f"{name}_std").tolist(),
            }
        return out

    def load_normalisation(self, norm: Mapping[str, Any]) -> None:
        for name in self._norm_names:
            try:
                self._set_norm(name, norm[name]["mean"], norm[name]["std"])
            except (KeyError, TypeError) as exc:
                raise ValueError(f"normalisation lacks {name!r} mean/std: {exc}") from None
            if getattr(self, f"{name}_mean").shape != getattr(self, f"_{name}_shape"):
                raise ValueError(f"normalisation {name!r} has the wrong size")

    @property
    def _norm_names(self) -> tuple[str, ...]:
        raise NotImplementedError

    def header(self) -> dict[str, Any]:
        """The architecture part of ``model.json``."""
        return {
            "arch": self.arch,
            "n_birds": self.n_birds,
            "hidden": self.hidden,
            "centred": self.centred,
            "normalisation": self.normalisation(),
        }


class PerBirdPolicy(_Policy):
    """Symmetric per-bird policy: pair encoder, masked mean + max pooling, head.

    Parameters
    ----------
    hidden : int, default 64
        Width of the encoder and head MLPs (two hidden layers each), in ``[4, 4096]``.
    n_birds : int, optional
        The ``B`` it was trained on (recorded only; it plays any ``B >= 2``).
    centred : bool, default True
        Output relative to the flock's mean acceleration (docs/distill.md).
    neighbours : int, optional
        Each bird pools only its ``neighbours`` nearest others (:func:`neighbour_mask`);
        ``None``: all of them.

    Notes
    -----
    :meth:`forward` is permutation-equivariant: permuting the birds of the input
    permutes the rows of the output, and the same weights serve every bird.
    """

    arch = "per_bird"
    _pair_shape = (len(PAIR_FEATURES),)
    _own_shape = (len(OWN_FEATURES),)

    def __init__(
        self,
        hidden: int = 64,
        n_birds: int | None = None,
        centred: bool = True,
        neighbours: int | None = None,
    ) -> None:
        super().__init__(hidden, n_birds, centred)
        self.neighbours = _check_neighbours(neighbours)
        self.encoder = _mlp(len(PAIR_FEATURES), self.hidden, self.hidden)
        self.head = _mlp(2 * self.hidden + len(OWN_FEATURES), self.hidden, 2)
        self._set_norm("pair", np.zeros(len(PAIR_FEATURES)), np.ones(len(PAIR_FEATURES)))
        self._set_norm("own", np.zeros(len(OWN_FEATURES)), np.ones(len(OWN_FEATURES)))

    @property
    def _norm_names(self) -> tuple[str, ...]:
        return ("pair", "own")

    def header(self) -> dict[str, Any]:
        return {**super().header(), "neighbours": self.neighbours}

    def features(
        self,
        pos: torch.Tensor,
        vel: torch.Tensor,
        alive: torch.Tensor,
        t_frac: torch.Tensor,
        attacking: torch.Tensor,
    ) -> tuple[torch.Tensor, ...]:
        """Raw features (float64, before normalisation).

        Returns
        -------
        pair : tensor ``(N, B, B, 5)``
            ``[i, j]``: bird ``j`` seen from bird ``i`` (:data:`PAIR_FEATURES`).
        pair_mask : bool tensor ``(N, B, B)``
            Both in the flock and ``i != j`` (and ``j`` among ``i``'s
            :attr:`neighbours` nearest).
        own : tensor ``(N, B, 3)``
            :data:`OWN_FEATURES`.
        heading : tensor ``(N, B, 2)``
            Unit headings (the output frames).
        speed : tensor ``(N, B)``
        alive : bool tensor ``(N, B)``
        """
        u, speed = _headings(vel)
        n, b = alive.shape
        ui = u[:, :, None, :]
        rel = _in_frame(pos[:, None, :, :] - pos[:, :, None, :], ui)
        dv = _in_frame(vel[:, None, :, :] - vel[:, :, None, :], ui)
        dist = torch.linalg.vector_norm(rel, dim=-1, keepdim=True)
        pair = torch.cat([rel, dv, dist], dim=-1)
        eye = torch.eye(b, dtype=torch.bool)[None]
        mask = alive[:, :, None] & alive[:, None, :] & ~eye
        if self.neighbours is not None:
            mask = neighbour_mask(dist[..., 0], mask, self.neighbours)
        own = torch.stack(
            [speed, t_frac[:, None].expand(n, b), attacking[:, None].expand(n, b)], dim=-1
        )
        return pair, mask, own, u, speed, alive

    def fit_normalisation(self, pos, vel, alive, t_frac, attacking) -> None:
        """Set the feature means and standard deviations from a batch of states."""
        pair, mask, own = self.features(pos, vel, alive, t_frac, attacking)[:3]
        p, o = pair[mask], own[alive]
        if p.shape[0] < 1:
            raise ValueError("no pair of birds in the flock to fit the normalisation on")
        self._set_norm("pair", p.mean(0).numpy(), p.std(0, correction=0).numpy())
        self._set_norm("own", o.mean(0).numpy(), o.std(0, correction=0).numpy())

    def forward(
        self,
        pos: torch.Tensor,
        vel: torch.Tensor,
        alive: torch.Tensor,
        t_frac: torch.Tensor,
        attacking: torch.Tensor,
        rho: float,
    ) -> torch.Tensor:
        """Accelerations ``(N, B, 2)`` (float64, world units, within ``rho ||v_i||``)."""
        return self.from_features(*self.features(pos, vel, alive, t_frac, attacking), rho=rho)

    def from_features(self, pair, mask, own, u, speed, alive, *, rho: float) -> torch.Tensor:
        """:meth:`forward` from :meth:`features` (training computes them once)."""
        e = self.encoder(self._norm("pair", pair))  # (N, B, B, H)
        m = mask[..., None]
        count = m.sum(2).clamp(min=1)
        mean = torch.where(m, e, 0.0).sum(2) / count
        top = torch.where(m, e, -torch.inf).amax(2)
        top = torch.where(m.any(2), top, 0.0)
        z = self.head(torch.cat([mean, top, self._norm("own", own)], dim=-1))
        bound = rho * speed
        return self._finish(_to_world(_squash(z.double()), u) * bound[..., None], alive, bound)


class FlatPolicy(_Policy):
    """An MLP on the flattened flock view in its mean-heading frame (fixed ``B``).

    Parameters
    ----------
    n_birds : int
        ``B`` (the input has ``5 B + 2`` entries), ``>= 2``.
    hidden : int, default 256
        Width of the two hidden layers, in ``[4, 4096]``.
    """

    arch = "flat"

    def __init__(self, n_birds: int, hidden: int = 256, centred: bool = True) -> None:
        if isinstance(n_birds, bool) or not isinstance(n_birds, int) or n_birds < 2:
            raise ValueError(f"n_birds must be an integer >= 2, got {n_birds!r}")
        super().__init__(hidden, n_birds, centred)
        self._input_shape = (5 * n_birds + 2,)
        self.net = _mlp(5 * n_birds + 2, self.hidden, 2 * n_birds)
        self._set_norm("input", np.zeros(self._input_shape), np.ones(self._input_shape))

    @property
    def _norm_names(self) -> tuple[str, ...]:
        return ("input",)

    def features(self, pos, vel, alive, t_frac, attacking) -> tuple[torch.Tensor, ...]:
        """``(view (N, 5 B + 2), frame (N, 2), speed (N, B), alive (N, B))``, float64.

        Per bird ``[x, y, vx, vy, alive]``: position relative to the flock's centroid
        and velocity, both in the flock's mean-heading frame (zero for removed birds);
        then ``t / T`` and the attack flag.
        """
        if pos.shape[1] != self.n_birds:
            raise ValueError(f"the flat policy plays B = {self.n_birds} birds, got {pos.shape[1]}")
        w = alive.to(pos.dtype)[..., None]
        count = w.sum(1).clamp(min=1)
        centroid = (pos * w).sum(1) / count
        frame, _ = _headings((vel * w).sum(1) / count)
        f = frame[:, None, :]
        rel = _in_frame(pos - centroid[:, None, :], f) * w
        v = _in_frame(vel, f) * w
        birds = torch.cat([rel, v, w], dim=-1).reshape(pos.shape[0], -1)
        view = torch.cat([birds, t_frac[:, None], attacking[:, None]], dim=-1)
        return view, frame, torch.linalg.vector_norm(vel, dim=-1), alive

    def fit_normalisation(self, pos, vel, alive, t_frac, attacking) -> None:
        """Set the input means and standard deviations from a batch of states."""
        view = self.features(pos, vel, alive, t_frac, attacking)[0]
        self._set_norm("input", view.mean(0).numpy(), view.std(0, correction=0).numpy())

    def forward(self, pos, vel, alive, t_frac, attacking, rho: float) -> torch.Tensor:
        """Accelerations ``(N, B, 2)`` (float64, world units, within ``rho ||v_i||``)."""
        return self.from_features(*self.features(pos, vel, alive, t_frac, attacking), rho=rho)

    def from_features(self, view, frame, speed, alive, *, rho: float) -> torch.Tensor:
        """:meth:`forward` from :meth:`features` (training computes them once)."""
        z = self.net(self._norm("input", view)).reshape(view.shape[0], self.n_birds, 2)
        bound = rho * speed
        out = _to_world(_squash(z.double()), frame[:, None, :]) * bound[..., None]
        return self._finish(out, alive, bound)


#: The architectures by name (``--arch``).
ARCHITECTURES = ("per_bird", "flat")


def build_policy(
    arch: str,
    n_birds: int,
    hidden: int | None = None,
    centred: bool = True,
    neighbours: int | None = None,
) -> _Policy:
    """A fresh policy of architecture ``arch`` (``"per_bird"`` or ``"flat"``;
    ``neighbours`` only for ``"per_bird"``)."""
    if arch == "per_bird":
        return PerBirdPolicy(64 if hidden is None else hidden, n_birds, centred, neighbours)
    if neighbours is not None:
        raise ValueError(f"neighbours is an option of the per_bird architecture, not of {arch!r}")
    if arch == "flat":
        return FlatPolicy(n_birds, 256 if hidden is None else hidden, centred)
    raise ValueError(f"arch must be one of {list(ARCHITECTURES)}, got {arch!r}")


# ------------------------------------------------------------------ saving, loading
def save_policy(
    policy: _Policy,
    path: str | os.PathLike[str],
    rho: float,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``policy`` as a model directory (``model.json`` + ``weights.pt``).

    The directory is written beside ``path`` under a temporary name and renamed into
    place, so a kill leaves either no model or a complete one. An existing ``path`` is
    replaced (the caller checks ``--overwrite``).

    Parameters
    ----------
    policy : PerBirdPolicy or FlatPolicy
    path : path-like
        The model directory.
    rho : float
        The control bound factor it was trained with (recorded).
    extra : mapping, optional
        JSON-able training record (the game, the expert, label counts, ...).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    header = {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        **policy.header(),
        "rho": float(rho),
        "torch": torch.__version__,
        "training": dict(extra or {}),
    }
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        torch.save(policy.state_dict(), tmp / WEIGHTS_NAME)
        (tmp / HEADER_NAME).write_text(json.dumps(header, indent=2, allow_nan=False) + "\n")
        if target.exists():
            old = target.with_name(f".{target.name}.old")
            target.rename(old)
            tmp.rename(target)
            for f in old.iterdir():
                f.unlink()
            old.rmdir()
        else:
            tmp.rename(target)
    finally:
        if tmp.exists():
            for f in tmp.iterdir():
                f.unlink()
            tmp.rmdir()
    return target


def read_header(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``model.json`` of a model directory, checked (ValueError names the problem)."""
    p = Path(path)
    head = p / HEADER_NAME
    if not head.is_file() or not (p / WEIGHTS_NAME).is_file():
        raise ValueError(
            f"no neural model at {str(path)!r}: a model is a directory with {HEADER_NAME} and "
            f"{WEIGHTS_NAME} (written by `vformation distill --out DIR`)"
        )
    try:
        header = json.loads(head.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{head} is not JSON: {exc}") from None
    if not isinstance(header, dict) or header.get("format") != MODEL_FORMAT:
        raise ValueError(f"{head} is not a {MODEL_FORMAT} header")
    if header.get("version") not in READABLE_VERSIONS:
        raise ValueError(
            f"{head} has version {header.get('version')!r}; this code reads versions "
            f"{list(READABLE_VERSIONS)}"
        )
    if header.get("arch") not in ARCHITECTURES:
        raise ValueError(
            f"{head}: arch must be one of {list(ARCHITECTURES)}, got {header.get('arch')!r}"
        )
    return header


def load_policy(path: str | os.PathLike[str]) -> tuple[_Policy, dict[str, Any]]:
    """``(policy, header)`` of a model directory written by :func:`save_policy`."""
    header = read_header(path)
    policy = build_policy(
        header["arch"],
        header["n_birds"],
        header["hidden"],
        header.get("centred", False),
        header.get("neighbours"),
    )
    policy.load_normalisation(header["normalisation"])
    state = torch.load(Path(path) / WEIGHTS_NAME, map_location="cpu", weights_only=True)
    try:
        policy.load_state_dict(state)
    except RuntimeError as exc:
        raise ValueError(f"the weights in {path} do not fit its header: {exc}") from None
    policy.eval()
    return policy, header


# ------------------------------------------------------------------------ player
def act_policy(
    policy: _Policy | PolicyInference, observation: Observation, spec: GameSpec
) -> NDArray[np.float64]:
    """A policy's accelerations ``(B, 2)`` for one full observation of game ``spec``
    (zero at the removal move): through torch for a policy, through NumPy for its
    :func:`~agents.neural_numpy.compile_policy` (what :class:`NeuralController` plays)."""
    pos, vel, alive, step, phase = unpack_observation(observation)
    if pos.ndim != 2 or pos.shape[1] != 2 or vel.shape != pos.shape or alive.shape != pos.shape[:1]:
        raise ValueError(f"pos, vel must be (B, 2) and alive (B,), got {pos.shape}, {alive.shape}")
    if phase == PHASE_REMOVE:
        return np.zeros_like(pos)
    if isinstance(policy, PolicyInference):
        acc = policy(
            pos[None],
            vel[None],
            alive[None],
            [step / spec.max_steps],
            [1.0 if phase == PHASE_ATTACK else 0.0],
            float(spec.flock.rho),
        )[0]
        return np.array(acc, dtype=np.float64)
    inputs = as_tensors(
        pos[None],
        vel[None],
        alive[None],
        [step / spec.max_steps],
        [1.0 if phase == PHASE_ATTACK else 0.0],
    )
    with torch.inference_mode():
        acc = policy(*inputs, rho=float(spec.flock.rho))[0].numpy()
    return np.array(acc, dtype=np.float64)


#: :meth:`NeuralController.act_batch` runs torch from this many flocks on, the inference
#: copy (:mod:`agents.neural_numpy`) below.
TORCH_BATCH = 64


class NeuralController(ScriptedPlayer):
    """A saved neural policy playing the controller through the policy API.

    Parameters
    ----------
    path : path-like
        The model directory (``model.json`` + ``weights.pt``).
    spec : GameSpec
        The game; its ``rho`` bounds the accelerations and its budget ``T`` gives
        ``t / T``. A flat model needs the game's ``B`` to be the one it learned; a
        per-bird model plays any ``B``.
    role : {"controller"}
        Neural players are controllers only.
    torch_threads : int or None, default 1
        ``torch.set_num_threads`` when built (``None`` leaves torch's setting): one
        thread is fastest for one small decision and right for one game per process.
    settle_below : float or None, default None
        Near a V, shorten the network's step (:func:`agents.settle.settle`): while
        ``J(s) < settle_below`` the flock flies ``alpha a`` for the ``alpha`` of
        :data:`~agents.settle.SETTLE_SCALES` whose predicted next state has the lowest
        ``J``. ``None``: the network's own step always. docs/distill.md, "Settling
        into the V", measured 0.005.

    Notes
    -----
    ``act`` returns accelerations ``(B, 2)`` and ``{"horizon": 0}``; zero at the
    removal move. The policy is deterministic, so ``reset`` has nothing to seed.
    ``act`` runs the policy's copy for inference (:attr:`inference`,
    :mod:`agents.neural_numpy`; a per-bird policy through the compiled kernel of
    :mod:`agents.neural_kernel`), which agrees with the torch ``forward`` to float32
    rounding and takes a fraction of its time.
    """

    role = "controller"

    def __init__(
        self,
        path: str | os.PathLike[str],
        spec: GameSpec,
        role: str = "controller",
        torch_threads: int | None = 1,
        settle_below: float | None = None,
    ) -> None:
        super().__init__()
        if role != "controller":
            raise ValueError(f"a neural model plays the controller only, not the {role!r}")
        if not isinstance(spec, GameSpec):
            raise ValueError(f"spec must be a GameSpec, got {type(spec).__name__}")
        if torch_threads is not None:
            if (
                isinstance(torch_threads, bool)
                or not isinstance(torch_threads, int)
                or torch_threads < 1
            ):
                raise ValueError(
                    f"torch_threads must be an integer >= 1 or None, got {torch_threads!r}"
                )
            torch.set_num_threads(torch_threads)
        self.path = Path(path)
        self.policy, self.header = load_policy(path)
        n_birds = spec.flock.n_birds
        if self.policy.arch == "flat" and self.policy.n_birds != n_birds:
            raise ValueError(
                f"the flat model {str(path)!r} learned B = {self.policy.n_birds} birds; the game "
                f"has {n_birds} (a per_bird model plays any B)"
            )
        self.spec = spec
        self.settle_below = (
            None
            if settle_below is None
            else check_real("settle_below", settle_below, low=0.0, low_open=True)
        )
        # torch trains; NumPy plays: one decision in a fraction of torch's overhead
        self.inference = compile_policy(self.policy)

    def act(self, observation: Observation) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """Accelerations ``(B, 2)`` for a full observation, and ``{"horizon": 0}``."""
        acc = act_policy(self.inference, observation, self.spec)
        if self.settle_below is not None:
            pos, vel, alive, _, phase = unpack_observation(observation)
            if phase != PHASE_REMOVE:
                acc = settle(
                    pos[None], vel[None], alive[None], acc[None], self.spec.flock,
                    self.settle_below,
                )[0]  # fmt: skip
        return acc, {"horizon": 0}

    def act_batch(self, observation: Mapping[str, Any]) -> NDArray[np.float64]:
        """Accelerations ``(K, B, 2)`` for ``K`` flocks at once: what :meth:`act` gives
        each, in one pass (NumPy below :data:`TORCH_BATCH` flocks, torch from there on;
        a batched controller of
        :class:`~vformation_env.attacker_vector_env.AttackerVectorEnv`).

        Parameters
        ----------
        observation : dict
            Batched full observations: ``pos``, ``vel`` ``(K, B, 2)``, ``alive``
            ``(K, B)``, ``step`` and ``phase`` ``(K,)``.
        """
        pos, vel, alive, step, phase = unpack_batched_observation(observation)
        k = pos.shape[0]
        inputs = (pos, vel, alive, step / self.spec.max_steps, (phase == PHASE_ATTACK) * 1.0)
        rho = float(self.spec.flock.rho)
        if k >= TORCH_BATCH:
            # large batches: torch's kernels beat the compiled per-flock loop (256 flocks
            # of B = 7: 51 against 62 ms, one thread), where for one flock its
            # per-operation overhead dominates
            with torch.inference_mode():
                acc = self.policy(*as_tensors(*inputs), rho=rho).numpy()
        else:
            acc = self.inference(*inputs, rho)
        acc = np.array(acc, dtype=np.float64)
        acc[phase == PHASE_REMOVE] = 0.0
        if self.settle_below is not None:
            acc = settle(pos, vel, alive, acc, self.spec.flock, self.settle_below)
        return acc

    def __repr__(self) -> str:
        settle_text = "" if self.settle_below is None else f", settle_below={self.settle_below}"
        return f"NeuralController({str(self.path)!r}, arch={self.policy.arch!r}{settle_text})"
