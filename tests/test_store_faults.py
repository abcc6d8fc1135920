"""The SMC store under faults: concurrent creation, a full disk, locks, read-only files and
folders, tampered or foreign files, dead workers, SIGTERM, and the committed store."""

import contextlib
import hashlib
import json
import multiprocessing
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

import vformation.smc.store as store_module
from tests.test_smc_runner import bernoulli_game, reference_records
from vformation.smc import (
    RunOptions,
    RunRecord,
    Store,
    StoreError,
    WorkersLost,
    committed_store_path,
    run_smc,
    user_store_path,
)
from vformation.smc import executors as executors_module
from vformation.smc.schema import SCHEMA_VERSION

REPO = Path(__file__).resolve().parents[1]


def main(argv):
    """``vformation.cli.main``, imported here: the pool workers that import this module
    for its games need not load the CLI and the model."""
    from vformation.cli import main as cli_main

    return cli_main(argv)


# the zero controller against 2 steps of random displacements of at most 0.1 (as test_cli)
COIN = ["--game", "rdg", "--M", "0.1", "--attack-steps", "2", "--recovery-steps", "2",
        "--controller", "zero"]  # fmt: skip


def record(index, seed=3, **changes):
    fields = dict(
        game_index=index, master_seed=seed, won=True, duration=4.0, mean_horizon=2.0,
        steps=4, collisions=0, final_J=1e-4, wall_time=0.1, extra={},
    )  # fmt: skip
    fields.update(changes)
    return RunRecord(**fields)


def fingerprint(path):
    """The file's sha256, size and mtime, and which of its -wal/-shm/-journal files exist."""
    path = Path(path)
    data = path.read_bytes()
    beside = sorted(p.name for p in path.parent.glob(path.name + "-*"))
    return hashlib.sha256(data).hexdigest(), len(data), path.stat().st_mtime_ns, beside


def small_store(path, n=4, seed=3):
    config = {"p": 0.5}
    with Store(path) as store:
        cid = store.register_config(config, "coin")
        for i in range(n):
            store.add_run(cid, record(i, seed))
    return cid


def one_line_error(err):
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


# ------------------------------------------------------------- item 7: creation race
def _open_at_barrier(barrier, folder, trials, results):
    for k in range(trials):
        barrier.wait()
        try:
            with Store(os.path.join(folder, f"s{k}.sqlite")) as store:
                store.register_config({"k": k}, "x")
            results.put("ok")
        except Exception as exc:  # noqa: BLE001 - reported to the test
            results.put(f"{type(exc).__name__}: {exc}")


def test_concurrent_creation_of_one_store_never_fails(tmp_path):
    context = multiprocessing.get_context("spawn")
    procs, trials = 4, 15
    barrier, results = context.Barrier(procs), context.Queue()
    workers = [
        context.Process(target=_open_at_barrier, args=(barrier, str(tmp_path), trials, results))
        for _ in range(procs)
    ]
    for w in workers:
        w.start()
    outcomes = [results.get(timeout=120) for _ in range(procs * trials)]
    for w in workers:
        w.join(timeout=30)
    failures = [o for o in outcomes if o != "ok"]
    assert not failures, failures[:3]
    for k in range(trials):
        with Store(tmp_path / f"s{k}.sqlite") as store:
            assert len(store.configs()) == 1 and store.meta["schema_version"] == str(SCHEMA_VERSION)
    assert not list(tmp_path.glob(".*creating*"))  # no temporary file left behind


# ------------------------------------------------------- item 10: refuse, change nothing
def test_foreign_sqlite_database_is_refused_unchanged(tmp_path):
    path = tmp_path / "other.sqlite"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE results (x INTEGER)")
    conn.execute("INSERT INTO results VALUES (1)")
    conn.commit()
    conn.close()
    before = fingerprint(path)
    time.sleep(0.01)
    with pytest.raises(StoreError, match="not a vformation SMC store"):
        Store(path)
    assert fingerprint(path) == before  # journal mode, bytes, mtime: untouched
    assert path.read_bytes()[18:20] == b"\x01\x01"  # still a rollback journal, not WAL


@pytest.mark.parametrize("content", [b"", None], ids=["0-byte file", "SQLite without tables"])
def test_empty_file_is_refused_not_converted(tmp_path, content):
    path = tmp_path / "empty.sqlite"
    if content is None:
        sqlite3.connect(path).execute("VACUUM").connection.close()
    else:
        path.write_bytes(content)
    before = fingerprint(path)
    with pytest.raises(StoreError, match="(empty file|without tables).*delete"):
        Store(path)
    assert fingerprint(path) == before


