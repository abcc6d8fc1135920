"""NumPy inference of the distilled policies: one decision in well under a millisecond.

:class:`agents.neural.NeuralController` plays with this, not with torch: for one small
observation torch spends its time in the overhead of each operation (about 5 ms a
decision for the per-bird policy), where the same arithmetic in NumPy takes a fraction
of a millisecond. :func:`compile_policy` copies a trained policy's weights and
normalisation into NumPy arrays once; the result computes what the policy's
``forward`` does, step for step and in the same precisions (features and the output
map in float64, the MLPs in float32), so the two agree to float32 rounding
(``tests/test_distill.py``).

A per-bird policy goes further: one compiled call of
:func:`agents.neural_kernel.per_bird_forward` instead of NumPy's sixty-odd small
operations, about a quarter of the time for one flock (``python -m benchmarks.rl``).
Its NumPy form (:meth:`PolicyInference.per_bird_numpy`) stays as the reference the
tests hold the kernel to.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["PolicyInference", "compile_policy"]

Layers = list[tuple[NDArray[np.float32], NDArray[np.float32]]]


def _layers(sequential: Any) -> Layers:
    """``(W.T, b)`` of each ``Linear`` of an ``nn.Sequential`` of Linear/SiLU layers."""
    out = []
    for module in sequential:
        weight = getattr(module, "weight", None)
        if weight is not None:
            w = weight.detach().cpu().numpy().astype(np.float32)
            b = module.bias.detach().cpu().numpy().astype(np.float32)
            out.append((np.ascontiguousarray(w.T), b))
    return out


def _mlp(layers: Layers, x: NDArray[np.float32]) -> NDArray[np.float32]:
    """Linear, SiLU, Linear, SiLU, ..., Linear (the policies' ``_mlp``)."""
    for k, (w, b) in enumerate(layers):
        x = x @ w + b
        if k < len(layers) - 1:
            # exp(-x) overflows to inf for x < -88 (float32); x / inf = -0 is SiLU's limit
            with np.errstate(over="ignore"):
                x = x / (np.float32(1.0) + np.exp(-x))
    return x


def _headings(vel: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    speed = np.linalg.norm(vel, axis=-1)
    ok = speed > 0
    u = np.where(ok[..., None], vel / np.where(ok, speed, 1.0)[..., None], 0.0)
    u[..., 0] += ~ok
    return u, speed


def _in_frame(r: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.stack(
        [
            u[..., 0] * r[..., 0] + u[..., 1] * r[..., 1],
            u[..., 0] * r[..., 1] - u[..., 1] * r[..., 0],
        ],
        axis=-1,
    )


def _to_world(a: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.stack(
        [
            a[..., 0] * u[..., 0] - a[..., 1] * u[..., 1],
            a[..., 0] * u[..., 1] + a[..., 1] * u[..., 0],
        ],
        axis=-1,
    )


def neighbour_mask(distance: NDArray[np.float64], mask: NDArray[np.bool_], k: int, tie: float):
    """NumPy form of :func:`agents.neural.neighbour_mask` (the same rule; ``tie`` is
    :data:`agents.neural_kernel.NEIGHBOUR_TIE`)."""
    b = distance.shape[-1]
    d = np.where(mask, distance, np.inf)
    dl, dj = d[..., :, None], d[..., None, :]
    lower = np.arange(b)[:, None] < np.arange(b)[None, :]
    with np.errstate(invalid="ignore"):  # inf - inf between two pairs outside the flock
        before = (dl < dj - tie) | ((np.abs(dl - dj) <= tie) & lower)
    ahead = (before & mask[..., :, None]).sum(-2)
    return mask & (ahead < k)


def _squash(z: NDArray[np.float64]) -> NDArray[np.float64]:
    r = np.linalg.norm(z, axis=-1, keepdims=True)
    safe = np.where(r > 1e-12, r, 1.0)
    return np.where(r > 1e-12, np.tanh(safe) / safe, 1.0) * z


class PolicyInference:
    """A trained policy as NumPy arrays: ``(pos, vel, alive, t_frac, attacking, rho) ->
    acc``.

    Shapes as :meth:`agents.neural.PerBirdPolicy.forward`: ``pos``, ``vel`` ``(N, B, 2)``
    float64, ``alive`` ``(N, B)`` bool, ``t_frac`` and ``attacking`` ``(N,)``; the
    accelerations ``(N, B, 2)`` float64 in world units, within ``rho ||v_i||``.
    """

    def __init__(self, policy: Any) -> None:
        self.arch = policy.arch
        self.n_birds = policy.n_birds
        self.centred = bool(policy.centred)
        self.neighbours: int | None = getattr(policy, "neighbours", None)
        self._norm = {
            name: (
                getattr(policy, f"{name}_mean").cpu().numpy().astype(np.float32),
                getattr(policy, f"{name}_std").cpu().numpy().astype(np.float32),
            )
            for name in policy._norm_names  # noqa: SLF001
        }
        if self.arch == "per_bird":
            self._encoder = _layers(policy.encoder)
            self._head = _layers(policy.head)
            self._forward: Callable[..., NDArray[np.float64]] = self._per_bird
            self._kernel_weights = self._per_bird_weights()
        elif self.arch == "flat":
            self._net = _layers(policy.net)
            self._forward = self._flat
        else:
            raise ValueError(f"no NumPy inference for architecture {self.arch!r}")

    def __call__(
        self,
        pos: NDArray[np.float64],
        vel: NDArray[np.float64],
        alive: NDArray[np.bool_],
        t_frac: NDArray[np.float64],
        attacking: NDArray[np.float64],
        rho: float,
    ) -> NDArray[np.float64]:
        return self._forward(
            np.asarray(pos, dtype=np.float64),
            np.asarray(vel, dtype=np.float64),
            np.asarray(alive).astype(bool),
            np.asarray(t_frac, dtype=np.float64).reshape(-1),
            np.asarray(attacking, dtype=np.float64).reshape(-1),
            float(rho),
        )

    def _per_bird_weights(self) -> dict[str, NDArray[np.float32]] | None:
        """The arrays of :func:`agents.neural_kernel.per_bird_one`, or ``None`` where
        the MLPs are not the three layers it computes."""
        if len(self._encoder) != 3 or len(self._head) != 3:
            return None
        out = {
            "pair_mean": self._norm["pair"][0],
            "pair_std": self._norm["pair"][1],
            "own_mean": self._norm["own"][0],
            "own_std": self._norm["own"][1],
        }
        for prefix, layers in (("e", self._encoder), ("h", self._head)):
            for k, (w, b) in enumerate(layers):
                out[f"{prefix}_w{k}"] = np.ascontiguousarray(w, dtype=np.float32)
                out[f"{prefix}_b{k}"] = np.ascontiguousarray(b, dtype=np.float32)
        return out

    def _normed(self, name: str, x: NDArray[np.float64]) -> NDArray[np.float32]:
        mean, std = self._norm[name]
        return (x.astype(np.float32) - mean) / std

    def _finish(self, acc, alive, bound) -> NDArray[np.float64]:
        w = alive[..., None].astype(np.float64)
        acc = acc * w
        if self.centred:
            mean = acc.sum(1, keepdims=True) / np.maximum(w.sum(1, keepdims=True), 1.0)
            acc = (acc - mean) * w
            norm = np.linalg.norm(acc, axis=-1)
            over = norm > bound
            scale = np.where(over, bound / np.where(over, norm, 1.0), 1.0)
            acc = acc * scale[..., None]
        return acc

    def _per_bird(self, pos, vel, alive, t_frac, attacking, rho) -> NDArray[np.float64]:
        if self._kernel_weights is not None:
            # one compiled call (agents.neural_kernel), flock by flock: a flock gets the
            # same accelerations alone (the player's case) or in a batch
            from agents.neural_kernel import per_bird_forward

            return per_bird_forward(
                self._kernel_weights,
                pos,
                vel,
                alive,
                t_frac,
                attacking,
                rho,
                self.centred,
                self.neighbours,
            )
        return self.per_bird_numpy(pos, vel, alive, t_frac, attacking, rho)

    def per_bird_numpy(self, pos, vel, alive, t_frac, attacking, rho) -> NDArray[np.float64]:
        """The per-bird policy's forward in NumPy, a batch of flocks at once (arguments
        as :meth:`__call__`, already as arrays): the compiled kernel's reference."""
        if alive.shape[0] and not alive.all() and (alive == alive[:1]).all():
            # one flock (the player's case) or flocks alike: the removed birds take no
            # part and get zero, so run on the birds in the flock only (B = 7 with one
            # removed: 36 pairs instead of 49)
            keep = np.flatnonzero(alive[0])
            out = np.zeros_like(pos)
            out[:, keep] = self._per_bird_all(
                pos[:, keep], vel[:, keep], alive[:, keep], t_frac, attacking, rho
            )
            return out
        return self._per_bird_all(pos, vel, alive, t_frac, attacking, rho)

    def _per_bird_all(self, pos, vel, alive, t_frac, attacking, rho) -> NDArray[np.float64]:
        u, speed = _headings(vel)
        n, b = alive.shape
        ui = u[:, :, None, :]
        rel = _in_frame(pos[:, None, :, :] - pos[:, :, None, :], ui)
        dv = _in_frame(vel[:, None, :, :] - vel[:, :, None, :], ui)
        dist = np.linalg.norm(rel, axis=-1, keepdims=True)
        pair = np.concatenate([rel, dv, dist], axis=-1)
        mask = alive[:, :, None] & alive[:, None, :] & ~np.eye(b, dtype=bool)[None]
        if self.neighbours is not None:
            from agents.neural_kernel import NEIGHBOUR_TIE

            mask = neighbour_mask(dist[..., 0], mask, self.neighbours, NEIGHBOUR_TIE)
        t_col = np.broadcast_to(t_frac[:, None], (n, b))
        flag = np.broadcast_to(attacking[:, None], (n, b))
        own = np.stack([speed, t_col, flag], axis=-1)
        e = _mlp(self._encoder, self._normed("pair", pair))  # (N, B, B, H)
        m = mask[..., None]
        count = np.maximum(m.sum(2), 1).astype(np.float32)
        mean = np.where(m, e, np.float32(0.0)).sum(2) / count
        top = np.where(m, e, -np.inf).max(2)
        top = np.where(m.any(2), top, 0.0).astype(np.float32)
        z = _mlp(self._head, np.concatenate([mean, top, self._normed("own", own)], axis=-1))
        bound = rho * speed
        acc = _to_world(_squash(z.astype(np.float64)), u) * bound[..., None]
        return self._finish(acc, alive, bound)

    def _flat(self, pos, vel, alive, t_frac, attacking, rho) -> NDArray[np.float64]:
        if pos.shape[1] != self.n_birds:
            raise ValueError(f"the flat policy plays B = {self.n_birds} birds, got {pos.shape[1]}")
        w = alive.astype(np.float64)[..., None]
        count = np.maximum(w.sum(1), 1.0)
        centroid = (pos * w).sum(1) / count
        frame, _ = _headings((vel * w).sum(1) / count)
        f = frame[:, None, :]
        rel = _in_frame(pos - centroid[:, None, :], f) * w
        v = _in_frame(vel, f) * w
        birds = np.concatenate([rel, v, w], axis=-1).reshape(pos.shape[0], -1)
        view = np.concatenate([birds, t_frac[:, None], attacking[:, None]], axis=-1)
        z = _mlp(self._net, self._normed("input", view)).reshape(pos.shape[0], self.n_birds, 2)
        bound = rho * np.linalg.norm(vel, axis=-1)
        out = _to_world(_squash(z.astype(np.float64)), f) * bound[..., None]
        return self._finish(out, alive, bound)


def compile_policy(policy: Any) -> PolicyInference:
    """The NumPy inference of a trained :class:`~agents.neural.PerBirdPolicy` or
    :class:`~agents.neural.FlatPolicy` (its weights copied now: retraining the policy
    later does not change it)."""
    return PolicyInference(policy)
