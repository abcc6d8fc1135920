"""Games judged by properties over their traces: the default property, ``run_smc``'s
``property=``, ``vformation smc --property`` and the committed store's traces."""

from __future__ import annotations

import dataclasses
import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from vformation.cli import main
from vformation.experiments import Experiment
from vformation.experiments.game import play_experiment, run_experiment
from vformation.smc import (
    SPRT,
    TRACE_SIGNALS,
    RunOptions,
    Store,
    StoreError,
    parse,
    run_smc,
)
from vformation_env.games import (
    AMPCAttackGame,
    RandomDisplacementGame,
    ReachGame,
    RemoveBirdsGame,
)

REPO = Path(__file__).resolve().parents[1]
COMMITTED = REPO / "results" / "vformation.sqlite"
QUIET = RunOptions(progress=False)

# the zero controller against two steps of small random displacements: wins and losses
COIN = Experiment(
    "rdg", {"M": 0.1, "attack_steps": 2, "recovery_steps": 2}, controller="zero", label="coin"
)


def _default(spec) -> object:
    return parse(spec.default_property, TRACE_SIGNALS)


def test_default_properties_are_the_papers_reachability():
    assert RemoveBirdsGame(removed=(2,)).default_property == "F[0,40] J < 0.001"
    assert ReachGame(m=30).default_property == "F[0,30] J < 0.001"
    assert RandomDisplacementGame(M=0.5).default_property == "F[20,40] J < 0.001"
    assert AMPCAttackGame(M=1.0).default_property == "F[20,40] J < 0.001"
    spec = RandomDisplacementGame(M=0.5, attack_steps=10, recovery_steps=5)
    assert spec.default_property == "F[10,15] J < 0.001"


def test_the_default_property_on_a_trace_is_the_games_outcome():
    config = COIN.to_config()
    formula = _default(COIN.spec)
    records = [play_experiment(config, i, 0) for i in range(24)]
    verdicts = [formula.evaluate(r.trace.as_mapping()) for r in records]
    assert verdicts == [r.won for r in records]
    assert 0 < sum(verdicts) < len(verdicts)  # both outcomes occur
    # J below phi before the counted window does not count, in the game and the formula
    early = [r for r in records if np.any(r.trace.as_mapping()["J"][:2] < 1e-3)]
    for r in early:
        assert formula.evaluate(r.trace.as_mapping()) == r.won


def test_run_smc_judges_stored_games_by_their_traces_without_playing_again(tmp_path):
    path = tmp_path / "p.sqlite"
    plain = run_experiment(COIN, 30, 0, path, options=QUIET)
    played: list[int] = []

    def refuse(config, game_index, master_seed):
        played.append(game_index)
        raise AssertionError("a stored game was played again")

    formula = parse("G[0,4] mindist >= 1", TRACE_SIGNALS)
    with Store(path) as store:
        cid = store.register_config(COIN.to_config(), "coin")
        expected = sum(formula.evaluate(t.as_mapping()) for t in store.traces(cid, 0).values())
    summary = run_smc(refuse, COIN.to_config(), 30, 0, path, options=QUIET, property=formula)
    assert played == []
    assert summary.runs == 30 and summary.wins == expected
    assert summary.property == "G[0,4] mindist >= 1"
    # the default property gives the table of the plain run
    default = run_smc(
        refuse, COIN.to_config(), 30, 0, path, options=QUIET, property=_default(COIN.spec)
    )
    assert (default.wins, default.mean_duration) == (plain.wins, plain.mean_duration)
    assert plain.property is None


def test_a_property_that_never_holds_counts_no_success_and_drives_the_sprt(tmp_path):
    never = parse("F[0,4] J < 0", TRACE_SIGNALS)
    options = RunOptions(progress=False, sequential=SPRT(0.5, 0.05, 0.05, 0.05))
    summary = run_experiment(COIN, 200, 0, tmp_path / "s.sqlite", options=options, property=never)
    assert summary.wins == 0 and summary.sprt_decision == "accept_h1"
    assert summary.runs < 200  # the test stopped early on the property's verdicts


def _store_without_traces(path: Path, n: int) -> str:
    config = COIN.to_config()
    with Store(path) as store:
        cid = store.register_config(config, "coin")
        for i in range(n):
            store.add_run(cid, dataclasses.replace(play_experiment(config, i, 0), trace=None))
    return cid


def test_stored_games_without_traces_are_replayed_once_for_their_traces(tmp_path):
    path = tmp_path / "old.sqlite"
    cid = _store_without_traces(path, 6)
    formula = parse("G[0,4] mindist >= 1", TRACE_SIGNALS)
    first = run_experiment(COIN, 6, 0, path, options=QUIET, property=formula)
    with Store(path) as store:
        assert store.missing_traces(cid) == []
        traces = store.traces(cid)
    assert first.wins == sum(formula.evaluate(t.as_mapping()) for t in traces.values())

    def refuse(config, game_index, master_seed):
        raise AssertionError("a game with a trace was played again")

    again = run_smc(refuse, COIN.to_config(), 6, 0, path, options=QUIET, property=formula)
    assert again == first


