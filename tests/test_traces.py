"""Per-step traces: the signals, their byte form, the store's schema 2 and its migration."""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from vformation.experiments import Experiment, play_experiment
from vformation.replay import differences, fill_traces, main
from vformation.smc import Store, StoreError
from vformation.smc.schema import SCHEMA_VERSION
from vformation_env.match import play_match
from vformation_env.trace import (
    TRACE_SIGNALS,
    GameTrace,
    flock_heading,
    min_pair_distance,
    wrap_degrees,
)

REPO = Path(__file__).resolve().parents[1]
COMMITTED = REPO / "results" / "vformation.sqlite"

# the zero controller against two steps of small random displacements: a few ms a game
COIN = Experiment(
    "rdg", {"M": 0.1, "attack_steps": 2, "recovery_steps": 2}, controller="zero", label="coin"
)


def _trace(n: int = 3, **signals) -> GameTrace:
    base = {name: np.zeros(n) for name in TRACE_SIGNALS}
    base["t"] = np.arange(n)
    base.update(signals)
    return GameTrace.from_mapping(base)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _as_v1(path: Path) -> None:
    """Turn a fresh store into one of schema version 1 (no traces table)."""
    with sqlite3.connect(path) as conn:
        conn.execute("DROP TABLE traces")
        conn.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    conn.close()


def _coin_store(path: Path, n: int, *, with_traces: bool) -> str:
    config = COIN.to_config()
    with Store(path) as store:
        cid = store.register_config(config, label="coin")
        for i in range(n):
            record = play_experiment(config, i, 0)
            store.add_run(cid, record if with_traces else dataclasses.replace(record, trace=None))
    return cid


def _trace_rows(path: Path) -> int:
    conn = sqlite3.connect(path)
    try:
        return conn.execute("SELECT COUNT(*) FROM traces").fetchone()[0]
    finally:
        conn.close()


# ------------------------------------------------------------------ the signals
def test_min_pair_distance_of_a_known_triangle_ignores_removed_birds():
    pos = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [0.1, 0.1]])
    alive = np.array([True, True, True, False])
    batch = np.stack([pos, pos + 10.0])  # (2, B, 2): translation keeps the distance
    out = min_pair_distance(batch, np.stack([alive, alive]))
    assert out.shape == (2,) and np.allclose(out, 3.0)
    assert min_pair_distance(pos, np.ones(4, bool)) == pytest.approx(np.hypot(0.1, 0.1))
    assert np.isnan(min_pair_distance(pos, np.array([True, False, False, False])))
    with pytest.raises(ValueError, match="pos must have shape"):
        min_pair_distance(pos, alive[:3])


def test_heading_and_its_wrap_at_180_degrees():
    back = np.array([[[-1.0, 1e-9]], [[-1.0, -1e-9]], [[-1.0, 0.0]], [[-1.0, -0.0]]])
    heading = flock_heading(back, np.ones((4, 1), bool))
    assert heading[0] == pytest.approx(180.0) and heading[1] == pytest.approx(-180.0)
    assert heading[2] == 180.0 and heading[3] == 180.0  # the interval is (-180, 180]
    # the mean of the alive birds' velocities: (1, 0) and (0, 1) -> 45 degrees
    vel = np.array([[1.0, 0.0], [0.0, 1.0], [-5.0, -5.0]])
    assert flock_heading(vel, np.array([True, True, False])) == pytest.approx(45.0)
    assert wrap_degrees(179.0 - (-179.0)) == pytest.approx(-2.0)
    assert wrap_degrees(-180.0) == 180.0 and wrap_degrees(540.0) == 180.0
    assert wrap_degrees(-190.0) == pytest.approx(170.0)