# ------------------------------------------------------------ item 8: tampered schema
@pytest.mark.parametrize(
    ("sql", "message"),
    [
        ("DROP TABLE runs", "table 'runs' is missing"),
        ("ALTER TABLE runs RENAME COLUMN won TO victory", "'runs' lacks the column.*won"),
        ("ALTER TABLE configs DROP COLUMN label", "'configs' lacks the column.*label"),
    ],
)
def test_tampered_schema_is_refused_with_one_message(tmp_path, capsys, sql, message):
    path = tmp_path / "s.sqlite"
    small_store(path)
    conn = sqlite3.connect(path)
    conn.execute(sql)
    conn.commit()
    conn.close()
    before = fingerprint(path)
    with pytest.raises(StoreError, match=f"changed outside vformation.*{message}"):
        Store(path)
    assert fingerprint(path) == before
    status = main(["plot", "success", "--db", str(path), "--out", str(tmp_path / "p.png")])
    line = one_line_error(capsys.readouterr().err)
    assert status == 2 and str(path) in line and "changed outside vformation" in line


# ----------------------------------------------------------------- item 8: full disk
def test_full_disk_is_a_store_error_and_keeps_the_stored_games(tmp_path):
    path = tmp_path / "full.sqlite"
    with Store(path) as store:
        cid = store.register_config({"p": 1}, "x")
        store.add_run(cid, record(0))
        (pages,) = store.conn.execute("PRAGMA page_count").fetchone()
        store.conn.execute(f"PRAGMA max_page_count = {pages + 2}")  # a disk with 2 pages left
        with pytest.raises(StoreError) as info:
            for i in range(1, 50):
                store.add_run(cid, record(i, extra={"pad": "x" * 3000}))
        assert "disk is full" in str(info.value) and str(path) in str(info.value)
        assert "kept" in str(info.value)
        kept = store.done_indices(cid)
    assert 0 in kept
    with Store(path) as store:
        assert store.done_indices(cid) == kept  # nothing lost, nothing half-written


def test_full_disk_through_the_cli_is_one_line(tmp_path, capsys, monkeypatch):
    import vformation.smc.runner as runner

    real = runner.open_store

    def nearly_full(*args, **kwargs):
        store = real(*args, **kwargs)
        (pages,) = store.conn.execute("PRAGMA page_count").fetchone()
        store.conn.execute(f"PRAGMA max_page_count = {pages}")
        return store

    monkeypatch.setattr(runner, "open_store", nearly_full)
    db = tmp_path / "s.sqlite"
    # 60 games overflow the runs table's first page, which the limit leaves no room for
    argv = ["smc", *COIN, "--runs", "60", "--workers", "1", "--no-progress", "--db", str(db)]
    status = main(argv)
    line = one_line_error(capsys.readouterr().err)
    assert status == 2 and "disk is full" in line and str(db) in line


# ----------------------------------------------------------- item 8: lock held too long
LOCKER = """
import sqlite3, sys, time
conn = sqlite3.connect(sys.argv[1], isolation_level=None)
conn.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
time.sleep(60)
"""


