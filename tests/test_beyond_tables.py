"""Tables 4 and 5 (beyond the paper) and the removal search, through ``main([...])`` on
cheap players (the zero controller), plus the search's candidates and the store keys."""

import json
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

import vformation.experiments.experiment as experiment_module
import vformation.experiments.game as experiments
from tests.test_cli import run, run_json
from vformation.cli import build_parser, experiment_from_args
from vformation.experiments import TABLES, SearchSettings, search_removals, table4, table5
from vformation.experiments.beyond import TABLE4_PLANS, table5_grid
from vformation.experiments.removal_search import (
    canonical,
    default_search_path,
    extensions,
    load_search,
    removal_experiment,
    screen_store_path,
)
from vformation.smc import Store
from vformation_env import games

ZERO = ["--controller", "zero", "--workers", "1", "--no-progress"]
#: A tiny search: the zero controller probes and screens, 2 games each, 2 screened.
TINY_SEARCH = ["--probe-controller", "zero", "--probe-games", "2", "--top", "2",
               "--screen-games", "2"]  # fmt: skip


def smc_experiment(*argv):
    """The experiment ``vformation smc ARGV`` plays."""
    return experiment_from_args(build_parser().parse_args(["smc", *argv]))


def stable(doc):
    """A search file without what depends on the clock or the path."""
    out = json.loads(json.dumps(doc["results"]))
    for by_r in out.values():
        for entry in by_r.values():
            for key in ("elapsed_s", "finished_at"):
                entry.pop(key)
            for fig in entry["probe"] + entry["screen"]:
                fig.pop("mean_wall_time")
    return out


@pytest.fixture
def no_collision(monkeypatch):
    """This version without the collision game."""
    monkeypatch.delitem(games.GAMES, "collision", raising=False)


@pytest.fixture
def with_collision(monkeypatch):
    """The collision game: this version's, or a stand-in with its parameters."""
    if "collision" in games.GAMES:
        return
    real = experiment_module.make_game_spec

    @dataclass(frozen=True)
    class Collision(games.RandomDisplacementGame):
        name: ClassVar[str] = "collision"
        channel: str = "spoof"

    def make(game, flock=None, **params):
        if game == "collision":
            return Collision(flock=flock, **params)
        return real(game, flock, **params)

    monkeypatch.setattr(experiment_module, "make_game_spec", make)


# ---------------------------------------------------------------------- table 4
def test_table4_rows_are_game_attacker_and_budget():
    labels = [plan.label for plan in TABLE4_PLANS]
    assert len(labels) == len(set(labels)) == 3 * 2 * 3 + 2
    assert labels[:3] == ["Energy random M=0.25", "Energy random M=0.50", "Energy random M=1.00"]
    assert labels[-2:] == ["Collision bird random", "Collision bird AMPC"]
    heading = [p for p in TABLE4_PLANS if p.game == "heading"]
    assert {(p.attacker, p.params["M"]) for p in heading} == {
        (a, m) for a in ("random", "ampc") for m in (0.25, 0.5, 1.0)
    }
    for row in table4().rows:  # the controller of Tables 1-3
        assert row.experiment.controller == "ampc"
        assert dict(row.experiment.controller_options) == {"preset": "default", "h_max": 5}
        assert row.paper is None


@pytest.mark.parametrize(
    "label, argv",
    [
        ("Heading random M=0.25", ["--game", "heading", "--M", "0.25", "--attacker", "random"]),
        ("Energy AMPC M=1.00", ["--game", "energy", "--M", "1.0", "--attacker", "ampc"]),
        ("Energy random M=0.50", ["--game", "energy", "--M", "0.5"]),
    ],
)
def test_table4_rows_have_the_keys_of_smc(label, argv):
    row = table4().row(label)
    smc = smc_experiment(*argv, "--runs", "200", "--seed", "0")
    assert row.experiment.key == smc.key


def test_collision_rows_have_the_keys_of_smc(with_collision):
    if "collision" not in games.GAMES:
        pytest.skip("this version's smc has no collision game")
    for label, argv in (
        ("Collision spoof AMPC M=0.50", ["--channel", "spoof", "--M", "0.5", "--attacker", "ampc"]),
        ("Collision bird random", ["--channel", "bird", "--attacker", "random"]),
    ):
        smc = smc_experiment("--game", "collision", *argv)
        assert table4().row(label).experiment.key == smc.key


