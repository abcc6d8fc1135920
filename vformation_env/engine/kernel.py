"""The compiled step of ``K`` flocks: each part of a game's rule, one function each.

One step of flock ``k`` (:func:`advance_one`) is, in order:

1. :func:`decode_controller` — the controller's actions to accelerations within the
   bound (:func:`vformation_env.spaces.decode_acceleration`);
2. :func:`decode_attacker` and the budget — the attacker's requests
   (:func:`vformation_env.spaces.decode_displacement`), projected onto ``R`` birds and
   magnitude ``M`` (:func:`vformation_env.attack_budget.project_onto_budget`), inside
   the attack window only;
3. :func:`transition` — ``v' = v + a``, ``x' = x + v' + d``
   (:func:`vformation_env.dynamics.bird_transition`);
4. the collisions of the step (:func:`vformation_env.collisions.count_flock_collisions`);
5. :func:`score` — ``J`` of the new state (:func:`vformation_env.fitness.state_fitness`),
   the reward and the outcome (:func:`outcome_of`; the energy game's
   :func:`budget_step`, the heading game's :func:`heading_step`, the collision game's
   :func:`collision_step`), then the learning view.

The collision game (``docs/games.md``) changes two of these steps by its channel
(``ipar[CHANNEL]``): spoofing keeps the attacker's projected requests out of the
transition (they offset the positions the controller observes, :func:`seen_view`);
the adversarial bird replaces the controller's acceleration of bird ``ADVERSARY`` by
the attacker's, decoded and bounded as a controller's (:func:`decode_adversary`), and
``J`` is the other birds' (:func:`flock_fitness`). Every other game has
``CHANNEL_NONE`` and takes none of these branches.

The packed arrays are read by the names of :mod:`vformation_env.engine.layout`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from vformation_env.attack_budget import project_onto_budget
from vformation_env.collisions import count_flock_collisions
from vformation_env.dynamics import bird_transition
from vformation_env.engine import layout as L
from vformation_env.engine.reward import change_reward
from vformation_env.fitness import state_fitness
from vformation_env.players import PHASE_ATTACK, PHASE_FREE, PHASE_REMOVE
from vformation_env.spaces import decode_acceleration, decode_displacement, relative_view_kernel

__all__ = ["advance_parallel", "advance_serial", "outcome_of", "refresh", "true_views"]


@numba.njit(cache=True, nogil=True)
def actions_finite(acc, disp, active, has_disp):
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


@numba.njit(cache=True, nogil=True, inline="always")
def outcome_of(t, j_val, counted_from, max_steps, phi):
    """The game's outcome rule at step ``t`` with ``J(s_t) = j_val``: :data:`~.layout.WON`
    at a counted step below ``phi``, :data:`~.layout.STALLED` if ``J`` is undefined,
    :data:`~.layout.LOST` when the budget is spent, else :data:`~.layout.RUNNING`."""
    if not math.isfinite(j_val):
        return L.STALLED
    if counted_from <= t and t <= max_steps and j_val < phi:
        return L.WON
    if t >= max_steps:
        return L.LOST
    return L.RUNNING


@numba.njit(cache=True, nogil=True, inline="always")
def budget_count(k, t, j_val, ub, ints, floats, ipar, phi):
    """Add ``s_t`` to flock ``k``'s out-of-V count and energy if ``t`` is counted."""
    if ipar[L.COUNTED_FROM] <= t and t <= ipar[L.MAX_STEPS]:
        if j_val >= phi:
            ints[k, L.OUT_OF_V] += 1
        floats[k, L.ENERGY] += ub - 1.0


@numba.njit(cache=True, nogil=True, inline="always")
def budget_step(k, t, j_val, ub, ints, floats, fpar, ipar):
    """The energy game's outcome rule at step ``t >= 1`` (``docs/games.md``): counts
    ``s_t``, then decides at the step budget: :data:`~.layout.WON` iff at most
    ``MAX_OUT_OF_V`` counted steps had ``J >= phi`` and the counted energy is at most
    ``MAX_ENERGY``; :data:`~.layout.STALLED` if ``J`` is undefined."""
    if not math.isfinite(j_val):
        return L.STALLED
    budget_count(k, t, j_val, ub, ints, floats, ipar, fpar[L.PHI])
    if t < ipar[L.MAX_STEPS]:
        return L.RUNNING
    if ints[k, L.OUT_OF_V] <= ipar[L.MAX_OUT_OF_V] and floats[k, L.ENERGY] <= fpar[L.MAX_ENERGY]:
        return L.WON
    return L.LOST


