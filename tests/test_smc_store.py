"""The SQLite store of vformation.smc.store: round trips, duplicates and bad files."""

import hashlib
import json
import math
import sqlite3

import numpy as np
import pytest

from vformation.smc.schema import SCHEMA_VERSION
from vformation.smc.store import RunRecord, Store, StoreError, config_id

CONFIG = {"game": "rbg", "removed": [2, 3], "m": 30, "h_max": 5, "phi": 1e-3}


def record(index, won=True, seed=11, **changes):
    fields = dict(
        game_index=index,
        master_seed=seed,
        won=won,
        duration=7.0 + index if won else None,
        mean_horizon=2.5 if won else 4.0,
        steps=10 + index,
        collisions=index % 2,
        final_J=5e-4 if won else 0.02,
        wall_time=0.25,
        extra={"removed": [2, 3], "trace": [0.1, 0.01]},
    )
    fields.update(changes)
    return RunRecord(**fields)


@pytest.fixture
def path(tmp_path):
    return tmp_path / "smc.sqlite"


def test_round_trip_and_reopen(path):
    records = [record(0), record(1, won=np.False_), record(2, final_J=math.nan, extra={})]
    with Store(path) as store:
        cid = store.register_config(CONFIG, "birds 2, 3")
        assert store.done_indices(cid) == set()
        for rec in reversed(records):
            assert store.add_run(cid, rec) is True
    with Store(path) as store:
        assert store.done_indices(cid) == {0, 1, 2}
        back = store.runs(cid)
        assert back == records  # in game_index order
        assert back[1].duration is None and back[1].won is False
        assert math.isnan(back[2].final_J)
        assert back[0].extra == {"removed": [2, 3], "trace": [0.1, 0.01]}
        assert store.config(cid) == (CONFIG, "birds 2, 3")
        meta = store.meta
        assert meta["schema_version"] == str(SCHEMA_VERSION)
        assert meta["created_at"] and meta["package_version"]


def test_config_id_is_sha256_of_canonical_json_and_key_order_free(path):
    text = json.dumps(CONFIG, sort_keys=True, separators=(",", ":"))
    assert config_id(CONFIG) == hashlib.sha256(text.encode()).hexdigest()
    assert config_id(dict(reversed(list(CONFIG.items())))) == config_id(CONFIG)
    assert config_id({**CONFIG, "m": 40}) != config_id(CONFIG)
    with Store(path) as store:
        assert store.register_config(CONFIG, "a") == config_id(CONFIG)
        assert store.register_config(dict(reversed(list(CONFIG.items()))), "b") == config_id(CONFIG)
        assert store.configs() == {config_id(CONFIG): "b"}  # re-registering renames
    with pytest.raises(ValueError, match="JSON"):
        config_id({"x": object()})
    with pytest.raises(ValueError, match="JSON"):
        config_id({"x": math.nan})


def test_identical_reinsert_is_harmless_and_different_duplicate_refused(path):
    with Store(path) as store:
        cid = store.register_config(CONFIG, "x")
        assert store.add_run(cid, record(0))
        assert store.add_run(cid, record(0)) is False
        assert store.add_run(cid, record(0, wall_time=9.0)) is False  # timing not compared
        with pytest.raises(StoreError, match="different result for game 0"):
            store.add_run(cid, record(0, steps=99))
        with pytest.raises(StoreError, match="master_seed"):
            store.add_run(cid, record(1, seed=12))
        with pytest.raises(StoreError, match="register_config"):
            store.add_run("0" * 64, record(0))
        assert store.runs(cid) == [record(0)]
        assert store.runs(cid)[0].wall_time == 0.25


def test_plain_sql_query_from_the_docstring(path):
    with Store(path) as store:
        cid = store.register_config(CONFIG, "birds 2, 3")
        for i in range(4):
            store.add_run(cid, record(i, won=i != 3))
    conn = sqlite3.connect(path)
    rows = conn.execute(
        "SELECT label, COUNT(*), AVG(won), AVG(CASE WHEN won THEN duration END) "
        "FROM runs JOIN configs USING (config_id) GROUP BY config_id"
    ).fetchall()
    conn.close()
    assert rows == [("birds 2, 3", 4, 0.75, 8.0)]


