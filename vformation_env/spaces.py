"""Observation and action spaces of the environments, and the learning view.

Two observation modes (``obs_mode``), the same for every environment and both agents
(the games are of full information: controller and attacker see the same thing):

* ``"full"``: the *full observation* of :mod:`vformation_env.players`, what scripted
  players act on (they always receive it, whatever the environment's ``obs_mode``). A
  :class:`gymnasium.spaces.Dict`:

  =========  ===========================  =====================================
  key        space                        meaning
  =========  ===========================  =====================================
  ``pos``    ``Box(-inf, inf, (B, 2))``   positions (float64)
  ``vel``    ``Box(-inf, inf, (B, 2))``   velocities, length per step (float64)
  ``alive``  ``MultiBinary(B)``           1 for the birds still in the flock
  ``step``   ``Discrete(T + 1)``          time index ``t`` (``T``: the budget)
  ``phase``  ``Discrete(3)``              0 removal due, 1 attack window, 2 free
  =========  ===========================  =====================================

  A removed bird keeps flying with its last velocity (no player acts on it and it takes
  no part in ``J``); its ``pos``/``vel`` entries stay the true ones, ``alive`` says 0.

* ``"relative"`` (default, the *learning view*): a flat float32 ``Box(-10, 10,
  (5 B + 4,))`` with finite bounds, what ``PPO("MlpPolicy", env)`` learns from,
  invariant to where the flock is and where it heads. With ``F`` the birds in the flock,
  ``c = mean_F x_i`` (centroid), ``vbar = mean_F v_i`` and ``Q`` the rotation by
  ``-atan2(vbar_y, vbar_x)`` (the mean heading becomes the ``+x`` axis; ``Q = I`` if
  ``vbar = 0``), bird ``i`` fills entries ``5 i .. 5 i + 4``:

  ====  ==================================  =======================================
  k     entry ``5 i + k``                   removed bird
  ====  ==================================  =======================================
  0, 1  ``Q (x_i - c) / POS_SCALE``         0
  2, 3  ``Q v_i / VEL_SCALE``               0
  4     1 (in the flock)                    0
  ====  ==================================  =======================================

  followed by ``t / T`` and the one-hot phase (3 entries). ``POS_SCALE = 3`` (a
  7-bird V then lies within about ``[-2, 2]``), ``VEL_SCALE = 1``;
  every entry is clipped into ``[-10, 10]``. Actions of an agent observing this view
  are read in the same heading frame (rotated back by ``Q^T``), see below.

Action modes (``action_mode``) of the agents (scripted opponents always act in the
players' raw world-frame units):

* ``"normalized"`` (default, what Stable-Baselines3 learns): the controller's action
  is a float32 ``Box(-1, 1, (2 B,))``; bird ``i``'s pair ``u_i`` gives
  ``a_i = rho * ||v_i|| * Q^T u_i``, scaled back onto the control bound
  ``||a_i|| <= rho ||v_i||`` if ``||u_i|| > 1`` (the corners of the square). The
  attacker's displacement action is the same box, ``d_i = M * Q^T u_i``; it is then
  projected by :func:`~vformation_env.games.project_displacement` (the ``R`` birds
  with the largest displacements, each at most ``M``).
* ``"raw"``: accelerations ``(B, 2)`` float64 (``Box(-inf, inf)``) clipped onto the
  bound, and displacements ``(B, 2)`` in ``Box(-M, M)`` projected as above: the units
  of :mod:`vformation_env.players`.

``Q = I`` in the ``"full"`` observation mode. In the remove-birds game (when the
attacker chooses the birds) the attacker's action is a float32 ``Box(-1, 1, (B,))``
of scores in both modes: at ``t = 0`` the ``R`` birds in the flock with the highest
scores are removed (ties: lower index first), so a player's 0/1 removal mask with
``R`` ones removes exactly those birds. Actions outside a box are not an error: the
bound and the projection apply anyway, to finite values of any size (up to the
largest double; a request whose norm overflows is scaled onto the bound all the
same). NaN, infinite values, None, a value that is not real-valued or a wrong shape
raise :class:`ValueError` naming the agent's action: an invalid input, not a move.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from vformation_env.dynamics import onto_bound
from vformation_env.fitness import as_flock_arrays

if TYPE_CHECKING:
    from vformation_env.games import GameSpec

__all__ = [
    "OBS_CLIP",
    "POS_SCALE",
    "VEL_SCALE",
    "attacker_action_space",
    "controller_action_space",
    "decode_acceleration",
    "decode_accelerations",
    "decode_displacement",
    "decode_displacements",
    "full_observation_space",
    "decode_accelerations_batch",
    "relative_observation",
    "relative_views_kernel",
    "relative_observation_size",
    "relative_observation_space",
]

#: Length unit of the relative positions.
POS_SCALE = 3.0
#: Unit of the relative velocities.
VEL_SCALE = 1.0
#: Every entry of the relative view is clipped into ``[-OBS_CLIP, OBS_CLIP]``.
OBS_CLIP = 10.0

OBS_MODES = ("relative", "full")
ACTION_MODES = ("normalized", "raw")


def relative_observation_size(n_birds: int) -> int:
    """Length ``5 B + 4`` of the relative view."""
    return 5 * n_birds + 4


def full_observation_space(n_birds: int, max_steps: int) -> spaces.Dict:
    """The Dict space of the full observation (see the module docstring)."""
    return spaces.Dict(
        {
            "pos": spaces.Box(-np.inf, np.inf, (n_birds, 2), dtype=np.float64),
            "vel": spaces.Box(-np.inf, np.inf, (n_birds, 2), dtype=np.float64),
            "alive": spaces.MultiBinary(n_birds),
            "step": spaces.Discrete(max_steps + 1),
            "phase": spaces.Discrete(3),
        }
    )


def relative_observation_space(n_birds: int) -> spaces.Box:
    """The float32 Box of the relative view, shape ``(5 B + 4,)``."""
    size = relative_observation_size(n_birds)
    return spaces.Box(-OBS_CLIP, OBS_CLIP, (size,), dtype=np.float32)


def controller_action_space(n_birds: int, action_mode: str) -> spaces.Box:
    """The controller's action space in ``action_mode`` (see the module docstring)."""
    if action_mode == "normalized":
        return spaces.Box(-1.0, 1.0, (2 * n_birds,), dtype=np.float32)
    return spaces.Box(-np.inf, np.inf, (n_birds, 2), dtype=np.float64)


