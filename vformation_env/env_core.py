"""The engine under the environments: ``K`` flocks of one game, stepped by one compiled call.

:class:`FlockBatch` holds the state of ``K`` games of one
:class:`~vformation_env.games.GameSpec` and advances all of them with one call of a
numba kernel: decode the actions, project the displacements, the transition, the
collision count, ``J`` (the compiled :func:`~vformation_env.fitness.state_fitness`),
the reward, the outcome and the learning view. The single-agent and the PettingZoo
environments use it with ``K = 1``; the vector environment with ``K = num_envs``.

It is the arithmetic of :meth:`vformation_env.games.Game.step`, operation for
operation, so a game played through an environment goes through the same states as
:func:`~vformation_env.match.play_match` with the same seed (``tests/test_envs.py``
checks it state for state). The start states are drawn by compiled replicas of
:meth:`~vformation_env.games.GameSpec.initial_state` that consume the generator the same
way (a random flock costs about a millisecond in Python, which would dominate an
episode of 40 steps of a few microseconds each).

Rewards (controller; the attacker receives the negative): ``J(s_t) - J(s_{t+1})`` per
step, plus ``outcome_bonus`` when the controller wins and minus it when the budget is
spent without a win. A bird that stops dead can never move again (its control bound
is 0) and ``J`` is undefined: the game is then lost at once (``terminated``, reward
``-outcome_bonus``, outcome ``"attacker"``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from vformation_env.config import FlockConfig, check_real
from vformation_env.fitness import state_fitness
from vformation_env.formations import leader_index
from vformation_env.games import GameSpec, make_game_spec
from vformation_env.players import PHASE_ATTACK, PHASE_FREE, PHASE_REMOVE
from vformation_env.spaces import (
    ACTION_MODES,
    OBS_MODES,
    relative_observation_size,
    relative_view_kernel,
)

__all__ = [
    "EnvOptions",
    "FlockBatch",
    "OUTCOMES",
    "FIRST",
    "as_action",
    "build_game",
    "child_seed",
    "draw_start_states",
]

#: ``info["outcome"]`` by outcome code (``FlockBatch.clock[:, 1]``).
OUTCOMES = ("running", "controller", "attacker", "attacker")
_RUNNING, _WON, _LOST, _STALLED = 0, 1, 2, 3

# Same defaults as GameSpec.initial_state -> sample_ideal_v / random_flock.
_IDEAL_SPEED = (0.5, 1.0)
_IDEAL_ORIGIN = (-10.0, 10.0)
_FLOCK_POS = (0.0, 3.0)
_FLOCK_VEL = (0.25, 0.75)
_FLOCK_MAX_TRIES = 10_000
_FLOCK_RESTART = 200
_POOL = 160  # uniforms per flock and round of the random-flock sampler (even)


@dataclass(frozen=True)
class EnvOptions:
    """Options of an environment on top of its game.

    Parameters
    ----------
    obs_mode : {"full", "relative"}
        ``"full"``: the players' observation dict; ``"relative"``: the flat learning
        view (see :mod:`vformation_env.spaces`).
    action_mode : {"normalized", "raw"}
        How the agents' actions are read (see :mod:`vformation_env.spaces`).
    outcome_bonus : float, default 1.0
        Reward added for the winner and subtracted for the loser at the end of a
        game, ``>= 0``.
    """

    obs_mode: str = "full"
    action_mode: str = "normalized"
    outcome_bonus: float = 1.0

    def __post_init__(self) -> None:
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        bonus = check_real("outcome_bonus", self.outcome_bonus, low=0.0)
        object.__setattr__(self, "outcome_bonus", bonus)


ENV_OPTIONS = tuple(f.name for f in fields(EnvOptions))
FLOCK_FIELDS = tuple(f.name for f in fields(FlockConfig))


def build_game(
    game: str | GameSpec = "reach",
    flock: FlockConfig | Mapping[str, Any] | None = None,
    **config: Any,
) -> tuple[GameSpec, EnvOptions]:
    """Split an environment's keyword arguments into its game and its options.

    Parameters
    ----------
    game : str or GameSpec
        A game name of :func:`~vformation_env.games.make_game_spec` (``"reach"``,
        ``"remove_birds"``, ``"random_displacement"``, ``"ampc_attack"`` and their
        aliases) or a ready spec (then no other game or flock parameter is allowed).
    flock : FlockConfig or dict, optional
        Model constants; the fields of :class:`~vformation_env.config.FlockConfig`
        (``n_birds``, ``phi``, ``rho``, ...) may also be passed directly.
    **config
        Game parameters (``m``, ``removed``, ``n_remove``, ``M``, ``R``,
        ``attack_steps``, ``recovery_steps``, ``start``), flock fields and the
        :class:`EnvOptions` (``obs_mode``, ``action_mode``, ``outcome_bonus``).

    Returns
    -------
    spec : GameSpec
    options : EnvOptions

    Raises
    ------
    ValueError
        An unknown or invalid parameter (the message names it).
    """
    options = {k: config.pop(k) for k in list(config) if k in ENV_OPTIONS}
    flock_kw = {k: config.pop(k) for k in list(config) if k in FLOCK_FIELDS}
    if isinstance(game, GameSpec):
        extra = sorted(config) + sorted(flock_kw) + (["flock"] if flock is not None else [])
        if extra:
            raise ValueError(
                f"game is a ready GameSpec; game/flock parameters {extra} are not allowed "
                "with it (put them in the spec)"
            )
        spec = game
    elif isinstance(game, str):
        if flock is None:
            flock_cfg = FlockConfig(**flock_kw)
        elif isinstance(flock, FlockConfig):
            flock_cfg = flock.replace(**flock_kw) if flock_kw else flock
        elif isinstance(flock, Mapping):
            unknown = set(flock) - set(FLOCK_FIELDS)
            if unknown:
                raise ValueError(
                    f"unknown flock field(s) {sorted(unknown)}; allowed: {list(FLOCK_FIELDS)}"
                )
            flock_cfg = FlockConfig(**{**flock, **flock_kw})
        else:
            raise ValueError(f"flock must be a FlockConfig or a dict, got {type(flock).__name__}")
        try:
            spec = make_game_spec(game, flock_cfg, **config)
        except ValueError as err:
            if "unknown parameter" not in str(err):
                raise
            raise ValueError(
                f"{err}; environment options: {list(ENV_OPTIONS)}; flock fields: "
                f"{list(FLOCK_FIELDS)}"
            ) from None
    else:
        raise ValueError(f"game must be a game name or a GameSpec, got {type(game).__name__}")
    return spec, EnvOptions(**options)


def as_action(name: str, value: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """``value`` as a C-contiguous float64 array of ``shape``.

    Raises
    ------
    ValueError
        Naming ``name`` when ``value`` is not numeric or has another shape (NaN and
        infinite values are caught by the compiled step).
    """
    if type(value) is np.ndarray and value.shape == shape and value.dtype.kind == "f":
        return value.astype(np.float64)  # the common case: a fresh C-contiguous copy
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape {shape}") from None
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return np.ascontiguousarray(arr)


# ----------------------------------------------------------------------- start states
@numba.njit(cache=True, nogil=True)
def _ideal_v_kernel(u, lead, d0, ul, speed_lo, speed_hi, box_lo, box_hi, pos, vel):
    """Ideal Vs from 4 uniforms per flock (heading, speed, origin x, origin y).

    The arithmetic of ``sample_ideal_v`` -> ``ideal_v``, term by term.
    """
    n_birds = pos.shape[1]
    two_pi = 2.0 * math.pi
    for k in range(pos.shape[0]):
        heading = 0.0 + (two_pi - 0.0) * u[k, 0]
        speed = speed_lo + (speed_hi - speed_lo) * u[k, 1]
        ox = box_lo + (box_hi - box_lo) * u[k, 2]
        oy = box_lo + (box_hi - box_lo) * u[k, 3]
        fx = math.cos(heading)
        fy = math.sin(heading)
        lx = -fy
        ly = fx
        for j in range(n_birds):
            offset = j - lead
            places = abs(offset)
            side = -1 if offset > 0 else (1 if offset < 0 else 0)
            back = places * d0
            lateral = (side * places) * ul
            pos[k, j, 0] = (ox - back * fx) + lateral * lx
            pos[k, j, 1] = (oy - back * fy) + lateral * ly
            vel[k, j, 0] = speed * fx
            vel[k, j, 1] = speed * fy


@numba.njit(cache=True, nogil=True)
def _random_flock_kernel(u, used, placed, tries, status, pos, lo, hi, d_min, restart, max_tries):
    """Resumable compiled ``random_flock`` position sampler for several flocks.

    Flock ``k`` consumes the uniforms ``u[k]`` two per candidate from ``used[k]`` on,
    with the rules of :func:`~vformation_env.formations.random_flock`. ``status[k]``:
    0 running, 1 done, 2 out of tries. A flock whose pool runs out stays at 0 with
    ``used[k] = len(u[k])``; call again with a fresh pool and ``used[k] = 0``.
    """
    n_birds = pos.shape[1]
    pool = u.shape[1]
    span = hi - lo
    d2_safe = d_min * d_min * (1.0 + 1e-9)  # q >= d2_safe: sqrt(q) >= d_min for sure
    for k in range(pos.shape[0]):
        if status[k] != 0:
            continue
        while placed[k] < n_birds:
            if used[k] + 2 > pool:
                break
            cx = lo + span * u[k, used[k]]
            cy = lo + span * u[k, used[k] + 1]
            used[k] += 2
            tries[k] += 1
            ok = True
            for j in range(placed[k]):
                dx = pos[k, j, 0] - cx
                dy = pos[k, j, 1] - cy
                q = dx * dx + dy * dy
                if q < d2_safe and not math.sqrt(q) >= d_min:
                    ok = False
                    break
            if ok:
                pos[k, placed[k], 0] = cx
                pos[k, placed[k], 1] = cy
                placed[k] += 1
                continue
            if tries[k] % restart == 0:
                placed[k] = 0
            if tries[k] >= max_tries:
                status[k] = 2
                break
        if placed[k] == n_birds:
            status[k] = 1


def draw_start_states(
    spec: GameSpec, rng: np.random.Generator, n: int, *, exact: bool = False
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Draw ``n`` start states of ``spec`` (before any removal).

    Parameters
    ----------
    spec : GameSpec
    rng : numpy Generator
    n : int
        Number of flocks.
    exact : bool
        With ``n = 1``: consume ``rng`` exactly as ``spec.initial_state(rng)`` does, so
        the state is the same one (the environments use this to reproduce
        :func:`~vformation_env.match.play_match`). Otherwise only the distribution is
        the same.

    Returns
    -------
    pos, vel : ndarray, shape ``(n, B, 2)``
    """
    n_birds = spec.flock.n_birds
    pos = np.empty((n, n_birds, 2))
    vel = np.empty((n, n_birds, 2))
    if spec.start == "ideal_v":
        u = rng.random((n, 4))
        _ideal_v_kernel(
            u,
            leader_index(n_birds),
            spec.flock.d0,
            spec.flock.upwash_lateral,
            *_IDEAL_SPEED,
            *_IDEAL_ORIGIN,
            pos,
            vel,
        )
        return pos, vel
    if spec.start != "random_flock":  # a start this module does not know: slow path
        for k in range(n):
            state = spec.initial_state(rng)
            pos[k], vel[k] = state.pos, state.vel
        return pos, vel
    used = np.zeros(n, dtype=np.int64)
    placed = np.zeros(n, dtype=np.int64)
    tries = np.zeros(n, dtype=np.int64)
    status = np.zeros(n, dtype=np.int8)
    rules = (*_FLOCK_POS, spec.flock.d_min, _FLOCK_RESTART, _FLOCK_MAX_TRIES)
    u = rng.random((n, _POOL))
    _random_flock_kernel(u, used, placed, tries, status, pos, *rules)
    pending = np.flatnonzero(status == 0)
    while pending.size:  # the flocks whose pool ran out go on with a fresh one
        u = rng.random((pending.size, _POOL))
        sub = [np.zeros(pending.size, np.int64), placed[pending], tries[pending], status[pending]]
        sub_pos = pos[pending]
        _random_flock_kernel(u, *sub, sub_pos, *rules)
        used[pending], placed[pending], tries[pending], status[pending] = sub
        pos[pending] = sub_pos
        pending = pending[status[pending] == 0]
    if np.any(status == 2):
        raise ValueError(
            f"random_flock: could not place {n_birds} birds at distance >= "
            f"d_min={spec.flock.d_min} in the box {_FLOCK_POS!r} after "
            f"{_FLOCK_MAX_TRIES} draws; enlarge pos_range"
        )
    lo, hi = _FLOCK_VEL
    if exact and n == 1:
        # the velocities are the uniforms right after the last position candidate
        rest = u[0, used[0] :]
        need = 2 * n_birds
        if rest.size < need:
            rest = np.concatenate([rest, rng.random(need - rest.size)])
        vel[0] = (lo + (hi - lo) * rest[:need]).reshape(n_birds, 2)
    else:
        vel[:] = lo + (hi - lo) * rng.random((n, n_birds, 2))
    return pos, vel


