"""Training one side: :func:`train` runs a :class:`~train.config.TrainConfig` and saves
``model.zip``, ``config.json``, ``evaluations.json``, ``best_model.zip`` and SB3's
``progress.csv``; :func:`run_from_args` / :func:`main_for` are its command line
(``vformation train controller|attacker``, :mod:`train.train_controller`,
:mod:`train.train_attacker`; the flags are :func:`train.flags.add_train_arguments`).

:func:`make_model` and :func:`torch_threads` are shared with :mod:`train.selfplay`.

:class:`TimeoutBootstrap` (always the last callback of :func:`train`) does SB3's value
bootstrap of truncated episodes in one batched call per step, which the vector path
(:func:`train.vec_env.make_vec_env`, ``vec_env="vector"``) needs to be fast.

Every model learns on the environments' learning view (``obs_mode="relative"``,
``action_mode="normalized"``; :data:`agents.sb3.LEARNING_VIEW`), which
:class:`agents.sb3.SB3Player` reproduces from the full observation.
"""

from __future__ import annotations

import argparse
import inspect
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure, make_output_format
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from agents.sb3 import CONFIG_NAME, load_config, resolve_model_path
from train.batched_ppo import BatchedPPO
from train.callbacks import TqdmCallback, WallClockLimit, WinRateCallback
from train.config import TrainConfig, model_config, refuse_saved, versions, write_config
from train.flags import add_train_arguments
from train.vec_env import GymnasiumVecEnv, env_role, make_env, make_vec_env, make_vector_env
from train.wrappers import wrap_for_training
from vformation.envs import has_vector_env
from vformation_env.mixed_vector_env import MixedVectorEnv

__all__ = [
    "ALGO_CLASSES",
    "TimeoutBootstrap",
    "config_from_args",
    "main_for",
    "make_model",
    "run_from_args",
    "torch_threads",
    "train",
]

#: Where a fine-tuned per-bird actor is saved in the output directory (``nn:OUT/actor``).
ACTOR_NAME = "actor"

#: The SB3 algorithm of each ``algo``.
ALGO_CLASSES: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}


def make_model(
    algo: str,
    venv: VecEnv,
    *,
    seed: int,
    device: str = "cpu",
    verbose: int = 0,
    policy_kwargs: Mapping[str, Any] | None = None,
    policy: str | type = "MlpPolicy",
    **algo_kwargs: Any,
) -> BaseAlgorithm:
    """A fresh model of ``algo`` on ``venv`` (``algo_kwargs``: the algorithm's
    hyper-parameters, e.g. :meth:`TrainConfig.algo_kwargs`; ``policy``: SB3's
    ``MlpPolicy`` unless told otherwise)."""
    return ALGO_CLASSES[algo](
        policy,
        venv,
        seed=seed,
        device=device,
        verbose=verbose,
        policy_kwargs=dict(policy_kwargs or {}) or None,
        **algo_kwargs,
    )