def attacker_action_space(spec: GameSpec, action_mode: str) -> spaces.Box | None:
    """The attacker's action space in the game ``spec``; None if it has no move.

    Scores ``(B,)`` when it chooses the birds of an RBG, the controller's space in the
    collision game's bird channel (the row of the adversarial bird is its acceleration,
    the other rows are ignored), displacements otherwise (the spoofing channel's
    offsets included).
    """
    n_birds = spec.flock.n_birds
    if spec.attack_channel == "bird":
        return controller_action_space(n_birds, action_mode)
    if spec.removes_birds:
        if not spec.removal_by_attacker:
            return None
        return spaces.Box(-1.0, 1.0, (n_birds,), dtype=np.float32)
    if spec.attack_window == 0 or spec.displaced_per_step == 0:
        return None
    if action_mode == "normalized":
        return spaces.Box(-1.0, 1.0, (2 * n_birds,), dtype=np.float32)
    bound = spec.displacement_bound
    return spaces.Box(-bound, bound, (n_birds, 2), dtype=np.float64)


# ------------------------------------------------------------------ decoding
@numba.njit(cache=True, nogil=True, inline="always")
def _huge_request(x, y, c, s, rotate, unit):
    """Direction and size of a finite request whose norm overflows on the ordinary path.

    The request is ``unit * Q^T (x, y)`` (the rotation by ``(c, s)`` when ``rotate``).
    The ordinary path computes ``sqrt(x * x + y * y)`` of the decoded request, which is
    ``inf`` from about ``1.3e154`` on; here ``(x, y)`` is first divided by its largest
    component, so nothing overflows before the norm.

    Returns
    -------
    (ux, uy, norm, key) : tuple of float
        The unit direction, the norm (``inf`` when it exceeds the largest double) and
        ``log(norm / unit)``, finite: it orders two requests of the same ``unit``
        whose norms are both ``inf``.
    """
    m = max(abs(x), abs(y))  # > 0: a zero request does not overflow
    px = x / m
    py = y / m
    if rotate:
        px, py = c * px - s * py, s * px + c * py
    n = math.sqrt(px * px + py * py)  # ~1 .. sqrt(2): no overflow, no underflow
    return px / n, py / n, (m * unit) * n, math.log(m) + math.log(n)