@numba.njit(cache=True, nogil=True, inline="always")
def wrap180(x):
    """``x`` degrees wrapped to ``(-180, 180]`` by the operations of
    :func:`vformation_env.trace.wrap_degrees` (NumPy's float ``mod``), bit for bit."""
    r = (x + 180.0) % 360.0 - 180.0  # Python's float %, which is NumPy's mod
    return 180.0 if r <= -180.0 else r


@numba.njit(cache=True, nogil=True, inline="always")
def heading_of(vel, alive):
    """The heading of one flock (``vel`` ``(B, 2)``), in degrees in ``(-180, 180]``: the
    operations of :func:`vformation_env.trace.flock_heading` (the alive birds' summed
    velocity, ``degrees(atan2(vy, vx))``)."""
    sx = 0.0
    sy = 0.0
    for i in range(vel.shape[0]):
        if alive[i]:
            sx += vel[i, 0]
            sy += vel[i, 1]
    return wrap180(math.atan2(sy, sx) * (180.0 / math.pi))


@numba.njit(cache=True, nogil=True, inline="always")
def heading_step(k, t, j_val, vel, alive, floats, fpar, ipar):
    """The heading game's outcome rule at step ``t`` (``docs/games.md``): records the
    heading's deviation from ``t = 0``; :data:`~.layout.STALLED` if ``J`` is undefined,
    :data:`~.layout.OFF_HEADING` when ``|dheading| > MAX_DHEADING`` (``dheading``
    rounded to float32, as a trace stores it, so the verdict is the default
    property's), else the reach rule (:func:`outcome_of`)."""
    if not math.isfinite(j_val):
        return L.STALLED
    dh = wrap180(heading_of(vel[k], alive[k]) - floats[k, L.HEADING0])
    floats[k, L.DHEADING] = dh
    if abs(float(np.float32(dh))) > fpar[L.MAX_DHEADING]:
        return L.OFF_HEADING
    return outcome_of(t, j_val, ipar[L.COUNTED_FROM], ipar[L.MAX_STEPS], fpar[L.PHI])


@numba.njit(cache=True, nogil=True, inline="always")
def min_distance(pos, alive):
    """Smallest distance between two alive birds of one flock (``pos`` ``(B, 2)``), by
    the operations of :func:`vformation_env.trace.min_pair_distance` (``hypot`` of the
    differences), bit for bit; ``inf`` with fewer than two."""
    best = math.inf
    n = pos.shape[0]
    for i in range(n):
        if not alive[i]:
            continue
        for j in range(i + 1, n):
            if alive[j]:
                d = math.hypot(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1])
                if d < best:
                    best = d
    return best


@numba.njit(cache=True, nogil=True, inline="always")
def collision_step(k, t, j_val, pos, alive, floats, fpar, ipar):
    """The collision game's outcome rule at step ``t`` (``docs/games.md``): records the
    state's smallest pair distance; :data:`~.layout.STALLED` if ``J`` is undefined,
    :data:`~.layout.COLLIDED` when it is below ``D_DANGER`` (rounded to float32, as a
    trace stores ``mindist``, so the verdict is the default property's), else the
    reach rule (:func:`outcome_of`)."""
    if not math.isfinite(j_val):
        return L.STALLED
    md = min_distance(pos[k], alive[k])
    floats[k, L.MINDIST] = md
    if float(np.float32(md)) < fpar[L.D_DANGER]:
        return L.COLLIDED
    return outcome_of(t, j_val, ipar[L.COUNTED_FROM], ipar[L.MAX_STEPS], fpar[L.PHI])


