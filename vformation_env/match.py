"""Play one game between two players: the loop shared by the CLI and the SMC runner.

:func:`play_match` takes the game (a :class:`~vformation_env.games.GameSpec`) and the
players as arguments; it imports no player. Seeding: one seed gives three independent
streams (start state, controller, attacker) through :class:`numpy.random.SeedSequence`,
so a game is reproducible whoever plays it. Every game records its per-step signals
(:class:`~vformation_env.trace.GameTrace`, :attr:`GameRecord.trace`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from vformation_env.games import Game, GameSpec, StepOutcome
from vformation_env.players import PHASE_ATTACK, PHASE_FREE, PHASE_REMOVE, Player, observation
from vformation_env.trace import GameTrace

__all__ = ["GameRecord", "observe", "play_match", "match_seeds"]


@dataclass
class GameRecord:
    """Result of one game.

    Attributes
    ----------
    won : bool
        The controller reached ``J < phi`` at a counted step.
    convergence_step : int or None
        First counted step with ``J < phi``, counted from the start of the counted
        window (``None`` when lost).
    steps : int
        Controller actions applied.
    mean_horizon : float or None
        Mean of the horizons the controller reported (``info["horizon"]``) over the
        applied steps; ``None`` if it reported none.
    collisions : int
        Pairs that came closer than ``d_min`` during the game (summed over steps).
    final_J : float
        ``J`` of the last state.
    wall_time : float
        Seconds the game took.
    J : list of float
        ``J`` at ``t = 0 .. steps``.
    horizons : list of int
        Horizon of each applied step (when reported).
    removed : list of int
        Birds removed (0-based indices) in RBG.
    trace : GameTrace or None
        The per-step signals at ``t = 0 .. steps`` (:mod:`vformation_env.trace`);
        :func:`play_match` always fills it.
    """

    won: bool
    convergence_step: int | None
    steps: int
    mean_horizon: float | None
    collisions: int
    final_J: float
    wall_time: float
    J: list[float] = field(default_factory=list)
    horizons: list[int] = field(default_factory=list)
    removed: list[int] = field(default_factory=list)
    trace: GameTrace | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (the trace as ``{signal: list}``, NaN as ``None``)."""
        out = asdict(replace(self, trace=None))
        out["trace"] = None if self.trace is None else self.trace.to_json()
        return out


def observe(game: Game, seen: bool = False) -> dict[str, Any]:
    """The full observation of the current state of ``game``; ``seen``: the
    controller's (:attr:`~vformation_env.games.Game.seen_state`: in the collision
    game's spoofing channel, the positions offset by the attacker)."""
    if game.state is None:
        raise RuntimeError("the game has not been reset")
    if game.removal_pending:
        phase = PHASE_REMOVE
    elif game.attacking:
        phase = PHASE_ATTACK
    else:
        phase = PHASE_FREE
    s = game.seen_state if seen else game.state
    return observation(s.pos, s.vel, s.alive, game.t, phase)


def match_seeds(seed: int | np.random.SeedSequence | None) -> list[np.random.SeedSequence]:
    """Three independent seed sequences (start state, controller, attacker) from one seed."""
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return root.spawn(3)


def play_match(
    spec: GameSpec,
    controller: Player,
    attacker: Player | None = None,
    seed: int | np.random.SeedSequence | None = None,
    *,
    on_step: Callable[[StepOutcome, dict[str, Any], dict[str, Any]], None] | None = None,
) -> GameRecord:
    """Play one game.

    Parameters
    ----------
    spec : GameSpec
    controller : Player
        Returns accelerations ``(B, 2)``.
    attacker : Player, optional
        Required for RBG without named birds (it returns the removal mask at
        ``t = 0``) and for the displacement games.
    seed : int or SeedSequence, optional
    on_step : callable, optional
        Called after each step with ``(outcome, controller_info, attacker_info)``.

    Returns
    -------
    GameRecord
    """
    start = time.perf_counter()
    s_state, s_ctrl, s_att = match_seeds(seed)
    needs_attacker = spec.attack_window > 0 or spec.removal_by_attacker
    if needs_attacker and attacker is None:
        raise ValueError(f"game {spec.name!r} needs an attacker player")
    controller.reset(seed=s_ctrl)
    if attacker is not None:
        attacker.reset(seed=s_att)
    game = Game(spec)
    game.reset(np.random.default_rng(s_state))
    removed: list[int] = []
    if game.removal_pending:
        assert attacker is not None
        mask, _ = attacker.act(observe(game))
        idx = np.flatnonzero(np.asarray(mask).reshape(-1) > 0)
        game.remove(idx)
        removed = idx.tolist()
    elif spec.removed is not None:
        removed = (np.asarray(spec.removed) - 1).tolist()
    horizons: list[int] = []
    s0 = game.state
    assert s0 is not None
    if spec.outcome_rule == "collision":
        # the engine's own parts (the bird channel scores the birds but the adversary)
        fit = [game.fitness]
    else:
        f0 = s0.fitness(spec.flock)
        fit = [(game.J_history[0], float(f0.vm), float(f0.cv), float(f0.ub))]
    spoofed = spec.attack_channel == "spoof"
    # The trace's rows, gathered as references and turned into arrays once at the end.
    states = [s0]
    moved = [np.zeros_like(s0.pos)]
    hits = [0]
    step_horizon = [math.nan]
    while not game.done:
        obs = observe(game)
        # the attacker observes the true state; a spoofed controller what it is shown
        acc, c_info = controller.act(observe(game, seen=True) if spoofed else obs)
        disp, a_info = None, {}
        if attacker is not None and game.attacking:
            disp, a_info = attacker.act(obs)
        outcome = game.step(acc, disp)
        if "horizon" in c_info:
            horizons.append(int(c_info["horizon"]))
        states.append(outcome.state)
        fit.append((outcome.J, outcome.vm, outcome.cv, outcome.ub))
        moved.append(outcome.displacement)
        hits.append(outcome.collisions)
        step_horizon.append(float(c_info["horizon"]) if "horizon" in c_info else math.nan)
        if on_step is not None:
            on_step(outcome, c_info, a_info)
    assert game.state is not None
    trace = GameTrace.from_states(
        np.stack([st.pos for st in states]),
        np.stack([st.vel for st in states]),
        np.stack([st.alive for st in states]),
        fit,
        np.stack(moved),
        hits,
        step_horizon,
    )
    return GameRecord(
        won=game.won,
        convergence_step=game.convergence_step,
        steps=game.t,
        mean_horizon=float(np.mean(horizons)) if horizons else None,
        collisions=game.collisions,
        final_J=game.J_history[-1],
        wall_time=time.perf_counter() - start,
        J=list(game.J_history),
        horizons=horizons,
        removed=removed,
        trace=trace,
    )
