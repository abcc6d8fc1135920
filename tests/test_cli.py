"""The ``vformation`` command, run in-process through ``main([...])`` on cheap players."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

import vformation.experiments.game as experiments
from vformation.cli import COMMANDS, build_parser, main
from vformation.smc import Store

REPO = Path(__file__).resolve().parents[1]

# the zero controller against 2 steps of random displacements of at most 0.1: ~60% won
COIN = ["--game", "rdg", "--M", "0.1", "--attack-steps", "2", "--recovery-steps", "2",
        "--controller", "zero"]  # fmt: skip
ROW_KEYS = {
    "label", "runs", "wins", "success_rate", "ci_low", "ci_high", "hoeffding_half_width",
    "mean_duration", "mean_horizon", "paper", "verdict",
}  # fmt: skip


def run(capsys, *argv):
    """``main(argv)``; returns (status, stdout, stderr)."""
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def run_json(capsys, *argv):
    status, out, err = run(capsys, *argv, "--json")
    assert status == 0, err
    return json.loads(out)


def deterministic(rows):
    """Rows without the timing fields."""
    return [{k: v for k, v in row.items() if k != "mean_wall_time"} for row in rows]


# ---------------------------------------------------------------------------- parser
def test_every_command_has_help_with_examples(capsys):
    assert run(capsys, "--help")[0] == 0
    parser = build_parser()
    names = parser._subparsers._group_actions[0].choices  # noqa: SLF001
    assert {"play", "smc", "reproduce"} <= set(names) and len(COMMANDS) >= 3
    for name in names:
        status, out, _ = run(capsys, name, "--help")
        assert status == 0 and "examples:" in out and f"vformation {name}" in out


def test_python_dash_m(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "vformation", "--version"],
        capture_output=True, text=True, cwd=tmp_path, timeout=60,
    )  # fmt: skip
    assert done.returncode == 0 and done.stdout.startswith("vformation ")


# ------------------------------------------------------------------------------ play
def test_play_json(capsys):
    out = run_json(capsys, "play", "--game", "rbg", "--remove", "2,5", "--m", "3",
                   "--controller", "zero", "--seed", "4")  # fmt: skip
    assert out["experiment"]["params"]["removed"] == [2, 5]
    assert out["won"] is False and out["duration"] is None and out["steps"] == 3
    assert out["extra"]["removed"] == [2, 5]
    traj = out["trajectory"]
    assert [row["t"] for row in traj] == [0, 1, 2, 3]
    assert traj[0]["J"] == out["extra"]["J0"]  # the reconstructed start is the game's
    assert set(traj[1]) == {"t", "J", "vm", "cv", "ub", "horizon", "collisions", "displaced"}
    assert traj[-1]["J"] == out["final_J"]


def test_play_replays_a_game_of_a_sample(capsys, tmp_path):
    db = tmp_path / "r.sqlite"
    run_json(capsys, "smc", *COIN, "--runs", "6", "--seed", "9", "--workers", "1", "--db", db)
    with Store(db) as store:
        (cid,) = store.configs()
        stored = store.runs(cid)[4]
    out = run_json(capsys, "play", *COIN, "--seed", "9", "--index", "4")
    assert (out["won"], out["final_J"], out["extra"]) == (stored.won, stored.final_J, stored.extra)


def test_play_text(capsys):
    status, out, _ = run(capsys, "play", "--game", "rbg", "--remove", "1", "--controller", "zero")
    assert status == 0
    assert "controller won" in out and "removed birds [1]" in out


def test_play_save_gif(capsys, tmp_path):
    pytest.importorskip("PIL")
    path = tmp_path / "game.gif"
    status, out, err = run(capsys, "play", *COIN, "--save", path)
    assert status == 0, err
    assert path.stat().st_size > 0 and "animation written" in out
    status, _, err = run(capsys, "play", *COIN, "--save", tmp_path / "game.txt")
    assert status == 2 and "--save must end in" in err


# ------------------------------------------------------------------------------- smc
def test_smc_json_and_resume(capsys, tmp_path):
    db = tmp_path / "deep" / "smc.sqlite"
    first = run_json(capsys, "smc", *COIN, "--runs", "10", "--workers", "1", "--db", db)
    for key in (
        "runs",
        "wins",
        "success_rate",
        "ci_low",
        "ci_high",
        "hoeffding_half_width",
        "mean_duration",
        "mean_horizon",
        "games_per_second",
        "elapsed",
        "experiment",
    ):
        assert key in first  # fmt: skip
    assert first["runs"] == 10 and first["new_games"] == 10 and 0 < first["wins"] < 10
    assert first["ci_low"] <= first["success_rate"] <= first["ci_high"]
    more = run_json(capsys, "smc", *COIN, "--runs", "16", "--workers", "1", "--db", db)
    assert more["new_games"] == 6
    fresh = run_json(capsys, "smc", *COIN, "--runs", "16", "--workers", "1",
                     "--db", tmp_path / "fresh.sqlite")  # fmt: skip
    same = ("runs", "wins", "success_rate", "clopper_pearson", "mean_duration", "config_id")
    assert {k: more[k] for k in same} == {k: fresh[k] for k in same}


def test_smc_sample_size_from_eps(capsys, tmp_path):
    out = run_json(capsys, "smc", *COIN, "--eps", "0.5", "--delta", "0.5", "--workers", "1",
                   "--db", tmp_path / "e.sqlite", "--no-progress")  # fmt: skip
    assert out["n_runs"] == out["runs"] == 23  # ceil(4 ln(4) / 0.25)
    assert out["delta"] == 0.5


def test_smc_sprt(capsys, tmp_path):
    out = run_json(capsys, "smc", "--game", "rbg", "--remove", "1", "--controller", "zero",
                   "--sprt", "0.5", "--indiff", "0.2", "--runs", "100", "--workers", "1",
                   "--db", tmp_path / "s.sqlite")  # fmt: skip
    assert out["sprt_decision"] == "accept_h0" and out["sprt"]["decision"] == "accept_h0"
    assert out["runs"] < 100 and out["wins"] == out["runs"]


def test_smc_text(capsys, tmp_path):
    status, out, _ = run(capsys, "smc", *COIN, "--runs", "4", "--workers", "1",
                         "--db", tmp_path / "t.sqlite")  # fmt: skip
    assert status == 0
    for word in ("success rate", "Hoeffding", "Clopper-Pearson", "mean duration", "games/s"):
        assert word in out


# ------------------------------------------------------------------------- reproduce
def test_reproduce_json(capsys, tmp_path):
    out = run_json(capsys, "reproduce", "table2", "--runs", "2", "--workers", "1",
                   "--controller", "zero", "--db", tmp_path / "t2.sqlite")  # fmt: skip
    assert out["table"] == "table2" and out["runs"] == 2
    assert [r["label"] for r in out["rows"]] == [
        "birds 2, 3", "birds 2, 4", "birds 2, 5", "birds 2, 6", "birds 3, 4", "birds 3, 5",
    ]  # fmt: skip
    for row in out["rows"]:
        assert ROW_KEYS <= set(row)
        assert set(row["paper"]) >= {"success", "duration", "horizon"}
        assert row["verdict"] in ("agree", "compatible", "differ")
        assert row["runs"] == 2 and row["wins"] == 0
    assert out["rows"][0]["paper"] == {
        "success": 0.008, "success_percent": 0.8, "duration": 25.18, "horizon": 4.30,
    }  # fmt: skip
    # 0 of 2 wins: the paper's 0.8% is inside our interval and 0% within 0.8% +- 3.6%
    assert out["rows"][0]["verdict"] == "agree"


def test_reproduce_text_and_list(capsys, tmp_path):
    status, out, _ = run(capsys, "reproduce", "table1", "--runs", "1", "--workers", "1",
                         "--controller", "zero", "--db", tmp_path / "t.sqlite")  # fmt: skip
    assert status == 0 and "bird 4" in out and "99.9%" in out and "verdict" in out
    status, out, _ = run(capsys, "reproduce", "table3", "--list")
    assert status == 0 and "AMPC M=0.75" in out and "63.4%" in out


def test_reproduce_markdown(capsys, tmp_path):
    status, out, _ = run(capsys, "reproduce", "table1", "--runs", "1", "--workers", "1",
                         "--controller", "zero", "--db", tmp_path / "t.sqlite",
                         "--markdown")  # fmt: skip
    rows = [line for line in out.splitlines() if line.startswith("| bird")]
    assert status == 0 and len(rows) == 3
    # the zero controller loses bird 4 (paper 99.9%): 0 of 1 won, the paper's rate beside
    assert rows[0].split("|")[2:5] == [" 1 ", " 0 ", " 0.0% "] and "99.9%" in rows[0]


TINY_AMPC = ["--h-max", "1", "--controller-opt", "iters_per_var=1",
             "--controller-opt", "beta=0.5"]  # fmt: skip


def test_reproduce_same_table_with_one_and_two_workers(capsys, tmp_path):
    pytest.importorskip("agents.ampc")
    args = ["reproduce", "table1", "--runs", "4", "--seed", "3", "--row", "bird 2", *TINY_AMPC]
    one = run_json(capsys, *args, "--workers", "1", "--db", tmp_path / "one.sqlite")
    two = run_json(capsys, *args, "--workers", "2", "--db", tmp_path / "two.sqlite")
    assert deterministic(one["rows"]) == deterministic(two["rows"])
    assert one["rows"][0]["experiment"]["controller"]["options"]["h_max"] == 1
    with Store(tmp_path / "one.sqlite") as a, Store(tmp_path / "two.sqlite") as b:
        (cid,) = a.configs()
        assert a.runs(cid) == b.runs(cid)


def test_interrupt_inside_a_compiled_kernel_exits_130(capsys, tmp_path, monkeypatch):
    # numba raises a signal that arrived during a kernel as a SystemError caused by it
    real = experiments.play_experiment
    calls = []

    def interrupted_in_a_kernel(config, game_index, master_seed):
        if len(calls) == 3:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as err:
                raise SystemError(
                    "<built-in function> returned a result with an exception set"
                ) from err
        calls.append(game_index)
        return real(config, game_index, master_seed)

    monkeypatch.setattr(experiments, "play_experiment", interrupted_in_a_kernel)
    db = tmp_path / "stopped.sqlite"
    status, _, err = run(capsys, "reproduce", "table1", "--runs", "5", "--workers", "1",
                         "--controller", "zero", "--db", db)  # fmt: skip
    assert status == 130 and "interrupted" in err and "resume" in err
    assert "Traceback" not in err and "SystemError" not in err
    with Store(db) as store:
        assert sum(len(store.runs(cid)) for cid in store.configs()) == 3

    # any other SystemError is still a crash
    def broken(config, game_index, master_seed):
        raise SystemError("a real bug")

    monkeypatch.setattr(experiments, "play_experiment", broken)
    with pytest.raises(SystemError, match="a real bug"):
        run(capsys, "reproduce", "table1", "--runs", "2", "--workers", "1",
            "--controller", "zero", "--db", tmp_path / "other.sqlite")  # fmt: skip


def test_reproduce_resumes_a_stopped_run(capsys, tmp_path, monkeypatch):
    args = ["reproduce", "table1", "--runs", "5", "--seed", "1", "--workers", "1",
            "--controller", "zero"]  # fmt: skip
    fresh = run_json(capsys, *args, "--db", tmp_path / "fresh.sqlite")
    real = experiments.play_experiment
    calls = []

    def stopped_after_seven(config, game_index, master_seed):
        if len(calls) == 7:
            raise KeyboardInterrupt
        calls.append(game_index)
        return real(config, game_index, master_seed)

    db = tmp_path / "stopped.sqlite"
    monkeypatch.setattr(experiments, "play_experiment", stopped_after_seven)
    status, _, err = run(capsys, *args, "--db", db, "--json")
    assert status == 130 and "interrupted" in err and "resume" in err
    with Store(db) as store:
        assert sum(len(store.runs(cid)) for cid in store.configs()) == 7
    monkeypatch.setattr(experiments, "play_experiment", real)
    resumed = run_json(capsys, *args, "--db", db)
    assert deterministic(resumed["rows"]) == deterministic(fresh["rows"])


# ---------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "argv, message",
    [
        (["play", "--game", "chess"], "invalid choice: 'chess'"),
        (
            ["play", "--remove", "9", "--controller", "zero"],
            "--remove: bird 9 is not in the flock (birds are numbered 1..7)",
        ),
        (["play", "--remove", "x"], "must be a bird number"),
        (["smc", "--runs", "0"], "must be an integer >= 1"),
        (["smc", "--runs", "5", "--eps", "0.1"], "not allowed with argument"),
        (
            ["smc", *COIN, "--sprt", "0.5", "--indiff", "1", "--runs", "3"],
            "argument --indiff: must be a number in (0, 1)",
        ),
        (["play", "--controller", "zero", "--preset", "paper"], "does not accept the options"),
        (["play", "--controller", "magic"], "controller must be one of"),
        (["play", "--preset", "fastest", "--remove", "1"], "preset must be one of"),
        (["play", "--game", "rdg", "--remove", "2"], "--remove is for --game rbg"),
        (["play", "--game", "rbg", "--M", "0.5"], "--M is for the displacement games"),
        (["play", "--game", "rbg", "--remove", "2", "--R", "2"], "disagrees"),
        (["play", "--flock", "rho"], "must be KEY=VALUE"),
        (["play", "--flock", "wings=2"], "unknown flock field"),
        (["reproduce", "table9"], "invalid choice: 'table9'"),
        (["reproduce", "table1", "--row", "bird 9"], "no row 'bird 9'"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv, message):
    status, out, err = run(capsys, *argv)
    assert status == 2
    assert "Traceback" not in err and out == ""
    last = err.strip().splitlines()[-1]
    assert last.startswith("vformation") and ": error: " in last and message in last


def test_store_with_another_seed_is_refused(capsys, tmp_path):
    db = tmp_path / "s.sqlite"
    assert run(capsys, "smc", *COIN, "--runs", "2", "--workers", "1", "--db", db)[0] == 0
    status, _, err = run(capsys, "smc", *COIN, "--runs", "2", "--seed", "5", "--workers", "1",
                         "--db", db)  # fmt: skip
    assert status == 2 and "master_seed 0" in err and len(err.strip().splitlines()) == 1
