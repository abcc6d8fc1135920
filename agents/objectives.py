"""Compiled, batched planning objectives of the AMPC players (``docs/model.md``, "AMPC").

A *plan* for horizon ``h`` is one particle of the swarm: for every planned step
``tau = 1..h`` and every bird still in the flock (in array order) two numbers, laid out
as ``x[2 * ((tau - 1) * B_alive + q) + {0, 1}]`` for the ``q``-th bird in the flock.
Two encodings of the same action set (a disc of radius ``r_q`` per bird and step):

* ``POLAR`` (the paper's): ``(magnitude, angle)`` in ``[0, r_q] x [0, 2 pi]``;
* ``CARTESIAN``: ``(x, y)`` in the square ``[-r_q, r_q]^2``, scaled back onto the disc
  when it lies outside it (direction kept).

In both the all-zero vector is the "do nothing" plan.

Controller (:func:`control_objective`): ``r_q = rho * ||v_q(t)||`` from the velocities at
the planning time; the plan is rolled out with ``d = 0`` by
:func:`vformation_env.dynamics.step_inplace` (which clips each planned acceleration
onto ``rho`` times the *current* planned speed, exactly as the real dynamics would) and
scored ``min over tau of J(s_tau)``; ``+inf`` when the first planned step collides
(:func:`vformation_env.collisions.state_collides`, already-close pairs included) or a
planned state has a bird at zero speed.

Attacker (:func:`attack_objective`): ``r_q = M``; the planned displacements of each step
are first projected onto the attacker's budget by the rule of
:mod:`vformation_env.attack_budget` (``keep_largest_lanes``: the ``R`` birds with the
largest displacement norms, ties to the lower index, zero for the others), so the decision
vector's norms *are* the bird-choice scores. The plan is rolled out with ``a = 0``
(``v`` constant, ``x' = x + v + d``) and scored ``-min over tau of J(s_tau)``: minimising
it maximises the *lowest* ``J`` of the planned states, i.e. the attacker looks for
displacements that keep the flock out of a V at every planned step (it wins only if no
counted step is a V). No collision term: collisions are the attacker's gain, not a
constraint.

Heading (the heading game, ``docs/games.md``). With a heading weight ``w > 0`` the
controller scores ``min over tau of (J(s_tau) + w * dev(s_tau)^2)``, ``dev`` the angle
in radians from the mission heading to the planned flock's mean velocity. The attacker
with ``turn=True`` (:data:`TURN_ANGLES`) scores its plan by the controller's incentive
to turn the flock further from the mission: displacements move positions only, so the
heading changes only through the controller's response, which the attacker predicts by
a rigid turn of the flock's velocities. At each planned state it compares ``C(0)``
with ``C(alpha)``, ``C(alpha) = J(s_tau with every velocity turned by alpha) +
w * (dev + alpha)^2``, for the angles ``alpha`` of :data:`TURN_ANGLES` that increase
``|dev|`` (both signs while ``dev = 0``), and the plan's value is ``-max over tau and
alpha of (C(0) - C(alpha))``: a positive gain means the controller's own objective
prefers turning away. With ``w = 0`` and ``turn=False`` (every paper game) no heading
arithmetic runs.

Energy (the energy game, ``docs/games.md``). With ``objective="energy"`` the attacker
scores a plan by the game's own costs along it: ``-sum over tau of (UB(s_tau) - 1 +
c [J(s_tau) >= phi])``, the energy its planned states would add and ``c`` per planned
state out of a V (``c`` = ``out_weight``; the energy attacker takes ``E_max / K``, so
that both budgets' shares count alike). Other games never set it, and their kernel
runs no energy arithmetic.

The whole swarm is evaluated in one compiled call, a chunk of
:data:`~vformation_env.lanes.LANES` plans at a time with one plan per SIMD lane: the
decoding, the dynamics (the operations of
:func:`~vformation_env.dynamics.step_inplace`), the first step's collision test (those
of :func:`~vformation_env.collisions.state_collides`) and the fitness
(:func:`~vformation_env.fitness.lane_fitness`) are loops over the lanes that LLVM
vectorises. The fitness scores a pair's clear-view or wash term only in the lanes
where it can be non-zero, packed together when few lanes need it
(:func:`vformation_env.lanes.chunk_fitness`; which lanes are scored together changes
no value, so plans and games are those of the kernels before). The controller's
kernel also skips the clear-view and wash passes of every planned state that cannot
lower its plan's value: ``J`` is rounded as ``(VM^2 + CV^2) + (UB - 1)^2``, so
``VM^2`` (from the velocities alone) is a lower bound, and a state whose bound is
already at least the plan's lowest value so far cannot change the min
(:data:`PRUNE_STATES`; the same values bit for bit, ``tests/test_bounds.py``).
The kernels agree with the scalar model functions to about ``1e-15`` (``cos``,
``sin``, ``exp`` and ``atan`` are computed by the polynomials of
:mod:`vformation_env.lanes`); the tests hold them to NumPy rollouts with the public
functions.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

from agents.pcg64 import restore_state, state_words
from agents.pso import CONTINUE, swarm_move, swarm_result, swarm_start, swarm_tell
from vformation_env.attack_budget import keep_largest, keep_largest_lanes
from vformation_env.collisions import pair_collides
from vformation_env.config import FlockConfig
from vformation_env.dynamics import bird_velocity_at
from vformation_env.fitness import lane_fitness, lane_work
from vformation_env.lanes import LANES, THETA_LIMIT, chunk_motion, chunk_view_wash, cos_sin

__all__ = [
    "ATTACK_OBJECTIVES",
    "CARTESIAN",
    "ENCODINGS",
    "POLAR",
    "TURN_ANGLES",
    "AttackProblem",
    "ControlProblem",
    "attack_objective",
    "control_objective",
    "decode_plan",
    "encode_plan",
    "plan_bounds",
]

POLAR = "polar"
CARTESIAN = "cartesian"
ENCODINGS = (POLAR, CARTESIAN)
_TWO_PI = 2.0 * math.pi
#: The turns (radians, one side; the other side is their negatives) by which the
#: heading attacker predicts the controller may turn the flock in one response:
#: 5, 10 and 20 degrees (``docs/games.md``, "Heading").
TURN_ANGLES = (math.radians(5.0), math.radians(10.0), math.radians(20.0))
#: The attacker's plan values (:class:`AttackProblem` ``objective``): ``"j"``, the
#: lowest planned ``J``; ``"energy"``, the energy game's predicted cost.
ATTACK_OBJECTIVES = ("j", "energy")
#: Whether the controller's objective skips the clear-view and wash passes of planned
#: states that cannot lower a plan's value (exact: the values are the same bit for bit;
#: docs/ampc.md). ``False`` runs the plain kernel, for benchmarks and tests that
#: compare the two; the environment variable ``VFORMATION_PLAN_PRUNE=0`` sets it at
#: import. Read each time a problem is evaluated.
PRUNE_STATES = os.environ.get("VFORMATION_PLAN_PRUNE", "1") != "0"


def _check_encoding(encoding: str) -> bool:
    """``True`` for polar, ``False`` for Cartesian; ValueError otherwise."""
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
    return encoding == POLAR


# --------------------------------------------------------------------------- kernels


@numba.njit(cache=True, nogil=True)
def _lane_arrays(n_birds, alive):  # pragma: no cover - compiled
    """Structure-of-arrays flocks for one chunk of plans and the flock's members."""
    members = np.empty(n_birds, dtype=np.int64)
    n_alive = 0
    for i in range(n_birds):
        if alive[i]:
            members[n_alive] = i
            n_alive += 1
    lane_pos = np.empty((4, n_birds, LANES))  # px, py, vx, vy
    return members[:n_alive], lane_pos, np.empty((4, LANES)), lane_work(n_birds)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _control_kernel(
    X, pos, vel, alive, idx, radius, horizon, polar, w, d0, lam, theta, rho, v_max, d_min,
    hw, mc, ms, prune, out,
):  # fmt: skip  # pragma: no cover - compiled
    """The controller's objective: the pruned kernel where it serves (``prune`` and
    the lane fitness's cone), else the plain one; both give the same values."""
    if prune and theta <= THETA_LIMIT:
        _control_kernel_pruned(
            X, pos, vel, alive, idx, radius, horizon, polar, w, d0, lam, theta, rho, v_max,
            d_min, hw, mc, ms, out,
        )  # fmt: skip
    else:
        _control_kernel_plain(
            X, pos, vel, alive, idx, radius, horizon, polar, w, d0, lam, theta, rho, v_max,
            d_min, hw, mc, ms, out,
        )  # fmt: skip


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _control_kernel_plain(
    X, pos, vel, alive, idx, radius, horizon, polar, w, d0, lam, theta, rho, v_max, d_min,
    hw, mc, ms, out,
):  # fmt: skip  # pragma: no cover - compiled
    # A chunk of plans at a time, one plan per lane: decoding, the dynamics
    # (step_inplace), the collision test (state_collides) and the fitness all run as
    # loops over lanes that LLVM vectorises. Same operations as the scalar kernels,
    # so the same bits, except cos/sin and the fitness's exp/atan (vformation_env.lanes).
    n_part, n_vars = X.shape
    n_birds = pos.shape[0]
    n_fly = idx.shape[0]
    members, lane, terms, work = _lane_arrays(n_birds, alive)
    px, py, vx, vy = lane[0], lane[1], lane[2], lane[3]
    # The birds' speeds, which the step needs: the lane fitness leaves those of the
    # state it scored in its work array; wider cones are scored flock by flock, and
    # then the step computes them itself.
    spd = work[0][0]
    own_speed = theta > THETA_LIMIT
    xt = np.empty((n_vars, LANES))
    acc = np.empty((3, n_fly, LANES))  # decoded accelerations (x, y, squared norm)
    best = np.empty(LANES)
    scored = np.empty(LANES)  # the heading game's lowest J + hw dev^2
    bad = np.empty(LANES)  # 1.0: the plan collides or stops a bird
    for c0 in range(0, n_part, LANES):
        n = min(LANES, n_part - c0)
        for k in range(n):
            for col in range(n_vars):
                xt[col, k] = X[c0 + k, col]
        for i in range(n_birds):
            for k in range(n):
                px[i, k] = pos[i, 0]
                py[i, k] = pos[i, 1]
                vx[i, k] = vel[i, 0]
                vy[i, k] = vel[i, 1]
        for q in range(n_fly):
            i = idx[q]
            s0 = math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1])
            for k in range(n):
                spd[i, k] = s0
        for k in range(n):
            best[k] = math.inf
            scored[k] = math.inf
            bad[k] = 0.0
        for tau in range(horizon):
            base = 2 * tau * n_fly
            for q in range(n_fly):
                xa, xb = xt[base + 2 * q], xt[base + 2 * q + 1]
                _lane_decode(xa, xb, n, radius[q], polar, acc, q)
                _lane_step(acc, q, n, idx[q], px, py, vx, vy, spd, own_speed, rho, v_max)
            if tau == 0:
                for a in range(members.shape[0]):
                    for b in range(a + 1, members.shape[0]):
                        _lane_collides(pos, px, py, members[a], members[b], n, d_min, bad)
            lane_fitness(px, py, vx, vy, n, members, alive, w, d0, lam, theta, work, terms)
            for k in range(n):
                j_val = terms[0, k]
                bad[k] = 1.0 if j_val == math.inf else bad[k]  # a bird at zero speed
                best[k] = min(best[k], j_val)
            if hw > 0.0:  # the heading game: J + w dev^2 (no arithmetic otherwise)
                for k in range(n):
                    dev = _lane_deviation(vx, vy, members, k, mc, ms)
                    scored[k] = min(scored[k], terms[0, k] + hw * dev * dev)
        if hw > 0.0:
            for k in range(n):
                best[k] = scored[k]
        for k in range(n):
            out[c0 + k] = math.inf if bad[k] > 0.0 else best[k]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _control_kernel_pruned(
    X, pos, vel, alive, idx, radius, horizon, polar, w, d0, lam, theta, rho, v_max, d_min,
    hw, mc, ms, out,
):  # fmt: skip  # pragma: no cover - compiled
    # _control_kernel_plain's values (theta <= THETA_LIMIT), bit for bit, without the
    # clear-view and wash passes of the planned states that cannot lower a plan's value
    # (docs/ampc.md, "Skipping states that cannot lower the minimum"). A plan's value
    # is the min over tau of v_tau = J(s_tau) [+ hw dev^2]; J is rounded as
    # (VM^2 + CV^2) + (UB - 1)^2, so with every term >= 0 and monotone rounding
    # J >= VM^2 and v_tau >= VM^2 [+ hw dev^2] =: lower. VM comes from the velocities
    # alone (chunk_motion); once lower >= the plan's lowest value so far, that state
    # cannot change the min and its passes are skipped (lower < inf: a state with an
    # overflowing VM is scored as before). Lanes that collide or stop a bird are +inf
    # whatever their J, and skipped too. The states still to score after tau = 1 are
    # few (about 1% of them at B = 15): they are gathered from all chunks into one
    # pooled chunk and scored LANES at a time; a stale (higher) lowest value only skips
    # less, and the min does not depend on the order in which states are scored.
    n_part, n_vars = X.shape
    n_birds = pos.shape[0]
    n_fly = idx.shape[0]
    members, lane, terms, work = _lane_arrays(n_birds, alive)
    px, py, vx, vy = lane[0], lane[1], lane[2], lane[3]
    scratch, lacc = work[0], work[1]
    spd, ux, uy = scratch[0], scratch[1], scratch[2]
    vm, stopped = lacc[0], lacc[4]
    xt = np.empty((n_vars, LANES))
    acc = np.empty((3, n_fly, LANES))  # decoded accelerations (x, y, squared norm)
    bad = np.empty(LANES)  # 1.0: the plan collides or stops a bird
    extra = np.zeros(LANES)  # hw dev^2 of this state (the heading game)
    todo = np.empty(LANES)  # 1.0: this state's passes must run
    bad_all = np.zeros(n_part)
    # the pool of states still to score: positions and headings (one state per lane),
    # VM, the plan each belongs to and its heading term
    pool_p = np.empty((2, n_birds, LANES))
    pool_work = lane_work(n_birds)
    pool_scratch, pool_acc = pool_work[0], pool_work[1]
    pool_plan = np.empty(LANES, dtype=np.int64)
    pool_extra = np.empty(LANES)
    n_pool = 0
    for c0 in range(0, n_part, LANES):
        n = min(LANES, n_part - c0)
        for k in range(n):
            for col in range(n_vars):
                xt[col, k] = X[c0 + k, col]
        for i in range(n_birds):
            for k in range(n):
                px[i, k] = pos[i, 0]
                py[i, k] = pos[i, 1]
                vx[i, k] = vel[i, 0]
                vy[i, k] = vel[i, 1]
        for q in range(n_fly):
            i = idx[q]
            s0 = math.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1])
            for k in range(n):
                spd[i, k] = s0
        for k in range(n):
            out[c0 + k] = math.inf
            bad[k] = 0.0
        for tau in range(horizon):
            base = 2 * tau * n_fly
            for q in range(n_fly):
                xa, xb = xt[base + 2 * q], xt[base + 2 * q + 1]
                _lane_decode(xa, xb, n, radius[q], polar, acc, q)
                _lane_step(acc, q, n, idx[q], px, py, vx, vy, spd, False, rho, v_max)
            if tau == 0:
                for a in range(members.shape[0]):
                    for b in range(a + 1, members.shape[0]):
                        _lane_collides(pos, px, py, members[a], members[b], n, d_min, bad)
            chunk_motion(vx, vy, n, members, scratch, lacc)  # also the speeds the step reads
            if hw > 0.0:
                for k in range(n):
                    dev = _lane_deviation(vx, vy, members, k, mc, ms)
                    extra[k] = hw * dev * dev
            n_todo = 0
            for k in range(n):
                bad[k] = 1.0 if stopped[k] > 0.0 else bad[k]  # a bird at zero speed: J = inf
                lower = vm[k] * vm[k] + extra[k] if hw > 0.0 else vm[k] * vm[k]
                skip = (bad[k] > 0.0) | ((lower >= out[c0 + k]) & (lower < math.inf))
                todo[k] = 0.0 if skip else 1.0
                n_todo += 0 if skip else 1
            if n_todo == 0:
                continue
            if tau == 0 or 4 * n_todo >= 3 * n:  # most lanes: score the chunk in place
                chunk_view_wash(px, py, n, members, w, d0, lam, theta, scratch, lacc, terms)
                for k in range(n):
                    j_val = terms[0, k] + extra[k] if hw > 0.0 else terms[0, k]
                    out[c0 + k] = min(out[c0 + k], j_val)
                continue
            for k in range(n):
                if todo[k] == 0.0:
                    continue
                for a in range(members.shape[0]):
                    i = members[a]
                    pool_p[0, i, n_pool] = px[i, k]
                    pool_p[1, i, n_pool] = py[i, k]
                    pool_scratch[1, i, n_pool] = ux[i, k]
                    pool_scratch[2, i, n_pool] = uy[i, k]
                pool_acc[0, n_pool] = vm[k]
                pool_acc[4, n_pool] = 0.0
                pool_plan[n_pool] = c0 + k
                pool_extra[n_pool] = extra[k]
                n_pool += 1
                if n_pool == LANES:
                    _score_pool(pool_p, n_pool, members, w, d0, lam, theta, pool_work,
                                terms, pool_plan, pool_extra, hw, out)  # fmt: skip
                    n_pool = 0
        for k in range(n):
            bad_all[c0 + k] = bad[k]
    if n_pool > 0:
        _score_pool(pool_p, n_pool, members, w, d0, lam, theta, pool_work, terms, pool_plan,
                    pool_extra, hw, out)  # fmt: skip
    for p in range(n_part):
        out[p] = math.inf if bad_all[p] > 0.0 else out[p]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _score_pool(
    pool_p, m, members, w, d0, lam, theta, pool_work, terms, plan, extra, hw, out
):  # fmt: skip  # pragma: no cover - compiled
    """Score the ``m`` pooled states and lower their plans' values ``out[plan]``."""
    chunk_view_wash(
        pool_p[0], pool_p[1], m, members, w, d0, lam, theta, pool_work[0], pool_work[1],
        terms,
    )  # fmt: skip
    for t in range(m):
        j_val = terms[0, t] + extra[t] if hw > 0.0 else terms[0, t]
        out[plan[t]] = min(out[plan[t]], j_val)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _lane_deviation(vx, vy, members, k, mc, ms):  # pragma: no cover - compiled
    """Angle (radians) from the mission heading ``(mc, ms)`` to lane ``k``'s mean
    velocity."""
    sx = 0.0
    sy = 0.0
    for a in range(members.shape[0]):
        sx += vx[members[a], k]
        sy += vy[members[a], k]
    return math.atan2(mc * sy - ms * sx, mc * sx + ms * sy)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _lane_step(
    acc, q, n, i, px, py, vx, vy, spd, own_speed, rho, v_max
):  # pragma: no cover - compiled
    """Step bird ``i`` in every lane (d = 0) with the accelerations ``acc[0:2, q]``;
    ``spd[i]`` holds its speeds (``sqrt(vx * vx + vy * vy)``), and with ``own_speed``
    it is updated here."""
    for k in range(n):
        ax = acc[0, q, k]
        ay = acc[1, q, k]
        nvx, nvy = bird_velocity_at(vx[i, k], vy[i, k], spd[i, k], ax, ay, rho, v_max)
        vx[i, k] = nvx
        vy[i, k] = nvy
        px[i, k] += nvx
        py[i, k] += nvy
        if own_speed:
            spd[i, k] = math.sqrt(nvx * nvx + nvy * nvy)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _lane_collides(pos, px, py, i, j, n, d_min, bad):  # pragma: no cover - compiled
    """vformation_env.collisions.state_collides for the pair ``(i, j)`` in every lane,
    from the state ``pos`` ``(B, 2)`` that every lane starts from."""
    rx = pos[j, 0] - pos[i, 0]  # the same in every lane: what depends on it is hoisted
    ry = pos[j, 1] - pos[i, 1]
    for k in range(n):
        drx = (px[j, k] - pos[j, 0]) - (px[i, k] - pos[i, 0])
        dry = (py[j, k] - pos[j, 1]) - (py[i, k] - pos[i, 1])
        hit = pair_collides(rx, ry, drx, dry, d_min)
        bad[k] = 1.0 if hit else bad[k]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _attack_kernel(
    X, pos, vel, alive, idx, bound, horizon, polar, n_displaced, w, d0, lam, theta, turn, hw,
    dev0, energy, phi, out_weight, out,
):  # fmt: skip  # pragma: no cover - compiled
    # As _control_kernel: a chunk of plans at a time, one per lane. With energy (and not
    # turn) a plan scores minus the predicted sum over tau of (UB - 1) + out_weight
    # [J >= phi]; otherwise -min over tau of J (the paper's games: energy is False and
    # no energy arithmetic runs).
    n_part, n_vars = X.shape
    n_birds = pos.shape[0]
    n_fly = idx.shape[0]
    n_keep = min(n_displaced, n_fly)
    members, lane, terms, work = _lane_arrays(n_birds, alive)
    px, py, vx, vy = lane[0], lane[1], lane[2], lane[3]
    xt = np.empty((n_vars, LANES))
    disp = np.empty((3, n_fly, LANES))  # x, y, squared norm of each bird's displacement
    taken = np.empty((n_fly, LANES))  # 1.0: displaced this step
    pick = np.empty((2, LANES))  # this round's largest norm and its bird
    worst = np.empty(LANES)  # lowest J along each plan; the attacker maximises it
    for i in range(n_birds):  # a = 0: the velocities never change
        for k in range(LANES):
            vx[i, k] = vel[i, 0]
            vy[i, k] = vel[i, 1]
    if turn:
        # the heading attack: the turns that take the flock further from the mission,
        # the flock's velocities turned by each, and each turn's heading penalty change
        turns = _turns(dev0)
        rvx = np.empty((turns.shape[0], n_birds, LANES))
        rvy = np.empty((turns.shape[0], n_birds, LANES))
        dpen = np.empty(turns.shape[0])
        for a in range(turns.shape[0]):
            ca = math.cos(turns[a])
            sa = math.sin(turns[a])
            for i in range(n_birds):
                for k in range(LANES):
                    rvx[a, i, k] = ca * vel[i, 0] - sa * vel[i, 1]
                    rvy[a, i, k] = sa * vel[i, 0] + ca * vel[i, 1]
            dpen[a] = hw * ((dev0 + turns[a]) ** 2 - dev0 * dev0)
        j_here = np.empty(LANES)
    for c0 in range(0, n_part, LANES):
        n = min(LANES, n_part - c0)
        for k in range(n):
            for col in range(n_vars):
                xt[col, k] = X[c0 + k, col]
        for i in range(n_birds):
            for k in range(n):
                px[i, k] = pos[i, 0]
                py[i, k] = pos[i, 1]
        for k in range(n):
            worst[k] = math.inf
        for tau in range(horizon):
            base = 2 * tau * n_fly
            for q in range(n_fly):
                _lane_decode(xt[base + 2 * q], xt[base + 2 * q + 1], n, bound, polar, disp, q)
            # the attacker's budget: the n_keep largest norms (ties: lower index), rest 0
            keep_largest_lanes(disp[2], n, n_keep, taken, pick)
            for i in range(n_birds):
                for k in range(n):
                    px[i, k] += vel[i, 0]
                    py[i, k] += vel[i, 1]
            for q in range(n_fly):
                i = idx[q]
                for k in range(n):
                    moved = taken[q, k] > 0.0
                    px[i, k] += disp[0, q, k] if moved else 0.0
                    py[i, k] += disp[1, q, k] if moved else 0.0
            lane_fitness(px, py, vx, vy, n, members, alive, w, d0, lam, theta, work, terms)
            if turn:
                # worst[k] holds minus the largest gain C(0) - C(alpha) so far
                for k in range(n):
                    j_here[k] = terms[0, k]
                for a in range(turns.shape[0]):
                    lane_fitness(
                        px, py, rvx[a], rvy[a], n, members, alive, w, d0, lam, theta, work,
                        terms,
                    )  # fmt: skip
                    for k in range(n):
                        gain = j_here[k] - terms[0, k] - dpen[a]
                        worst[k] = min(worst[k], -gain)
            elif energy:
                # worst[k] holds minus the predicted cost so far (0 before the first step)
                for k in range(n):
                    cost = (terms[3, k] - 1.0) + (out_weight if terms[0, k] >= phi else 0.0)
                    worst[k] = (0.0 if tau == 0 else worst[k]) - cost
            else:
                for k in range(n):
                    worst[k] = min(worst[k], terms[0, k])
        for k in range(n):
            out[c0 + k] = worst[k] if (turn or energy) else -worst[k]