# ------------------------------------------------------------------------ the step
# fpar: rho, v_max (<= 0: none), d_min, w, d0, lam, theta, M, phi, bonus
# ipar: R, attack_window, counted_from, max_steps, ctrl_norm, ctrl_rot, att_norm,
#       att_rot, relative, has_disp
# ints[k]: t, outcome, convergence step, collisions so far, collisions of the step,
#          terminated, truncated
# floats[k]: J, vm, cv, ub, reward of the step, cos and sin of the view's heading


@numba.njit(cache=True, nogil=True)
def _actions_finite(acc, disp, active, has_disp):
    """0 if every action of an active flock is finite, else ``k + 1`` (controller of
    flock ``k``) or ``-(k + 1)`` (attacker)."""
    for k in range(acc.shape[0]):
        if not active[k]:
            continue
        for i in range(acc.shape[1]):
            if not (math.isfinite(acc[k, i, 0]) and math.isfinite(acc[k, i, 1])):
                return k + 1
        if has_disp:
            for i in range(disp.shape[1]):
                if not (math.isfinite(disp[k, i, 0]) and math.isfinite(disp[k, i, 1])):
                    return -(k + 1)
    return 0


@numba.njit(cache=True, nogil=True)
def _advance_one(
    k,
    pos,
    vel,
    alive,
    ints,
    floats,
    acc_in,
    disp_in,
    fpar,
    ipar,
    rel,
    applied,
    work,
    scratch,
):
    """Advance flock ``k`` by one step (see :class:`FlockBatch` for the arrays).

    ``applied[k]`` receives the displacements the step applied (after the projection).
    ``work`` (float64 ``(4, B, 2)``) and ``scratch`` (float64 ``(3, B)``) are work space.
    """
    n_birds = pos.shape[1]
    rho = fpar[0]
    v_max = fpar[1]
    d_min = fpar[2]
    bound_m = fpar[7]
    phi = fpar[8]
    bonus = fpar[9]
    n_disp = ipar[0]
    attack_window = ipar[1]
    counted_from = ipar[2]
    max_steps = ipar[3]
    ints[k, 4] = 0
    ints[k, 5] = 0
    ints[k, 6] = 0
    for i in range(n_birds):
        applied[k, i, 0] = 0.0
        applied[k, i, 1] = 0.0
    if ints[k, 1] == 1:
        # won at t = 0 (a V from the start): the episode ends without a move
        floats[k, 4] = bonus
        ints[k, 5] = 1
        return
    c = floats[k, 5]
    s = floats[k, 6]
    acc = work[0]
    disp = work[1]
    prev = work[2]
    nrm = work[3]
    # controller: decode, zero the removed birds, clip onto the bound
    for i in range(n_birds):
        ax = acc_in[k, i, 0]
        ay = acc_in[k, i, 1]
        if ipar[5]:
            ax, ay = c * ax - s * ay, s * ax + c * ay
        vx = vel[k, i, 0]
        vy = vel[k, i, 1]
        bound = rho * math.sqrt(vx * vx + vy * vy)
        if ipar[4]:
            ax = ax * bound
            ay = ay * bound
        if not alive[k, i]:
            ax = 0.0
            ay = 0.0
        na = math.sqrt(ax * ax + ay * ay)
        if na > bound:
            f = bound / na
            ax = ax * f
            ay = ay * f
        acc[i, 0] = ax
        acc[i, 1] = ay
    # attacker: decode, then project onto R birds and magnitude M
    t = ints[k, 0]
    attacking = ipar[9] != 0 and t < attack_window and n_disp > 0
    for i in range(n_birds):
        dx = 0.0
        dy = 0.0
        if attacking and alive[k, i]:
            dx = disp_in[k, i, 0]
            dy = disp_in[k, i, 1]
            if ipar[7]:
                dx, dy = c * dx - s * dy, s * dx + c * dy
            if ipar[6]:
                dx = dx * bound_m
                dy = dy * bound_m
        disp[i, 0] = dx
        disp[i, 1] = dy
        nrm[i, 0] = math.sqrt(dx * dx + dy * dy)
        nrm[i, 1] = 0.0  # 1: kept
    if attacking:
        for _ in range(min(n_disp, n_birds)):
            best = -1
            for i in range(n_birds):
                if nrm[i, 1] == 0.0 and (best < 0 or nrm[i, 0] > nrm[best, 0]):
                    best = i
            if best >= 0:
                nrm[best, 1] = 1.0
        for i in range(n_birds):
            if nrm[i, 1] == 0.0 or not nrm[i, 0] > 0.0:
                disp[i, 0] = 0.0
                disp[i, 1] = 0.0
            elif nrm[i, 0] > bound_m:
                f = bound_m / nrm[i, 0]
                disp[i, 0] = disp[i, 0] * f
                disp[i, 1] = disp[i, 1] * f
            applied[k, i, 0] = disp[i, 0]
            applied[k, i, 1] = disp[i, 1]
    # the transition v' = v + a, x' = x + v' + d
    for i in range(n_birds):
        prev[i, 0] = pos[k, i, 0]
        prev[i, 1] = pos[k, i, 1]
        vx = vel[k, i, 0] + acc[i, 0]
        vy = vel[k, i, 1] + acc[i, 1]
        if v_max > 0.0:
            sp = math.sqrt(vx * vx + vy * vy)
            if sp > v_max:
                vx = vx * (v_max / sp)
                vy = vy * (v_max / sp)
        vel[k, i, 0] = vx
        vel[k, i, 1] = vy
        pos[k, i, 0] = (pos[k, i, 0] + vx) + disp[i, 0]
        pos[k, i, 1] = (pos[k, i, 1] + vy) + disp[i, 1]
    # collisions during the step (the rule of vformation_env.collisions); a pair whose
    # squared closest approach is safely above d_min**2 is rejected without a sqrt
    n_hits = 0
    d2_safe = d_min * d_min * (1.0 + 1e-9)
    for i in range(n_birds):
        if not alive[k, i]:
            continue
        for j in range(i + 1, n_birds):
            if not alive[k, j]:
                continue
            rx = prev[j, 0] - prev[i, 0]
            ry = prev[j, 1] - prev[i, 1]
            drx = (pos[k, j, 0] - prev[j, 0]) - (pos[k, i, 0] - prev[i, 0])
            dry = (pos[k, j, 1] - prev[j, 1]) - (pos[k, i, 1] - prev[i, 1])
            dd = drx * drx + dry * dry
            sc = 0.0
            if dd > 0.0:
                sc = min(max(-(rx * drx + ry * dry) / dd, 0.0), 1.0)
            cx = rx + sc * drx
            cy = ry + sc * dry
            q = cx * cx + cy * cy
            if q >= d2_safe:
                continue
            closest = math.sqrt(q)
            if closest < d_min:
                start = math.sqrt(rx * rx + ry * ry)
                if start >= d_min or closest < start - 1e-9:
                    n_hits += 1
    ints[k, 4] = n_hits
    ints[k, 3] += n_hits
    # J, reward, outcome
    j_new, vm, cv, ub = state_fitness(
        pos[k], vel[k], alive[k], fpar[3], fpar[4], fpar[5], fpar[6], scratch
    )
    j_old = floats[k, 0]
    floats[k, 0] = j_new
    floats[k, 1] = vm
    floats[k, 2] = cv
    floats[k, 3] = ub
    t += 1
    ints[k, 0] = t
    if not math.isfinite(j_new):
        ints[k, 1] = 3
        floats[k, 4] = -bonus
        ints[k, 5] = 1
    else:
        r = j_old - j_new
        if counted_from <= t and t <= max_steps and j_new < phi:
            ints[k, 1] = 1
            ints[k, 2] = t - counted_from
            r += bonus
            ints[k, 5] = 1
        elif t >= max_steps:
            ints[k, 1] = 2
            r -= bonus
            ints[k, 6] = 1
        floats[k, 4] = r
    if ipar[8]:
        phase = 1 if t < attack_window else 2
        frame = floats[k, 5:7]
        relative_view_kernel(pos[k], vel[k], alive[k], t / max_steps, phase, rel[k], frame)


