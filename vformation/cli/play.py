"""``vformation play``: one game, printed step by step (J and its parts, the horizon)."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from vformation.experiments import record_from_game
from vformation.smc import game_seed_sequence

from .common import check_animation_path, describe, fmt, print_json, refuse_existing
from .flags import (
    add_fps_argument,
    add_game_arguments,
    add_json_argument,
    add_overwrite_argument,
    add_player_arguments,
    add_save_argument,
    add_seed_arguments,
    experiment_from_args,
)

__all__ = ["add_play_command", "start_state"]


def start_state(spec, seed: np.random.SeedSequence, removed: list[int]):
    """The state at ``t = 0`` of the game :func:`play_match` plays with ``seed``."""
    from vformation_env.games import Game
    from vformation_env.match import match_seeds

    game = Game(spec)
    game.reset(np.random.default_rng(match_seeds(seed)[0]))
    if game.removal_pending:
        game.remove(removed)
    return game.state


def _play_row(row: dict[str, Any], phi: float, counted_from: int) -> str:
    """One line of the ``play`` table (``*``: a V-formation, ``J < phi``, that counts)."""
    h = "" if row["horizon"] is None else row["horizon"]
    mark = " *" if row["J"] < phi and row["t"] >= counted_from else ""
    return (
        f"{row['t']:>4} {row['J']:>11.4e} {row['vm']:>11.4e} {row['cv']:>11.4e} "
        f"{row['ub']:>11.4e} {h:>3} {row['collisions']:>4}  "
        f"{','.join(map(str, row['displaced']))}{mark}"
    )


def _play(args: argparse.Namespace) -> int:
    from vformation_env.match import play_match

    exp = experiment_from_args(args)
    check_animation_path(args.save, "--save")
    refuse_existing(args.save, "--save", args.overwrite)
    spec, controller, attacker = exp.build()
    phi = spec.flock.phi
    steps: list[dict[str, Any]] = []
    frames: list[tuple] = []
    starts: list[tuple[Any, dict[str, Any]]] = []  # the state at t = 0 and its row
    stream = not args.json  # the table is printed row by row, as the game is played

    def start_row(removed: list[int]) -> None:
        state = start_state(spec, game_seed_sequence(args.seed, args.index), removed)
        terms = state.fitness(spec.flock)
        row = {"t": 0, "J": float(terms.J), "vm": float(terms.vm), "cv": float(terms.cv),
               "ub": float(terms.ub), "horizon": None, "collisions": 0,
               "displaced": []}  # fmt: skip
        starts.append((state, row))
        if stream:
            print(_play_row(row, phi, spec.counted_from), flush=True)

    def on_step(outcome, c_info, a_info) -> None:
        if not starts:  # the birds removed at t = 0 are those missing after the first step
            start_row(np.flatnonzero(~outcome.state.alive).tolist())
        steps.append(
            {
                "t": outcome.t,
                "J": outcome.J,
                "vm": outcome.vm,
                "cv": outcome.cv,
                "ub": outcome.ub,
                "horizon": c_info.get("horizon"),
                "collisions": outcome.collisions,
                "displaced": [
                    int(i) + 1 for i in np.flatnonzero(np.any(outcome.displacement != 0, axis=1))
                ],
            }
        )
        if stream:
            print(_play_row(steps[-1], phi, spec.counted_from), flush=True)
        if args.save is not None:
            s = outcome.state
            info = {k: steps[-1][k] for k in ("t", "J", "vm", "cv", "ub", "horizon")}
            frames.append((s.pos, s.vel, s.alive, outcome.displacement, info))

    if stream:
        print(describe(exp))
        print(f"seed {args.seed}, game {args.index}; J counts from t = {spec.counted_from}")
        print(f"{'t':>4} {'J':>11} {'vm':>11} {'cv':>11} {'ub':>11} {'h':>3} {'coll':>4}  "
              "displaced", flush=True)  # fmt: skip
    game = play_match(
        spec, controller, attacker, game_seed_sequence(args.seed, args.index), on_step=on_step
    )
    if not starts:  # a game over before its first step
        start_row(game.removed)
    start, first = starts[0]
    trajectory = [first, *steps]
    record = record_from_game(game, args.index, args.seed)
    saved = None
    if args.save is not None:
        from vformation_env.animation import record_episode

        states = [(start.pos, start.vel, start.alive, None, {k: first[k] for k in ("t", "J")})]
        saved = record_episode(
            states + frames, args.save, fps=args.fps, config=spec.flock, title=exp.label
        )
    if args.json:
        out = {
            "label": exp.label,
            "experiment": exp.to_config(),
            "seed": args.seed,
            "index": args.index,
            "phi": phi,
            "counted_from": spec.counted_from,
            **record.to_dict(),
            "trajectory": trajectory,
            "saved": None if saved is None else str(saved),
        }
        print_json(out)
        return 0
    if spec.outcome_rule == "budget":  # the energy game: decided on the whole trace
        trace = game.trace.as_mapping()
        out_of_v = int(np.count_nonzero(trace["J"] >= phi))
        energy = float(np.sum(trace["UB"] - 1.0))
        outcome = (
            f"{'controller' if record.won else 'attacker'} won: {out_of_v} steps out of a V "
            f"(limit {spec.out_of_v_budget}), energy {energy:.2f} bird-steps without upwash "
            f"(limit {spec.energy_budget:g}); final J = {record.final_J:.3e}"
        )
    elif spec.outcome_rule == "heading" and not record.won:  # the heading game's loss
        dheading = game.trace.as_mapping()["dheading"]
        worst = float(np.max(np.abs(dheading)))
        why = (
            f"the heading left its bound ({worst:.2f} > {spec.heading_bound:g} degrees) at "
            f"t = {game.steps}"
            if worst > spec.heading_bound
            else f"J stayed >= phi = {phi:g} (heading within {worst:.2f} degrees)"
        )
        outcome = f"attacker won: {why}; final J = {record.final_J:.3e}"
    elif spec.outcome_rule == "collision" and not record.won:  # the collision game's loss
        closest = float(np.nanmin(game.trace.as_mapping()["mindist"]))
        why = (
            f"two birds came within {closest:.3f} < d_danger = {spec.danger_distance:g} at "
            f"t = {game.steps}"
            if closest < spec.danger_distance
            else f"J stayed >= phi = {phi:g} (closest pair {closest:.3f})"
        )
        outcome = f"attacker won: {why}; final J = {record.final_J:.3e}"
    elif record.won:
        outcome = (
            f"controller won: J = {record.final_J:.3e} < phi = {phi:g} at t = {game.steps} "
            f"(convergence {record.duration:g} steps after t = {spec.counted_from})"
        )
    else:
        outcome = f"attacker won: J stayed >= phi = {phi:g}; final J = {record.final_J:.3e}"
    print(outcome)
    print(
        f"{record.steps} steps, mean horizon {fmt(record.mean_horizon)}, "
        f"{record.collisions} collisions, {record.wall_time:.2f} s"
        + (f"; removed birds {record.extra['removed']}" if record.extra["removed"] else "")
    )
    if saved is not None:
        print(f"animation written to {saved}")
    return 0


def add_play_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "play",
        help="play one game and print it step by step",
        description="Play one game and print J (and vm, cv, ub), the controller's horizon, "
        "collisions and the displaced birds at every step, then the outcome. "
        "--seed S --index I replays game I of an SMC sample with master seed S.",
        epilog="examples:\n"
        "  vformation play --game rbg --remove 4 --seed 0\n"
        "  vformation play --game rbg --remove 2,3 --m 30 --preset paper --json\n"
        "  vformation play --game rdg --M 0.75 --seed 3 --save rdg.gif\n"
        "  vformation play --game ampc --M 1.0 --controller mpc --horizon 2\n"
        "  vformation play --game rbg --R 1 --attacker remove --attacker-opt strategy=random\n"
        "  vformation play --game collision --channel bird --attacker ampc --seed 0",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_game_arguments(parser)
    add_player_arguments(parser)
    o = parser.add_argument_group("output")
    add_seed_arguments(o)
    add_save_argument(o)
    add_overwrite_argument(o, "the file at --save if it exists")
    add_fps_argument(o)
    add_json_argument(o)
    parser.set_defaults(handler=_play)
