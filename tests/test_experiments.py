"""Experiments: the config schema and its canonical key, the game function, the paper's
tables, the verdict rule and reproduce() on cheap players."""

import dataclasses
import json
import pickle

import numpy as np
import pytest

from vformation.experiments import (
    PAPER_RUNS,
    SCHEMA,
    TABLES,
    Experiment,
    PaperRow,
    PaperTable,
    Statistic,
    TableRow,
    default_attacker,
    play_experiment,
    record_from_game,
    reproduce,
    verdict,
)
from vformation.registry import make_player
from vformation.smc import (
    RunOptions,
    RunRecord,
    Store,
    clopper_pearson,
    config_id,
    game_seed_sequence,
)
from vformation.smc.records import canonical_json
from vformation_env.games import Game
from vformation_env.match import match_seeds, play_match

# A cheap game with both outcomes: the zero controller against 2 steps of random
# displacements of at most 0.1 (about 60% won, a few ms per game).
COIN = Experiment(
    "rdg", {"M": 0.1, "attack_steps": 2, "recovery_steps": 2}, controller="zero", label="coin"
)


# ------------------------------------------------------------------- config & key
def test_aliases_and_defaults_give_one_key():
    a = Experiment("rbg", {"removed": (4,)})
    b = Experiment(
        "remove_birds",
        {"removed": [4], "m": 40, "n_remove": 1, "start": "ideal_v"},
        flock={"phi": 1e-3, "n_birds": 7},
        controller="ampc",
        controller_options={"h_max": 5, "preset": "default"},
        attacker="none",
        label="another label",
    )
    assert a.to_config() == b.to_config()
    assert a.key == b.key == canonical_json(a.to_config())
    assert config_id(a.to_config()) == config_id(b.to_config())
    assert a != b  # the labels differ; the label is not part of the key
    assert a.label == "RBG bird 4 m=40"


def test_config_layout_and_round_trip():
    exp = Experiment(
        "rbg",
        {"removed": [3, 2], "m": 30},
        flock={"rho": 0.5},
        controller="ampc",
        controller_options={"preset": "paper", "encodings": ["polar", "cartesian"]},
        label="x",
    )
    config = exp.to_config()
    assert config == {
        "schema": SCHEMA,
        "game": "remove_birds",
        "params": {"m": 30, "n_remove": 2, "removed": [2, 3], "start": "ideal_v"},
        "flock": {"rho": 0.5},
        "controller": {
            "name": "ampc",
            "options": {"encodings": ["polar", "cartesian"], "h_max": 5, "preset": "paper"},
        },
        "attacker": {"name": "none", "options": {}},
    }
    json.dumps(config, allow_nan=False)  # JSON-able
    back = Experiment.from_config(json.loads(json.dumps(config)), label="x")
    assert back == exp and back.to_config() == config and hash(back) == hash(exp)
    assert pickle.loads(pickle.dumps(exp)) == exp


def test_different_experiments_have_different_keys():
    base = Experiment("rbg", {"removed": [4]})
    others = [
        Experiment("rbg", {"removed": [3]}),
        Experiment("rbg", {"removed": [4], "m": 30}),
        Experiment("rbg", {"removed": [4]}, flock={"phi": 1e-4}),
        Experiment("rbg", {"removed": [4]}, controller_options={"preset": "paper"}),
        Experiment("rbg", {"removed": [4]}, controller="zero"),
        Experiment("rbg", {"removed": [4]}, attacker="random"),
    ]
    keys = {base.key} | {e.key for e in others}
    assert len(keys) == len(others) + 1


def test_energy_attack_objective_is_in_the_key():
    # the energy game's planner plans the energy objective unless told otherwise; the
    # J-maximising attack of earlier versions is another experiment in the store
    energy = Experiment("energy", {}, attacker="ampc")
    assert energy.to_config()["attacker"]["options"]["objective"] == "energy"
    j_attack = Experiment("energy", {}, attacker="ampc", attacker_options={"objective": "j"})
    assert j_attack.key != energy.key
    heading = Experiment("heading", {}, attacker="ampc")
    assert "objective" not in heading.to_config()["attacker"]["options"]
    attacker = make_player("attacker", "ampc", energy.spec, **dict(energy.attacker_options))
    assert attacker.objective == "energy"


def test_experiment_is_frozen():
    exp = Experiment("rbg", {"removed": [4]})
    with pytest.raises(dataclasses.FrozenInstanceError):
        exp.game = "reach"  # type: ignore[misc]
    with pytest.raises(TypeError, match="read-only"):
        exp.params["m"] = 3  # type: ignore[index]
    with pytest.raises(TypeError, match="read-only"):
        exp.controller_options.update(h_max=1)  # type: ignore[attr-defined]


