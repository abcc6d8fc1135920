"""run_smc on synthetic games: seeding, resume after SIGKILL, Ctrl-C, SPRT mode, Ray."""

import dataclasses
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from vformation.smc import (
    SPRT,
    RunOptions,
    RunRecord,
    Store,
    StoreError,
    game_seed_sequence,
    run_smc,
    sprt_decide,
    summarize,
)
from vformation.smc.progress import Progress

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ synthetic games
def bernoulli_game(config, game_index, master_seed):
    """Won with probability config["p"]; duration and horizon drawn from the same stream."""
    start = time.perf_counter()
    rng = np.random.default_rng(game_seed_sequence(master_seed, game_index))
    won = bool(rng.random() < config["p"])
    duration = float(rng.integers(1, 20))
    horizon = float(rng.uniform(1.0, 5.0))
    if config.get("slow_from", 0) <= game_index:
        time.sleep(config.get("sleep", 0.0))
    return RunRecord(
        game_index=game_index,
        master_seed=master_seed,
        won=won,
        duration=duration if won else None,
        mean_horizon=horizon,
        steps=int(duration) if won else 40,
        collisions=int(rng.integers(0, 2)),
        final_J=float(rng.uniform(0.0, 1e-3) if won else rng.uniform(1e-3, 1.0)),
        wall_time=time.perf_counter() - start,
        extra={"draw": float(rng.random())},
    )


CALLS = []


def counting_game(config, game_index, master_seed):
    CALLS.append(game_index)
    return bernoulli_game(config, game_index, master_seed)


def failing_game(config, game_index, master_seed):
    if game_index == config["fail_at"]:
        raise ArithmeticError("synthetic failure")
    return bernoulli_game(config, game_index, master_seed)


def without_timing(summary):
    out = summary.to_dict()
    del out["mean_wall_time"]
    return out


def reference_records(config, n, master_seed):
    return [bernoulli_game(config, i, master_seed) for i in range(n)]


# -------------------------------------------------------------------------- seeding
def test_game_seed_sequence_depends_only_on_seed_and_index():
    def draw(seed, index):
        return np.random.default_rng(game_seed_sequence(seed, index)).random(3).tolist()

    assert draw(5, 3) == draw(5, 3)
    assert len({tuple(draw(s, i)) for s in range(3) for i in range(3)}) == 9
    with pytest.raises(ValueError, match="game_index"):
        game_seed_sequence(1, -1)
    with pytest.raises(ValueError, match="master_seed"):
        game_seed_sequence(1.5, 0)


# -------------------------------------------------------------------------- summary
def test_summarize_counts_and_means_over_wins():
    records = reference_records({"p": 0.6}, 50, master_seed=2)
    s = summarize(records, delta=0.05, alpha=0.1, label="coin")
    won = [r for r in records if r.won]
    assert (s.label, s.runs, s.wins) == ("coin", 50, len(won))
    assert s.success_rate == len(won) / 50
    assert s.mean_duration == pytest.approx(np.mean([r.duration for r in won]))
    assert s.mean_horizon == pytest.approx(np.mean([r.mean_horizon for r in won]))
    assert s.collisions == sum(r.collisions for r in records)
    assert s.hoeffding_half_width == pytest.approx(np.sqrt(np.log(2 / 0.05) / 100))
    lo, hi = s.clopper_pearson
    assert lo < s.success_rate < hi
    assert s.to_dict()["clopper_pearson"] == [lo, hi]

    lost = summarize([dataclasses.replace(r, won=False, duration=None) for r in records])
    assert (lost.wins, lost.mean_duration, lost.mean_horizon) == (0, None, None)
    assert lost.clopper_pearson[0] == 0.0
    with pytest.raises(ValueError, match="at least one"):
        summarize([])


