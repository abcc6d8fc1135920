"""Reinforcement-learning baselines: Stable-Baselines3 controllers and attackers.

* :mod:`train.common` — the training configuration (:class:`~train.common.TrainConfig`),
  building SB3 vector environments from the Gymnasium ids (including the adapter
  :class:`~train.common.GymnasiumVecEnv` from a :class:`gymnasium.vector.VectorEnv`),
  the win-rate evaluation callback, :func:`~train.common.train` (saves ``model.zip``
  and ``config.json``) and the shared command-line flags;
* :mod:`train.train_controller` / :mod:`train.train_attacker` — the two single-agent
  scripts (``python -m train.train_controller ...`` = ``vformation train controller
  ...``);
* :mod:`train.selfplay` — alternating training of a controller and an attacker on the
  two-player PettingZoo game.

Trained models play through :class:`agents.sb3.SB3Player` (``sb3:PATH`` in the
registry, the CLI and the SMC harness). See ``docs/rl.md``.
"""