def test_default_attackers():
    assert Experiment("rbg", {"removed": [2]}).attacker == "none"
    assert Experiment("rbg", {"removed": None, "n_remove": 1}).attacker == "remove"
    assert Experiment("rdg").attacker == "random"
    ampc = Experiment("ampc")
    assert ampc.attacker == "ampc" and dict(ampc.attacker_options) == {
        "preset": "default",
        "h_max": 5,
    }
    assert default_attacker(Experiment("reach").spec) == "none"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"game": "chess"}, "game must be one of"),
        ({"game": "rbg", "params": {"removed": [9]}}, r"removed must be an integer in \[1, 7\]"),
        ({"game": "rbg", "params": {"M": 0.5}}, "unknown parameter"),
        ({"game": "rdg", "params": {"M": -1.0}}, "M must be"),
        ({"flock": {"wings": 2}}, "unknown flock field"),
        ({"flock": {"phi": 0.0}}, "phi must be"),
        ({"controller": "magic"}, "controller must be one of"),
        ({"attacker": "magic"}, "attacker must be one of"),
        ({"controller_options": {"h_max": float("nan")}}, "must be finite"),
        ({"controller_options": {"f": object()}}, "JSON values"),
        ({"label": 3}, "label must be a str"),
    ],
)
def test_invalid_experiments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Experiment(**kwargs)


def test_from_config_rejects_bad_configs():
    good = Experiment("rbg", {"removed": [4]}).to_config()
    with pytest.raises(ValueError, match="newer than this vformation"):
        Experiment.from_config({**good, "schema": SCHEMA + 1})
    with pytest.raises(ValueError, match="schema"):
        Experiment.from_config({k: v for k, v in good.items() if k != "schema"})
    with pytest.raises(ValueError, match="unknown"):
        Experiment.from_config({**good, "seed": 3})
    with pytest.raises(ValueError, match="controller"):
        Experiment.from_config({**good, "controller": "ampc"})


def test_bad_player_options_fail_at_build():
    exp = Experiment("rbg", {"removed": [4]}, controller="zero", controller_options={"h_max": 3})
    with pytest.raises(ValueError, match="does not accept"):
        exp.build()


def test_with_controller():
    exp = TABLES["table1"].rows[0].experiment
    paper = exp.with_controller(preset="paper")
    assert dict(paper.controller_options) == {"preset": "paper", "h_max": 5}
    assert paper.label == exp.label and paper.spec == exp.spec
    zero = exp.with_controller("zero")
    assert zero.controller == "zero" and dict(zero.controller_options) == {}
    tiny = exp.with_controller(h_max=1, beta=0.5)
    assert dict(tiny.controller_options) == {"preset": "default", "h_max": 1, "beta": 0.5}
    assert tiny.with_controller(beta=None, h_max=None) == exp  # None: back to the default


# -------------------------------------------------------------------- the game function
def test_play_experiment_is_deterministic_and_seeded_by_index():
    config = COIN.to_config()
    first = play_experiment(config, 3, 11)
    play_experiment(config, 4, 11)  # the cached players are reused in between
    again = play_experiment(config, 3, 11)
    assert isinstance(first, RunRecord) and first == again
    assert (first.game_index, first.master_seed) == (3, 11)
    records = [play_experiment(config, i, 11) for i in range(12)]
    assert len({r.final_J for r in records}) > 6
    assert 0 < sum(r.won for r in records) < 12

    def start(index):
        game = Game(COIN.spec)
        rng = np.random.default_rng(match_seeds(game_seed_sequence(11, index))[0])
        return game.reset(rng)

    assert not np.allclose(start(3).pos, start(4).pos)


def test_record_fields():
    exp = Experiment("rbg", {"removed": [1]}, controller="zero")  # a tip: still a V
    won = play_experiment(exp.to_config(), 0, 0)
    assert won.won and won.duration == 0.0 and won.steps == 0
    assert won.extra == {
        "removed": [1],
        "horizons": [],
        "J0": won.final_J,
        "J_min": won.final_J,
        "n_J": 1,
    }
    exp = Experiment("rbg", {"removed": [2, 5], "m": 3}, controller="zero")
    lost = play_experiment(exp.to_config(), 0, 0)
    assert not lost.won and lost.duration is None and lost.steps == 3
    assert lost.extra["removed"] == [2, 5] and lost.extra["n_J"] == 4
    assert lost.extra["horizons"] == [0, 0, 0] and lost.mean_horizon == 0.0
    json.dumps(lost.extra, allow_nan=False)


