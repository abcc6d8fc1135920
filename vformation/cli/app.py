"""The ``vformation`` parser, its plugins, and :func:`main`: errors become exit statuses."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

from vformation.smc import Terminated, WorkersLost, sigterm_as_interrupt
from vformation.warmup import add_warmup_command, ensure_compiled

from .common import PROG
from .distill import add_distill_command
from .play import add_play_command
from .plot import add_plot_command
from .render import add_render_command
from .reproduce import add_reproduce_command
from .smc import add_smc_command

__all__ = ["COMMANDS", "COMMAND_ENTRY_POINTS", "build_parser", "main", "plugin_commands"]

#: The subcommands, each registered by one function ``add_NAME_command(subparsers)``.
COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_play_command,
    add_smc_command,
    add_reproduce_command,
    add_render_command,
    add_plot_command,
    add_warmup_command,
    add_distill_command,
]

#: The entry-point group through which other packages add subcommands: each entry
#: point names an ``add_NAME_command(subparsers)`` function (``vformation train`` is
#: ``train = "train.cli:add_train_command"`` in ``pyproject.toml``), so this package
#: never imports the packages that extend it.
COMMAND_ENTRY_POINTS = "vformation.commands"


def plugin_commands() -> list[Callable[[argparse._SubParsersAction], None]]:
    """The ``add_NAME_command`` functions of the :data:`COMMAND_ENTRY_POINTS` group.

    Sorted by entry-point name; a plugin that fails to import is left out (with a
    warning), so ``vformation --help`` and the other commands keep working.
    """
    from importlib.metadata import entry_points

    found = []
    for ep in sorted(entry_points(group=COMMAND_ENTRY_POINTS), key=lambda e: e.name):
        try:
            found.append(ep.load())
        except ImportError as exc:
            print(f"{PROG}: warning: command {ep.name!r} unavailable: {exc}", file=sys.stderr)
    return found


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("vformation")
    except Exception:  # noqa: BLE001 - not installed: running from a checkout
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    """The ``vformation`` parser: the subcommands of :data:`COMMANDS` and the plugins."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="V-formation games of 'Attacking the V': play games, run statistical "
        "model checking, reproduce the paper's tables.",
        epilog="examples:\n"
        "  vformation play --game rbg --remove 4\n"
        "  vformation smc --game rdg --M 0.75 --runs 200\n"
        "  vformation reproduce table1 --runs 30 --json\n"
        "  vformation render --game rbg --remove 2 --save game.gif\n"
        "  vformation plot success --table table1 --out table1.png\n"
        "  vformation train controller --env vformation/RemoveBirds-v0 --timesteps 200000 "
        "--out runs/ppo\n"
        "run 'vformation COMMAND --help' for the options of a command",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in [*COMMANDS, *plugin_commands()]:
        add(subparsers)
    return parser


def _error(command: str | None, message: str) -> None:
    where = PROG if command is None else f"{PROG} {command}"
    print(f"{where}: error: {' '.join(str(message).split())}", file=sys.stderr)


def _interrupt_cause(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C (or SIGTERM, :class:`Terminated`) behind ``exc``, if any.

    A signal that arrives while numba's compiled code runs is raised when the kernel
    returns, and CPython then reports "returned a result with an exception set": a
    ``SystemError`` whose cause is the ``KeyboardInterrupt``."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return cause
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return None


def _interrupted(command: str, args: argparse.Namespace, exc: KeyboardInterrupt) -> int:
    """Report an interrupted command; returns its exit status (130, or 128 + the
    signal for SIGTERM)."""
    db = getattr(args, "db", None)
    kept = f"; the finished games are kept in {db}: run the same command to resume" if db else ""
    if isinstance(exc, Terminated):
        _error(command, f"terminated by SIGTERM{kept}")
        return 128 + exc.signum
    _error(command, f"interrupted{kept}")
    return 130


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``vformation`` command line; returns the exit status.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default: ``sys.argv[1:]``).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error (status 2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    command = args.command
    try:
        with sigterm_as_interrupt():  # `kill PID` stops a run as Ctrl-C does
            ensure_compiled(command, args)  # a first run: say so, compile, show progress
            return int(args.handler(args))
    except BrokenPipeError:  # e.g. `vformation ... --json | head`: the reader left
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return 1
    except KeyboardInterrupt as exc:
        return _interrupted(command, args, exc)
    except Exception as exc:
        interrupt = _interrupt_cause(exc)
        if interrupt is not None:  # Ctrl-C or SIGTERM that arrived inside a compiled kernel
            return _interrupted(command, args, interrupt)
        if args.debug:
            raise
        from gymnasium.error import DependencyNotInstalled

        if isinstance(exc, DependencyNotInstalled | ImportError | WorkersLost):
            _error(command, str(exc))
            return 1
        if isinstance(exc, ValueError | OSError):
            _error(command, str(exc))
            return 2
        raise