def test_collision_rows_are_listed_when_the_game_is_missing(capsys, no_collision):
    tab = table4()
    assert [r.experiment.game for r in tab.rows] == ["energy"] * 6 + ["heading"] * 6
    assert len(tab.unavailable) == 8
    assert all("not available in this version" in why for _, why in tab.unavailable)
    status, out, _ = run(capsys, "reproduce", "table4", "--list")
    assert status == 0 and "Collision bird AMPC" in out and "no game 'collision'" in out
    status, _, err = run(capsys, "reproduce", "table4", "--row", "Collision bird AMPC")
    assert status == 2 and "is not available" in err


def test_collision_rows_are_included_with_the_game(with_collision):
    tab = table4()
    assert tab.unavailable == ()
    assert len(tab.rows) == 20
    bird = tab.row("Collision bird random").experiment
    assert bird.game == "collision" and bird.params["channel"] == "bird"
    assert tab.row("Collision spoof AMPC M=1.00").experiment.params["M"] == 1.0


def test_table4_counts_the_games_smc_played(capsys, tmp_path, monkeypatch):
    db = tmp_path / "s.sqlite"
    argv = ["--game", "heading", "--M", "0.25", "--attacker", "random", "--seed", "0"]
    smc = run_json(capsys, "smc", *argv, "--runs", "3", "--db", db, *ZERO)
    assert smc["new_games"] == 3

    def refuse(config, game_index, master_seed):
        raise AssertionError("reproduce played a game smc had stored")

    monkeypatch.setattr(experiments, "play_experiment", refuse)
    out = run_json(capsys, "reproduce", "table4", "--row", "Heading random M=0.25",
                   "--runs", "3", "--db", db, *ZERO)  # fmt: skip
    (row,) = out["rows"]
    assert row["runs"] == 3 and row["wins"] == smc["wins"]
    assert row["config_id"] == smc["config_id"]


def test_stored_plays_nothing_and_lists_rows_not_run(capsys, tmp_path, monkeypatch):
    db = tmp_path / "s.sqlite"
    argv = ["--game", "heading", "--M", "0.5", "--attacker", "random", "--seed", "0"]
    smc = run_json(capsys, "smc", *argv, "--runs", "3", "--db", db, *ZERO)

    def refuse(config, game_index, master_seed):
        raise AssertionError("--stored played a game")

    monkeypatch.setattr(experiments, "play_experiment", refuse)
    out = run_json(capsys, "reproduce", "table4", "--stored", "--row", "Heading random M=0.50",
                   "--row", "Energy random M=0.50", "--db", db, *ZERO)  # fmt: skip
    (row,) = out["rows"]  # 3 stored of the default 200; the energy row has none
    assert row["label"] == "Heading random M=0.50"
    assert row["runs"] == 3 and row["wins"] == smc["wins"]
    assert {"label": "Energy random M=0.50", "reason": NOT_RUN} in out["unavailable"]
    out = run_json(capsys, "reproduce", "table4", "--stored", "--runs", "2",
                   "--row", "Heading random M=0.50", "--db", db, *ZERO)  # fmt: skip
    assert out["rows"][0]["runs"] == 2  # at most --runs


NOT_RUN = "not run yet: no stored game (run it without --stored)"


def test_table4_json_shape_and_statistics(capsys, tmp_path):
    db = tmp_path / "t4.sqlite"
    out = run_json(capsys, "reproduce", "table4", "--row", "Energy random M=0.50",
                   "--row", "Heading random M=1.00", "--runs", "2", "--db", db, *ZERO)  # fmt: skip
    assert out["table"] == "table4" and out["runs"] == 2
    assert out["paper_runs"] is None and out["verdict_rule"] is None
    assert isinstance(out["unavailable"], list)
    energy, heading = out["rows"]
    for row in out["rows"]:
        assert row["paper"] is None and row["verdict"] is None and row["paper_interval"] is None
        assert row["runs"] == 2 and row["experiment"]["controller"]["name"] == "zero"
    assert set(energy["statistics"]) == {"median_out_of_v", "median_energy", "median_wall_time"}
    assert set(heading["statistics"]) == {"median_max_dheading", "median_wall_time"}
    # the zero controller never accelerates and displacements move positions only
    assert heading["statistics"]["median_max_dheading"] == 0.0
    with Store(db) as store:
        traces = store.traces(energy["config_id"], 0)
    out_of_v = [int(np.sum(t.J >= 1e-3)) for t in traces.values()]
    energy_used = [float(np.sum(t.UB - 1.0)) for t in traces.values()]
    assert len(traces) == 2
    assert energy["statistics"]["median_out_of_v"] == pytest.approx(np.median(out_of_v))
    assert energy["statistics"]["median_energy"] == pytest.approx(np.median(energy_used))