def test_duration_counts_from_the_counted_window():
    config = COIN.to_config()
    for i in range(20):
        r = play_experiment(config, i, 0)
        if r.won:
            assert r.steps == 2 + r.duration  # attack_steps + convergence step
            return
    pytest.fail("no game of COIN was won")  # pragma: no cover


def test_record_from_game_matches_play_match():
    spec, controller, attacker = COIN.build()
    game = play_match(spec, controller, attacker, game_seed_sequence(5, 2))
    assert record_from_game(game, 2, 5) == play_experiment(COIN.to_config(), 2, 5)


def test_tiny_ampc_games_are_reproducible():
    exp = Experiment(
        "rbg",
        {"removed": [2], "m": 3},
        controller_options={"h_max": 2, "iters_per_var": 1, "beta": 0.5},
    )
    a = play_experiment(exp.to_config(), 1, 3)
    play_experiment(exp.to_config(), 2, 3)
    b = play_experiment(exp.to_config(), 1, 3)
    assert a == b and a.mean_horizon is not None and a.mean_horizon >= 1


# ------------------------------------------------------------------------ the tables
#: The paper's Tables 1-3 (docs/reproduction.md), with the labels the tables print,
#: written out here rather than rebuilt with the code's own expression.
PAPER_TABLES = {
    "table1": [
        ((4,), "bird 4", 99.9, 12.75, 3.64),
        ((3,), "bird 3", 99.8, 18.98, 4.25),
        ((2,), "bird 2", 100.0, 10.82, 3.45),
    ],
    "table2": [
        ((2, 3), "birds 2, 3", 0.8, 25.18, 4.30),
        ((2, 4), "birds 2, 4", 83.1, 11.11, 2.94),
        ((2, 5), "birds 2, 5", 80.3, 9.59, 2.83),
        ((2, 6), "birds 2, 6", 98.6, 7.02, 2.27),
        ((3, 4), "birds 3, 4", 2.0, 22.86, 4.30),
        ((3, 5), "birds 3, 5", 92.8, 11.8, 3.43),
    ],
    "table3": [
        ("random_displacement", 0.50, "RDG M=0.50", 99.9, 3.33, 1.07),
        ("random_displacement", 0.75, "RDG M=0.75", 97.9, 3.61, 1.11),
        ("random_displacement", 1.00, "RDG M=1.00", 92.3, 4.14, 1.18),
        ("ampc_attack", 0.50, "AMPC M=0.50", 97.5, 4.29, 1.09),
        ("ampc_attack", 0.75, "AMPC M=0.75", 63.4, 5.17, 1.23),
        ("ampc_attack", 1.00, "AMPC M=1.00", 20.0, 7.30, 1.47),
    ],
}


@pytest.mark.parametrize("name, m", [("table1", 40), ("table2", 30)])
def test_rbg_tables_match_the_paper(name, m):
    table = TABLES[name]
    assert table.paper_runs == PAPER_RUNS == 2000
    assert len(table.rows) == len(PAPER_TABLES[name])
    for row, (removed, label, success, duration, horizon) in zip(
        table.rows, PAPER_TABLES[name], strict=True
    ):
        exp = row.experiment
        assert exp.game == "remove_birds" and exp.spec.removed == removed and exp.spec.m == m
        assert exp.spec.n_remove == len(removed) and exp.spec.start == "ideal_v"
        assert exp.controller == "ampc" and exp.controller_options["h_max"] == 5
        assert dict(exp.flock) == {} and exp.attacker == "none"
        assert row.paper == PaperRow(success, duration, horizon)
        assert row.label == label


def test_table3_matches_the_paper():
    table = TABLES["table3"]
    assert len(table.rows) == len(PAPER_TABLES["table3"])
    for row, (game, M, label, success, duration, horizon) in zip(
        table.rows, PAPER_TABLES["table3"], strict=True
    ):
        exp = row.experiment
        assert exp.game == game and exp.spec.M == M and exp.spec.R == 1
        assert exp.spec.attack_steps == 20 and exp.spec.recovery_steps == 20
        assert exp.spec.max_steps == 40 and exp.controller_options["h_max"] == 5
        assert exp.attacker == ("random" if game == "random_displacement" else "ampc")
        assert row.paper == PaperRow(success, duration, horizon)
        assert row.label == label


def test_resources_rows():
    rows = TABLES["resources"].rows
    assert TABLES["resources"].paper_runs == 500
    assert rows[0].experiment.spec.removed == (3, 4) and rows[0].experiment.spec.m == 40
    assert rows[1].experiment.spec.M == 1.0
    assert all(r.experiment.controller_options["h_max"] == 10 for r in rows)
    assert [r.paper.success_percent for r in rows] == [9.0, 30.8]