# ---------------------------------------------------------------- run_smc, locally
def test_same_seed_same_summary_with_one_and_two_workers(tmp_path, capsys):
    config = {"p": 0.7}
    one = run_smc(
        bernoulli_game, config, 24, 9, tmp_path / "a.sqlite", options=RunOptions(progress=False)
    )
    two = run_smc(
        bernoulli_game,
        config,
        24,
        9,
        tmp_path / "b.sqlite",
        options=RunOptions(workers=2, progress=False),
    )
    assert without_timing(one) == without_timing(two)
    assert one.runs == 24 and one.label == one.config_id[:12]
    assert summarize(reference_records(config, 24, 9)).wins == one.wins
    with Store(tmp_path / "a.sqlite") as a, Store(tmp_path / "b.sqlite") as b:
        assert a.runs(one.config_id) == b.runs(two.config_id) == reference_records(config, 24, 9)
    assert capsys.readouterr().err == ""  # progress=False draws nothing


def test_resume_skips_stored_games(tmp_path):
    config = {"p": 0.5}
    db = tmp_path / "s.sqlite"
    CALLS.clear()
    run_smc(counting_game, config, 10, 3, db, label="half", options=RunOptions(progress=False))
    full = run_smc(counting_game, config, 25, 3, db, options=RunOptions(progress=False))
    assert CALLS == list(range(25))  # the first ten were not played again
    assert full.label == "half"  # the stored label is kept
    fresh = run_smc(
        bernoulli_game, config, 25, 3, tmp_path / "f.sqlite", options=RunOptions(progress=False)
    )
    assert without_timing(full) | {"label": ""} == without_timing(fresh) | {"label": ""}
    # A smaller sample of the same store summarises its prefix; nothing is played.
    CALLS.clear()
    assert run_smc(counting_game, config, 5, 3, db, options=RunOptions(progress=False)).runs == 5
    assert CALLS == []
    with pytest.raises(StoreError, match="master_seed 3"):
        run_smc(counting_game, config, 30, 4, db, options=RunOptions(progress=False))


def test_progress_bar_on_stderr(tmp_path, capsys):
    run_smc(bernoulli_game, {"p": 0.5}, 5, 1, tmp_path / "t.sqlite", label="tq")
    err = capsys.readouterr().err
    assert "tq" in err and "5/5" in err and "runs/s" in err
    bar = Progress(4, 1, "own", enabled=True, use_tqdm=False)
    for _ in range(3):
        bar.update()
    bar.close()
    err = capsys.readouterr().err
    assert "own: 4/4" in err and "runs/s" in err and "ETA" in err and err.endswith("\n")


def test_game_error_propagates_and_keeps_earlier_games(tmp_path):
    db = tmp_path / "e.sqlite"
    with pytest.raises(ArithmeticError, match="synthetic") as info:
        run_smc(
            failing_game, {"p": 0.5, "fail_at": 4}, 10, 0, db, options=RunOptions(progress=False)
        )
    assert any("game_index=4" in note for note in info.value.__notes__)
    with Store(db) as store:
        (cid,) = store.configs()
        assert store.done_indices(cid) == {0, 1, 2, 3}


def test_argument_validation(tmp_path):
    db = tmp_path / "v.sqlite"
    with pytest.raises(ValueError, match="n_runs"):
        run_smc(bernoulli_game, {"p": 0.5}, 0, 0, db)
    with pytest.raises(ValueError, match="workers"):
        run_smc(bernoulli_game, {"p": 0.5}, 5, 0, db, options=RunOptions(workers=0))
    with pytest.raises(ValueError, match="executor"):
        run_smc(bernoulli_game, {"p": 0.5}, 5, 0, db, options=RunOptions(executor="dask"))
    with pytest.raises(TypeError, match="picklable"):
        run_smc(lambda c, i, s: None, {"p": 0.5}, 5, 0, db, options=RunOptions(workers=2))
    with pytest.raises(TypeError, match="RunRecord"):
        run_smc(lambda c, i, s: None, {"p": 0.5}, 5, 0, db, options=RunOptions(progress=False))