def test_from_states_disp_and_dheading_of_known_steps():
    pos = np.array([[[0.0, 0.0], [2.0, 0.0]]] * 2)
    vel = np.array([[[-1.0, 0.1], [-1.0, 0.1]], [[-1.0, -0.1], [-1.0, -0.1]]])
    disp = np.array([[[0.0, 0.0], [0.0, 0.0]], [[3.0, 4.0], [0.0, -1.0]]])
    trace = GameTrace.from_states(
        pos, vel, np.ones((2, 2), bool), np.zeros((2, 4)), disp, [0, 1], [np.nan, 3.0]
    )
    assert trace.disp.tolist() == [0.0, 6.0]
    assert trace.mindist.tolist() == [2.0, 2.0]
    # from about +174.3 to about -174.3: 11.4 degrees, not -348.6
    expected = 2 * np.degrees(np.arctan2(0.1, 1.0))
    assert trace.dheading[0] == 0.0 and trace.dheading[1] == pytest.approx(expected, abs=1e-4)
    assert np.isnan(trace.horizon[0]) and trace.horizon[1] == 3.0
    assert trace.collisions.tolist() == [0.0, 1.0] and trace.t.tolist() == [0.0, 1.0]


def test_bytes_round_trip_keeps_nan_and_the_float64_fitness():
    j = np.array([0.1 + 1e-17, 2e-4, 1.0 / 3.0])
    trace = _trace(3, J=j, horizon=np.array([np.nan, 2.0, np.nan]), mindist=[0.1, 0.2, 0.3])
    back = GameTrace.from_bytes(trace.to_bytes())
    assert back == trace and len(back) == 3
    assert back.J.tolist() == j.tolist()  # float64: the J < phi decisions are exact
    assert np.isnan(back.horizon[[0, 2]]).all()
    assert back.mindist[1] == np.float32(0.2)  # stored as float32, held rounded
    assert back != _trace(3, J=j)
    with pytest.raises(ValueError, match="not a game trace"):
        GameTrace.from_bytes(b"XXXX" + trace.to_bytes()[4:])
    with pytest.raises(ValueError, match="damaged"):
        GameTrace.from_bytes(trace.to_bytes()[:-3])
    with pytest.raises(ValueError, match="one length"):
        _trace(3, J=np.zeros(4))
    with pytest.raises(ValueError, match="must hold integers"):
        _trace(2, collisions=[0.0, 0.5])


@pytest.mark.parametrize(
    ("game", "params"),
    [
        ("rbg", {"removed": (3,), "m": 6}),
        ("rdg", {"M": 0.5, "attack_steps": 3, "recovery_steps": 3}),
    ],
)
def test_a_played_games_trace_has_steps_plus_one_rows_and_its_J(game, params):
    exp = Experiment(game, params, controller="zero")
    spec, controller, attacker = exp.build()
    applied = []
    record = play_match(
        spec, controller, attacker, seed=3,
        on_step=lambda outcome, c, a: applied.append(outcome.displacement.copy()),
    )  # fmt: skip
    trace = record.trace
    assert trace is not None and len(trace) == record.steps + 1 == len(record.J)
    assert trace.J.tolist() == record.J and trace.t.tolist() == list(range(record.steps + 1))
    assert trace.disp[0] == 0.0 and trace.collisions[0] == 0.0 and np.isnan(trace.horizon[0])
    moved = [float(np.linalg.norm(d, axis=1).sum()) for d in applied]
    assert np.allclose(trace.disp[1:], moved, rtol=1e-6)
    assert (trace.disp[1:] > 0).any() == (game == "rdg")
    assert trace.collisions.sum() == record.collisions
    assert trace.dheading[0] == 0.0 and (trace.mindist > 0).all()
    assert record.to_dict()["trace"]["J"] == record.J  # JSON form


def test_a_replayed_record_equals_a_stored_one_without_trace():
    record = play_experiment(COIN.to_config(), 1, 0)
    assert record.trace is not None and len(record.trace) == record.steps + 1
    bare = dataclasses.replace(record, trace=None)
    assert bare == record and hash(bare) == hash(record)
    assert differences(bare, record) == []
    other = dataclasses.replace(record, trace=_trace(record.steps + 1))
    assert other == record and differences(record, other)[0].startswith("trace: signal(s) J")
    with pytest.raises(ValueError, match="steps \\+ 1"):
        dataclasses.replace(record, trace=_trace(record.steps + 3))