def test_labels_and_keys_are_unique_across_tables():
    rows = [r for t in TABLES.values() for r in t.rows]
    assert len({r.label for r in rows}) == len(rows)
    assert len({r.experiment.key for r in rows}) == len(rows)


# --------------------------------------------------------------------------- verdict
@pytest.mark.parametrize(
    "wins, runs, paper, expected",
    [
        (30, 30, 0.999, ("agree", True, True)),  # both checks hold
        (29, 30, 0.999, ("agree", True, True)),
        (28, 30, 0.999, ("differ", False, False)),  # 93.3%: off by more than 0.0364
        (25, 30, 0.999, ("differ", False, False)),
        # many runs: our narrow interval excludes the paper's rate, but our rate is
        # within the accuracy the paper's 2,000 runs guarantee
        (1960, 2000, 0.999, ("compatible", False, True)),
        # few runs: the paper's rate is in our wide interval, ours is off its accuracy
        (7, 10, 0.831, ("compatible", True, False)),
        (0, 30, 0.008, ("agree", True, True)),
    ],
)
def test_verdict_rule(wins, runs, paper, expected):
    ci = clopper_pearson(wins, runs)
    word, a, b, (lo, hi) = verdict(wins, runs, ci, paper)
    assert (word, a, b) == expected
    half = np.sqrt(np.log(2 / 0.01) / 4000)
    assert half == pytest.approx(0.0364, abs=1e-4)
    assert lo == pytest.approx(max(0.0, paper - half)) and hi == pytest.approx(
        min(1.0, paper + half)
    )


def test_verdict_uses_the_table_sample_size():
    # the paper's 500-run rows have a wider interval: +-0.0728
    assert verdict(95, 1000, clopper_pearson(95, 1000), 0.09, paper_runs=500)[3][1] == (
        pytest.approx(0.09 + np.sqrt(np.log(200) / 1000))
    )


# ------------------------------------------------------------------------- reproduce
def test_reproduce_with_a_cheap_controller(tmp_path):
    db = tmp_path / "sub" / "t.sqlite"
    options = RunOptions(workers=1, progress=False)
    results = reproduce("table1", runs=3, master_seed=2, db=db, options=options,
                        controller="zero")  # fmt: skip
    assert [r.label for r in results] == ["bird 4", "bird 3", "bird 2"]
    for r in results:
        assert r.summary.runs == 3 and r.summary.wins == 0  # doing nothing never repairs a V
        assert r.verdict == "differ" and not r.paper_in_ci and not r.ours_in_paper_interval
        row = r.to_dict()
        assert row["paper"]["success"] == pytest.approx(r.row.paper.success)
        assert row["experiment"]["controller"] == {"name": "zero", "options": {}}
        json.dumps(row, allow_nan=False)
    with Store(db) as store:
        assert sorted(store.configs().values()) == ["bird 2", "bird 3", "bird 4"]
    again = reproduce("table1", runs=3, master_seed=2, db=db, options=options,
                      controller="zero", rows=["bird 3"])  # fmt: skip
    assert again[0].summary == results[1].summary


def test_reproduce_rejects_unknown_tables_and_rows(tmp_path):
    with pytest.raises(ValueError, match="table must be one of"):
        reproduce("table9", runs=1, db=tmp_path / "x.sqlite")
    with pytest.raises(ValueError, match="no row"):
        reproduce("table1", runs=1, db=tmp_path / "x.sqlite", rows=["bird 9"])


def test_reproduce_a_table_without_paper_numbers(tmp_path):
    steps = Statistic("median_steps", "median steps", lambda spec, r, trace: r.steps, False)
    last_t = Statistic("median_last_t", "median last t", lambda spec, r, trace: trace.t[-1])
    table = PaperTable("coin", "Coin", (TableRow(COIN, None, (steps, last_t)),), default_runs=5)
    assert not table.has_paper
    (result,) = reproduce(table, db=tmp_path / "c.sqlite",
                          options=RunOptions(workers=1, progress=False))  # fmt: skip
    assert result.summary.runs == 5 and result.verdict is None
    row = result.to_dict()
    assert row["paper"] is None and row["paper_in_ci"] is None and row["paper_interval"] is None
    with Store(tmp_path / "c.sqlite") as store:
        played = [r.steps for r in store.runs(result.summary.config_id)]
    assert row["statistics"] == {
        "median_steps": float(np.median(played)), "median_last_t": float(np.median(played)),
    }  # fmt: skip