@contextlib.contextmanager
def locked_by_another_process(path):
    proc = subprocess.Popen([sys.executable, "-c", LOCKER, str(path)], stdout=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        assert proc.stdout.readline().strip() == "locked"
        yield
    finally:
        proc.kill()
        proc.wait()


def test_lock_held_by_another_process_is_a_store_error(tmp_path, capsys, monkeypatch):
    path = tmp_path / "s.sqlite"
    cid = small_store(path)
    with locked_by_another_process(path):
        with Store(path, timeout=0.2) as store:
            assert store.done_indices(cid) == {0, 1, 2, 3}  # reading still works
            start = time.monotonic()
            with pytest.raises(StoreError, match=r"another process held its lock for more "
                               r"than 0.2 s.*wait for the other"):  # fmt: skip
                store.add_run(cid, record(4))
            assert time.monotonic() - start < 5
        monkeypatch.setattr(store_module, "DEFAULT_TIMEOUT", 0.2)
        status = main(["smc", *COIN, "--runs", "2", "--workers", "1", "--no-progress",
                       "--db", str(path)])  # fmt: skip
        line = one_line_error(capsys.readouterr().err)
        assert status == 2 and "held its lock" in line and str(path) in line
    with Store(path) as store:
        assert store.done_indices(cid) == {0, 1, 2, 3}


# ----------------------------------------------------- items 8, 9: read-only stores
@contextlib.contextmanager
def read_only_folder(folder):
    """Make ``folder`` read-only for this process, whatever its privileges.

    Permission bits do not stop root, so as root the folder is bind-mounted read-only on
    itself (a read-only file system stops everyone); otherwise chmod does it.
    """
    folder = Path(folder)
    if os.geteuid() != 0:
        modes = {p: p.stat().st_mode for p in [folder, *folder.iterdir()]}
        for p in modes:
            p.chmod(0o555 if p.is_dir() else 0o444)
        try:
            yield
        finally:
            for p, mode in modes.items():
                p.chmod(mode)
        return
    mounted = subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot make a read-only folder as root here: {mounted.stderr!r}")
    try:
        ro = subprocess.run(["mount", "-o", "remount,bind,ro", str(folder)], capture_output=True)
        if ro.returncode != 0:
            pytest.skip(f"cannot remount read-only: {ro.stderr!r}")
        yield
    finally:
        subprocess.run(["umount", str(folder)], check=True)


CALLS = []


def counted_game(config, game_index, master_seed):
    CALLS.append(game_index)
    return bernoulli_game(config, game_index, master_seed)


def test_complete_store_in_a_read_only_folder_is_read_by_smc_and_plot(tmp_path, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    path = folder / "s.sqlite"
    config = {"p": 0.7}
    full = run_smc(bernoulli_game, config, 6, 5, path, options=RunOptions(progress=False))
    before = fingerprint(path)
    CALLS.clear()
    with read_only_folder(folder):
        again = run_smc(counted_game, config, 6, 5, path, options=RunOptions(progress=False))
        assert CALLS == [] and again.wins == full.wins and again.runs == 6
        with Store(path) as store:
            assert not store.writable and len(store.runs(full.config_id)) == 6
        out = tmp_path / "p.png"
        status = main(["plot", "success", "--db", str(path), "--out", str(out), "--json"])
        assert status == 0, capsys.readouterr().err
        assert json.loads(capsys.readouterr().out)["rows"][0]["runs"] == 6
        # more games than are stored: refused before any game is played
        with pytest.raises(StoreError, match=r"read-only.*make it writable, or pass another"):
            run_smc(counted_game, config, 9, 5, path, options=RunOptions(progress=False))
        assert CALLS == []
    assert fingerprint(path) == before


# ------------------------------------------------------------------ item 11: dead workers
def dying_game(config, game_index, master_seed):
    """Kills its own worker process in game ``die_at``: once (a marker file), or always."""
    if game_index == config["die_at"]:
        marker = config["marker"]
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            first = True
        except FileExistsError:
            first = False
        if first or config.get("always"):
            os.kill(os.getpid(), signal.SIGKILL)
    return bernoulli_game({"p": config["p"]}, game_index, master_seed)


def test_a_killed_worker_is_replaced_and_its_games_replayed(tmp_path):
    config = {"p": 0.5, "die_at": 5, "marker": str(tmp_path / "died")}
    path = tmp_path / "s.sqlite"
    summary = run_smc(
        dying_game, config, 14, 2, path, options=RunOptions(workers=2, progress=False)
    )
    assert (tmp_path / "died").exists()  # the worker did die
    with Store(path) as store:
        stored = store.runs(summary.config_id)
        (count,) = store.conn.execute("SELECT COUNT(*) FROM runs").fetchone()
    assert count == 14 and [r.game_index for r in stored] == list(range(14))
    assert stored == reference_records({"p": 0.5}, 14, 2)


def test_workers_dying_again_and_again_stop_with_the_resume_message(tmp_path, monkeypatch):
    monkeypatch.setattr(executors_module, "MAX_POOL_RESTARTS", 1)
    config = {"p": 0.5, "die_at": 3, "always": True, "marker": str(tmp_path / "died")}
    path = tmp_path / "s.sqlite"
    with pytest.raises(WorkersLost, match=r"died 2 times in a row.*run the same command"):
        run_smc(dying_game, config, 8, 2, path, options=RunOptions(workers=2, progress=False))
    with Store(path) as store:
        (cid,) = store.configs()
        kept = store.runs(cid)
    assert 3 not in {r.game_index for r in kept}
    reference = {r.game_index: r for r in reference_records({"p": 0.5}, 8, 2)}
    assert kept and all(r == reference[r.game_index] for r in kept)


# ---------------------------------------------------------------------- item 12: SIGTERM
def _count_runs(db):
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
        finally:
            conn.close()
    except sqlite3.OperationalError:
        return 0


def test_sigterm_stops_like_ctrl_c_and_the_run_resumes(tmp_path, capsys):
    db = tmp_path / "s.sqlite"
    argv = ["smc", *COIN, "--no-progress", "--db", str(db)]
    env = {**os.environ, "HOME": str(tmp_path), "XDG_DATA_HOME": str(tmp_path / "data")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "vformation", *argv, "--workers", "2", "--runs", "100000"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 300  # a first run compiles the kernels first
        while _count_runs(db) < 1:
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)  # to the command only, as `kill PID` does
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 143, err
    assert "terminated by SIGTERM; the finished games are kept in" in err
    assert "run the same command to resume" in err
    assert "leaked semaphore" not in err and "Traceback" not in err
    with contextlib.suppress(ProcessLookupError):  # the workers are gone with it
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            os.killpg(proc.pid, 0)
            time.sleep(0.1)
        raise AssertionError("worker processes outlived the command")
    kept = _count_runs(db)
    assert kept >= 1
    n = kept + 3
    status = main([*argv, "--workers", "1", "--runs", str(n), "--json"])
    resumed = json.loads(capsys.readouterr().out)
    assert status == 0 and resumed["new_games"] == 3 and resumed["runs"] == n
    status = main([*argv[:-1], str(tmp_path / "fresh.sqlite"), "--workers", "1",
                   "--runs", str(n), "--json"])  # fmt: skip
    fresh = json.loads(capsys.readouterr().out)
    assert (resumed["wins"], resumed["mean_duration"]) == (fresh["wins"], fresh["mean_duration"])


# --------------------------------------------------- item 2: the committed store stays
@pytest.fixture
def user_home(tmp_path, monkeypatch):
    """HOME and XDG_DATA_HOME in tmp_path; the user store is then under it."""
    monkeypatch.delenv("VFORMATION_DB", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    return tmp_path / "data" / "vformation" / "vformation.sqlite"


def test_user_store_path_follows_the_environment(tmp_path, monkeypatch, user_home):
    assert user_store_path() == user_home
    monkeypatch.delenv("XDG_DATA_HOME")
    assert user_store_path() == tmp_path / "home" / ".local/share/vformation/vformation.sqlite"
    monkeypatch.setenv("VFORMATION_DB", str(tmp_path / "mine.sqlite"))
    assert user_store_path() == tmp_path / "mine.sqlite"


@pytest.fixture
def committed():
    path = committed_store_path()
    if path is None:
        pytest.skip("not run from a checkout: no results/vformation.sqlite")
    assert path == REPO / "results" / "vformation.sqlite"
    return path


def test_smc_without_db_writes_the_user_store_not_the_committed_one(capsys, user_home, committed):
    before = fingerprint(committed)
    status = main(["smc", *COIN, "--runs", "3", "--workers", "1", "--no-progress"])
    out = capsys.readouterr().out
    assert status == 0 and f"db {user_home} (new games)" in out and str(committed) in out
    assert fingerprint(committed) == before
    with Store(user_home) as store:
        assert sum(len(store.runs(c)) for c in store.configs()) == 3


def test_reproduce_shows_the_committed_games_without_playing(
    capsys, monkeypatch, user_home, committed
):
    import vformation.experiments.game as experiments

    def no_game(*args):
        raise AssertionError("reproduce played a game the committed store holds")

    monkeypatch.setattr(experiments, "play_experiment", no_game)
    before = fingerprint(committed)
    start = time.monotonic()
    status = main(["reproduce", "table1", "--runs", "2000", "--workers", "1", "--no-progress",
                   "--json"])  # fmt: skip
    elapsed = time.monotonic() - start
    out = json.loads(capsys.readouterr().out)
    assert status == 0 and elapsed < 60
    assert out["db"] == str(user_home) and out["db_sources"] == [str(committed)]
    # Table 1 as committed (README, docs/reproduction.md)
    assert [(r["label"], r["runs"], r["wins"]) for r in out["rows"]] == [
        ("bird 4", 2000, 1999), ("bird 3", 2000, 1957), ("bird 2", 2000, 2000),
    ]  # fmt: skip
    assert fingerprint(committed) == before
    status = main(["plot", "success", "--table", "table1", "--out",
                   str(user_home.parent / "t1.png"), "--json"])  # fmt: skip
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert status == 0 and [r["runs"] for r in rows] == [2000, 2000, 2000]
    assert fingerprint(committed) == before


def test_committed_store_is_opened_truly_read_only(tmp_path, committed):
    copy = tmp_path / "committed.sqlite"
    copy.write_bytes(committed.read_bytes())
    os.utime(copy, ns=(0, 10**18))
    before = fingerprint(copy)
    user = tmp_path / "user.sqlite"
    with Store(user, sources=[copy]) as store:
        (cid,) = [c for c, label in store.configs().items() if label == "bird 4"]
        assert len(store.runs(cid)) == 2000 and store.master_seed(cid) == 0
        new = store.register_config(store.config(cid)[0], "bird 4")
        assert new == cid and store.done_indices(cid) == set(range(2000))
        with pytest.raises(StoreError, match="read-only"):
            store.sources[0].add_run(cid, record(2000, seed=0))
    assert fingerprint(copy) == before  # no -wal, no -shm, same bytes and mtime