@numba.njit(cache=True, nogil=True)
def _advance_serial(
    pos,
    vel,
    alive,
    ints,
    floats,
    acc_in,
    disp_in,
    active,
    fpar,
    ipar,
    rel,
    applied,
):
    bad = _actions_finite(acc_in, disp_in, active, ipar[9] != 0)
    if bad != 0:
        return bad
    work = np.empty((4, pos.shape[1], 2))
    scratch = np.empty((3, pos.shape[1]))
    for k in range(pos.shape[0]):
        if active[k]:
            _advance_one(
                k,
                pos,
                vel,
                alive,
                ints,
                floats,
                acc_in,
                disp_in,
                fpar,
                ipar,
                rel,
                applied,
                work,
                scratch,
            )
        else:
            floats[k, 4] = 0.0
            ints[k, 4] = 0
            ints[k, 5] = 0
            ints[k, 6] = 0
            applied[k] = 0.0
    return 0


@numba.njit(cache=True, nogil=True, parallel=True)
def _advance_parallel(
    pos,
    vel,
    alive,
    ints,
    floats,
    acc_in,
    disp_in,
    active,
    fpar,
    ipar,
    rel,
    applied,
):
    bad = _actions_finite(acc_in, disp_in, active, ipar[9] != 0)
    if bad != 0:
        return bad
    n_birds = pos.shape[1]
    for k in numba.prange(pos.shape[0]):
        if active[k]:
            work = np.empty((4, n_birds, 2))
            scratch = np.empty((3, n_birds))
            _advance_one(
                k,
                pos,
                vel,
                alive,
                ints,
                floats,
                acc_in,
                disp_in,
                fpar,
                ipar,
                rel,
                applied,
                work,
                scratch,
            )
        else:
            floats[k, 4] = 0.0
            ints[k, 4] = 0
            ints[k, 5] = 0
            ints[k, 6] = 0
            applied[k] = 0.0
    return 0