@numba.njit(cache=True, nogil=True, inline="always")
def flock_fitness(k, pos, vel, alive, fpar, ipar, scratch):
    """``(J, vm, cv, ub)`` of flock ``k``: of its alive birds, less bird ``ADVERSARY``
    in the collision game's bird channel (a V "of the others")."""
    adv = ipar[L.ADVERSARY] if ipar[L.CHANNEL] == L.CHANNEL_BIRD else -1
    was = False
    if adv >= 0:
        was = alive[k, adv]
        alive[k, adv] = False
    out = state_fitness(
        pos[k], vel[k], alive[k], fpar[L.W], fpar[L.D0], fpar[L.LAM], fpar[L.THETA], scratch
    )
    if adv >= 0:
        alive[k, adv] = was
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def decode_adversary(k, disp_in, vel, c, s, fpar, ipar, acc):
    """The bird channel: bird ``ADVERSARY``'s acceleration from the attacker's action
    for it (its row of ``disp_in``), decoded and bounded like a controller's
    (``||a|| <= rho ||v||``, in the attacker's action mode), into ``acc``."""
    adv = ipar[L.ADVERSARY]
    ax, ay = decode_acceleration(
        disp_in[k, adv, 0], disp_in[k, adv, 1], vel[k, adv, 0], vel[k, adv, 1], c, s,
        ipar[L.ATT_ROTATED] != 0, ipar[L.ATT_NORMALIZED] != 0, fpar[L.RHO],
    )  # fmt: skip
    acc[adv, 0] = ax
    acc[adv, 1] = ay


@numba.njit(cache=True, nogil=True, inline="always")
def seen_view(k, pos, applied, seen):
    """The spoofing channel: the positions the controller observes, the true ones plus
    the offsets the last step applied, into ``seen`` ``(B, 2)``."""
    for i in range(seen.shape[0]):
        seen[i, 0] = pos[k, i, 0] + applied[k, i, 0]
        seen[i, 1] = pos[k, i, 1] + applied[k, i, 1]


@numba.njit(cache=True, nogil=True, inline="always")
def view_phase(t, attack_window, removal_due):
    """The phase the players see at step ``t``."""
    if removal_due:
        return PHASE_REMOVE
    return PHASE_ATTACK if t < attack_window else PHASE_FREE


@numba.njit(cache=True, nogil=True, inline="always")
def decode_controller(k, acc_in, vel, alive, c, s, fpar, ipar, acc):
    """Flock ``k``'s accelerations, within the bound, into ``acc`` ``(B, 2)``."""
    rho = fpar[L.RHO]
    rotate = ipar[L.CTRL_ROTATED] != 0
    normalized = ipar[L.CTRL_NORMALIZED] != 0
    for i in range(acc.shape[0]):
        if alive[k, i]:
            ax, ay = decode_acceleration(
                acc_in[k, i, 0], acc_in[k, i, 1], vel[k, i, 0], vel[k, i, 1], c, s, rotate,
                normalized, rho,
            )  # fmt: skip
        else:
            ax, ay = 0.0, 0.0
        acc[i, 0] = ax
        acc[i, 1] = ay


@numba.njit(cache=True, nogil=True, inline="always")
def decode_attacker(k, disp_in, alive, c, s, fpar, ipar, disp, budget):
    """Flock ``k``'s displacement requests into ``disp`` ``(B, 2)``, their sizes and
    keys into ``budget[0]``, ``budget[1]`` (zero for removed birds)."""
    bound_m = fpar[L.BOUND_M]
    rotate = ipar[L.ATT_ROTATED] != 0
    normalized = ipar[L.ATT_NORMALIZED] != 0
    for i in range(disp.shape[0]):
        if alive[k, i]:
            dx, dy, nd, key = decode_displacement(
                disp_in[k, i, 0], disp_in[k, i, 1], c, s, rotate, normalized, bound_m
            )
        else:
            dx, dy, nd, key = 0.0, 0.0, 0.0, 0.0
        disp[i, 0] = dx
        disp[i, 1] = dy
        budget[0, i] = nd
        budget[1, i] = key


@numba.njit(cache=True, nogil=True, inline="always")
def transition(k, pos, vel, acc, disp, v_max, prev):
    """Flock ``k``'s transition in place; its positions before it into ``prev``."""
    for i in range(acc.shape[0]):
        prev[i, 0] = pos[k, i, 0]
        prev[i, 1] = pos[k, i, 1]
        px, py, vx, vy = bird_transition(
            pos[k, i, 0], pos[k, i, 1], vel[k, i, 0], vel[k, i, 1], acc[i, 0], acc[i, 1],
            disp[i, 0], disp[i, 1], v_max,
        )  # fmt: skip
        pos[k, i, 0] = px
        pos[k, i, 1] = py
        vel[k, i, 0] = vx
        vel[k, i, 1] = vy