def test_missing_ray_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match=r"pip install 'vformation\[ray\]'"):
        run_smc(
            bernoulli_game,
            {"p": 0.5},
            5,
            0,
            tmp_path / "r.sqlite",
            options=RunOptions(executor="ray"),
        )


# -------------------------------------------------------------------- sequential
def test_sequential_mode_stops_on_the_in_order_prefix(tmp_path):
    config = {"p": 0.95}
    test = SPRT(theta=0.5, indiff=0.1)
    one = run_smc(
        bernoulli_game,
        config,
        200,
        5,
        tmp_path / "a.sqlite",
        options=RunOptions(sequential=test, progress=False),
    )
    two = run_smc(
        bernoulli_game,
        config,
        200,
        5,
        tmp_path / "b.sqlite",
        options=RunOptions(sequential=test, workers=2, progress=False),
    )
    expected = sprt_decide((r.won for r in reference_records(config, 200, 5)), 0.5, 0.1)
    assert (one.sprt_decision, one.runs) == expected
    assert expected[0] == "accept_h0" and expected[1] < 50
    assert without_timing(one) == without_timing(two)
    assert test.n == 0  # the caller's test is not consumed
    # Resuming a decided sample plays nothing and gives the same answer.
    CALLS.clear()
    again = run_smc(
        counting_game,
        config,
        200,
        5,
        tmp_path / "b.sqlite",
        options=RunOptions(sequential=test, progress=False),
    )
    assert CALLS == [] and without_timing(again) == without_timing(one)


def test_sequential_undecided_uses_all_runs(tmp_path):
    s = run_smc(
        bernoulli_game,
        {"p": 0.5},
        6,
        0,
        tmp_path / "u.sqlite",
        options=RunOptions(sequential=SPRT(theta=0.5, indiff=0.01), progress=False),
    )
    assert s.runs == 6 and s.sprt_decision is None


# ------------------------------------------------------------ interruption, resume
# The child restores Python's Ctrl-C handler: a test run started in the background of a
# non-interactive shell inherits SIGINT as ignored, and Python then keeps it ignored.
_CHILD = textwrap.dedent(
    """
    import signal
    import sys
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from tests.test_smc_runner import bernoulli_game
    from vformation.smc import RunOptions, run_smc
    try:
        run_smc(bernoulli_game, {config!r}, {n}, 21, {db!r},
                options=RunOptions(workers={workers}, progress=False))
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        sys.exit(130)
    print("finished", flush=True)
    """
)