@numba.njit(cache=True, nogil=True, inline="always")
def decode_acceleration(x, y, vx, vy, c, s, rotate, normalized, rho):
    """Compiled: one bird's acceleration from the controller's action ``(x, y)``.

    ``rotate``: the action is in the heading frame ``(c, s)`` (rotated back by
    ``Q^T``); ``normalized``: it is in units of the bound ``rho * ||v||`` (the
    ``"normalized"`` action mode). The result is scaled back onto the control bound
    :func:`~vformation_env.dynamics.onto_bound`, a finite request of any size
    included. Returns ``(ax, ay)``.
    """
    bound = rho * math.sqrt(vx * vx + vy * vy)
    ax = x
    ay = y
    if rotate:
        ax, ay = c * ax - s * ay, s * ax + c * ay
    if normalized:
        ax = ax * bound
        ay = ay * bound
    na = math.sqrt(ax * ax + ay * ay)
    if na <= bound:
        return ax, ay
    if na < math.inf:
        return onto_bound(ax, ay, na, bound)
    # a huge request (the norm overflowed): onto the bound all the same
    ux, uy, na, _ = _huge_request(x, y, c, s, rotate, bound if normalized else 1.0)
    na = min(na, bound)
    return ux * na, uy * na


@numba.njit(cache=True, nogil=True, inline="always")
def decode_displacement(x, y, c, s, rotate, normalized, bound_m):
    """Compiled: one bird's displacement request from the attacker's action ``(x, y)``.

    ``rotate`` and ``normalized`` as in :func:`decode_acceleration` (the unit is
    ``M``). Returns ``(dx, dy, norm, key)``: the request and its norm; for a request
    whose norm overflows, ``(dx, dy)`` is its direction times the norm, or the unit
    direction when the norm is ``inf``, and ``key`` orders such requests (``0``
    otherwise). The budget (:mod:`vformation_env.attack_budget`) applies next.
    """
    dx = x
    dy = y
    if rotate:
        dx, dy = c * dx - s * dy, s * dx + c * dy
    if normalized:
        dx = dx * bound_m
        dy = dy * bound_m
    nd = math.sqrt(dx * dx + dy * dy)
    if nd < math.inf:
        return dx, dy, nd, 0.0
    dx, dy, nd, key = _huge_request(x, y, c, s, rotate, bound_m if normalized else 1.0)
    if nd < math.inf:
        dx = dx * nd
        dy = dy * nd
    return dx, dy, nd, key


@numba.njit(cache=True, nogil=True)
def decode_accelerations(u, vel, alive, c, s, rho, out):
    """Compiled: :func:`decode_acceleration` of a normalized action ``u`` ``(B, 2)`` in
    the heading frame ``(c, s)``, for every bird (zero for removed birds), into ``out``."""
    for i in range(u.shape[0]):
        if alive[i]:
            ax, ay = decode_acceleration(
                u[i, 0], u[i, 1], vel[i, 0], vel[i, 1], c, s, True, True, rho
            )
        else:
            ax, ay = 0.0, 0.0
        out[i, 0] = ax
        out[i, 1] = ay


@numba.njit(cache=True, nogil=True)
def decode_displacements(u, c, s, bound_m, out):
    """Compiled: the requests ``M Q^T u_i`` of a normalized action ``u`` ``(B, 2)``
    into ``out`` (the budget's projection is the game's)."""
    for i in range(u.shape[0]):
        dx, dy, nd, _ = decode_displacement(u[i, 0], u[i, 1], c, s, True, True, bound_m)
        if not nd < math.inf:
            dx = dx * bound_m
            dy = dy * bound_m
        out[i, 0] = dx
        out[i, 1] = dy