@numba.njit(cache=True, nogil=True)
def _turns(dev0):  # pragma: no cover - compiled
    """The turns of :data:`TURN_ANGLES` that increase ``|dev0|`` (both signs at 0)."""
    one = np.array(TURN_ANGLES)
    if dev0 > 0.0:
        return one
    if dev0 < 0.0:
        return -one
    return np.concatenate((one, -one))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _lane_decode(xa, xb, n, radius, polar, disp, q):  # pragma: no cover - compiled
    """Bird ``q``'s planned vector in every lane, and its squared norm.

    Polar ``(magnitude a, angle b)`` gives ``a (cos b, sin b)``; Cartesian ``(a, b)``
    is scaled back onto the disc of ``radius`` when it lies outside it.
    """
    for k in range(n):
        a = xa[k]
        b = xb[k]
        if polar:
            cos_b, sin_b = cos_sin(b)
            ex = a * cos_b
            ey = a * sin_b
        else:
            n2 = a * a + b * b
            outside = n2 > radius * radius
            s = radius / math.sqrt(n2 if outside else 1.0)
            ex = a * s if outside else a
            ey = b * s if outside else b
        disp[0, q, k] = ex
        disp[1, q, k] = ey
        disp[2, q, k] = ex * ex + ey * ey


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _plan_values(
    X, attack, pos, vel, alive, idx, radius, horizon, polar, n_displaced, w, d0, lam, theta,
    rho, v_max, d_min, turn, hw, mc, ms, dev0, prune, energy, phi, out_weight, out,
):  # fmt: skip  # pragma: no cover - compiled
    """The objective of either problem: one argument list for both kernels."""
    if attack:
        _attack_kernel(
            X, pos, vel, alive, idx, radius[0], horizon, polar, n_displaced, w, d0, lam,
            theta, turn, hw, dev0, energy, phi, out_weight, out,
        )  # fmt: skip
    else:
        _control_kernel(
            X, pos, vel, alive, idx, radius, horizon, polar, w, d0, lam, theta, rho, v_max,
            d_min, hw, mc, ms, prune, out,
        )  # fmt: skip


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _plan_swarm(gen, words, lb, ub, opt, init, problem):  # pragma: no cover - compiled
    """One PSO swarm (agents.pso's steps) on a planning objective, in one compiled call."""
    state = swarm_start(gen, words, lb, ub, init, opt)
    x, f = state[0], state[4]
    _plan_values(x, *problem, f)
    flag = swarm_tell(state, opt)
    while flag == CONTINUE:
        swarm_move(gen, words, state, lb, ub, opt)
        _plan_values(x, *problem, f)
        flag = swarm_tell(state, opt)
    return state, flag


