"""PPO on the compiled vector environment without SB3's per-environment bookkeeping.

:class:`BatchedPPO` runs Stable-Baselines3's PPO — its policy, its optimiser, its
update rule and its hyper-parameters, read from a :class:`~stable_baselines3.PPO`
model — on a :class:`~vformation_env.vector_env.FlockVectorEnv` in
``AutoresetMode.SAME_STEP``, with every per-step quantity kept as ``(n_steps, K)``
arrays. What it leaves out is what costs on the vector path: SB3's ``VecEnv``
adapter (``K`` info dicts per step), the per-sample rollout buffer copies and the
``Distribution`` objects built per minibatch. The model it trains is the SB3 model it
was given, so ``model.save`` writes an ordinary PPO ``model.zip`` that
:class:`agents.sb3.SB3Player` loads.

The same algorithm, step for step:

* rollouts: ``n_steps`` steps of the ``K`` flocks, actions sampled from the policy's
  diagonal Gaussian, clipped into the action box for the environment (the unclipped
  action is stored), multiplied by ``action_scale`` (:class:`train.wrappers.ScaleAction`);
* the end of a game's budget: with ``budget_end="terminal"`` a termination
  (:class:`train.wrappers.BudgetEndIsTerminal`), with ``"bootstrap"`` SB3's
  ``gamma * V(final observation)`` added to the last reward (one batched value call);
* GAE(``gamma``, ``gae_lambda``) as ``RolloutBuffer.compute_returns_and_advantage``;
* ``n_epochs`` passes over the rollout in minibatches of ``batch_size`` drawn by
  ``np.random.permutation`` of the samples flattened environment-major (as
  ``RolloutBuffer.get``), each the clipped surrogate with per-minibatch advantage
  normalisation, the (optionally clipped) value loss, the entropy term, gradient
  clipping at ``max_grad_norm`` and one optimiser step, ``target_kl`` early stopping;
  the learning rate and clip range follow the model's schedules.

``tests/test_batched_ppo.py`` checks one update against ``PPO.train`` on the same
rollout. The optimiser is rebuilt as torch's fused Adam with SB3's arguments (the same
arithmetic, one kernel per step instead of one per tensor) when the policy's is Adam.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import explained_variance

__all__ = ["BatchedPPO", "Rollout"]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class Rollout:
    """One rollout of ``K`` flocks over ``n_steps`` steps, as torch tensors.

    Attributes
    ----------
    obs : Tensor (n_steps, K, obs_dim) float32
    actions : Tensor (n_steps, K, act_dim) float32
        Sampled, before clipping.
    rewards, values, log_probs : Tensor (n_steps, K) float32
    episode_starts : Tensor (n_steps, K) float32
        1 where the observation is the first of an episode.
    advantages, returns : Tensor (n_steps, K) float32
        Filled by :meth:`compute_returns`.
    """

    def __init__(self, n_steps: int, n_envs: int, obs_dim: int, act_dim: int) -> None:
        shape = (n_steps, n_envs)
        self.n_steps, self.n_envs = n_steps, n_envs
        self.obs = torch.zeros((*shape, obs_dim))
        self.actions = torch.zeros((*shape, act_dim))
        self.rewards = torch.zeros(shape)
        self.values = torch.zeros(shape)
        self.log_probs = torch.zeros(shape)
        self.episode_starts = torch.zeros(shape)
        self.advantages = torch.zeros(shape)
        self.returns = torch.zeros(shape)

    def compute_returns(
        self, last_values: torch.Tensor, dones: torch.Tensor, gamma: float, gae_lambda: float
    ) -> None:
        """GAE advantages and TD(lambda) returns, as SB3's rollout buffer computes them.

        Parameters
        ----------
        last_values : Tensor (K,)
            The value of the observation after the last step.
        dones : Tensor (K,) float
            1 where the last step ended an episode.
        """
        gae = torch.zeros(self.n_envs)
        for step in reversed(range(self.n_steps)):
            if step == self.n_steps - 1:
                non_terminal = 1.0 - dones
                next_values = last_values
            else:
                non_terminal = 1.0 - self.episode_starts[step + 1]
                next_values = self.values[step + 1]
            delta = self.rewards[step] + gamma * next_values * non_terminal - self.values[step]
            gae = delta + gamma * gae_lambda * non_terminal * gae
            self.advantages[step] = gae
        self.returns = self.advantages + self.values

    def flat(self) -> dict[str, torch.Tensor]:
        """The samples flattened environment-major (``k * n_steps + t``), as
        ``RolloutBuffer.get`` orders them."""
        n = self.n_steps * self.n_envs

        def flatten(x: torch.Tensor) -> torch.Tensor:
            return x.transpose(0, 1).reshape(n, *x.shape[2:])

        return {
            "obs": flatten(self.obs),
            "actions": flatten(self.actions),
            "values": flatten(self.values),
            "log_probs": flatten(self.log_probs),
            "advantages": flatten(self.advantages),
            "returns": flatten(self.returns),
        }


class BatchedPPO:
    """Train an SB3 ``PPO`` model on a SAME_STEP vector environment (module docstring).

    Parameters
    ----------
    model : stable_baselines3.PPO
        Its policy (a Box-action ``ActorCriticPolicy`` without gSDE) is trained in place;
        its ``n_steps``, ``batch_size``, ``n_epochs``, ``gamma``, ``gae_lambda``,
        ``clip_range``, ``clip_range_vf``, ``normalize_advantage``, ``ent_coef``,
        ``vf_coef``, ``max_grad_norm``, ``target_kl`` and learning-rate schedule are
        used. ``model.num_timesteps`` counts the steps learned from.
    venv : gymnasium.vector.VectorEnv
        ``K`` environments (``K`` must equal ``model.n_envs``) in
        ``AutoresetMode.SAME_STEP``, whose ``step`` takes a ``(K, act_dim)`` array and
        returns ``(K, obs_dim)`` observations, with ``info["final_obs"]`` and
        ``info["final_info"]`` for the finished ones (:class:`FlockVectorEnv` does).
    action_scale : float
        The environment receives ``action_scale * clip(u, low, high)``.
    budget_end : {"terminal", "bootstrap"}
        How a truncation reaches the learner (module docstring).
    seed : int or None
        ``venv.reset(seed=seed)`` at the start of :meth:`learn`.

    Raises
    ------
    ValueError
        A model or environment this loop does not run (named in the message).
    """

    def __init__(
        self,
        model: PPO,
        venv: Any,
        *,
        action_scale: float = 1.0,
        budget_end: str = "terminal",
        seed: int | None = None,
    ) -> None:
        if not isinstance(model, PPO):
            raise ValueError(f"model must be a stable_baselines3 PPO, got {type(model).__name__}")
        if model.use_sde:
            raise ValueError("BatchedPPO does not run gSDE (use_sde=True); use the SB3 learner")
        if not isinstance(model.action_space, spaces.Box):
            raise ValueError(f"BatchedPPO needs a Box action space, got {model.action_space}")
        if not isinstance(model.observation_space, spaces.Box):
            raise ValueError(
                f"BatchedPPO needs a Box observation space, got {model.observation_space}"
            )
        mode = venv.metadata.get("autoreset_mode")
        if AutoresetMode(mode) != AutoresetMode.SAME_STEP:
            raise ValueError(f"venv must reset in AutoresetMode.SAME_STEP, got {mode!r}")
        if venv.num_envs != model.n_envs:
            raise ValueError(f"venv has {venv.num_envs} environments but the model {model.n_envs}")
        if budget_end not in ("terminal", "bootstrap"):
            raise ValueError(f"budget_end must be 'terminal' or 'bootstrap', got {budget_end!r}")
        if (
            isinstance(action_scale, bool)
            or not isinstance(action_scale, int | float)
            or not 0 < action_scale <= 1
        ):
            raise ValueError(f"action_scale must be a number in (0, 1], got {action_scale!r}")
        self.model = model
        self.venv = venv
        #: The side the learner plays: its wins are the episodes this side won.
        self.role = getattr(venv, "agent_side", None) or "controller"
        self.action_scale = float(action_scale)
        self.budget_end = budget_end
        self.seed = seed
        policy = model.policy
        if type(policy.optimizer) is torch.optim.Adam:
            # SB3's Adam, fused: the same update, one call for all the tensors
            group = policy.optimizer.param_groups[0]
            policy.optimizer = torch.optim.Adam(
                policy.parameters(),
                lr=group["lr"],
                betas=group["betas"],
                eps=group["eps"],
                weight_decay=group["weight_decay"],
                fused=True,
            )
        self._low = torch.as_tensor(model.action_space.low, dtype=torch.float32)
        self._high = torch.as_tensor(model.action_space.high, dtype=torch.float32)
        obs_dim = int(np.prod(model.observation_space.shape))
        act_dim = int(np.prod(model.action_space.shape))
        self.rollout = Rollout(model.n_steps, model.n_envs, obs_dim, act_dim)
        self._params = list(policy.parameters())
        #: Episodes finished while learning, and how many the learner won.
        self.episodes = 0
        self.wins = 0
        self._returns = np.zeros(model.n_envs)
        self._recent_returns: deque[float] = deque(maxlen=100)
        self._recent_lengths: deque[int] = deque(maxlen=100)
        self._lengths = np.zeros(model.n_envs, dtype=np.int64)

    # ------------------------------------------------------------------ the policy
    def _heads(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The Gaussian's mean ``(n, act_dim)`` and the value ``(n,)`` of ``obs``."""
        policy = self.model.policy
        features = policy.extract_features(obs)
        if policy.share_features_extractor:
            latent_pi, latent_vf = policy.mlp_extractor(features)
        else:
            pi_features, vf_features = features
            latent_pi = policy.mlp_extractor.forward_actor(pi_features)
            latent_vf = policy.mlp_extractor.forward_critic(vf_features)
        return policy.action_net(latent_pi), policy.value_net(latent_vf).squeeze(-1)

    def _log_prob(self, actions: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
        """Log-density ``(n,)`` of ``actions`` under ``N(mean, exp(log_std)^2)``."""
        log_std = self.model.policy.log_std
        z = (actions - mean) * torch.exp(-log_std)
        return -0.5 * (z * z).sum(-1) - (log_std.sum() + _HALF_LOG_2PI * mean.shape[-1])

    def _entropy(self) -> torch.Tensor:
        """Entropy of the policy's Gaussian (the same for every observation)."""
        log_std = self.model.policy.log_std
        return (0.5 + _HALF_LOG_2PI + log_std).sum()

    # ------------------------------------------------------------------ rollouts
    def reset(self) -> None:
        """Start every environment (``venv.reset(seed=seed)``) and the episode books."""
        self._last_obs, _ = self.venv.reset(seed=self.seed)
        self._last_starts = np.ones(self.model.n_envs, dtype=np.float32)
        self._returns[:] = 0.0
        self._lengths[:] = 0

    def collect_rollout(self, callback: BaseCallback | None = None) -> bool:
        """Fill :attr:`rollout` with ``n_steps`` steps of every environment, with its
        advantages and returns (call :meth:`reset` once first). Returns False when a
        callback asked to stop (the rollout is then incomplete)."""
        model, venv, buf = self.model, self.venv, self.rollout
        policy = model.policy
        policy.set_training_mode(False)
        std = torch.exp(policy.log_std.detach())
        if callback is not None:
            callback.on_rollout_start()
        for step in range(model.n_steps):
            obs = torch.as_tensor(self._last_obs, dtype=torch.float32)
            with torch.no_grad():
                mean, values = self._heads(obs)
                actions = mean + std * torch.randn_like(mean)
                log_probs = self._log_prob(actions, mean)
            clipped = torch.clamp(actions, self._low, self._high)
            env_actions = clipped.numpy()
            if self.action_scale != 1.0:
                env_actions = env_actions * np.float32(self.action_scale)
            new_obs, rewards, terminated, truncated, infos = venv.step(env_actions)
            model.num_timesteps += venv.num_envs
            rewards = np.asarray(rewards, dtype=np.float64)
            done = np.logical_or(terminated, truncated)
            self._returns += rewards
            self._lengths += 1
            if self.budget_end == "bootstrap" and truncated.any():
                cut = np.flatnonzero(truncated & ~terminated)
                if cut.size:
                    final = np.stack(infos["final_obs"][cut]).astype(np.float32)
                    with torch.no_grad():
                        final_values = self._heads(torch.as_tensor(final))[1].numpy()
                    rewards = rewards.copy()
                    rewards[cut] += model.gamma * final_values
            buf.obs[step] = obs
            buf.actions[step] = actions
            buf.rewards[step] = torch.as_tensor(rewards, dtype=torch.float32)
            buf.episode_starts[step] = torch.as_tensor(self._last_starts)
            buf.values[step] = values
            buf.log_probs[step] = log_probs
            finished = np.flatnonzero(done)
            outcomes = self._finish(finished, infos) if finished.size else []
            self._last_obs = new_obs
            self._last_starts = done.astype(np.float32)
            if callback is not None:
                callback.update_locals(
                    {
                        "dones": np.ones(len(outcomes), dtype=bool),
                        "infos": [{"outcome": o} for o in outcomes],
                    }
                )
                if not callback.on_step():
                    return False
        with torch.no_grad():
            last_values = self._heads(torch.as_tensor(self._last_obs, dtype=torch.float32))[1]
        buf.compute_returns(
            last_values, torch.as_tensor(self._last_starts), model.gamma, model.gae_lambda
        )
        if callback is not None:
            callback.update_locals({"dones": np.zeros(0, dtype=bool), "infos": []})
            callback.on_rollout_end()
        return True

    def _finish(self, finished: np.ndarray, infos: dict[str, Any]) -> list[str]:
        """Book the episodes that ended in this step; returns their outcomes."""
        outcomes = np.asarray(infos["final_info"]["outcome"])[finished].tolist()
        self.episodes += len(outcomes)
        self.wins += sum(o == self.role for o in outcomes)
        self._recent_returns.extend(self._returns[finished].tolist())
        self._recent_lengths.extend(self._lengths[finished].tolist())
        self._returns[finished] = 0.0
        self._lengths[finished] = 0
        return outcomes

    # ------------------------------------------------------------------ updates
    def update(self) -> dict[str, float]:
        """``n_epochs`` passes of minibatch updates over :attr:`rollout` (as ``PPO.train``).

        Returns
        -------
        dict
            The means SB3 logs under ``train/``: ``entropy_loss``,
            ``policy_gradient_loss``, ``value_loss``, ``approx_kl`` (of the last
            epoch), ``clip_fraction``, ``loss`` (the last minibatch's),
            ``explained_variance``, ``std``, ``clip_range``, ``learning_rate``.
        """
        model = self.model
        policy = model.policy
        policy.set_training_mode(True)
        progress = model._current_progress_remaining
        model._update_learning_rate(policy.optimizer)
        clip = float(model.clip_range(progress))
        clip_vf = None if model.clip_range_vf is None else float(model.clip_range_vf(progress))
        data = self.rollout.flat()
        n = data["obs"].shape[0]
        batch = model.batch_size
        pg, vl, ent, cf = [], [], [], []
        kls: list[torch.Tensor] = []
        loss = torch.zeros(())
        stop = False
        for _epoch in range(model.n_epochs):
            kls = []
            # the global generator, as RolloutBuffer.get (the model's seed seeds it)
            perm = torch.from_numpy(np.random.permutation(n))  # noqa: NPY002
            shuffled = {key: value[perm] for key, value in data.items()}
            for start in range(0, n, batch):
                mb = {key: value[start : start + batch] for key, value in shuffled.items()}
                mean, values = self._heads(mb["obs"])
                log_prob = self._log_prob(mb["actions"], mean)
                adv = mb["advantages"]
                if model.normalize_advantage and len(adv) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                log_ratio = log_prob - mb["log_probs"]
                ratio = torch.exp(log_ratio)
                policy_loss = -torch.min(
                    adv * ratio, adv * torch.clamp(ratio, 1 - clip, 1 + clip)
                ).mean()
                if clip_vf is not None:
                    old = mb["values"]
                    values = old + torch.clamp(values - old, -clip_vf, clip_vf)
                value_loss = torch.mean((mb["returns"] - values) ** 2)
                entropy_loss = -self._entropy()
                loss = policy_loss + model.ent_coef * entropy_loss + model.vf_coef * value_loss
                with torch.no_grad():
                    kl = torch.mean(torch.exp(log_ratio) - 1 - log_ratio)
                    pg.append(policy_loss.detach())
                    vl.append(value_loss.detach())
                    ent.append(entropy_loss.detach())
                    cf.append(torch.mean((torch.abs(ratio - 1) > clip).float()))
                    kls.append(kl)
                if model.target_kl is not None and float(kl) > 1.5 * model.target_kl:
                    stop = True
                    break
                policy.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self._params, model.max_grad_norm, foreach=True)
                policy.optimizer.step()
            model._n_updates += 1
            if stop:
                break

        def avg(xs: list[torch.Tensor]) -> float:
            return float(torch.stack(xs).mean()) if xs else float("nan")

        return {
            "entropy_loss": avg(ent),
            "policy_gradient_loss": avg(pg),
            "value_loss": avg(vl),
            "approx_kl": avg(kls),
            "clip_fraction": avg(cf),
            "loss": float(loss.detach()),
            "explained_variance": float(
                explained_variance(
                    self.rollout.values.flatten().numpy(), self.rollout.returns.flatten().numpy()
                )
            ),
            "std": float(torch.exp(policy.log_std.detach()).mean()),
            "clip_range": clip,
            "learning_rate": float(policy.optimizer.param_groups[0]["lr"]),
        }

    # ------------------------------------------------------------------ learning
    def learn(
        self,
        total_timesteps: int,
        callback: BaseCallback | None = None,
        log_interval: int = 10,
    ) -> PPO:
        """Collect rollouts and update until ``total_timesteps`` steps (or a callback's
        stop); returns the model.

        ``callback`` is an SB3 callback (e.g. a ``CallbackList``): it gets
        ``on_training_start``, ``on_rollout_start``/``end`` and an ``on_step`` per
        vector step, whose ``locals`` hold ``dones`` and ``infos`` for the episodes that
        finished in that step only (each info ``{"outcome": ...}``). The model's
        logger gets SB3's ``train/``, ``rollout/`` and ``time/`` keys every
        ``log_interval`` iterations.
        """
        model = self.model
        if (
            isinstance(total_timesteps, bool)
            or not isinstance(total_timesteps, int)
            or (total_timesteps < 1)
        ):
            raise ValueError(f"total_timesteps must be an integer >= 1, got {total_timesteps!r}")
        if getattr(model, "_logger", None) is None:  # set_logger not called: log nowhere
            model.set_logger(Logger(folder=None, output_formats=[]))
        model._total_timesteps = total_timesteps
        model.num_timesteps = 0
        model._num_timesteps_at_start = 0
        model._current_progress_remaining = 1.0
        self.reset()
        start = time.perf_counter()
        if callback is not None:
            callback.init_callback(model)
            callback.on_training_start(locals(), globals())
        iteration = 0
        while model.num_timesteps < total_timesteps:
            if not self.collect_rollout(callback):
                break
            iteration += 1
            model._current_progress_remaining = 1.0 - model.num_timesteps / total_timesteps
            stats = self.update()
            if log_interval and iteration % log_interval == 0:
                self._log(stats, iteration, time.perf_counter() - start)
        if callback is not None:
            callback.on_training_end()
        return model

    def _log(self, stats: dict[str, float], iteration: int, elapsed: float) -> None:
        logger = self.model.logger
        for key, value in stats.items():
            logger.record(f"train/{key}", value)
        logger.record("train/n_updates", self.model._n_updates, exclude="tensorboard")
        if self._recent_returns:
            logger.record("rollout/ep_rew_mean", float(np.mean(self._recent_returns)))
            logger.record("rollout/ep_len_mean", float(np.mean(self._recent_lengths)))
        logger.record("time/iterations", iteration, exclude="tensorboard")
        logger.record("time/fps", int(self.model.num_timesteps / max(elapsed, 1e-9)))
        logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        logger.record("time/total_timesteps", self.model.num_timesteps, exclude="tensorboard")
        logger.dump(step=self.model.num_timesteps)