def _start_child(db, config, n, workers):
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    code = _CHILD.format(config=config, n=n, db=str(db), workers=workers)
    return subprocess.Popen(
        [sys.executable, "-c", code],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _wait_for_runs(db, proc, at_least, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        try:  # read-only: a plain connect would create an empty file, which Store refuses
            conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
            (count,) = conn.execute("SELECT COUNT(*) FROM runs").fetchone()
            conn.close()
        except sqlite3.OperationalError:  # not created yet
            count = 0
        if count >= at_least:
            return count
        time.sleep(0.05)
    raise AssertionError(f"fewer than {at_least} runs after {timeout} s")


def _group_alive(pgid):
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_sigkill_midway_then_resume_gives_the_uninterrupted_result(tmp_path):
    config = {"p": 0.6, "sleep": 0.05}
    db = tmp_path / "killed.sqlite"
    proc = _start_child(db, config, 30, workers=2)
    try:
        _wait_for_runs(db, proc, 8)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    # The orphaned workers notice and exit instead of playing on.
    deadline = time.monotonic() + 10
    while _group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _group_alive(proc.pid)
    with Store(db) as store:
        (cid,) = store.configs()
        kept = store.done_indices(cid)
    assert 8 <= len(kept) < 30

    resumed = run_smc(bernoulli_game, config, 30, 21, db, options=RunOptions(progress=False))
    straight = run_smc(
        bernoulli_game, config, 30, 21, tmp_path / "s.sqlite", options=RunOptions(progress=False)
    )
    assert without_timing(resumed) == without_timing(straight)
    with Store(db) as a, Store(tmp_path / "s.sqlite") as b:
        assert a.runs(cid) == b.runs(cid)


def test_ctrl_c_stops_workers_and_keeps_committed_games(tmp_path):
    # Games from index 6 on take 60 s: only stopping the workers lets the child exit fast.
    config = {"p": 0.5, "sleep": 60.0, "slow_from": 6}
    db = tmp_path / "int.sqlite"
    proc = _start_child(db, config, 40, workers=2)
    try:
        _wait_for_runs(db, proc, 6)
        time.sleep(0.3)  # let the workers start the slow games
        os.killpg(proc.pid, signal.SIGINT)  # like Ctrl-C in a terminal: the whole group
        start = time.monotonic()
        out, err = proc.communicate(timeout=30)
        elapsed = time.monotonic() - start
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130 and "interrupted" in out, err
    assert elapsed < 15
    with Store(db) as store:
        (cid,) = store.configs()
        assert store.done_indices(cid) == set(range(6))
        assert store.runs(cid) == reference_records(config | {"sleep": 0.0}, 6, 21)


# ---------------------------------------------------------------------------- Ray
@pytest.fixture
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        ignore_reinit_error=True,
        runtime_env={"env_vars": {"PYTHONPATH": str(REPO)}},
        logging_level="ERROR",
    )
    yield ray
    ray.shutdown()


def test_ray_executor_gives_the_local_table(tmp_path, ray_cluster):
    config = {"p": 0.4}
    local = run_smc(
        bernoulli_game, config, 16, 8, tmp_path / "l.sqlite", options=RunOptions(progress=False)
    )
    remote = run_smc(
        bernoulli_game,
        config,
        16,
        8,
        tmp_path / "r.sqlite",
        options=RunOptions(executor="ray", workers=2, progress=False),
    )
    assert without_timing(local) == without_timing(remote)
    with Store(tmp_path / "r.sqlite") as store:
        assert store.runs(remote.config_id) == reference_records(config, 16, 8)


def test_ctrl_c_during_a_submission_is_delivered_after_it():
    # A KeyboardInterrupt inside ProcessPoolExecutor.submit would leave the pool's
    # shutdown lock held and hang the abort path: SIGINT waits for the submission.
    from vformation.smc.signals import interrupts_deferred

    reached = False
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # see _CHILD
    try:
        with pytest.raises(KeyboardInterrupt):
            with interrupts_deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
                reached = True  # not interrupted inside
        assert reached
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_run_with_a_read_only_source_plays_only_what_it_lacks(tmp_path):
    config = {"p": 0.5}
    committed = tmp_path / "committed.sqlite"
    run_smc(bernoulli_game, config, 6, 0, committed, options=RunOptions(progress=False))
    CALLS.clear()
    with Store(tmp_path / "user.sqlite", sources=[committed]) as store:
        extended = run_smc(counting_game, config, 9, 0, store, options=RunOptions(progress=False))
    assert CALLS == [6, 7, 8]  # the source's six games are not played again
    with Store(tmp_path / "user2.sqlite", sources=[committed]) as store:
        other_seed = run_smc(counting_game, config, 4, 1, store, options=RunOptions(progress=False))
    assert CALLS == [6, 7, 8, 0, 1, 2, 3]  # another seed: a sample of its own, no mixing
    straight = run_smc(
        bernoulli_game, config, 9, 0, tmp_path / "s.sqlite", options=RunOptions(progress=False)
    )
    assert without_timing(extended) == without_timing(straight)
    fresh = run_smc(
        bernoulli_game, config, 4, 1, tmp_path / "f.sqlite", options=RunOptions(progress=False)
    )
    assert without_timing(other_seed) == without_timing(fresh)
