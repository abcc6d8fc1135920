"""Every command of the README's "The command line" block runs, shrunk to a few games.

The block is read from ``README.md`` when the test runs, so a command added to or changed
in the README is tested as it stands. Each command is run in-process through
:func:`vformation.cli.main` in a temporary working directory (relative ``--out``,
``--save`` and ``sb3:`` paths land there, and a later command finds what an earlier one
wrote), after rewriting what only sets its size:

* ``--runs`` to 1 (``--eps`` is replaced by it; an SPRT gets it as its cap), and
  ``reproduce`` without ``--row`` to the table's first row;
* ``--timesteps`` to 16, with a PPO rollout of 16 steps and one evaluation episode;
* a displacement game to one attack and one recovery step;
* ``--workers`` to 1 and ``--db`` to a temporary store: an empty one, or for ``plot``
  a copy of the committed ``results/vformation.sqlite`` (never the file itself).

Everything else — the subcommand, the game, the players, ``--json``, ``--sprt`` — is
what the README says.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
from pathlib import Path

import pytest

from vformation.cli import build_parser, main
from vformation.experiments import TABLES

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
COMMITTED_STORE = REPO / "results" / "vformation.sqlite"

_DISPLACEMENT_GAMES = {"rdg", "ampc", "random_displacement", "ampc_attack"}
_TINY_PPO = {"n_steps": 16, "batch_size": 16, "n_epochs": 1}


def readme_commands(text: str) -> list[str]:
    """The ``vformation ...`` lines of the first code block after "## The command line".

    Comments (``# ...``) are dropped and lines ending in a backslash are joined.
    """
    section = re.search(r"^## The command line\s*$(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert section, "README.md has no '## The command line' section"
    block = re.search(r"^```[^\n]*\n(.*?)^```", section.group(1), re.M | re.S)
    assert block, "the '## The command line' section has no ``` block"
    joined = re.sub(r"\\\n", " ", block.group(1))
    commands = [shlex.join(shlex.split(line, comments=True)) for line in joined.splitlines()]
    commands = [c for c in commands if c]
    assert commands and all(c.startswith("vformation ") for c in commands), commands
    return commands


def _leaf_parser(argv: list[str]):
    """The parser of the (sub-)subcommand ``argv`` names, e.g. ``plot success``."""
    parser = build_parser()
    for word in argv:
        subparsers = parser._subparsers  # noqa: SLF001 - argparse keeps no public handle
        if subparsers is None:
            break
        choices = subparsers._group_actions[0].choices  # noqa: SLF001
        if word not in choices:
            break
        parser = choices[word]
    return parser


def _value_index(argv: list[str], flag: str) -> int | None:
    return argv.index(flag) + 1 if flag in argv else None


def _set(argv: list[str], flag: str, value: str) -> None:
    """Give ``flag`` the value ``value``, replacing the one in ``argv`` if any."""
    i = _value_index(argv, flag)
    if i is None:
        argv.extend([flag, value])
    else:
        argv[i] = value


def _drop(argv: list[str], flag: str) -> None:
    i = _value_index(argv, flag)
    if i is not None:
        del argv[i - 1 : i + 1]


def shrink(argv: list[str], tmp_path: Path) -> list[str]:
    """``argv`` with its sizes made small and its store in ``tmp_path`` (module docstring)."""
    argv = list(argv)
    accepts = _leaf_parser(argv)._option_string_actions  # noqa: SLF001
    if "--runs" in accepts:
        _drop(argv, "--eps")
        _set(argv, "--runs", "1")
    if argv[0] == "reproduce" and "--row" not in argv and len(argv) > 1 and argv[1] in TABLES:
        _set(argv, "--row", TABLES[argv[1]].rows[0].label)
    if "--timesteps" in accepts:
        _set(argv, "--timesteps", "16")
        _set(argv, "--n-envs", "1")
        _set(argv, "--eval-episodes", "1")
        if "--algo" not in argv or argv[_value_index(argv, "--algo")] == "ppo":
            _set(argv, "--hyperparams", json.dumps(_TINY_PPO))
    i = _value_index(argv, "--game")
    if i is not None and argv[i] in _DISPLACEMENT_GAMES and "--attack-steps" in accepts:
        _set(argv, "--attack-steps", "1")
        _set(argv, "--recovery-steps", "1")
    if "--workers" in accepts:
        _set(argv, "--workers", "1")
    if "--no-progress" in accepts:
        argv.append("--no-progress")
    if "--db" in accepts:
        if argv[0] == "plot":
            store = tmp_path / "committed.sqlite"
            if not store.exists():
                shutil.copyfile(COMMITTED_STORE, store)
        else:
            store = tmp_path / "store.sqlite"
        _set(argv, "--db", str(store))
    return argv


def test_every_readme_command_parses_as_written():
    """Each line, at the README's own sizes, is a command with flags the parser knows."""
    commands = readme_commands(README.read_text(encoding="utf-8"))
    assert len(commands) >= 5
    for command in commands:
        try:
            build_parser().parse_args(shlex.split(command)[1:])
        except SystemExit as exc:
            pytest.fail(f"README command does not parse (exit {exc.code}): {command}")


def test_readme_parser_joins_continuations_and_drops_comments():
    text = (
        "intro\n## The command line\n\n```\n"
        "vformation play --seed 0   # a comment\n"
        "vformation smc --game rbg \\\n    --runs 5\n"
        "```\n\n## Next\n```\nvformation not-this-one\n```\n"
    )
    assert readme_commands(text) == [
        "vformation play --seed 0",
        "vformation smc --game rbg --runs 5",
    ]


def test_shrink_sets_small_sizes_and_a_temporary_store(tmp_path):
    argv = shrink(["smc", "--game", "rdg", "--M", "0.75", "--runs", "200"], tmp_path)
    assert argv[argv.index("--runs") + 1] == "1"
    assert argv[argv.index("--attack-steps") + 1] == "1"
    assert argv[argv.index("--db") + 1] == str(tmp_path / "store.sqlite")
    assert "--db" not in shrink(["play", "--game", "rbg"], tmp_path)  # play stores nothing
    train = shrink(["train", "controller", "--timesteps", "200000", "--out", "runs/ppo"], tmp_path)
    assert train[train.index("--timesteps") + 1] == "16" and "--hyperparams" in train
    table = shrink(["reproduce", "table2", "--runs", "30", "--json"], tmp_path)
    assert table[table.index("--row") + 1] == "birds 2, 3"


def test_every_readme_command_runs(tmp_path, monkeypatch, capsys):
    """Each README command, shrunk, exits 0 without a traceback, in the README's order."""
    pytest.importorskip("PIL", reason="the README renders a GIF")
    pytest.importorskip("stable_baselines3", reason="the README trains a controller")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    for command in readme_commands(README.read_text(encoding="utf-8")):
        argv = shrink(shlex.split(command)[1:], tmp_path)
        status = main(argv)
        out, err = capsys.readouterr()
        assert "Traceback" not in err, f"{command}\n{err}"
        assert status == 0, f"{command}\n  ran as: {shlex.join(argv)}\n  exit {status}: {err}"
    assert list(work.iterdir()), "the README's commands wrote nothing"
