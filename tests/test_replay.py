"""The replay tool: stored games played again compare equal, and a changed record is caught."""

from __future__ import annotations

import dataclasses
import sqlite3

from vformation.experiments import Experiment, play_experiment
from vformation.replay import differences, main, replay_row
from vformation.smc import Store, config_id

# the zero controller against two steps of small random displacements: a few ms a game
COIN = Experiment(
    "rdg", {"M": 0.1, "attack_steps": 2, "recovery_steps": 2}, controller="zero", label="coin"
)


def _store_with_games(path, n: int) -> dict:
    config = COIN.to_config()
    with Store(path) as store:
        cid = store.register_config(config, label="coin")
        for i in range(n):
            store.add_run(cid, play_experiment(config, i, 0))
    return config


def test_replayed_games_equal_their_records(tmp_path):
    config = _store_with_games(tmp_path / "s.sqlite", 4)
    with Store(tmp_path / "s.sqlite", read_only=True) as store:
        result = replay_row(store, config, "coin", games=3)
    assert result.replayed == 3
    assert result.differing == ()


def test_a_changed_record_is_reported_with_its_field(tmp_path):
    path = tmp_path / "s.sqlite"
    config = _store_with_games(path, 3)
    with sqlite3.connect(path) as conn:
        conn.execute(
            "UPDATE runs SET steps = steps + 1 WHERE config_id = ? AND game_index = 1",
            (config_id(config),),
        )
    with Store(path, read_only=True) as store:
        result = replay_row(store, config, "coin", games=3)
    assert [index for index, _ in result.differing] == [1]
    assert result.differing[0][1][0].startswith("steps: ")


def test_differences_ignore_the_wall_time_only():
    record = play_experiment(COIN.to_config(), 0, 0)
    slower = dataclasses.replace(record, wall_time=record.wall_time + 5.0)
    assert differences(record, slower) == []
    other = dataclasses.replace(record, final_J=record.final_J * 2 + 1.0)
    assert [d.split(":")[0] for d in differences(record, other)] == ["final_J"]


def test_command_line_names_a_store_without_the_rows_games(tmp_path, capsys):
    _store_with_games(tmp_path / "s.sqlite", 1)
    # the coin store holds none of Table 3's rows: each row reports it and the exit is 1
    code = main(["--table", "table3", "--row", "RDG M=0.50", "--db", str(tmp_path / "s.sqlite")])
    out = capsys.readouterr().out
    assert code == 1
    assert "no stored games of 'RDG M=0.50'" in out