class TimeoutBootstrap(BaseCallback):
    """SB3's value bootstrap of truncated episodes, batched: one forward pass per step.

    An on-policy algorithm adds ``gamma * V(terminal_observation)`` to the reward of
    every environment whose episode was truncated (``info["TimeLimit.truncated"]``),
    with one value call *per environment*: with 1,024 flocks and 40-step games about
    25 calls per step, which costs more than the compiled step itself. This callback
    does the same addition in :meth:`_on_step` (which SB3 calls after ``env.step`` and
    before its own loop) for all of them in one call, on the ``rewards`` array the
    algorithm then stores, and clears their ``"TimeLimit.truncated"`` so that SB3's
    loop skips them. Put it *last* in the callback list (the callbacks before it see
    the flags unchanged). Off-policy algorithms (SAC), whose replay buffer reads the
    flag, are left alone.
    """

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        #: Truncated episodes bootstrapped, and the value calls made for them.
        self.bootstrapped = 0
        self.calls = 0

    def _init_callback(self) -> None:
        self.active = isinstance(self.model, OnPolicyAlgorithm)

    def _on_step(self) -> bool:
        if not self.active:
            return True
        dones = self.locals["dones"]
        infos = self.locals["infos"]
        rewards = self.locals["rewards"]
        idx = [
            i
            for i in np.flatnonzero(dones).tolist()
            if infos[i].get("TimeLimit.truncated", False)
            and infos[i].get("terminal_observation") is not None
        ]
        if not idx:
            return True
        first = infos[idx[0]]["terminal_observation"]
        if isinstance(first, Mapping):
            batch: Any = {
                k: np.stack([infos[i]["terminal_observation"][k] for i in idx]) for k in first
            }
        else:
            batch = np.stack([infos[i]["terminal_observation"] for i in idx])
        policy = self.model.policy
        obs, _ = policy.obs_to_tensor(batch)
        with torch.no_grad():
            values = policy.predict_values(obs).cpu().numpy().reshape(-1)
        rewards[idx] += self.model.gamma * values.astype(rewards.dtype, copy=False)
        for i in idx:
            infos[i]["TimeLimit.truncated"] = False
        self.bootstrapped += len(idx)
        self.calls += 1
        return True


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """``torch.set_num_threads(n)`` inside the block, the previous number after it."""
    threads = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def train(
    config: TrainConfig,
    out: str | os.PathLike[str],
    *,
    progress_bar: bool = False,
    tensorboard: str | os.PathLike[str] | None = None,
    verbose: int = 1,
    log_interval: int = 10,
    overwrite: bool = True,
) -> dict[str, Any]:
    """Train ``config`` and save ``model.zip``, ``config.json`` and ``evaluations.json``.

    Parameters
    ----------
    config : TrainConfig
    out : path-like
        Output directory (created). It also receives SB3's ``progress.csv`` and
        ``best_model.zip`` (best evaluation win rate).
    progress_bar : bool
        A tqdm bar on stderr.
    tensorboard : path-like, optional
        Also log for TensorBoard into this directory.
    verbose : int
        SB3 verbosity (1: the logger's tables on stdout).
    log_interval : int
        PPO: log every ``log_interval`` rollouts; SAC: every ``log_interval`` episodes.
    overwrite : bool
        With ``False``, an ``out`` that already holds a ``model.zip`` or a
        ``config.json`` is refused (ValueError) before anything is trained or written.

    Returns
    -------
    dict
        The content of ``config.json``: the model's description (role, algo, game,
        view, shapes), ``train`` (:meth:`TrainConfig.to_dict`), ``hyperparams``
        (resolved), ``vec_env`` (resolved), ``wall_time``, ``timesteps_per_second``,
        ``final_eval``, ``best_eval``, ``versions``.
    """
    out = Path(out)
    if not overwrite:
        refuse_saved(out, (out / "model.zip", out / CONFIG_NAME), "a saved model")
    out.mkdir(parents=True, exist_ok=True)
    with torch_threads(config.torch_threads):
        eval_env = make_env(config.env_id, config.env_kwargs)
        role = env_role(eval_env)
        if role != config.role:  # the ids' sides are fixed; guard against a mismatch
            raise ValueError(f"{config.env_id} is a {role} environment")
        batched = config.learner == "batched"
        if batched:
            # the SB3 model is built on an adapter it never steps: BatchedPPO steps gvec
            gvec = make_vector_env(config.env_id, config.env_kwargs, config.n_envs)
            if config.mix:
                gvec = MixedVectorEnv(
                    [gvec]
                    + [
                        make_vector_env(m["env_id"], m["env_kwargs"], m["n_envs"])
                        for m in config.mix
                    ]
                )
            venv, kind = GymnasiumVecEnv(gvec, info_keys=()), "vector"
        else:
            venv, kind = make_vec_env(
                config.env_id, config.env_kwargs, config.n_envs, config.vec_env
            )
            venv = wrap_for_training(
                venv,
                role,
                reward=config.reward,
                reward_eps=config.reward_eps,
                action_scale=config.action_scale,
                budget_end=config.budget_end,
            )
        venv.seed(config.seed)
        algo_kwargs = config.algo_kwargs(kind)
        policy_kwargs = dict(config.policy_kwargs)
        policy: str | type = "MlpPolicy"
        init_state = None
        if config.init_from is not None:
            from agents.neural_sb3 import PerBirdActorCriticPolicy, actor_spec

            spec, init_state = actor_spec(config.init_from)
            rho = float(eval_env.unwrapped.game_spec.flock.rho)
            if spec["rho"] != rho:
                raise ValueError(
                    f"init_from: {config.init_from} was trained with rho = {spec['rho']}, "
                    f"the environment has rho = {rho}"
                )
            policy, policy_kwargs["actor"] = PerBirdActorCriticPolicy, spec
        resumed, before = None, 0
        if config.resume_from is not None:
            model, resumed = _resume(config, venv, eval_env, verbose)
            before = int(resumed.get("timesteps_total", resumed["timesteps"]))
            algo_kwargs = {**resumed.get("hyperparams", {}), **config.hyperparams}
        else:
            model = make_model(
                config.algo,
                venv,
                seed=config.seed,
                device=config.device,
                verbose=verbose,
                policy_kwargs=policy_kwargs,
                policy=policy,
                **algo_kwargs,
            )
        if init_state is not None:
            model.policy.per_bird.load_state_dict(init_state)
        formats = ["csv"] + (["stdout"] if verbose else [])
        logger = configure(str(out), formats)
        if tensorboard is not None:
            tb_dir = Path(tensorboard) / out.name
            logger.output_formats.append(make_output_format("tensorboard", str(tb_dir)))
        model.set_logger(logger)
        win = WinRateCallback(
            role,
            eval_env,
            config.eval_freq,
            config.eval_episodes,
            out,
            action_scale=config.action_scale,
            verbose=verbose,
        )
        callbacks: list[Any] = [win]
        if progress_bar:
            callbacks.append(TqdmCallback(config.timesteps))
        clock = None
        if config.max_wall_time is not None:
            clock = WallClockLimit(config.max_wall_time)
            callbacks.append(clock)
        if config.budget_end == "bootstrap" and not batched:
            callbacks.append(TimeoutBootstrap())  # last: it clears the flags it served
        start = time.perf_counter()
        learn = model.learn
        if batched:
            learn = BatchedPPO(
                model,
                gvec,
                action_scale=config.action_scale,
                budget_end=config.budget_end,
                seed=config.seed,
            ).learn
        learn(config.timesteps, callback=CallbackList(callbacks), log_interval=log_interval)
        wall = time.perf_counter() - start
        model.save(out / "model.zip")
        actor_dir = None
        if config.init_from is not None or (resumed or {}).get("actor"):
            from agents.neural_sb3 import export_actor

            actor_dir = ACTOR_NAME
            export_actor(
                model.policy,
                out / ACTOR_NAME,
                extra={
                    "fine_tuned_from": str(config.init_from or resumed["init_from"]),
                    "train": config.to_dict(),
                    "timesteps": int(model.num_timesteps),
                },
            )
        venv.close()
        data = model_config(
            role,
            config.algo,
            eval_env.unwrapped.game_spec,
            eval_env.observation_space,
            eval_env.action_space,
            config.env_id,
            config.env_kwargs,
            train=config.to_dict(),
            hyperparams=algo_kwargs,
            policy_kwargs=dict(config.policy_kwargs),
            action_scale=config.action_scale,
            reward=config.reward,
            budget_end=config.budget_end,
            learner=config.learner,
            init_from=config.init_from or (resumed or {}).get("init_from"),
            actor=actor_dir,
            resumed_from=config.resume_from,
            timesteps_before=before,
            stopped_by_wall_clock=bool(clock is not None and clock.stopped),
            vec_env=kind,
            timesteps=int(model.num_timesteps),
            timesteps_total=int(model.num_timesteps) + before,
            wall_time=wall,
            timesteps_per_second=model.num_timesteps / wall if wall > 0 else None,
            final_eval=win.history[-1] if win.history else None,
            best_eval=win.best,
            train_episodes=win.train_episodes,
            train_win_rate=win.train_wins / win.train_episodes if win.train_episodes else None,
            versions=versions(),
        )
        eval_env.close()
        write_config(out, data)
        return data