@numba.njit(cache=True, nogil=True)
def relative_view_kernel(pos, vel, alive, t_frac, phase, out, frame):
    """Compiled relative view of one flock (no validation).

    ``pos``, ``vel`` float64 ``(B, 2)``, ``alive`` bool ``(B,)``; writes the view into
    ``out`` (float32 ``(5 B + 4,)``) and the unit mean heading ``(cos, sin)`` into
    ``frame`` (float64 ``(2,)``).
    """
    n_birds = pos.shape[0]
    cx = 0.0
    cy = 0.0
    mvx = 0.0
    mvy = 0.0
    n_alive = 0
    for i in range(n_birds):
        if alive[i]:
            n_alive += 1
            cx += pos[i, 0]
            cy += pos[i, 1]
            mvx += vel[i, 0]
            mvy += vel[i, 1]
    c = 1.0
    s = 0.0
    if n_alive > 0:
        cx /= n_alive
        cy /= n_alive
        norm = math.sqrt(mvx * mvx + mvy * mvy)
        if norm > 0.0:
            c = mvx / norm
            s = mvy / norm
    frame[0] = c
    frame[1] = s
    for i in range(n_birds):
        base = 5 * i
        if alive[i]:
            dx = pos[i, 0] - cx
            dy = pos[i, 1] - cy
            px = (c * dx + s * dy) / POS_SCALE
            py = (c * dy - s * dx) / POS_SCALE
            vx = (c * vel[i, 0] + s * vel[i, 1]) / VEL_SCALE
            vy = (c * vel[i, 1] - s * vel[i, 0]) / VEL_SCALE
            out[base] = min(max(px, -OBS_CLIP), OBS_CLIP)
            out[base + 1] = min(max(py, -OBS_CLIP), OBS_CLIP)
            out[base + 2] = min(max(vx, -OBS_CLIP), OBS_CLIP)
            out[base + 3] = min(max(vy, -OBS_CLIP), OBS_CLIP)
            out[base + 4] = 1.0
        else:
            for k in range(5):
                out[base + k] = 0.0
    tail = 5 * n_birds
    out[tail] = min(max(t_frac, -OBS_CLIP), OBS_CLIP)
    for k in range(3):
        out[tail + 1 + k] = 1.0 if phase == k else 0.0


@numba.njit(cache=True, nogil=True)
def relative_views_kernel(pos, vel, alive, t_frac, phase, out, frames):
    """Compiled: :func:`relative_view_kernel` of ``K`` flocks (``pos``, ``vel`` ``(K, B,
    2)``, ``alive`` ``(K, B)``, ``t_frac``, ``phase`` ``(K,)``) into ``out`` ``(K, 5 B +
    4)`` and ``frames`` ``(K, 2)``."""
    for k in range(pos.shape[0]):
        relative_view_kernel(pos[k], vel[k], alive[k], t_frac[k], phase[k], out[k], frames[k])


@numba.njit(cache=True, nogil=True)
def decode_accelerations_batch(u, vel, alive, frames, rho, out):
    """Compiled: :func:`decode_accelerations` of ``K`` flocks (``u``, ``vel``, ``out``
    ``(K, B, 2)``, ``alive`` ``(K, B)``, ``frames`` ``(K, 2)``)."""
    for k in range(u.shape[0]):
        decode_accelerations(u[k], vel[k], alive[k], frames[k, 0], frames[k, 1], rho, out[k])


def relative_observation(
    pos: ArrayLike,
    vel: ArrayLike,
    alive: ArrayLike | None = None,
    step: int = 0,
    max_steps: int = 1,
    phase: int = 2,
) -> NDArray[np.float32]:
    """The relative (learning) view of one flock, as the environments compute it.

    Parameters
    ----------
    pos, vel : array_like, shape ``(B, 2)``
    alive : array_like of bool, shape ``(B,)``, optional
        Default: every bird.
    step : int
        Time index ``t``.
    max_steps : int
        The game's budget ``T`` (``t / T`` is the step fraction), ``>= 1``.
    phase : int
        0, 1 or 2 (:data:`~vformation_env.players.PHASE_REMOVE` ...).

    Returns
    -------
    ndarray of float32, shape ``(5 B + 4,)``
        See the module docstring for the layout.
    """
    pos_a, vel_a, alive_a = as_flock_arrays(pos, vel, alive, min_birds=1)
    if pos_a.ndim != 2:
        raise ValueError(f"pos must have shape (B, 2), got {pos_a.shape}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if phase not in (0, 1, 2):
        raise ValueError(f"phase must be 0, 1 or 2, got {phase!r}")
    out = np.empty(relative_observation_size(pos_a.shape[0]), dtype=np.float32)
    frame = np.empty(2)
    relative_view_kernel(
        np.ascontiguousarray(pos_a),
        np.ascontiguousarray(vel_a),
        np.ascontiguousarray(alive_a),
        float(step) / max_steps,
        int(phase),
        out,
        frame,
    )
    return out