@numba.njit(cache=True, nogil=True, inline="always")
def score(k, pos, vel, alive, ints, floats, fpar, ipar, scratch):
    """``J`` of flock ``k``'s new state, the step's reward and the outcome (the clock
    has advanced to the new ``t``)."""
    j_new, vm, cv, ub = flock_fitness(k, pos, vel, alive, fpar, ipar, scratch)
    j_old = floats[k, L.J]
    floats[k, L.J] = j_new
    floats[k, L.VM] = vm
    floats[k, L.CV] = cv
    floats[k, L.UB] = ub
    t = ints[k, L.STEP]
    bonus = fpar[L.BONUS]
    rule = ipar[L.OUTCOME_RULE]
    if rule == L.RULE_BUDGET:
        outcome = budget_step(k, t, j_new, ub, ints, floats, fpar, ipar)
    elif rule == L.RULE_HEADING:
        outcome = heading_step(k, t, j_new, vel, alive, floats, fpar, ipar)
    elif rule == L.RULE_COLLISION:
        outcome = collision_step(k, t, j_new, pos, alive, floats, fpar, ipar)
    else:
        outcome = outcome_of(t, j_new, ipar[L.COUNTED_FROM], ipar[L.MAX_STEPS], fpar[L.PHI])
    if outcome == L.STALLED:
        ints[k, L.OUTCOME] = L.STALLED
        floats[k, L.REWARD] = -bonus
        ints[k, L.TERMINATED] = 1
        return
    if outcome == L.OFF_HEADING or outcome == L.COLLIDED:
        # the heading left its bound, or two birds came too close: lost at once, the
        # game's terminal state
        ints[k, L.OUTCOME] = L.LOST
        floats[k, L.REWARD] = change_reward(fpar[L.LOG_SCALE], j_old, j_new) - bonus
        ints[k, L.TERMINATED] = 1
        return
    r = change_reward(fpar[L.LOG_SCALE], j_old, j_new)
    if outcome == L.WON and ipar[L.OUTCOME_RULE] == L.RULE_BUDGET:
        # decided at the step budget: the game ends like a spent budget (truncated);
        # its "convergence step" is the counted steps spent out of V
        ints[k, L.OUTCOME] = L.WON
        ints[k, L.CONVERGENCE] = ints[k, L.OUT_OF_V]
        r += bonus
        ints[k, L.TRUNCATED] = 1
    elif outcome == L.WON:
        ints[k, L.OUTCOME] = L.WON
        ints[k, L.CONVERGENCE] = t - ipar[L.COUNTED_FROM]
        r += bonus
        ints[k, L.TERMINATED] = 1
    elif outcome == L.LOST:
        ints[k, L.OUTCOME] = L.LOST
        r -= bonus
        ints[k, L.TRUNCATED] = 1
    floats[k, L.REWARD] = r


@numba.njit(cache=True, nogil=True, inline="always")
def _clear_step(k, ints, floats, applied):
    """The per-step results of flock ``k`` back to "nothing happened"."""
    floats[k, L.REWARD] = 0.0
    ints[k, L.COLLISIONS] = 0
    ints[k, L.TERMINATED] = 0
    ints[k, L.TRUNCATED] = 0
    for i in range(applied.shape[1]):
        applied[k, i, 0] = 0.0
        applied[k, i, 1] = 0.0