@numba.njit(cache=True, nogil=True)
def _refresh_kernel(pos, vel, alive, ints, floats, pending, idx, fpar, ipar, rel):
    """``J``, the win at ``t = 0`` and the relative view of the flocks ``idx`` after a
    start or a removal. Returns ``k + 1`` if flock ``k`` has a bird at zero speed."""
    scratch = np.empty((3, pos.shape[1]))
    for n in range(idx.shape[0]):
        k = idx[n]
        j_val, vm, cv, ub = state_fitness(
            pos[k], vel[k], alive[k], fpar[3], fpar[4], fpar[5], fpar[6], scratch
        )
        if not math.isfinite(j_val):
            return k + 1
        floats[k, 0] = j_val
        floats[k, 1] = vm
        floats[k, 2] = cv
        floats[k, 3] = ub
        if ipar[2] == 0 and j_val < fpar[8] and not pending[k]:
            ints[k, 1] = 1
            ints[k, 2] = 0
        if ipar[8]:
            t = ints[k, 0]
            phase = 0 if pending[k] else (1 if t < ipar[1] else 2)
            frame = floats[k, 5:7]
            relative_view_kernel(pos[k], vel[k], alive[k], t / ipar[3], phase, rel[k], frame)
    return 0


#: ``FlockBatch.start(FIRST, ...)``: start flock 0 (the single-flock environments).
FIRST = slice(0, 1)
_FIRST_INDEX = np.array([0])
_START_INTS = np.array([0, _RUNNING, -1, 0, 0, 0, 0])


