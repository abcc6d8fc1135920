"""Reinforcement-learning baselines: Stable-Baselines3 controllers and attackers.

In the shape of Stable-Baselines3:

* :mod:`train.config` — :class:`~train.config.TrainConfig` (one run, validated), the
  default hyper-parameters, and ``config.json`` beside ``model.zip``;
* :mod:`train.vec_env` — environments from the Gymnasium ids and SB3 ``VecEnv`` s of
  them (:func:`~train.vec_env.make_vec_env`, the adapter
  :class:`~train.vec_env.GymnasiumVecEnv` from a :class:`gymnasium.vector.VectorEnv`,
  the two-player :class:`~train.vec_env.TwoPlayerVecEnv` of self-play);
* :mod:`train.wrappers` — the training-only reward (``log_j``) and action scale;
* :mod:`train.callbacks` — the win-rate callback (periodic evaluation, best model) and
  the progress bar;
* :mod:`train.evaluation` — win rates of a model on an id, or of two players in
  matches;
* :mod:`train.training` — :func:`~train.training.train` (saves ``model.zip`` and
  ``config.json``) and its command line;
* :mod:`train.batched_ppo` — :class:`~train.batched_ppo.BatchedPPO`, SB3's PPO run
  on the compiled vector environment's arrays (``--learner batched``);
* :mod:`train.flags` — the command-line flags (importable without SB3);
* :mod:`train.train_controller` / :mod:`train.train_attacker` — the two single-agent
  scripts (``python -m train.train_controller ...`` = ``vformation train controller
  ...``);
* :mod:`train.selfplay` — alternating training of a controller and an attacker on the
  two-player PettingZoo game.
* :mod:`train.cli` — the ``vformation train`` subcommand, which this package adds to
  the ``vformation`` command through the ``vformation.commands`` entry point (so
  :mod:`vformation` never imports :mod:`train`; see ``docs/model.md``).

Trained models play through :class:`agents.sb3.SB3Player` (``sb3:PATH`` in the
registry, the CLI and the SMC harness). See ``docs/rl.md``.
"""