@numba.njit(cache=True, nogil=True)
def advance_one(k, pos, vel, alive, ints, floats, acc_in, disp_in, fpar, ipar, rel, applied,
                work, budget, scratch):  # fmt: skip
    """Advance flock ``k`` by one step (see :class:`~vformation_env.engine.FlockBatch`).

    ``applied[k]`` receives the displacements the step applied (after the budget).
    ``work`` (float64 ``(3, B, 2)``), ``budget`` (``(3, B)``) and ``scratch``
    (``(3, B)``) are work space.
    """
    _clear_step(k, ints, floats, applied)
    if ints[k, L.OUTCOME] == L.WON:
        # won at t = 0 (a V from the start): the episode ends without a move
        floats[k, L.REWARD] = fpar[L.BONUS]
        ints[k, L.TERMINATED] = 1
        return
    if ints[k, L.OUTCOME] == L.LOST and ipar[L.OUTCOME_RULE] == L.RULE_COLLISION:
        # a start state with a pair closer than D_DANGER: lost at t = 0, no move
        floats[k, L.REWARD] = -fpar[L.BONUS]
        ints[k, L.TERMINATED] = 1
        return
    c = floats[k, L.FRAME_COS]
    s = floats[k, L.FRAME_SIN]
    acc = work[0]
    disp = work[1]
    prev = work[2]
    decode_controller(k, acc_in, vel, alive, c, s, fpar, ipar, acc)
    t = ints[k, L.STEP]
    channel = ipar[L.CHANNEL]
    attack = ipar[L.HAS_DISP] != 0 and t < ipar[L.ATTACK_WINDOW]
    if channel == L.CHANNEL_BIRD:
        # the attacker flies its bird; the controller's acceleration for it is ignored
        adv = ipar[L.ADVERSARY]
        acc[adv, 0] = 0.0
        acc[adv, 1] = 0.0
        if attack:
            decode_adversary(k, disp_in, vel, c, s, fpar, ipar, acc)
        for i in range(disp.shape[0]):
            disp[i, 0] = 0.0
            disp[i, 1] = 0.0
    elif attack and ipar[L.N_DISPLACED] > 0:
        decode_attacker(k, disp_in, alive, c, s, fpar, ipar, disp, budget)
        project_onto_budget(
            disp, budget[0], budget[1], ipar[L.N_DISPLACED], fpar[L.BOUND_M], budget[2], disp
        )
        for i in range(disp.shape[0]):
            applied[k, i, 0] = disp[i, 0]
            applied[k, i, 1] = disp[i, 1]
        if channel == L.CHANNEL_SPOOF:
            # offsets of what the controller observes next: the flock moves as it is
            for i in range(disp.shape[0]):
                disp[i, 0] = 0.0
                disp[i, 1] = 0.0
    else:
        for i in range(disp.shape[0]):
            disp[i, 0] = 0.0
            disp[i, 1] = 0.0
    transition(k, pos, vel, acc, disp, fpar[L.V_MAX], prev)
    hits = count_flock_collisions(prev, pos[k], alive[k], fpar[L.D_MIN])
    ints[k, L.COLLISIONS] = hits
    ints[k, L.TOTAL_COLLISIONS] += hits
    ints[k, L.STEP] = t + 1
    score(k, pos, vel, alive, ints, floats, fpar, ipar, scratch)
    if ipar[L.RELATIVE]:
        if channel == L.CHANNEL_SPOOF:
            # the learning view is the controller's: of the positions it is shown
            seen_view(k, pos, applied, prev)
            _view(k, prev, vel, alive, ints, floats, ipar, rel, False)
        else:
            _view(k, pos[k], vel, alive, ints, floats, ipar, rel, False)


@numba.njit(cache=True, nogil=True, inline="always")
def _view(k, pos_k, vel, alive, ints, floats, ipar, rel, removal_due):
    """Flock ``k``'s relative view of the positions ``pos_k`` ``(B, 2)``."""
    t = ints[k, L.STEP]
    phase = view_phase(t, ipar[L.ATTACK_WINDOW], removal_due)
    frame = floats[k, L.FRAME_COS : L.FRAME_SIN + 1]
    relative_view_kernel(pos_k, vel[k], alive[k], t / ipar[L.MAX_STEPS], phase, rel[k], frame)


@numba.njit(cache=True, nogil=True)
def advance_serial(pos, vel, alive, ints, floats, acc_in, disp_in, active, fpar, ipar, rel,
                   applied):  # fmt: skip
    """One step of the ``active`` flocks, one after another. Returns the status of
    :func:`actions_finite` (nothing is changed unless it is 0)."""
    bad = actions_finite(acc_in, disp_in, active, ipar[L.HAS_DISP] != 0)
    if bad != 0:
        return bad
    n_birds = pos.shape[1]
    work = np.empty((3, n_birds, 2))
    budget = np.empty((3, n_birds))
    scratch = np.empty((3, n_birds))
    for k in range(pos.shape[0]):
        if active[k]:
            advance_one(k, pos, vel, alive, ints, floats, acc_in, disp_in, fpar, ipar, rel,
                        applied, work, budget, scratch)  # fmt: skip
        else:
            _clear_step(k, ints, floats, applied)
    return 0