def _resume(
    config: TrainConfig, venv: VecEnv, eval_env: Any, verbose: int
) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """The model saved at ``config.resume_from``, on ``venv``, with ``config.hyperparams``
    set over its own, seeded by ``config.seed``; and its ``config.json``."""
    path, _ = resolve_model_path(config.resume_from)
    saved = load_config(path)
    for name, space in (
        ("observation_shape", eval_env.observation_space),
        ("action_shape", eval_env.action_space),
    ):
        if list(saved.get(name, [])) != list(space.shape):
            raise ValueError(
                f"resume_from {config.resume_from!r}: the saved model's {name} is "
                f"{saved.get(name)} ({saved.get('n_birds')} birds), {config.env_id} with "
                f"these env_kwargs has {list(space.shape)}"
            )
    algo_class = ALGO_CLASSES[config.algo]
    allowed = set(inspect.signature(algo_class.__init__).parameters) - {
        "self",
        "policy",
        "env",
        "policy_kwargs",
        "device",
        "seed",
        "verbose",
    }
    unknown = sorted(set(config.hyperparams) - allowed)
    if unknown:  # SB3's load would set any attribute, a typo included
        raise ValueError(
            f"hyperparams: {unknown} are not {algo_class.__name__} arguments "
            f"(allowed: {sorted(allowed)})"
        )
    model = algo_class.load(path, env=venv, device=config.device, **dict(config.hyperparams))
    model.set_random_seed(config.seed)
    model.verbose = verbose
    return model, saved