def test_table4_markdown_has_no_paper_columns(capsys, tmp_path):
    status, out, _ = run(capsys, "reproduce", "table4", "--row", "Energy random M=0.25",
                         "--runs", "1", "--db", tmp_path / "m.sqlite", "--markdown",
                         *ZERO)  # fmt: skip
    header, rule, row = [line for line in out.splitlines() if line.startswith("|")]
    assert status == 0 and "paper" not in header and "verdict" not in header
    assert "median energy" in header and header.count("|") == rule.count("|") == row.count("|")
    assert row.split("|")[1:5] == [" Energy random M=0.25 ", " 1 ", " 0 ", " 0.0% "]


# ---------------------------------------------------------------------- the search
def test_candidates_up_to_the_mirror():
    assert canonical((6,), 7) == (2,) and canonical((5, 6), 7) == (2, 3)
    assert canonical((4, 5), 8) == (4, 5)  # an even flock has no mirror symmetry
    assert extensions([()], 7) == [(1,), (2,), (3,), (4,)]
    assert extensions([()], 15) == [(k,) for k in range(1, 9)]
    assert extensions([(3,)], 7) == [(1, 3), (1, 5), (2, 3), (2, 5), (3, 4), (3, 5)]
    with pytest.raises(ValueError, match="at most B - 2"):
        extensions([(1, 2, 3, 4)], 6)


def test_b7_rows_are_the_paper_rows():
    """With the paper's budgets a B = 7 row is the paper's row (its games count)."""
    bird3 = TABLES["table1"].row("bird 3").experiment
    birds23 = TABLES["table2"].row("birds 2, 3").experiment
    assert removal_experiment(7, (3,), 40).key == bird3.key
    assert removal_experiment(7, (2, 3), 30).key == birds23.key
    assert removal_experiment(9, (3,), 40).to_config()["flock"] == {"n_birds": 9}


def test_search_then_table5(capsys, tmp_path):
    path = tmp_path / "search.json"
    doc = run_json(capsys, "reproduce", "table5", "--search", "--B", "7", "--R", "2",
                   "--search-file", path, *TINY_SEARCH, *ZERO)  # fmt: skip
    assert set(doc["results"]) == {"B=7"} and set(doc["results"]["B=7"]) == {"R=1", "R=2"}
    one, two = doc["results"]["B=7"]["R=1"], doc["results"]["B=7"]["R=2"]
    assert one["candidates"] == 4 and one["m"] == 40 and two["m"] == 30
    assert [f["removed"] for f in one["probe"]][-1] == [1]  # a wing tip leaves a V
    assert len(one["screen"]) == 2 and one["removed"] == one["screen"][0]["removed"]
    assert two["bases"] == [one["removed"]]
    (base,) = one["removed"]
    assert all(base in f["removed"] or 8 - base in f["removed"] for f in two["probe"])
    assert doc["settings"]["controller"] == "zero" and doc["settings"]["master_seed"] == 1
    assert "--search" in doc["command"] and "--controller zero" in doc["command"]
    assert screen_store_path(path).exists()

    out = run_json(capsys, "reproduce", "table5", "--search-file", path, "--B", "7",
                   "--runs", "2", "--db", tmp_path / "t5.sqlite", *ZERO)  # fmt: skip
    assert [r["label"] for r in out["rows"]] == [
        f"B=7 R=1: bird {one['removed'][0]}",
        f"B=7 R=2: birds {', '.join(map(str, two['removed']))}",
    ]
    assert [r["experiment"]["params"]["removed"] for r in out["rows"]] == [
        one["removed"], two["removed"],
    ]  # fmt: skip
    assert [u["label"] for u in out["unavailable"]] == ["B=7 R=3"]
    assert out["search"]["file"] == str(path) and out["search"]["command"] == doc["command"]
    assert out["rows"][0]["statistics"]["median_wall_time"] >= 0.0


