"""A warm start for PPO: behaviour cloning of the classical controller (our deviation from the paper).

The paper trains from a random network over 19.2 M steps on 28 cores; these
machines give a few hundred thousand steps per hour.  A fresh network under
PPO's exploration noise here learnt to end its episodes early (the energy term
costs more than its early progress earns) rather than to drive.  So a run may
start lesson 1 from a network that imitates :mod:`xt28_policy.classical`
instead, and PPO then optimises the paper's reward from there:

1. :func:`collect`: roll the classical controller out on the lesson's training
   terrains (one per env, as training does), in parallel processes.  Half the
   episodes add Gaussian noise of ``noise_std`` to the executed action (so the
   data also covers the states a slightly wrong actor reaches, as DART does);
   the label is always the controller's clean action.  Rewards give the
   discounted return-to-go of every step.
2. :func:`pretrain`: fit the SB3 policy's action mean to the labels (MSE) and
   its value head to the returns (MSE), through the shared CNN, with Adam; then
   set the Gaussian's log sigma to ``log_std``.

``xt28-train --init classical`` runs both before lesson 1 and records it in the
run's ``run.json`` and in every exported policy's metadata (``"init"``).
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context

import numpy as np

from xt28_policy.errors import PolicyConfigError, require


@dataclass(frozen=True)
class ImitationConfig:
    """Settings of the behaviour-cloning warm start.

    Attributes:
        steps: control steps of classical rollouts to collect.
        noise_std: std of the Gaussian noise on the executed actions of the noisy half of the episodes.
        epochs: passes over the data.
        batch_size: minibatch size [samples].
        learning_rate: Adam step size.
        value_coef: weight of the value loss against the action loss.
        log_std: the policy's log sigma after pretraining (PPO explores with it).  The paper's reward is very
            sensitive to action noise: the cloned policy's return on a lesson-1 training terrain was +45
            deterministic, +7 with sigma 0.05, -12 with sigma 0.1 and -31 with sigma 0.2 (energy and the two
            slip products); with a negative return, ending the episode early is what PPO learns.  Hence 0.05.
        gamma: discount of the value targets (PPO's).
    """

    steps: int = 60_000
    noise_std: float = 0.2
    epochs: int = 12
    batch_size: int = 256
    learning_rate: float = 1e-3
    value_coef: float = 0.5
    log_std: float = -3.0
    gamma: float = 0.99

    def __post_init__(self):
        for name in ("steps", "epochs", "batch_size"):
            v = getattr(self, name)
            require(isinstance(v, int) and v > 0, PolicyConfigError, f"imitation {name} must be a positive int, "
                                                                     f"got {v!r}")
        require(self.noise_std >= 0 and self.learning_rate > 0 and 0 < self.gamma <= 1, PolicyConfigError,
                f"imitation noise_std >= 0, learning_rate > 0, gamma in (0, 1] expected, got {self!r}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Demonstrations:
    """Observations (n, 634) float32, the teacher's actions (n, 14) float32, discounted returns (n,) float32."""

    obs: np.ndarray
    actions: np.ndarray
    returns: np.ndarray
    episodes: int
    success_rate: float
    normalised_return_mean: float

    def __len__(self) -> int:
        return len(self.obs)


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Return-to-go sum_k gamma^k r_{t+k} of one episode's rewards."""
    out = np.empty(len(rewards), dtype=np.float64)
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        out[t] = acc
    return out


def _collect_worker(args: tuple) -> tuple:
    lesson, terrain_seed, steps, noise_std, gamma, seed = args
    from xt28_policy.classical import ClassicalController
    from xt28_policy.envs import make_env

    env = make_env(lesson, terrain_seed)
    teacher = ClassicalController()
    rng = np.random.default_rng(seed)
    obs_l, act_l, ret_l, ends = [], [], [], []
    episode = 0
    try:
        while sum(len(a) for a in act_l) < steps:
            obs, _ = env.reset(seed=seed * 10_000 + episode)
            noisy = episode % 2 == 1
            o_ep, a_ep, r_ep = [], [], []
            while True:
                label = np.asarray(teacher(obs), dtype=np.float32)
                act = label + rng.normal(0.0, noise_std, label.shape).astype(np.float32) if noisy else label
                o_ep.append(obs)
                a_ep.append(label)
                obs, r, terminated, truncated, info = env.step(np.clip(act, -1.0, 1.0))
                r_ep.append(r)
                if terminated or truncated:
                    break
            obs_l.append(np.asarray(o_ep, dtype=np.float32))
            act_l.append(np.asarray(a_ep, dtype=np.float32))
            ret_l.append(discounted_returns(np.asarray(r_ep), gamma).astype(np.float32))
            ends.append((info["is_success"], info["normalised_return"]))
            episode += 1
    finally:
        env.close()
    return np.concatenate(obs_l), np.concatenate(act_l), np.concatenate(ret_l), ends


class _InProcess:
    """``map`` in this process (one worker: no pool to start)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    @staticmethod
    def map(fn, jobs):
        return map(fn, jobs)


def collect(lesson: int, config: ImitationConfig, n_envs: int, workers: int, seed: int = 0,
            progress: bool = True) -> Demonstrations:
    """Classical rollouts on the training terrains 0..n_envs-1 of ``lesson`` (see the module docstring)."""
    require(isinstance(n_envs, int) and n_envs > 0, PolicyConfigError, f"n_envs must be a positive int, got {n_envs!r}")
    per_env = math.ceil(config.steps / n_envs)
    jobs = [(lesson, i, per_env, config.noise_std, config.gamma, seed * 1000 + i) for i in range(n_envs)]
    t0 = time.monotonic()
    parts = []
    workers = max(1, min(workers, n_envs))
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("forkserver")) if workers > 1 else \
            _InProcess() as ex:
        for k, part in enumerate(ex.map(_collect_worker, jobs), start=1):
            parts.append(part)
            if progress:
                print(f"[imitation] collected terrain {k}/{n_envs} ({len(part[0])} steps, "
                      f"{time.monotonic() - t0:.0f} s)", flush=True)
    ends = [e for part in parts for e in part[3]]
    return Demonstrations(
        obs=np.concatenate([p[0] for p in parts]), actions=np.concatenate([p[1] for p in parts]),
        returns=np.concatenate([p[2] for p in parts]), episodes=len(ends),
        success_rate=float(np.mean([s for s, _ in ends])), normalised_return_mean=float(np.mean([r for _, r in ends])),
    )


def pretrain(policy, demos: Demonstrations, config: ImitationConfig, seed: int = 0, progress: bool = True) -> dict:
    """Fit an SB3 ``ActorCriticPolicy``'s action mean and value to ``demos``; returns the final losses."""
    import torch

    require(len(demos) >= config.batch_size, PolicyConfigError,
            f"imitation needs at least one minibatch of demonstrations ({config.batch_size}), got {len(demos)}")
    gen = torch.Generator().manual_seed(seed)
    obs = torch.as_tensor(demos.obs)
    act = torch.as_tensor(demos.actions)
    ret = torch.as_tensor(demos.returns)
    params = [p for name, p in policy.named_parameters() if name != "log_std"]
    opt = torch.optim.Adam(params, lr=config.learning_rate)
    policy.set_training_mode(True)
    n = len(demos)
    t0 = time.monotonic()
    losses = {}
    for epoch in range(config.epochs):
        perm = torch.randperm(n, generator=gen)
        sums = np.zeros(2)
        for start in range(0, n - config.batch_size + 1, config.batch_size):
            idx = perm[start:start + config.batch_size]
            features = policy.extract_features(obs[idx], policy.features_extractor)
            latent_pi, latent_vf = policy.mlp_extractor(features)
            action_loss = torch.mean((policy.action_net(latent_pi) - act[idx]) ** 2)
            value_loss = torch.mean((policy.value_net(latent_vf)[:, 0] - ret[idx]) ** 2)
            loss = action_loss + config.value_coef * value_loss
            opt.zero_grad()
            loss.backward()
            opt.step()
            sums += (action_loss.item(), value_loss.item())
        batches = n // config.batch_size
        losses = dict(action_mse=sums[0] / batches, value_mse=sums[1] / batches)
        if progress:
            print(f"[imitation] epoch {epoch + 1}/{config.epochs}: action MSE {losses['action_mse']:.4f}, "
                  f"value MSE {losses['value_mse']:.3f} ({time.monotonic() - t0:.0f} s)", flush=True)
    policy.set_training_mode(False)
    with torch.no_grad():
        policy.log_std.fill_(config.log_std)
    return losses


def warm_start(model, lesson: int, config: ImitationConfig, n_envs: int, workers: int, seed: int = 0) -> dict:
    """Collect classical demonstrations and pretrain ``model.policy`` on them; returns what to record."""
    t0 = time.monotonic()
    demos = collect(lesson, config, n_envs, workers, seed)
    print(f"[imitation] {len(demos)} steps in {demos.episodes} episodes: teacher success "
          f"{demos.success_rate:.0%} (noisy half included), return {demos.normalised_return_mean:.3f}", flush=True)
    losses = pretrain(model.policy, demos, config, seed)
    # PPO's optimiser keeps no state from the pretraining (its own Adam starts fresh)
    return dict(teacher="classical", lesson=lesson, steps=len(demos), episodes=demos.episodes,
                teacher_success_rate=demos.success_rate, teacher_return=demos.normalised_return_mean,
                wall_s=time.monotonic() - t0, config=config.to_dict(), **losses)