def test_games_of_a_read_only_source_get_their_traces_in_the_users_store(tmp_path):
    source = tmp_path / "committed.sqlite"
    cid = _store_without_traces(source, 4)
    before = source.read_bytes()
    user = tmp_path / "user.sqlite"
    formula = parse("F[2,4] J < 1e-3", TRACE_SIGNALS)
    with Store(user, sources=[source]) as store:
        summary = run_experiment(COIN, 6, 0, store, options=QUIET, property=formula)
        assert sorted(store.traces(cid)) == list(range(6))
        assert store.missing_traces(cid) == []
    plain = run_experiment(COIN, 6, 0, tmp_path / "fresh.sqlite", options=QUIET)
    assert summary.wins == plain.wins  # the default property is the win
    assert source.read_bytes() == before


def test_stored_games_without_traces_in_a_read_only_store_are_refused(tmp_path):
    path = tmp_path / "old.sqlite"
    _store_without_traces(path, 3)
    formula = parse("G[0,4] mindist >= 1", TRACE_SIGNALS)
    with Store(path, read_only=True) as store:
        with pytest.raises(StoreError, match=r"3 stored games of 'coin' have no trace.*read-only"):
            run_experiment(COIN, 3, 0, store, options=QUIET, property=formula)


def test_a_stored_game_that_replays_differently_is_refused_and_the_rest_kept(tmp_path):
    path = tmp_path / "old.sqlite"
    cid = _store_without_traces(path, 3)
    with sqlite3.connect(path) as conn:  # game 1 as an older version might have stored it
        conn.execute("UPDATE runs SET final_J = 123.0 WHERE game_index = 1")
    conn.close()
    formula = parse("G[0,4] mindist >= 1", TRACE_SIGNALS)
    with pytest.raises(StoreError, match=r"1 stored games of 'coin' replay to another record"):
        run_experiment(COIN, 3, 0, path, options=QUIET, property=formula)
    with Store(path) as store:
        assert store.missing_traces(cid) == [1]


def test_run_smc_refuses_a_property_that_is_not_a_formula(tmp_path):
    with pytest.raises(TypeError, match="property must be a vformation.smc.properties.Formula"):
        run_experiment(COIN, 2, 0, tmp_path / "x.sqlite", options=QUIET, property="F[0,4] J < 1")


def test_cli_smc_property_json_and_text(tmp_path, capsys):
    db = str(tmp_path / "cli.sqlite")
    args = ["smc", "--game", "rdg", "--M", "0.1", "--attack-steps", "2", "--recovery-steps",
            "2", "--controller", "zero", "--runs", "20", "--db", db, "--no-progress",
            "--workers", "1"]  # fmt: skip
    assert main([*args, "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert plain["property"] == "F[2,4] J < 0.001" and plain["property_is_default"]
    assert main([*args, "--json", "--property", "F[2, 4] J<1e-3"]) == 0
    same = json.loads(capsys.readouterr().out)
    assert same["property"] == "F[2,4] J < 0.001" and not same["property_is_default"]
    assert same["wins"] == plain["wins"] and same["new_games"] == 0
    assert main([*args, "--property", "count[0,4](J >= 1e-3) <= 5"]) == 0
    text = capsys.readouterr().out
    assert "property         count[0,4](J >= 0.001) <= 5" in text
    assert "satisfied        20" in text


def test_cli_smc_property_errors_point_at_the_position(capsys):
    assert main(["smc", "--game", "rbg", "--runs", "1", "--property", "G[0,40 mindist >= 1"]) == 2
    err = capsys.readouterr().err
    assert "argument --property: property 'G[0,40 mindist >= 1': expected ']'" in err
    lines = err.splitlines()
    assert lines[-2] == "    G[0,40 mindist >= 1" and lines[-1] == "          ^"
    assert main(["smc", "--game", "rbg", "--runs", "1", "--property", "G[0,40] speed >= 1"]) == 2
    assert "unknown signal 'speed'" in capsys.readouterr().err


def test_cli_smc_notes_a_property_that_looks_past_the_game(tmp_path, capsys):
    db = str(tmp_path / "n.sqlite")
    code = main(["smc", "--game", "rbg", "--remove", "1", "--controller", "zero", "--runs",
                 "2", "--db", db, "--no-progress", "--workers", "1",
                 "--property", "F[0,60] J < 1e-3"])  # fmt: skip
    assert code == 0
    assert "looks up to step 60, but a game lasts at most 40 steps" in capsys.readouterr().err


def _committed_traces() -> list[tuple[str, str, dict, int, bool, object]]:
    """(label, config_json, ..., game_index, won, trace) of the committed games with a trace."""
    if not COMMITTED.exists():
        pytest.skip("no committed store in this checkout")
    with Store(COMMITTED, read_only=True) as store:
        if not store.has_traces:
            pytest.skip("the committed store keeps no traces")
        out = []
        for cid, label in store.configs().items():
            config, _ = store.config(cid)
            won = {r.game_index: r.won for r in store.runs(cid)}
            for i, trace in store.traces(cid).items():
                out.append((label, cid, config, i, won[i], trace))
    return out


def test_the_default_property_reproduces_the_committed_outcomes():
    games = _committed_traces()
    assert len(games) >= 200, "the committed store should keep traces of Tables 1-3's games"
    labels = {label for label, *_ in games}
    assert {"bird 2", "bird 3", "bird 4", "birds 2, 4", "RDG M=0.50"} <= labels
    formulas: dict[str, object] = {}
    for label, cid, config, i, won, trace in games:
        if cid not in formulas:
            formulas[cid] = _default(Experiment.from_config(config).spec)
        assert formulas[cid].evaluate(trace.as_mapping()) == won, (label, i)
    assert any(won for *_, won, _ in games) and not all(won for *_, won, _ in games)