def test_search_resumes_after_an_interruption(capsys, tmp_path, monkeypatch):
    argv = ["reproduce", "table5", "--search", "--B", "7", "--R", "2", *TINY_SEARCH, *ZERO]
    fresh = run_json(capsys, *argv, "--search-file", tmp_path / "fresh.json")
    real = experiments.play_experiment
    calls = []

    def stopped(config, game_index, master_seed):
        if len(calls) == 15:  # R = 1 takes 4 x 2 probe + 2 x 2 screen games: inside R = 2
            raise KeyboardInterrupt
        calls.append(game_index)
        return real(config, game_index, master_seed)

    path = tmp_path / "stopped.json"
    monkeypatch.setattr(experiments, "play_experiment", stopped)
    status, _, err = run(capsys, *argv, "--search-file", path, "--json")
    assert status == 130 and "interrupted" in err
    assert set(load_search(path)["results"]["B=7"]) == {"R=1"}  # written after each (B, R)
    with Store(screen_store_path(path)) as store:
        assert sum(len(store.runs(cid)) for cid in store.configs()) == 15
    monkeypatch.setattr(experiments, "play_experiment", real)
    calls.clear()
    resumed = run_json(capsys, *argv, "--search-file", path)
    assert stable(resumed) == stable(fresh)


def test_search_with_other_settings_is_refused(capsys, tmp_path):
    path = tmp_path / "s.json"
    argv = ["reproduce", "table5", "--search", "--B", "7", "--R", "1", "--search-file", path]
    assert run(capsys, *argv, *TINY_SEARCH, *ZERO)[0] == 0
    status, _, err = run(capsys, *argv, *TINY_SEARCH[:-1], "3", *ZERO)
    assert status == 2 and "other settings" in err and "screen_games" in err


def test_default_search_file_is_in_the_user_data_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert default_search_path() == tmp_path / "vformation" / "removal_search.json"
    assert table5().unavailable[0][0] == "B=7 R=1"  # nothing searched there yet


def test_search_api_checks_its_input(tmp_path):
    with pytest.raises(ValueError, match="beam must be in"):
        SearchSettings(top=1, beam=2)
    with pytest.raises(ValueError, match="probe_games must be an integer >= 1"):
        SearchSettings(probe_games=0)
    with pytest.raises(ValueError, match="R must be one of"):
        search_removals([(7, 4)], tmp_path / "x.json")
    with pytest.raises(ValueError, match="B must be among 7, 9, 11, 15, got 8"):
        table5_grid([8], None)
    assert not (tmp_path / "x.json").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["table4", "--row", "Energy M=9"], "no row 'Energy M=9'"),
        (["table5", "--B", "8"], "--B: B must be among 7, 9, 11, 15, got 8"),
        (["table5", "--R", "4"], "--R: R must be among 1, 2, 3, got 4"),
        (["table5", "--R", "x"], "must be an integer or a comma-separated list"),
        (["table5", "--search", "--search-seed", "0"], "is the table's --seed"),
        (["table5", "--search", "--top", "0"], "must be an integer >= 1"),
        (["table5", "--search", "--top", "1", "--beam", "2"], "beam must be in [1, top = 1]"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, tmp_path, argv, message):
    search_file = ["--search-file", tmp_path / "none.json"] if argv[0] == "table5" else []
    status, out, err = run(capsys, "reproduce", *argv, *search_file)
    assert status == 2 and out == "" and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert ": error: " in last and message in last
    assert not (tmp_path / "none.json").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["table4", "--B", "7"], "--B: only table5 takes these flags"),
        (["table1", "--search"], "--search: only table5 takes these flags"),
    ],
)
def test_table5_flags_are_refused_elsewhere(capsys, argv, message):
    status, out, err = run(capsys, "reproduce", *argv)
    assert status == 2 and out == "" and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert ": error: " in last and message in last


def test_table5_without_a_search_says_how_to_run_it(capsys, tmp_path):
    status, _, err = run(capsys, "reproduce", "table5", "--search-file", tmp_path / "no.json")
    assert status == 2 and "table5 --search" in err