# ------------------------------------------------------------------ the store
def test_new_store_keeps_traces_with_their_runs(tmp_path):
    path = tmp_path / "s.sqlite"
    cid = _coin_store(path, 3, with_traces=True)
    with Store(path, read_only=True) as store:
        assert store.meta["schema_version"] == str(SCHEMA_VERSION) == "2"
        traces = store.traces(cid)
        assert sorted(traces) == [0, 1, 2]
        assert traces[2] == play_experiment(COIN.to_config(), 2, 0).trace
        assert store.trace(cid, 1) == traces[1] and store.trace(cid, 7) is None


def test_migration_of_the_committed_store_keeps_every_row(tmp_path):
    if not COMMITTED.exists():
        pytest.skip("no committed store in this checkout")
    copy = tmp_path / "committed.sqlite"
    shutil.copyfile(COMMITTED, copy)
    with sqlite3.connect(copy) as conn:  # the committed store as it was before traces
        if conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] != "1":
            conn.execute("DROP TABLE traces")
            conn.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
            conn.execute("DELETE FROM meta WHERE key IN ('migrated_from', 'migrated_at')")
    conn.close()

    def dump(path: Path) -> dict[str, list[tuple]]:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            return {
                table: conn.execute(f"SELECT * FROM {table} ORDER BY 1, 2").fetchall()
                for table in ("runs", "configs")
            }
        finally:
            conn.close()

    before = dump(copy)
    assert len(before["runs"]) > 1000
    with Store(copy) as store:
        assert store.has_traces
        meta = store.meta
    assert meta["schema_version"] == "2" and meta["migrated_from"] == "1"
    assert meta["migrated_at"] and meta["created_at"]
    assert dump(copy) == before  # every column of every row, and every config
    assert _trace_rows(copy) == 0
    with Store(copy) as store:  # opened again: nothing more to migrate
        assert store.meta == meta


def test_a_migrated_store_accepts_new_runs_with_traces(tmp_path):
    path = tmp_path / "v1.sqlite"
    cid = _coin_store(path, 2, with_traces=False)
    _as_v1(path)
    with Store(path) as store:
        assert store.has_traces and store.traces(cid) == {}
        assert store.missing_traces(cid) == [0, 1]
        record = play_experiment(COIN.to_config(), 2, 0)
        assert store.add_run(cid, record)
        assert store.trace(cid, 2) == record.trace and store.missing_traces(cid) == [0, 1]
        assert len(store.runs(cid)) == 3


def test_a_read_only_v1_store_is_read_as_it_is(tmp_path):
    path = tmp_path / "v1.sqlite"
    cid = _coin_store(path, 2, with_traces=False)
    _as_v1(path)
    digest = _digest(path)
    with Store(path, read_only=True) as store:
        assert not store.has_traces and store.meta["schema_version"] == "1"
        assert len(store.runs(cid)) == 2 and store.traces(cid) == {}
        assert store.trace(cid, 0) is None
    # as a source of a new store: its games read, without traces; the user's have theirs
    with Store(tmp_path / "user.sqlite", sources=[path]) as user:
        user.register_config(COIN.to_config(), "coin")
        user.add_run(cid, play_experiment(COIN.to_config(), 5, 0))
        assert [r.game_index for r in user.runs(cid)] == [0, 1, 5]
        assert sorted(user.traces(cid)) == [5] and user.trace(cid, 0) is None
    assert _digest(path) == digest


def test_a_newer_schema_version_is_refused_unchanged(tmp_path):
    path = tmp_path / "s.sqlite"
    Store(path).close()
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE meta SET value = '3' WHERE key = 'schema_version'")
    conn.close()
    digest = _digest(path)
    with pytest.raises(StoreError, match="schema_version '3'.*reads versions 1, 2"):
        Store(path)
    assert _digest(path) == digest


