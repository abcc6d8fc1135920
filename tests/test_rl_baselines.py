"""The fast-path baselines of docs/rl.md: the budget's end as a termination, the
wall-clock limit (``--budget-end``, ``--max-wall-time``) and the learning-curve plot."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from train.callbacks import WallClockLimit  # noqa: E402
from train.config import TrainConfig  # noqa: E402
from train.curves import load_curve, plot_curves  # noqa: E402
from train.train_controller import main as train_main  # noqa: E402
from train.vec_env import make_vec_env  # noqa: E402
from train.wrappers import BudgetEndIsTerminal, wrap_for_training  # noqa: E402
from vformation.smc import clopper_pearson  # noqa: E402


def _play_out(venv, steps):
    venv.reset()
    actions = np.zeros((venv.num_envs, *venv.action_space.shape), dtype=np.float32)
    for _ in range(steps):
        _, _, dones, infos = venv.step(actions)
    return dones, infos


def test_budget_end_is_reported_as_a_termination():
    raw, _ = make_vec_env("vformation/RemoveBirds-v0", {"removed": [2]}, 2, "vector")
    dones, infos = _play_out(raw, 40)  # doing nothing never wins: the budget ends
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    venv, _ = make_vec_env("vformation/RemoveBirds-v0", {"removed": [2]}, 2, "vector")
    dones, infos = _play_out(BudgetEndIsTerminal(venv), 40)
    assert dones.all()
    assert not any(info["TimeLimit.truncated"] for info in infos)
    assert all(info["outcome"] == "attacker" for info in infos)
    assert all("terminal_observation" in info for info in infos)


def test_wrap_for_training_applies_the_budget_end():
    venv, _ = make_vec_env("vformation/RemoveBirds-v0", {"removed": [2]}, 2, "vector")
    wrapped = wrap_for_training(venv, "controller", budget_end="terminal")
    assert isinstance(wrapped, BudgetEndIsTerminal)
    assert wrap_for_training(venv, "controller", budget_end="bootstrap") is venv
    with pytest.raises(ValueError, match="budget_end"):
        wrap_for_training(venv, "controller", budget_end="truncate")


def test_train_config_validates_the_budget_end_and_the_wall_clock():
    assert TrainConfig().budget_end == "terminal" and TrainConfig().max_wall_time is None
    with pytest.raises(ValueError, match="budget_end"):
        TrainConfig(budget_end="truncate")
    for bad in (0.0, -1.0, float("nan"), True, "10"):
        with pytest.raises(ValueError, match="max_wall_time"):
            TrainConfig(max_wall_time=bad)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="limit"):
            WallClockLimit(bad)


def test_training_stops_on_the_wall_clock_and_records_it(tmp_path):
    out = tmp_path / "run"
    argv = [
        "--max-wall-time", "0.5", "--env", "vformation/RemoveBirds-v0",
        "--env-kwargs", '{"removed": [2]}', "--vec-env", "vector", "--n-envs", "4",
        "--hyperparams", '{"n_steps": 16, "batch_size": 64, "n_epochs": 1}',
        "--timesteps", "10000000", "--eval-freq", "0", "--eval-episodes", "1",
        "--out", str(out), "--quiet",
    ]  # fmt: skip
    assert train_main(argv) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["train"]["max_wall_time"] == 0.5
    assert config["train"]["budget_end"] == "terminal" and config["budget_end"] == "terminal"
    assert config["stopped_by_wall_clock"] is True
    assert 0 < config["timesteps"] < 10_000_000
    assert config["final_eval"]["episodes"] == 1


def _evaluations(path, rows):
    evals = [
        {"timesteps": t, "wins": w, "episodes": n, "win_rate": w / n, "train_win_rate": tr}
        for t, w, n, tr in rows
    ]
    path.mkdir()
    (path / "evaluations.json").write_text(json.dumps({"evaluations": evals}))


def test_load_curve_and_its_intervals(tmp_path):
    _evaluations(tmp_path / "a", [(1000, 0, 50, None), (2000, 25, 50, 0.1), (3000, 50, 50, 0.4)])
    curve = load_curve(tmp_path / "a", "A")
    assert curve.label == "A"
    np.testing.assert_array_equal(curve.timesteps, [1000, 2000, 3000])
    np.testing.assert_allclose(curve.win_rate, [0.0, 0.5, 1.0])
    assert np.isnan(curve.train_win_rate[0]) and curve.train_win_rate[2] == 0.4
    low, high = curve.interval()
    for k, (lo, hi) in enumerate(zip(low, high, strict=True)):
        assert (lo, hi) == pytest.approx(clopper_pearson(int(curve.wins[k]), 50))
    assert load_curve(tmp_path / "a" / "evaluations.json").label == "a"


def test_load_curve_refuses_bad_files(tmp_path):
    with pytest.raises(ValueError, match="no evaluations.json"):
        load_curve(tmp_path / "missing")
    _evaluations(tmp_path / "empty", [])
    with pytest.raises(ValueError, match="no evaluation"):
        load_curve(tmp_path / "empty")
    _evaluations(tmp_path / "bad", [(1000, 60, 50, None)])
    with pytest.raises(ValueError, match="wins must be in"):
        load_curve(tmp_path / "bad")


def test_plot_curves_writes_the_figure(tmp_path):
    pytest.importorskip("matplotlib")
    _evaluations(tmp_path / "a", [(1000, 0, 50, None), (2000, 40, 50, 0.2)])
    curve = load_curve(tmp_path / "a", "A")
    out = plot_curves([curve], tmp_path / "fig" / "curve.png", target={"A": 0.9})
    assert out.is_file() and out.stat().st_size > 0
    with pytest.raises(ValueError, match="suffix"):
        plot_curves([curve], tmp_path / "curve")
    with pytest.raises(ValueError, match="at least one"):
        plot_curves([], tmp_path / "curve.png")
    with pytest.raises(ValueError, match="target"):
        plot_curves([curve], tmp_path / "c.png", target={"A": 90})