# ---------------------------------------------------------------------- command line
def config_from_args(args: argparse.Namespace, role: str) -> TrainConfig:
    """The :class:`TrainConfig` of parsed :func:`add_train_arguments` flags."""
    env_kwargs = dict(args.env_kwargs)
    vec_env = args.vec_env
    if role == "attacker":
        env_kwargs.setdefault("opponent", args.opponent)
        if args.opponent_options:
            env_kwargs.setdefault("opponent_options", dict(args.opponent_options))
        if vec_env is None:
            vec_env = "vector" if has_vector_env(args.env, env_kwargs) else "subproc"
    return TrainConfig(
        env_id=args.env,
        algo=args.algo,
        timesteps=args.timesteps,
        seed=args.seed,
        env_kwargs=env_kwargs,
        n_envs=args.n_envs,
        vec_env=vec_env,
        hyperparams=args.hyperparams,
        policy_kwargs=args.policy_kwargs,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        reward=args.reward,
        reward_eps=args.reward_eps,
        action_scale=args.action_scale,
        budget_end=args.budget_end,
        learner=args.learner,
        init_from=getattr(args, "init_from", None),
        resume_from=args.resume_from,
        mix=tuple(getattr(args, "mix", ())),
        max_wall_time=args.max_wall_time,
        device=args.device,
        torch_threads=args.torch_threads,
    )


def run_from_args(args: argparse.Namespace, role: str) -> int:
    """Train from parsed flags; prints a one-line summary. Returns the exit status."""
    config = config_from_args(args, role)
    data = train(
        config,
        args.out,
        progress_bar=args.progress_bar,
        tensorboard=args.tensorboard,
        verbose=0 if args.quiet else 1,
        overwrite=args.overwrite,
    )
    final = data.get("final_eval") or {}
    rate = final.get("win_rate")
    print(
        f"saved {Path(args.out) / 'model.zip'}: {data['timesteps']} steps in "
        f"{data['wall_time']:.1f} s ({data['timesteps_per_second']:.0f} steps/s, "
        f"{data['vec_env']}); eval win rate "
        + ("n/a" if rate is None else f"{rate:.3f} over {final['episodes']} episodes")
    )
    return 0


def main_for(role: str, argv: Sequence[str] | None, prog: str, description: str) -> int:
    """The ``main`` of :mod:`train.train_controller` / :mod:`train.train_attacker`."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_train_arguments(parser, role)
    args = parser.parse_args(argv)
    return run_from_args(args, role)