@numba.njit(cache=True, nogil=True, parallel=True)
def advance_parallel(pos, vel, alive, ints, floats, acc_in, disp_in, active, fpar, ipar, rel,
                     applied):  # fmt: skip
    """:func:`advance_serial` on all of numba's threads (the same games, bit for bit)."""
    bad = actions_finite(acc_in, disp_in, active, ipar[L.HAS_DISP] != 0)
    if bad != 0:
        return bad
    n_birds = pos.shape[1]
    for k in numba.prange(pos.shape[0]):
        if active[k]:
            work = np.empty((3, n_birds, 2))
            budget = np.empty((3, n_birds))
            scratch = np.empty((3, n_birds))
            advance_one(k, pos, vel, alive, ints, floats, acc_in, disp_in, fpar, ipar, rel,
                        applied, work, budget, scratch)  # fmt: skip
        else:
            _clear_step(k, ints, floats, applied)
    return 0


@numba.njit(cache=True, nogil=True)
def true_views(pos, vel, alive, ints, ipar, pending, out):
    """The relative views of the true states into ``out`` ``(K, 5 B + 4)``: in the
    spoofing channel the attacker's (the engine's own views are the controller's, of
    the positions it is shown). The heading frame is the same (velocities are not
    spoofed), so it is not stored."""
    frame = np.empty(2)
    for k in range(pos.shape[0]):
        t = ints[k, L.STEP]
        phase = view_phase(t, ipar[L.ATTACK_WINDOW], pending[k])
        relative_view_kernel(pos[k], vel[k], alive[k], t / ipar[L.MAX_STEPS], phase, out[k], frame)


@numba.njit(cache=True, nogil=True)
def refresh(pos, vel, alive, ints, floats, pending, idx, fpar, ipar, rel):
    """``J``, the win at ``t = 0`` and the relative view of the flocks ``idx`` after a
    start or a removal. Returns ``k + 1`` if flock ``k`` has a bird at zero speed."""
    scratch = np.empty((3, pos.shape[1]))
    for n in range(idx.shape[0]):
        k = idx[n]
        j_val, vm, cv, ub = flock_fitness(k, pos, vel, alive, fpar, ipar, scratch)
        if not math.isfinite(j_val):
            return k + 1
        floats[k, L.J] = j_val
        floats[k, L.VM] = vm
        floats[k, L.CV] = cv
        floats[k, L.UB] = ub
        t = ints[k, L.STEP]
        if ipar[L.OUTCOME_RULE] == L.RULE_BUDGET:
            # the start state (or what a removal left) is the first counted row
            ints[k, L.OUT_OF_V] = 0
            floats[k, L.ENERGY] = 0.0
            if not pending[k]:
                budget_count(k, t, j_val, ub, ints, floats, ipar, fpar[L.PHI])
        elif ipar[L.OUTCOME_RULE] == L.RULE_HEADING:
            # the start state (or what a removal left) sets the mission heading
            floats[k, L.HEADING0] = heading_of(vel[k], alive[k])
            floats[k, L.DHEADING] = 0.0
        elif ipar[L.OUTCOME_RULE] == L.RULE_COLLISION:
            md = min_distance(pos[k], alive[k])
            floats[k, L.MINDIST] = md
            if float(np.float32(md)) < fpar[L.D_DANGER]:
                ints[k, L.OUTCOME] = L.LOST  # the start is already too close
        if ints[k, L.OUTCOME] == L.LOST:
            pass
        elif ipar[L.OUTCOME_RULE] != L.RULE_BUDGET and not pending[k]:
            if outcome_of(t, j_val, ipar[L.COUNTED_FROM], ipar[L.MAX_STEPS], fpar[L.PHI]) == L.WON:
                ints[k, L.OUTCOME] = L.WON
                ints[k, L.CONVERGENCE] = t - ipar[L.COUNTED_FROM]
        if ipar[L.RELATIVE]:
            _view(k, pos[k], vel, alive, ints, floats, ipar, rel, pending[k])
    return 0
