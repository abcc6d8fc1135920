"""Issue 13 for the command line: help with examples everywhere, flags named in errors,
the SPRT at every threshold, and one rule for writing over an existing file."""

from __future__ import annotations

import argparse
import json
import re
import shlex
from pathlib import Path

import pytest

import vformation_env.match
from vformation.cli import build_parser, main

# the zero controller against 2 steps of random displacements of at most 0.1: cheap games
COIN = ["--game", "rdg", "--M", "0.1", "--attack-steps", "2", "--recovery-steps", "2",
        "--controller", "zero"]  # fmt: skip


def run(capsys, *argv):
    """``main(argv)``; returns (status, stdout, stderr)."""
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def all_parsers() -> list[argparse.ArgumentParser]:
    """The ``vformation`` parser and every (sub-)subcommand parser under it."""
    found, todo = [], [build_parser()]
    while todo:
        parser = todo.pop()
        found.append(parser)
        if parser._subparsers is not None:  # noqa: SLF001 - argparse has no public walk
            for action in parser._subparsers._group_actions:  # noqa: SLF001
                todo.extend(action.choices.values())
    return found


def help_examples(parser: argparse.ArgumentParser) -> list[str]:
    """The ``vformation ...`` commands of the examples section of ``parser``'s help."""
    text = parser.format_help()
    match = re.search(r"^examples?:\s*$(.*)", text, re.M | re.S | re.I)
    if match is None:
        return []
    joined = re.sub(r"\\\n\s*", " ", match.group(1))
    lines = [line.strip() for line in joined.splitlines()]
    return [line for line in lines if line.startswith("vformation ")]


# ---------------------------------------------------------------------- help texts
def test_the_walk_reaches_every_leaf_command():
    progs = {p.prog for p in all_parsers()}
    expected = {"vformation", "vformation play", "vformation smc", "vformation plot success",
                "vformation plot durations", "vformation plot horizons",
                "vformation train controller", "vformation train attacker",
                "vformation train selfplay"}  # fmt: skip
    assert expected <= progs


@pytest.mark.parametrize("parser", all_parsers(), ids=lambda p: p.prog)
def test_every_command_help_has_an_example_of_itself(parser):
    examples = help_examples(parser)
    assert examples, f"'{parser.prog} --help' has no examples section with a vformation line"
    assert any(e == parser.prog or e.startswith(parser.prog + " ") for e in examples), (
        f"no example of '{parser.prog}' itself in its help: {examples}"
    )


@pytest.mark.parametrize("parser", all_parsers(), ids=lambda p: p.prog)
def test_every_help_example_parses(parser):
    for example in help_examples(parser):
        try:
            build_parser().parse_args(shlex.split(example, comments=True)[1:])
        except SystemExit as exc:
            pytest.fail(f"example in '{parser.prog} --help' does not parse ({exc.code}): {example}")


@pytest.mark.parametrize("command", [["smc"], ["play"], ["render"], ["plot", "horizons"]])
def test_sb3_paths_carry_a_trust_warning(command):
    text = " ".join(next(p for p in all_parsers() if p.prog.split()[1:] == command)
                    .format_help().split())  # fmt: skip
    assert "load only models you trust" in text


def test_rl_docs_warn_about_loading_models():
    docs = (Path(__file__).resolve().parents[1] / "docs" / "rl.md").read_text(encoding="utf-8")
    assert "only models you trust" in docs and "unpickles" in docs


# ------------------------------------------------------------------------------ SPRT
@pytest.mark.parametrize("theta", ["0.01", "0.5", "0.95", "0.96", "0.99", "0.999"])
def test_smc_sprt_runs_at_every_threshold_with_the_default_indifference(capsys, tmp_path, theta):
    status, out, err = run(capsys, "smc", "--game", "rbg", "--remove", "4", "--m", "2",
                           "--controller", "zero", "--sprt", theta, "--runs", "80",
                           "--workers", "1", "--no-progress", "--json",
                           "--db", tmp_path / "s.sqlite")  # fmt: skip
    assert status == 0 and "Traceback" not in err, err
    sprt = json.loads(out)["sprt"]
    assert 0 < sprt["p1"] < float(theta) < sprt["p0"] < 1 and sprt["indiff"] == 0.05
    assert sprt["decision"] == "accept_h1"  # the zero controller never closes the gap


def test_smc_sprt_095_prints_the_clamped_region(capsys, tmp_path):
    status, out, err = run(capsys, "smc", "--game", "rbg", "--remove", "4", "--m", "2",
                           "--controller", "zero", "--sprt", "0.95", "--runs", "20",
                           "--workers", "1", "--no-progress",
                           "--db", tmp_path / "s.sqlite")  # fmt: skip
    assert status == 0, err
    assert "indifference region [0.9, 0.975]" in out and "P < 0.95" in out