# --------------------------------------------------------------------------- problems


def _flock_arrays(
    pos: NDArray, vel: NDArray, alive: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.int64]]:
    pos_a = np.ascontiguousarray(pos, dtype=np.float64)
    vel_a = np.ascontiguousarray(vel, dtype=np.float64)
    alive_a = np.ascontiguousarray(alive, dtype=np.bool_)
    n_birds = alive_a.shape[0]
    if pos_a.shape != (n_birds, 2) or vel_a.shape != (n_birds, 2):
        raise ValueError(
            f"pos and vel must have shape ({n_birds}, 2) like alive, got {pos_a.shape} "
            f"and {vel_a.shape}"
        )
    idx = np.flatnonzero(alive_a).astype(np.int64)
    if idx.size == 0:
        raise ValueError("the flock has no bird left (alive is all False)")
    return pos_a, vel_a, alive_a, idx


def plan_bounds(
    radius: NDArray[np.float64], horizon: int, encoding: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Box ``[lb, ub]`` of the decision vector.

    Parameters
    ----------
    radius : ndarray, shape ``(B_alive,)``
        Largest vector norm of each bird in the flock (controller: ``rho ||v_q(t)||``,
        attacker: ``M``).
    horizon : int
        Planned steps ``h``.
    encoding : {"polar", "cartesian"}

    Returns
    -------
    lb, ub : ndarray, shape ``(2 * B_alive * h,)``
    """
    polar = _check_encoding(encoding)
    r = np.asarray(radius, dtype=np.float64)
    if polar:
        lb = np.zeros((horizon, r.size, 2))
        ub = np.empty((horizon, r.size, 2))
        ub[..., 0] = r
        ub[..., 1] = _TWO_PI
    else:
        ub = np.broadcast_to(r[None, :, None], (horizon, r.size, 2)).copy()
        lb = -ub
    return lb.reshape(-1), ub.reshape(-1)


def decode_plan(
    X: NDArray[np.float64], radius: NDArray[np.float64], encoding: str
) -> NDArray[np.float64]:
    """Vectors of plans, as the kernels read them (NumPy; for tests and warm starts).

    Parameters
    ----------
    X : ndarray, shape ``(..., 2 * B_alive * h)``
    radius : ndarray, shape ``(B_alive,)``
    encoding : {"polar", "cartesian"}

    Returns
    -------
    ndarray, shape ``(..., h, B_alive, 2)``
        Planned vectors (accelerations or displacements, before any projection).
    """
    polar = _check_encoding(encoding)
    r = np.asarray(radius, dtype=np.float64)
    Z = np.asarray(X, dtype=np.float64)
    Z = Z.reshape(Z.shape[:-1] + (-1, r.size, 2))
    if polar:
        return np.stack([Z[..., 0] * np.cos(Z[..., 1]), Z[..., 0] * np.sin(Z[..., 1])], axis=-1)
    norm = np.linalg.norm(Z, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(norm > r[:, None], r[:, None] / norm, 1.0)
    return Z * scale


def encode_plan(
    vectors: NDArray[np.float64], radius: NDArray[np.float64], encoding: str
) -> NDArray[np.float64]:
    """Decision vector of a plan given as vectors (inverse of :func:`decode_plan`).

    Parameters
    ----------
    vectors : ndarray, shape ``(h, B_alive, 2)``
        Planned vectors; norms above ``radius`` are scaled onto it.
    radius : ndarray, shape ``(B_alive,)``
    encoding : {"polar", "cartesian"}

    Returns
    -------
    ndarray, shape ``(2 * B_alive * h,)``
    """
    polar = _check_encoding(encoding)
    r = np.asarray(radius, dtype=np.float64)
    vec = np.asarray(vectors, dtype=np.float64)
    norm = np.linalg.norm(vec, axis=-1)
    mag = np.minimum(norm, r)
    if polar:
        ang = np.mod(np.arctan2(vec[..., 1], vec[..., 0]), _TWO_PI)
        out = np.stack([mag, np.where(mag > 0.0, ang, 0.0)], axis=-1)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(norm > 0.0, mag / norm, 0.0)
        out = vec * scale[..., None]
    return out.reshape(-1)


class _PlanProblem:
    """What both planning problems share: the birds in the flock, the horizon, the
    encoding, the per-bird radius of the decision box, and the batch check of ``X``."""

    def _init_common(self) -> None:
        """Validate and store ``pos, vel, alive, horizon, encoding`` (frozen dataclass)."""
        pos, vel, alive, idx = _flock_arrays(self.pos, self.vel, self.alive)
        if not (isinstance(self.horizon, int | np.integer) and self.horizon >= 1):
            raise ValueError(f"horizon must be an integer >= 1, got {self.horizon!r}")
        polar = _check_encoding(self.encoding)
        set_ = object.__setattr__
        for name, value in (("pos", pos), ("vel", vel), ("alive", alive), ("idx", idx)):
            set_(self, name, value)
        set_(self, "horizon", int(self.horizon))
        set_(self, "_polar", polar)

    @property
    def nvars(self) -> int:
        """Decision variables ``2 * B_alive * h``."""
        return 2 * self.idx.size * self.horizon

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lb, ub)`` of the decision vector, each ``(nvars,)``."""
        return plan_bounds(self.radius, self.horizon, self.encoding)

    def _batch(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        Xc = np.ascontiguousarray(X, dtype=np.float64)
        if Xc.ndim != 2 or Xc.shape[1] != self.nvars:
            raise ValueError(f"X must have shape (p, {self.nvars}), got {np.shape(X)}")
        return Xc

    def _kernel_args(self) -> tuple:
        """The problem as :func:`_plan_values` reads it (after ``X``, before ``out``)."""
        c = self.config
        attack = self._n_displaced() > 0
        mc, ms = self.mission
        return (
            attack, self.pos, self.vel, self.alive, self.idx, self.radius, self.horizon,
            self._polar, self._n_displaced(), c.w, c.d0, c.lam, c.theta, c.rho,
            0.0 if c.v_max is None else c.v_max, c.d_min, self._turn(), self.heading_weight,
            mc, ms, self._deviation(), PRUNE_STATES, *self._energy(),
        )  # fmt: skip

    def _energy(self) -> tuple[bool, float, float]:
        """``(energy, phi, out_weight)`` of the energy objective; off for the controller."""
        return False, 0.0, 0.0

    def _n_displaced(self) -> int:
        """Birds displaced per step: 0 for the controller's problem."""
        return 0

    def _turn(self) -> bool:
        """Whether the attacker scores the controller's incentive to turn."""
        return False

    def _deviation(self) -> float:
        """The flock's heading deviation from the mission now, in radians (0 without a
        heading term: never read then)."""
        if not (self._turn() or self.heading_weight > 0.0):
            return 0.0
        mc, ms = self.mission
        s = self.vel[self.idx].sum(axis=0)
        return math.atan2(mc * s[1] - ms * s[0], mc * s[0] + ms * s[1])

    def _init_heading(self) -> None:
        """Validate ``heading_weight`` and ``mission`` (frozen dataclass)."""
        w = self.heading_weight
        if isinstance(w, bool) or not isinstance(w, int | float | np.floating | np.integer):
            raise ValueError(f"heading_weight must be a finite number >= 0, got {w!r}")
        w = float(w)
        if not (math.isfinite(w) and w >= 0.0):
            raise ValueError(f"heading_weight must be a finite number >= 0, got {w!r}")
        m = np.asarray(self.mission, dtype=np.float64).reshape(-1)
        norm = float(np.hypot(m[0], m[1])) if m.shape == (2,) else math.nan
        if not (math.isfinite(norm) and norm > 0.0):
            raise ValueError(
                f"mission must be a non-zero finite direction (x, y), got {self.mission!r}"
            )
        set_ = object.__setattr__
        set_(self, "heading_weight", w)
        set_(self, "mission", (float(m[0] / norm), float(m[1] / norm)))

    def __call__(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        Xc = self._batch(X)
        out = np.empty(Xc.shape[0])
        _plan_values(Xc, *self._kernel_args(), out)
        return out

    def compiled_swarm(
        self,
        gen: np.random.Generator,
        lb: NDArray[np.float64],
        ub: NDArray[np.float64],
        opt: NDArray[np.float64],
        init: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], float, int, int, int]:
        """One PSO swarm on this objective in compiled code (the protocol of
        :func:`agents.pso.particleswarm`): the same result as the loop calling ``self``."""
        words = state_words(gen, skip=int(opt[-1]) * lb.size)  # p * nvars: see swarm_move
        state, flag = _plan_swarm(gen, words, lb, ub, opt, init, self._kernel_args())
        restore_state(gen, words)
        return (*swarm_result(state), int(flag))

    def encode(self, vectors: NDArray[np.float64]) -> NDArray[np.float64]:
        """Decision vector of planned vectors ``(h, B, 2)`` (accelerations or displacements,
        clipped onto the box's disc)."""
        return encode_plan(np.asarray(vectors)[:, self.idx], self.radius, self.encoding)


@dataclass(frozen=True)
class ControlProblem(_PlanProblem):
    """The controller's planning problem at one state: a batched objective for PSO.

    Parameters
    ----------
    pos, vel : ndarray, shape ``(B, 2)``
        State at the planning time.
    alive : bool ndarray, shape ``(B,)``
    horizon : int
        Planned steps ``h >= 1``.
    encoding : {"polar", "cartesian"}
    config : FlockConfig
        ``w, d0, lam, theta`` (fitness), ``rho``, ``v_max`` (dynamics), ``d_min``.
    heading_weight : float, default 0.0
        ``w >= 0`` of the heading term ``w * dev^2`` (radians; the heading game); 0: the
        paper's objective, computed exactly as without the term.
    mission : (float, float), default (1.0, 0.0)
        The mission heading, a direction (normalised here).

    Calling it with ``X`` of shape ``(p, 2 * B_alive * h)`` returns the ``(p,)``
    objective values (see the module docstring).
    """

    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    alive: NDArray[np.bool_]
    horizon: int
    encoding: str
    config: FlockConfig
    heading_weight: float = 0.0
    mission: tuple[float, float] = (1.0, 0.0)
    idx: NDArray[np.int64] = field(init=False, repr=False)
    radius: NDArray[np.float64] = field(init=False, repr=False)
    _polar: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._init_common()
        self._init_heading()
        radius = self.config.rho * np.linalg.norm(self.vel[self.idx], axis=1)
        object.__setattr__(self, "radius", radius)

    def accelerations(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Planned accelerations of one plan, ``(h, B, 2)`` (zeros for removed birds)."""
        vec = decode_plan(x, self.radius, self.encoding)
        out = np.zeros((self.horizon, self.alive.size, 2))
        out[:, self.idx] = vec
        return out


@dataclass(frozen=True)
class AttackProblem(_PlanProblem):
    """The attacker's planning problem at one state: a batched objective for PSO.

    Parameters
    ----------
    pos, vel : ndarray, shape ``(B, 2)``
    alive : bool ndarray, shape ``(B,)``
    horizon : int
        Planned steps ``h >= 1``.
    encoding : {"polar", "cartesian"}
    n_displaced : int
        ``R``: birds displaced per step (``>= 1``).
    max_displacement : float
        ``M >= 0``.
    config : FlockConfig
        ``w, d0, lam, theta``.
    heading_weight : float, default 0.0
        The controller's heading weight ``w`` the heading attack assumes.
    mission : (float, float), default (1.0, 0.0)
        The mission heading, a direction (normalised here).
    turn : bool, default False
        Score the controller's incentive to turn away from the mission (the heading
        attack) instead of ``J``.
    objective : {"j", "energy"}, default "j"
        ``"energy"``: score the energy game's cost (:data:`ATTACK_OBJECTIVES`; not
        with ``turn``).
    out_weight : float, default 0.0
        ``c >= 0`` of the energy objective: what one planned state out of a V
        (``J >= config.phi``) adds to its cost, in units of ``UB - 1``.

    Calling it with ``X`` of shape ``(p, 2 * B_alive * h)`` returns the ``(p,)`` values
    ``-min over tau of J(s_tau)``, with ``turn`` minus the largest turn gain, or with
    ``objective="energy"`` ``-sum over tau of (UB(s_tau) - 1 + c [J(s_tau) >= phi])``
    (see the module docstring).
    """

    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    alive: NDArray[np.bool_]
    horizon: int
    encoding: str
    n_displaced: int
    max_displacement: float
    config: FlockConfig
    heading_weight: float = 0.0
    mission: tuple[float, float] = (1.0, 0.0)
    turn: bool = False
    objective: str = "j"
    out_weight: float = 0.0
    idx: NDArray[np.int64] = field(init=False, repr=False)
    radius: NDArray[np.float64] = field(init=False, repr=False)
    _polar: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._init_common()
        self._init_heading()
        if not isinstance(self.turn, bool | np.bool_):
            raise ValueError(f"turn must be a bool, got {self.turn!r}")
        object.__setattr__(self, "turn", bool(self.turn))
        if self.objective not in ATTACK_OBJECTIVES:
            raise ValueError(
                f"objective must be one of {ATTACK_OBJECTIVES}, got {self.objective!r}"
            )
        if self.turn and self.objective != "j":
            raise ValueError("objective must be 'j' with turn=True (the heading attack)")
        c = float(self.out_weight)
        if not (math.isfinite(c) and c >= 0.0):
            raise ValueError(f"out_weight must be a finite float >= 0, got {self.out_weight!r}")
        object.__setattr__(self, "out_weight", c)
        if not (isinstance(self.n_displaced, int | np.integer) and self.n_displaced >= 1):
            raise ValueError(f"n_displaced must be an integer >= 1, got {self.n_displaced!r}")
        m = float(self.max_displacement)
        if not (math.isfinite(m) and m >= 0.0):
            raise ValueError(f"max_displacement must be a finite float >= 0, got {m!r}")
        set_ = object.__setattr__
        set_(self, "n_displaced", int(self.n_displaced))
        set_(self, "max_displacement", m)
        set_(self, "radius", np.full(self.idx.size, m))

    def _n_displaced(self) -> int:
        return self.n_displaced

    def _turn(self) -> bool:
        return self.turn

    def _energy(self) -> tuple[bool, float, float]:
        return self.objective == "energy", self.config.phi, self.out_weight

    def displacements(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Planned displacements of one plan after the budget projection, ``(h, B, 2)``.

        The same rule as the kernel and as
        :func:`vformation_env.games.project_displacement`.
        """
        vec = decode_plan(x, self.radius, self.encoding)
        norm2 = np.einsum("hqk,hqk->hq", vec, vec)
        out = np.zeros((self.horizon, self.alive.size, 2))
        no_key = np.zeros(self.idx.size)
        kept = np.empty(self.idx.size)
        for tau in range(self.horizon):
            keep_largest(np.ascontiguousarray(norm2[tau]), no_key, self.n_displaced, kept)
            keep = kept > 0.0
            out[tau, self.idx[keep]] = vec[tau, keep]
        return out


def control_objective(
    X: NDArray[np.float64],
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    alive: NDArray[np.bool_],
    horizon: int,
    encoding: str = POLAR,
    config: FlockConfig | None = None,
) -> NDArray[np.float64]:
    """The controller's objective for a batch of plans (functional form).

    Parameters
    ----------
    X : ndarray, shape ``(p, 2 * B_alive * horizon)``
    pos, vel : ndarray, shape ``(B, 2)``
    alive : bool ndarray, shape ``(B,)``
    horizon : int
    encoding : {"polar", "cartesian"}
    config : FlockConfig, optional

    Returns
    -------
    ndarray, shape ``(p,)``
        ``min over tau of J(s_tau)``, ``+inf`` for infeasible plans.
    """
    problem = ControlProblem(pos, vel, alive, horizon, encoding, config or FlockConfig())
    return problem(X)


def attack_objective(
    X: NDArray[np.float64],
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    alive: NDArray[np.bool_],
    horizon: int,
    n_displaced: int,
    max_displacement: float,
    encoding: str = CARTESIAN,
    config: FlockConfig | None = None,
) -> NDArray[np.float64]:
    """The attacker's objective for a batch of plans (functional form).

    Returns
    -------
    ndarray, shape ``(p,)``
        ``-min over tau of J(s_tau)`` after projecting each step's displacements onto
        ``R = n_displaced`` birds and magnitude ``M = max_displacement``.
    """
    problem = AttackProblem(
        pos, vel, alive, horizon, encoding, n_displaced, max_displacement, config or FlockConfig()
    )
    return problem(X)