def test_not_an_sqlite_file_raises_store_error(path):
    path.write_bytes(b"this is not a database, just some text\n" * 200)
    with pytest.raises(StoreError, match="not a usable SQLite database.*another --db"):
        Store(path)
    assert isinstance(StoreError("x"), ValueError)


def test_other_sqlite_database_raises_store_error(path):
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE results (x INTEGER)")
    conn.commit()
    conn.close()
    with pytest.raises(StoreError, match="not a vformation SMC store"):
        Store(path)


def test_wrong_schema_version_raises_store_error(path):
    Store(path).close()
    conn = sqlite3.connect(path)
    conn.execute("UPDATE meta SET value = '999' WHERE key = 'schema_version'")
    conn.commit()
    conn.close()
    with pytest.raises(StoreError, match="schema_version '999'.*another --db"):
        Store(path)


def test_mismatched_config_json_raises_store_error(path):
    with Store(path) as store:
        cid = store.register_config(CONFIG, "x")
    conn = sqlite3.connect(path)
    tampered = json.dumps({"game": "rdg"})
    conn.execute("UPDATE configs SET config_json = ? WHERE config_id = ?", (tampered, cid))
    conn.commit()
    conn.close()
    with Store(path) as store, pytest.raises(StoreError, match="differs from the given"):
        store.register_config(CONFIG, "x")


def test_directory_and_unregistered_config(tmp_path):
    with pytest.raises(StoreError, match="directory"):
        Store(tmp_path)
    with Store(tmp_path / "s.sqlite") as store, pytest.raises(StoreError, match="register"):
        store.config("abc")


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"game_index": -1}, "game_index"),
        ({"steps": 1.5}, "steps"),
        ({"won": 2}, "won"),
        ({"duration": math.nan}, "duration"),
        ({"final_J": "x"}, "final_J"),
        ({"extra": {"a": object()}}, "extra"),
        ({"extra": [1]}, "extra"),
    ],
)
def test_run_record_validates_fields(changes, name):
    with pytest.raises(ValueError, match=name):
        record(0, **changes)


# ------------------------------------------------------------------ read-only sources
def test_sources_add_their_games_of_one_seed_and_are_never_written(tmp_path):
    committed = tmp_path / "committed.sqlite"
    with Store(committed) as store:
        cid = store.register_config(CONFIG, "birds 2, 3")
        for i in range(5):
            store.add_run(cid, record(i, seed=0))
    before = committed.read_bytes(), committed.stat().st_mtime_ns
    with Store(tmp_path / "user.sqlite", sources=[committed]) as store:
        assert store.configs() == {cid: "birds 2, 3"}
        assert store.config(cid) == (CONFIG, "birds 2, 3")
        assert store.master_seed(cid) == 0 and store.master_seed(cid, sources=False) is None
        assert [r.game_index for r in store.runs(cid)] == [0, 1, 2, 3, 4]
        assert store.runs(cid, master_seed=7) == [] and store.done_indices(cid, 7) == set()
        store.register_config(CONFIG, "birds 2, 3")
        assert store.add_run(cid, record(5, seed=0))  # extends the committed sample
        assert store.done_indices(cid) == set(range(6))
        assert store.runs(cid) == [record(i, seed=0) for i in range(6)]
    with Store(tmp_path / "user.sqlite") as own:
        assert own.done_indices(cid) == {5}  # the new game went to the user store only
    with Store(tmp_path / "other.sqlite", sources=[committed]) as store:
        store.register_config(CONFIG, "birds 2, 3")
        store.add_run(cid, record(0, seed=9))  # another sample: the source's are left out
        assert store.runs(cid) == [record(0, seed=9)] and store.done_indices(cid) == {0}
    assert (committed.read_bytes(), committed.stat().st_mtime_ns) == before
    assert sorted(p.name for p in tmp_path.glob("committed.sqlite*")) == ["committed.sqlite"]


def test_read_only_open_never_creates_and_refuses_writes(tmp_path):
    with pytest.raises(StoreError, match="no SMC store at"):
        Store(tmp_path / "missing.sqlite", read_only=True)
    assert not (tmp_path / "missing.sqlite").exists()
    Store(path := tmp_path / "s.sqlite").close()
    with Store(path, read_only=True) as store:
        assert not store.writable
        with pytest.raises(StoreError, match="read-only.*opened read-only"):
            store.register_config(CONFIG, "x")
    with pytest.raises(ValueError, match="timeout"):
        Store(path, timeout=0)
