"""Stable-Baselines3 callbacks of the training runs.

* :class:`WinRateCallback` — logs the learner's win rate (from ``info["outcome"]``)
  of the training episodes and of periodic deterministic evaluations
  (:func:`train.evaluation.evaluate`), keeps the best model by evaluation win rate,
  and writes ``evaluations.json``.
* :class:`TqdmCallback` — a tqdm progress bar over the timesteps.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from train.evaluation import evaluate, learner_won

__all__ = ["TqdmCallback", "WallClockLimit", "WinRateCallback"]


class WinRateCallback(BaseCallback):
    """Win rates while learning: of the training episodes and of periodic evaluations.

    Logs ``rollout/win_rate`` (the learner's side, over the last ``window`` finished
    training episodes) at every rollout, and every ``eval_freq`` timesteps (and at the
    end of training) runs :func:`evaluate` on ``eval_env`` and logs ``eval/win_rate``,
    ``eval/mean_reward``, ``eval/mean_length``, ``eval/mean_convergence``. The model
    with the best evaluation win rate (ties: the higher mean reward) is saved as
    ``best_model.zip`` in ``out``, and the history as ``evaluations.json``.

    Parameters
    ----------
    role : {"controller", "attacker"}
    eval_env : gymnasium.Env or None
    eval_freq : int
        Timesteps between evaluations (0: only at the end).
    eval_episodes : int
    out : path-like or None
        Where ``best_model.zip`` and ``evaluations.json`` go (None: not saved).
    window : int
        Training episodes in the running win rate.
    action_scale : float
        As :class:`~train.config.TrainConfig` (applied to the model's actions in evaluation).
    """

    def __init__(
        self,
        role: str,
        eval_env: gym.Env | None = None,
        eval_freq: int = 0,
        eval_episodes: int = 0,
        out: str | os.PathLike[str] | None = None,
        window: int = 100,
        action_scale: float = 1.0,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.role = role
        self.action_scale = action_scale
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.eval_episodes = eval_episodes if eval_env is not None else 0
        self.out = None if out is None else Path(out)
        self.recent: deque[bool] = deque(maxlen=window)
        self.train_episodes = 0
        self.train_wins = 0
        self.history: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self._next_eval = eval_freq if eval_freq > 0 else math.inf
        self._start = time.perf_counter()

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        infos = self.locals.get("infos")
        if dones is not None and infos is not None:
            for done, info in zip(dones, infos, strict=False):
                if done:
                    won = learner_won(info, self.role)
                    self.recent.append(won)
                    self.train_episodes += 1
                    self.train_wins += won
        if self.num_timesteps >= self._next_eval:
            while self._next_eval <= self.num_timesteps:
                self._next_eval += self.eval_freq
            self._evaluate()
        return True

    def _on_rollout_end(self) -> None:
        if self.recent:
            self.logger.record("rollout/win_rate", float(np.mean(self.recent)))
        self.logger.record("rollout/episodes", self.train_episodes)

    def _on_training_end(self) -> None:
        if self.eval_episodes and (
            not self.history or self.history[-1]["timesteps"] != self.num_timesteps
        ):
            self._evaluate()
        self._write()

    def _evaluate(self) -> None:
        if not self.eval_episodes:
            return
        stats = evaluate(
            self.model, self.eval_env, self.eval_episodes, action_scale=self.action_scale
        )
        stats["timesteps"] = int(self.num_timesteps)
        stats["wall_time"] = time.perf_counter() - self._start
        stats["train_win_rate"] = float(np.mean(self.recent)) if self.recent else None
        self.history.append(stats)
        for key in ("win_rate", "mean_reward", "mean_length", "mean_convergence", "mean_final_J"):
            if stats[key] is not None:
                self.logger.record(f"eval/{key}", stats[key])
        self.logger.dump(self.num_timesteps)
        better = self.best is None or (stats["win_rate"], stats["mean_reward"]) > (
            self.best["win_rate"],
            self.best["mean_reward"],
        )
        if better:
            self.best = stats
            if self.out is not None:
                self.model.save(self.out / "best_model.zip")
        self._write()

    def _write(self) -> None:
        if self.out is None:
            return
        data = {"role": self.role, "evaluations": self.history, "best": self.best}
        (self.out / "evaluations.json").write_text(json.dumps(data, indent=2) + "\n")


class TqdmCallback(BaseCallback):
    """A tqdm progress bar over the timesteps (SB3's own needs ``rich``)."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total = total
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, unit="step", dynamic_ncols=True)

    def _on_step(self) -> bool:
        self.bar.update(self.model.n_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class WallClockLimit(BaseCallback):
    """Stop learning once ``limit`` seconds have passed since ``learn`` started.

    SB3 then ends ``learn`` as at its last timestep (the other callbacks' training-end
    hooks run: the final evaluation of :class:`WinRateCallback`), so a run keeps what
    it learned within the limit.

    Parameters
    ----------
    limit : float
        Seconds, ``> 0``.
    """

    def __init__(self, limit: float, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(limit, bool) or not isinstance(limit, int | float) or not limit > 0:
            raise ValueError(f"limit must be a number of seconds > 0, got {limit!r}")
        self.limit = float(limit)
        self._start = time.perf_counter()
        #: Whether the limit stopped the run.
        self.stopped = False

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        if time.perf_counter() - self._start < self.limit:
            return True
        self.stopped = True
        return False