def test_resume_stores_no_duplicate_trace_rows(tmp_path, monkeypatch):
    path = tmp_path / "s.sqlite"
    config = COIN.to_config()
    records = [play_experiment(config, i, 0) for i in range(2)]
    with Store(path) as store:
        cid = store.register_config(config, "coin")
        assert store.add_run(cid, records[0])
        assert not store.add_run(cid, records[0])  # a resumed run re-adding the game
        # a crash between the run row and the trace row rolls both back
        monkeypatch.setattr(GameTrace, "to_bytes", lambda self: 1 / 0)
        with pytest.raises(ZeroDivisionError):
            store.add_run(cid, records[1])
        monkeypatch.undo()
        assert store.done_indices(cid) == {0}
        assert store.add_run(cid, records[1])
        # a game stored without a trace gets it when added again
        bare = play_experiment(config, 2, 0)
        assert store.add_run(cid, dataclasses.replace(bare, trace=None))
        assert not store.add_run(cid, bare) and store.trace(cid, 2) == bare.trace
        assert not store.add_trace(cid, 2, bare.trace)
        with pytest.raises(StoreError, match="different trace"):
            store.add_trace(cid, 2, _trace(bare.steps + 1))
    assert _trace_rows(path) == 3


# ------------------------------------------------------------------ filling old games
def test_fill_traces_fills_old_games_once_and_lists_changed_ones(tmp_path, capsys):
    path = tmp_path / "old.sqlite"
    cid = _coin_store(path, 4, with_traces=False)
    _as_v1(path)
    with sqlite3.connect(path) as conn:  # a game whose stored record no longer replays
        conn.execute("UPDATE runs SET final_J = final_J + 1 WHERE game_index = 3")
    conn.close()
    assert main(["--fill-traces", "--db", str(path), "--games", "2"]) == 0
    out = capsys.readouterr()
    assert "coin: 2 traces filled, 2 still without one, 0 differ" in out.out
    assert "2/2 replayed" in out.err
    assert main(["--fill-traces", "--db", str(path)]) == 1  # resumes: games 2 and 3
    out = capsys.readouterr().out
    assert "coin: 1 traces filled, 1 still without one, 1 differ" in out
    assert "game 3: final_J" in out
    with Store(path) as store:
        assert sorted(store.traces(cid)) == [0, 1, 2]
        assert store.traces(cid)[1] == play_experiment(COIN.to_config(), 1, 0).trace
        result = fill_traces(store, cid)
    assert result.filled == 0 and result.missing == 1 and len(result.differing) == 1
    assert _trace_rows(path) == 3


def test_fill_traces_needs_an_existing_db(tmp_path):
    with pytest.raises(SystemExit):
        main(["--fill-traces"])
    with pytest.raises(SystemExit):
        main(["--fill-traces", "--db", str(tmp_path / "missing.sqlite")])
    assert not (tmp_path / "missing.sqlite").exists()


def test_fill_traces_of_the_configurations_of_a_label(tmp_path, capsys):
    path = tmp_path / "old.sqlite"
    coin = _coin_store(path, 2, with_traces=False)
    other = dataclasses.replace(COIN, params={**dict(COIN.params), "M": 0.2}, label="other")
    with Store(path) as store:
        oid = store.register_config(other.to_config(), label="other")
        record = play_experiment(other.to_config(), 0, 0)
        store.add_run(oid, dataclasses.replace(record, trace=None))
    _as_v1(path)
    assert main(["--fill-traces", "--db", str(path), "--label", "other"]) == 0
    assert "other: 1 traces filled" in capsys.readouterr().out
    with Store(path) as store:
        assert sorted(store.traces(oid)) == [0] and store.traces(coin) == {}
    with pytest.raises(SystemExit):
        main(["--fill-traces", "--db", str(path), "--label", "nothing"])
    assert "--label: no configuration" in capsys.readouterr().err