def child_seed(root: np.random.SeedSequence, i: int) -> np.random.SeedSequence:
    """The ``i``-th child of ``root``, as ``root.spawn`` makes it (without spawning)."""
    return np.random.SeedSequence(
        root.entropy, spawn_key=(*root.spawn_key, i), pool_size=root.pool_size
    )


class FlockBatch:
    """``K`` games of one spec, advanced together by one compiled call.

    Parameters
    ----------
    spec : GameSpec
    options : EnvOptions
    n_flocks : int
        ``K``.
    controller_agent, attacker_agent : bool
        Whether that side's actions come from an agent (read in ``options.action_mode``
        and, with the relative view, in the heading frame) or from a scripted player
        (raw world-frame accelerations / displacements).
    parallel : bool
        Step the flocks on all of numba's threads.

    Attributes
    ----------
    pos, vel : ndarray, shape ``(K, B, 2)``
    alive : bool ndarray, shape ``(K, B)``
    clock : int64 ndarray, shape ``(K, 4)``
        ``t``, outcome code (index into :data:`OUTCOMES`), convergence step (-1 until
        won), collisions so far.
    fit : ndarray, shape ``(K, 4)``
        ``J, vm, cv, ub`` of the current states.
    frame : ndarray, shape ``(K, 2)``
        ``(cos, sin)`` of the mean heading of the last relative view (``(1, 0)`` in the
        full observation mode).
    rel : float32 ndarray, shape ``(K, 5 B + 4)``
        The relative views (relative mode only).
    pending : bool ndarray, shape ``(K,)``
        The attacker's removal is due (RBG without named birds).
    reward, hits : ndarray, shape ``(K,)``
        Controller reward and collisions of the last step.
    disp : ndarray, shape ``(K, B, 2)``
        The displacements the last step applied, after the projection onto ``R``
        birds and magnitude ``M`` (world frame; zeros outside the attack window and
        after a start or a removal): what a rendered frame draws as arrows.
    terminated, truncated : bool ndarray, shape ``(K,)``
        The flags of the last step (fresh arrays).

    Notes
    -----
    ``clock``, ``hits``, ``fit``, ``reward`` and ``frame`` are views of two packed
    arrays, ``ints`` (int64 ``(K, 7)``) and ``floats`` (``(K, 7)``), which is what the
    compiled step reads and writes.
    """

    def __init__(
        self,
        spec: GameSpec,
        options: EnvOptions,
        n_flocks: int = 1,
        *,
        controller_agent: bool = True,
        attacker_agent: bool = False,
        parallel: bool = False,
    ) -> None:
        self.spec = spec
        self.options = options
        self.n_flocks = n_flocks
        n_birds = spec.flock.n_birds
        self.n_birds = n_birds
        self.pos = np.zeros((n_flocks, n_birds, 2))
        self.vel = np.zeros((n_flocks, n_birds, 2))
        self.alive = np.ones((n_flocks, n_birds), dtype=bool)
        # the compiled step reads and writes two packed arrays (fewer arguments to
        # dispatch); the named attributes are views of them
        self.ints = np.zeros((n_flocks, 7), dtype=np.int64)
        self.floats = np.zeros((n_flocks, 7))
        self.clock = self.ints[:, :4]
        self.hits = self.ints[:, 4]
        self.fit = self.floats[:, :4]
        self.reward = self.floats[:, 4]
        self.frame = self.floats[:, 5:7]
        self.frame[:, 0] = 1.0
        self.rel = np.zeros((n_flocks, relative_observation_size(n_birds)), dtype=np.float32)
        self.pending = np.zeros(n_flocks, dtype=bool)
        self.disp = np.zeros((n_flocks, n_birds, 2))
        self._zero_disp = np.zeros((n_flocks, n_birds, 2))
        self._all = np.ones(n_flocks, dtype=bool)
        self._advance = _advance_parallel if parallel else _advance_serial
        relative = options.obs_mode == "relative"
        normalized = options.action_mode == "normalized"
        f = spec.flock
        self.fpar = np.array(
            [
                f.rho,
                -1.0 if f.v_max is None else f.v_max,
                f.d_min,
                f.w,
                f.d0,
                f.lam,
                f.theta,
                spec.displacement_bound,
                f.phi,
                options.outcome_bonus,
            ]
        )
        self.ipar = np.array(
            [
                spec.displaced_per_step,
                spec.attack_window,
                spec.counted_from,
                spec.max_steps,
                controller_agent and normalized,
                controller_agent and relative,
                attacker_agent and normalized,
                attacker_agent and relative,
                relative,
                0,
            ],
            dtype=np.int64,
        )
        self.relative = relative
        self._attack_window = spec.attack_window
        self._n_disp = spec.displaced_per_step
        removed = getattr(spec, "removed", None) if spec.removes_birds else None
        self._named_removal = None if removed is None else np.asarray(removed) - 1
        self._removal_due = spec.removes_birds and removed is None

    # ------------------------------------------------------------------ starting
    def start(
        self,
        idx: NDArray[np.int64],
        pos: NDArray[np.float64],
        vel: NDArray[np.float64],
        alive: NDArray[np.bool_] | None = None,
    ) -> None:
        """Start the flocks ``idx`` (int array, or :data:`FIRST` for flock 0) from the
        states ``pos, vel`` ``(n, B, 2)``.

        Applies a named RBG removal, or marks the attacker's removal as due.
        """
        rows = idx if isinstance(idx, slice) else idx[:, None]
        self.pos[idx] = pos
        self.vel[idx] = vel
        self.alive[idx] = True if alive is None else alive
        if self._named_removal is not None:
            self.alive[rows, self._named_removal] = False
        self.ints[idx] = _START_INTS
        self.reward[idx] = 0.0
        self.disp[idx] = 0.0
        self.pending[idx] = self._removal_due
        self._refresh(_FIRST_INDEX if isinstance(idx, slice) else idx)

    def _refresh(self, idx: NDArray[np.int64]) -> None:
        """Recompute ``J``, the win at ``t = 0`` and the views of the flocks ``idx``
        (their clocks are at ``t = 0``)."""
        bad = _refresh_kernel(
            self.pos,
            self.vel,
            self.alive,
            self.ints,
            self.floats,
            self.pending,
            np.asarray(idx, dtype=np.int64),
            self.fpar,
            self.ipar,
            self.rel,
        )
        if bad:
            raise ValueError("a start state has a bird in the flock at zero speed (J undefined)")

    def remove(self, k: int, birds: NDArray[np.int64]) -> float:
        """The attacker's one-shot removal in flock ``k`` (0-based bird indices).

        Returns the controller's reward of the removal, ``J`` before minus ``J`` after
        (plus the bonus if what is left is already a V).
        """
        if not self.pending[k]:
            raise RuntimeError(
                "a removal is only allowed once, at t = 0 of an RBG without named birds"
            )
        birds = np.unique(np.asarray(birds, dtype=np.int64).reshape(-1))
        n_remove = self.spec.n_remove  # type: ignore[attr-defined]
        if birds.size != n_remove or np.any((birds < 0) | (birds >= self.n_birds)):
            raise ValueError(
                f"the removal must name exactly R = {n_remove} distinct birds in "
                f"[0, {self.n_birds - 1}], got {birds.tolist()}"
            )
        j_before = self.fit[k, 0]
        self.alive[k, birds] = False
        self.disp[k] = 0.0
        self.pending[k] = False
        self._refresh(np.array([k]))
        reward = j_before - self.fit[k, 0]
        if self.clock[k, 1] == _WON:
            reward += self.options.outcome_bonus
        return float(reward)

    def remove_many(self, idx: NDArray[np.int64], birds: NDArray[np.int64]) -> None:
        """Remove ``birds[n]`` (``R`` 0-based indices each) from flock ``idx[n]``, all
        flocks at ``t = 0`` with their removal due (no reward is computed)."""
        if not np.all(self.pending[idx]):
            raise RuntimeError(
                "a removal is only allowed once, at t = 0 of an RBG without named birds"
            )
        self.alive[idx[:, None], birds] = False
        self.pending[idx] = False
        self.disp[idx] = 0.0
        self._refresh(idx)

    def removal_from_scores(self, k: int, scores: NDArray[np.float64]) -> NDArray[np.int64]:
        """The ``R`` birds of flock ``k`` with the highest scores (ties: lower index)."""
        masked = np.where(self.alive[k], scores, -np.inf)
        return np.sort(np.argsort(-masked, kind="stable")[: self.spec.n_remove])  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ stepping
    def advance(
        self,
        acc: NDArray[np.float64],
        disp: NDArray[np.float64] | None = None,
        active: NDArray[np.bool_] | None = None,
    ) -> None:
        """One step of the flocks ``active`` (default all).

        ``acc`` and ``disp`` are C-contiguous float64 ``(K, B, 2)`` in the units of
        their side (see the class parameters); ``disp=None``: no displacement.
        Results are in :attr:`reward`, :attr:`terminated`, :attr:`truncated`,
        :attr:`hits`, :attr:`disp` and the state arrays.

        Raises
        ------
        ValueError
            A NaN or infinite action (nothing is changed then).
        """
        self.ipar[9] = disp is not None
        status = self._advance(
            self.pos,
            self.vel,
            self.alive,
            self.ints,
            self.floats,
            acc,
            self._zero_disp if disp is None else disp,
            self._all if active is None else active,
            self.fpar,
            self.ipar,
            self.rel,
            self.disp,
        )
        if status:
            side = "controller" if status > 0 else "attacker"
            where = f" (flock {abs(status) - 1})" if self.n_flocks > 1 else ""
            raise ValueError(f"the {side}'s action contains NaN or infinite values{where}")

    @property
    def terminated(self) -> NDArray[np.bool_]:
        """Whether each flock's last step ended its game by termination (a new array)."""
        return self.ints[:, 5] != 0

    @property
    def truncated(self) -> NDArray[np.bool_]:
        """Whether each flock's last step spent its budget (a new array)."""
        return self.ints[:, 6] != 0

    # ------------------------------------------------------------------ views
    def phase(self, k: int) -> int:
        """``PHASE_REMOVE``, ``PHASE_ATTACK`` or ``PHASE_FREE`` of flock ``k``."""
        if self.pending[k]:
            return PHASE_REMOVE
        return PHASE_ATTACK if self.clock[k, 0] < self._attack_window else PHASE_FREE

    def attacking(self, k: int) -> bool:
        """Whether the attacker's displacement applies at flock ``k``'s next step."""
        return bool(self.clock[k, 0] < self._attack_window) and self._n_disp > 0

    def full_observation(self, k: int) -> dict[str, Any]:
        """The players' full observation of flock ``k`` (fresh copies)."""
        return {
            "pos": self.pos[k].copy(),
            "vel": self.vel[k].copy(),
            "alive": self.alive[k].astype(np.int8),
            "step": int(self.clock[k, 0]),
            "phase": self.phase(k),
        }

    def observation(self, k: int) -> dict[str, Any] | NDArray[np.float32]:
        """Flock ``k``'s observation in the options' mode (fresh copies)."""
        if self.relative:
            return self.rel[k].copy()
        return self.full_observation(k)

    def observe(self, k: int) -> tuple[dict[str, Any] | NDArray[np.float32], dict[str, Any]]:
        """``(observation, info)`` of flock ``k`` (fresh objects): what a step returns."""
        t, outcome, convergence, total, hits = self.ints[k, :5].tolist()
        j_val, vm, cv, ub = self.fit[k].tolist()
        if self.pending[k]:
            phase = PHASE_REMOVE
        else:
            phase = PHASE_ATTACK if t < self._attack_window else PHASE_FREE
        info = {
            "t": t,
            "J": j_val,
            "vm": vm,
            "cv": cv,
            "ub": ub,
            "collisions": hits,
            "total_collisions": total,
            "outcome": OUTCOMES[outcome],
            "convergence_step": convergence,
            "phase": phase,
        }
        if self.relative:
            return self.rel[k].copy(), info
        obs = {
            "pos": self.pos[k].copy(),
            "vel": self.vel[k].copy(),
            "alive": self.alive[k].astype(np.int8),
            "step": t,
            "phase": phase,
        }
        return obs, info

    def info(self, k: int) -> dict[str, Any]:
        """The info dict of flock ``k`` after its last step or start."""
        t, outcome, convergence, total = self.clock[k].tolist()
        j_val, vm, cv, ub = self.fit[k].tolist()
        return {
            "t": t,
            "J": j_val,
            "vm": vm,
            "cv": cv,
            "ub": ub,
            "collisions": int(self.hits[k]),
            "total_collisions": total,
            "outcome": OUTCOMES[outcome],
            "convergence_step": convergence,
            "phase": self.phase(k),
        }