# ------------------------------------------------------------------- flags in errors
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--remove", "9"], "--remove: bird 9 is not in the flock (birds are numbered 1..7)"),
        (["--remove", "0"], "--remove: bird 0 is not in the flock (birds are numbered 1..7)"),
        (["--remove", "2,9"], "--remove: bird 9 is not in the flock"),
        (["--n-birds", "5", "--remove", "6"], "birds are numbered 1..5"),
        (["--flock", "n_birds=4", "--remove", "5"], "birds are numbered 1..4"),
        (["--remove", "3", "--remove", "3"], "--remove: bird 3 is named more than once"),
        (["--remove", "1,2,3,4,5,6"], "--remove: "),  # at most 5 of 7: the model's message
        (["--R", "6"], "--R: "),
        (["--game", "rdg", "--R", "9"], "--R: R must be an integer in [1, 7], got 9"),
        (["--game", "rdg", "--M", "-1"], "--M: M must be a finite number in [0.0, inf]"),
        (["--game", "ampc", "--M", "nan"], "argument --M: must be a finite number, got 'nan'"),
        (["--phi", "inf"], "argument --phi: must be a finite number, got 'inf'"),
        (["--flock", "rho=nan"], "--flock rho: "),
        (["--n-birds", "1"], "--n-birds: n_birds must be an integer in [2, inf], got 1"),
        (["--phi", "0"], "--phi: phi must be a finite number in (0.0, inf]"),
        (["--flock", "rho=-1"], "--flock rho: rho must be a finite number"),
        (["--controller", "magic"], "--controller: controller must be one of"),
        (["--attacker", "magic"], "--attacker: attacker must be one of"),
    ],
)
@pytest.mark.parametrize("command", ["play", "smc", "render"])
def test_bad_game_flags_name_the_flag_and_the_range(capsys, tmp_path, command, argv, message):
    if "--controller" not in argv:
        argv = [*argv, "--controller", "zero"]
    extra = {"play": [], "smc": ["--runs", "1", "--db", tmp_path / "s.sqlite"],
             "render": ["--save", tmp_path / "g.gif"]}[command]  # fmt: skip
    status, out, err = run(capsys, command, *argv, *extra)
    assert status == 2 and out == "" and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"vformation {command}: error: ") and message in last, last
    assert "np.int64" not in last


@pytest.mark.parametrize("fps", ["0", "-4", "nan", "101"])
@pytest.mark.parametrize("command", ["play", "render"])
def test_bad_fps_is_refused_before_playing(capsys, tmp_path, no_games, command, fps):
    status, out, err = run(capsys, command, *COIN, "--save", tmp_path / "g.gif", "--fps", fps)
    assert status == 2 and out == "" and "Traceback" not in err
    assert "argument --fps: must be a" in err.strip().splitlines()[-1]
    assert not (tmp_path / "g.gif").exists()


# ------------------------------------------------------------------- overwriting
@pytest.fixture
def no_games(monkeypatch):
    """Fail the test if a game is played (the refusal must come first)."""

    def refuse(*args, **kwargs):
        raise AssertionError("a game was played before the existing file was refused")

    monkeypatch.setattr(vformation_env.match, "play_match", refuse)


def _existing(tmp_path: Path, name: str) -> Path:
    path = tmp_path / name
    path.write_bytes(b"keep me")
    return path


def _assert_refused(status: int, err: str, flag: str, path: Path) -> None:
    assert status == 2 and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert f"{flag} {path} already exists" in last and "--overwrite" in last, last
    assert path.read_bytes() == b"keep me"


@pytest.mark.parametrize("command", ["play", "render"])
def test_save_refuses_an_existing_file_before_playing(capsys, tmp_path, no_games, command):
    path = _existing(tmp_path, "game.gif")
    status, _, err = run(capsys, command, *COIN, "--save", path)
    _assert_refused(status, err, "--save", path)


@pytest.mark.parametrize("command", ["play", "render"])
def test_save_with_overwrite_replaces_the_file(capsys, tmp_path, command):
    pytest.importorskip("PIL")
    path = _existing(tmp_path, "game.gif")
    status, _, err = run(capsys, command, *COIN, "--save", path, "--overwrite", "--json")
    assert status == 0, err
    assert path.read_bytes()[:6] in (b"GIF87a", b"GIF89a")


def test_render_out_folder_and_save_are_checked_together(capsys, tmp_path, no_games):
    path = _existing(tmp_path, "game.gif")
    status, _, err = run(capsys, "render", *COIN, "--out", tmp_path / "frames", "--save", path)
    _assert_refused(status, err, "--save", path)
    assert not (tmp_path / "frames").exists()


@pytest.fixture
def coin_store(capsys, tmp_path) -> Path:
    db = tmp_path / "coin.sqlite"
    status, _, err = run(capsys, "smc", *COIN, "--runs", "3", "--workers", "1", "--no-progress",
                         "--db", db)  # fmt: skip
    assert status == 0, err
    return db


@pytest.mark.parametrize("kind", ["success", "durations"])
def test_plot_out_refuses_an_existing_file(capsys, tmp_path, coin_store, kind):
    pytest.importorskip("matplotlib")
    path = _existing(tmp_path, f"{kind}.png")
    status, _, err = run(capsys, "plot", kind, "--db", coin_store, "--out", path)
    _assert_refused(status, err, "--out", path)
    status, _, err = run(capsys, "plot", kind, "--db", coin_store, "--out", path, "--overwrite")
    assert status == 0, err
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_plot_horizons_out_refuses_before_playing(capsys, tmp_path, no_games):
    path = _existing(tmp_path, "h.png")
    status, _, err = run(
        capsys, "plot", "horizons", "--game", "rbg", "--remove", "4", "--out", path
    )
    _assert_refused(status, err, "--out", path)


def test_selfplay_out_refuses_a_saved_run_before_training(capsys, tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    import train.selfplay

    def refuse(*args, **kwargs):
        raise AssertionError("self-play started before the saved run was refused")

    monkeypatch.setattr(train.selfplay, "selfplay", refuse)
    out = tmp_path / "sp"
    out.mkdir()
    (out / "selfplay.json").write_text("{}")
    status, _, err = run(capsys, "train", "selfplay", "--out", out)
    assert status == 2 and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert f"--out {str(out)!r} already holds a self-play run" in last and "--overwrite" in last
    with pytest.raises(AssertionError, match="self-play started"):  # --overwrite goes on
        main(["train", "selfplay", "--out", str(out), "--overwrite"])
