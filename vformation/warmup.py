"""Compiling the numba kernels ahead of time: ``vformation warmup`` and the first-run notice.

Every compiled kernel of the suite is a ``numba.njit(cache=True)`` function: the first
call in a fresh install compiles it (a minute or two for all of them on two cores) and
writes the machine code to numba's cache, which later processes load in well under a
second. This module

* groups the kernels by what uses them (:data:`GROUPS`): the model (``fitness``,
  ``lanes``, ``dynamics``, ``collisions``), the planners (``agents.objectives``,
  ``agents.pso``, ``agents.pcg64``), the environments (``engine``, ``spaces``) and
  the renderer's upwash field;
* compiles a group by running a small real workload through it (one cheap game, one
  env step, one frame), so the cache holds exactly the signatures the commands call;
* tells whether a group is compiled (:func:`cold_groups`) by asking numba's cache
  index of each of the group's kernels for an entry made from the current source and
  for this machine's CPU, without compiling anything;
* prints, once, what is happening when a command is about to compile
  (:func:`ensure_compiled`, called by the CLI before a command runs).

Where numba writes the cache: ``NUMBA_CACHE_DIR`` when it is set; otherwise the
``__pycache__`` folder beside each source file when that folder is writable (an
editable install, or a virtual environment of your own); otherwise the user's cache
folder (``~/.cache/numba`` on Linux), e.g. for a system-wide, read-only
``site-packages``. An entry is valid for one version of the kernel's source file (its
contents; its time stamp and size in older numba), one numba version and one CPU, so an
upgrade or an edit of a kernel's file compiles again (once).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

__all__ = [
    "COMMAND_GROUPS",
    "GROUPS",
    "KernelGroup",
    "NOTICE",
    "add_warmup_command",
    "cold_groups",
    "ensure_compiled",
    "kernel_is_cached",
    "warm_up",
]

#: What :func:`ensure_compiled` prints (on stderr) before a first run compiles.
NOTICE = (
    "Compiling the numba kernels (first run only, a minute or two on 2 cores; "
    "`vformation warmup` does it ahead)..."
)


@dataclass(frozen=True)
class KernelGroup:
    """Kernels compiled together by one small workload.

    Attributes
    ----------
    name : str
        Shown in the progress lines (``"model"``, ``"planners"``, ...).
    what : str
        The modules whose kernels the workload compiles, in words.
    kernels : tuple of (str, str)
        ``(module, function)`` of the kernels the workload calls from Python: the
        ones whose cache entries tell whether the group is compiled (kernels that
        only other kernels call are compiled with, and cached inside, their callers).
    run : callable
        The workload: ``run() -> None``.
    """

    name: str
    what: str
    kernels: tuple[tuple[str, str], ...]
    run: Callable[[], None]

    def dispatchers(self) -> list[Any]:
        """The numba dispatchers of :attr:`kernels` (imports their modules)."""
        return [getattr(importlib.import_module(mod), fn) for mod, fn in self.kernels]


# ----------------------------------------------------------------------- workloads
def _play(game: str, params: dict[str, Any], controller: str, **kw: Any) -> None:
    from vformation.experiments import Experiment
    from vformation.smc import game_seed_sequence
    from vformation_env.match import play_match

    spec, ctrl, att = Experiment(game, params, controller=controller, **kw).build()
    play_match(spec, ctrl, att, game_seed_sequence(0, 0))


def _run_model() -> None:
    import numpy as np

    import vformation_env as vf

    pos, vel = vf.ideal_v(7)
    vf.fitness(pos, vel)
    vf.fitness(np.stack([pos, pos]), np.stack([vel, vel]))  # a batch of states
    # the game engine: dynamics, collisions and fitness of every state reached
    _play("rbg", {"removed": [2], "m": 2}, "zero")
    _play("rdg", {"M": 0.1, "attack_steps": 1, "recovery_steps": 1}, "zero")


def _run_planners() -> None:
    # the AMPC controller (both searches of the default preset) and the AMPC attacker
    _play("rbg", {"removed": [2], "m": 1}, "ampc", controller_options={"h_max": 2})
    _play("rbg", {"removed": [2], "m": 1}, "mpc", controller_options={"preset": "paper"})
    _play(
        "ampc",
        {"M": 0.5, "attack_steps": 1, "recovery_steps": 0},
        "zero",
        attacker_options={"h_max": 1},
    )


def _run_envs() -> None:
    import warnings

    import gymnasium as gym
    import numpy as np

    import vformation_env  # noqa: F401 - registers the ids

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's checker notes on a tiny run
        for obs_mode in ("full", "relative"):
            env = gym.make("vformation/RandomDisplacement-v0", obs_mode=obs_mode)
            env.reset(seed=0)
            env.step(env.action_space.sample())
            env.close()
            for parallel in (False, True):
                envs = gym.make_vec(
                    "vformation/RandomDisplacement-v0",
                    num_envs=2,
                    obs_mode=obs_mode,
                    parallel=parallel,
                )
                envs.reset(seed=0)
                envs.step(np.zeros(envs.action_space.shape, envs.action_space.dtype))
                envs.close()
        for env_id in ("vformation/Reach-v0", "vformation/RemoveBirds-v0"):
            envs = gym.make_vec(env_id, num_envs=2)
            envs.reset(seed=0)
            envs.step(np.zeros(envs.action_space.shape, envs.action_space.dtype))
            envs.close()
        # the collision game's spoofing: the attacker's relative views of the truth
        envs = gym.make_vec("vformation/Collision-v0", num_envs=2)
        envs.reset(seed=0)
        envs.step(np.zeros(envs.action_space.shape, envs.action_space.dtype))
        envs.close()


def _run_render() -> None:
    import numpy as np

    import vformation_env as vf
    from vformation_env.rendering import FlockRenderer, upwash_field

    pos, vel = vf.ideal_v(7)
    try:
        FlockRenderer((160, 120)).draw(pos, vel, info={"t": 0})  # the path frames take
    except ImportError:  # no Pillow: compile the field's kernel alone
        upwash_field(np.zeros((4, 4, 2)), pos, vel)


def _run_neural() -> None:
    import numpy as np

    from agents.neural_kernel import per_bird_forward

    # a tiny per-bird policy (the kernel takes any width; torch is not needed)
    rng = np.random.default_rng(0)
    weights = {
        "pair_mean": np.zeros(5, np.float32),
        "pair_std": np.ones(5, np.float32),
        "own_mean": np.zeros(3, np.float32),
        "own_std": np.ones(3, np.float32),
    }
    for prefix, n_in, n_out in (("e", 5, 4), ("h", 11, 2)):
        sizes = [(n_in, 4), (4, 4), (4, 4 if prefix == "e" else n_out)]
        for k, shape in enumerate(sizes):
            weights[f"{prefix}_w{k}"] = rng.normal(size=shape).astype(np.float32)
            weights[f"{prefix}_b{k}"] = np.zeros(shape[1], np.float32)
    pos = rng.normal(size=(1, 3, 2))
    ones = np.ones(1)
    per_bird_forward(weights, pos, np.ones((1, 3, 2)), np.ones((1, 3), bool), ones, ones, 1.0, True)


#: The kernel groups, in the order ``vformation warmup`` compiles them.
GROUPS: tuple[KernelGroup, ...] = (
    KernelGroup(
        "model",
        "fitness, lanes, dynamics, collisions",
        (("vformation_env.fitness", "_fitness_kernel"),),
        _run_model,
    ),
    KernelGroup(
        "planners",
        "AMPC objectives, PSO, PCG64",
        (("agents.objectives", "_plan_values"), ("agents.objectives", "_plan_swarm")),
        _run_planners,
    ),
    KernelGroup(
        "envs",
        "engine, spaces (Gymnasium and vector envs)",
        (
            ("vformation_env.engine.start_states", "_ideal_v_kernel"),
            ("vformation_env.engine.start_states", "_random_flock_kernel"),
            ("vformation_env.engine.kernel", "advance_serial"),
            ("vformation_env.engine.kernel", "advance_parallel"),
            ("vformation_env.engine.kernel", "refresh"),
            ("vformation_env.engine.kernel", "true_views"),
        ),
        _run_envs,
    ),
    KernelGroup(
        "neural",
        "the distilled controllers' one-flock inference",
        (("agents.neural_kernel", "_kernel"),),
        _run_neural,
    ),
    KernelGroup(
        "render",
        "the upwash field of the frames",
        (("vformation_env.rendering.field", "_field_kernel"),),
        _run_render,
    ),
)

_BY_NAME = {g.name: g for g in GROUPS}

#: The groups each command compiles when it runs (``plot`` only for ``horizons``,
#: which replays a game).
COMMAND_GROUPS: dict[str, tuple[str, ...]] = {
    "play": ("model", "planners", "neural"),
    "smc": ("model", "planners", "neural"),
    "reproduce": ("model", "planners", "neural"),
    "render": ("model", "planners", "neural", "render"),
    "plot": ("model", "planners"),
    "train": ("model", "planners", "neural", "envs"),
    "distill": ("model", "planners", "neural"),
}


# ----------------------------------------------------------------------- detection
def kernel_is_cached(dispatcher: Any) -> bool:
    """Whether numba's cache holds machine code of ``dispatcher`` for this source and CPU.

    Reads the cache index only (nothing is compiled or loaded). A kernel already
    compiled in this process counts as cached.

    Parameters
    ----------
    dispatcher : numba dispatcher
        A function decorated with ``numba.njit(cache=True)``.

    Returns
    -------
    bool
        False when the index is missing, was written by another numba version or
        from another version of the source file, or holds no entry for this CPU.

    Raises
    ------
    TypeError
        ``dispatcher`` is not a numba function with ``cache=True``.
    """
    cache = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    if cache_file is None:
        raise TypeError(
            f"{getattr(dispatcher, '__name__', dispatcher)!r} is not a numba.njit(cache=True) "
            "function"
        )
    if dispatcher.signatures:
        return True
    try:
        index = cache_file._load_index()  # {} when missing or stale
        magic = dispatcher.targetctx.codegen().magic_tuple()
    except Exception:  # noqa: BLE001 - an unreadable index is a cold cache
        return False
    # index keys are (signature, codegen magic tuple (target triple, CPU, features), ...)
    return any(isinstance(key, tuple) and len(key) > 1 and key[1] == magic for key in index)


def cold_groups(names: Iterable[str] | None = None) -> list[KernelGroup]:
    """The groups (of ``names``, default all) with a kernel missing from the cache.

    Raises
    ------
    ValueError
        An unknown group name.
    """
    groups = GROUPS if names is None else [_group(n) for n in names]
    return [g for g in groups if not all(kernel_is_cached(d) for d in g.dispatchers())]


def _group(name: str) -> KernelGroup:
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ValueError(f"unknown kernel group {name!r}: one of {', '.join(_BY_NAME)}") from None


# ------------------------------------------------------------------------ compiling
def warm_up(
    groups: Sequence[KernelGroup] | None = None, *, stream: TextIO | None = None
) -> dict[str, float]:
    """Compile (or load from the cache) the kernels of ``groups``, one line per group.

    Parameters
    ----------
    groups : sequence of KernelGroup, optional
        Default: all of :data:`GROUPS`.
    stream : text file, optional
        Where the progress lines go (default ``sys.stderr``); each line is flushed when
        its group is done.

    Returns
    -------
    dict of str to float
        Seconds per group.
    """
    out = sys.stderr if stream is None else stream
    groups = GROUPS if groups is None else groups
    times: dict[str, float] = {}
    for k, group in enumerate(groups, 1):
        print(f"  [{k}/{len(groups)}] {group.name} ({group.what}) ...", end="", file=out)
        out.flush()
        start = time.perf_counter()
        group.run()
        times[group.name] = time.perf_counter() - start
        print(f" {times[group.name]:.1f} s", file=out, flush=True)
    return times


def ensure_compiled(command: str, args: argparse.Namespace | None = None) -> bool:
    """Before ``command`` runs: if its kernels are not cached, say so and compile them.

    Prints :data:`NOTICE` and one progress line per group on stderr, then the total
    time; prints nothing when the cache is warm.

    Parameters
    ----------
    command : str
        A subcommand of ``vformation``; those not in :data:`COMMAND_GROUPS` compile
        nothing.
    args : argparse.Namespace, optional
        The parsed arguments (``plot`` compiles only for ``horizons``).

    Returns
    -------
    bool
        Whether anything was compiled.
    """
    names = COMMAND_GROUPS.get(command)
    if names is None or (command == "plot" and getattr(args, "kind", None) != "horizons"):
        return False
    cold = cold_groups(names)
    if not cold:
        return False
    print(NOTICE, file=sys.stderr, flush=True)
    start = time.perf_counter()
    warm_up(cold)
    print(
        f"compiled in {time.perf_counter() - start:.0f} s; later runs load the kernels from "
        "numba's cache",
        file=sys.stderr,
        flush=True,
    )
    return True


# -------------------------------------------------------------------------- command
def _warmup(args: argparse.Namespace) -> int:
    groups = [_group(n) for n in args.group] if args.group else list(GROUPS)
    cold = cold_groups(g.name for g in groups)
    if not cold and not args.force:
        print(
            f"the numba kernels are already compiled ({', '.join(g.name for g in groups)}); "
            "--force runs the workloads anyway"
        )
        return 0
    todo = groups if args.force else cold
    print(f"compiling {len(todo)} kernel group(s); the first time takes a minute or two")
    start = time.perf_counter()
    warm_up(todo, stream=sys.stdout)
    print(f"done in {time.perf_counter() - start:.1f} s; later runs load them from the cache")
    return 0


def add_warmup_command(subparsers: argparse._SubParsersAction) -> None:
    """Register ``vformation warmup``."""
    parser = subparsers.add_parser(
        "warmup",
        help="compile the numba kernels now (the first command otherwise does it)",
        description="Compile every numba kernel of the suite into numba's cache, one group "
        "at a time with its time: "
        + "; ".join(f"{g.name}: {g.what}" for g in GROUPS)
        + ". Takes a minute or two on two cores after an install or an upgrade; then "
        "every command starts at once. Already compiled groups are skipped.",
        epilog="examples:\n"
        "  vformation warmup\n"
        "  vformation warmup --group model --group planners\n"
        "  NUMBA_CACHE_DIR=/tmp/nb vformation warmup   # numba's cache elsewhere",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--group",
        action="append",
        choices=[g.name for g in GROUPS],
        help="compile only this group (repeat it for several; default: all)",
    )
    parser.add_argument(
        "--force", action="store_true", help="run the workloads even when already compiled"
    )
    parser.set_defaults(handler=_warmup)
