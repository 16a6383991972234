"""Cost of one PPO minibatch update of the paper's network on this CPU, and the throughput ceiling it sets.

Each setting times what SB3's PPO does per minibatch: ``evaluate_actions`` of the policy (the shared CNN and both
heads) on ``--batch`` observations, a loss, ``backward`` and the Adam step (the PPO loss's own arithmetic is a
few elementwise terms and left out).  Each of the paper's ``n_epochs`` passes over a rollout of N samples is
N // batch minibatches and one of the rest (SB3's PPO: a rollout of 5120 ends each epoch on one of 320), so the
updates alone cap training at

    ceiling = N / (n_epochs x ((N // batch) x t(batch) + t(N % batch)))   [PPO steps per second]

whatever the simulation's speed (``bench_train.py`` measures whole iterations).  Settings: torch threads, the
CNN's update precision (``PPOConfig.update_dtype``; bfloat16 only where the CPU has it natively unless asked:
emulated it took 3-4 s a minibatch on an AVX2 host), and oneDNN on or off for the convolutions.  No
simulation: random observations with the env's spaces.

    python benchmarks/bench_update.py [--threads 1 2] [--update-dtype float32 bfloat16] [--repeats 15] [--n-envs 4]
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from xt28_msgs_py import observation
from xt28_policy.config import PPOConfig
from xt28_policy.model import make_ppo, native_bfloat16
from xt28_sim import constants


class _Spaces(gym.Env):
    """Only the env's spaces (the update never steps it)."""

    action_space = gym.spaces.Box(-1.0, 1.0, (constants.N_ACTIONS,), np.float32)
    observation_space = gym.spaces.Box(-np.inf, np.inf, (observation.OBS_SIZE,), np.float32)

    def reset(self, *, seed=None, options=None):
        return np.zeros(observation.OBS_SIZE, np.float32), {}

    def step(self, action):
        return np.zeros(observation.OBS_SIZE, np.float32), 0.0, False, False, {}


def minibatch_s(update_dtype: str, threads: int, sizes: list[int], repeats: int, onednn: bool) -> list[float]:
    """Median seconds of one minibatch update of each size in ``sizes`` (3 warm-up steps first)."""
    torch.set_num_threads(threads)
    model = make_ppo(DummyVecEnv([_Spaces]), PPOConfig(n_envs=1, update_dtype=update_dtype), seed=0)
    policy = model.policy
    policy.set_training_mode(True)
    rng = np.random.default_rng(0)
    medians = []
    for batch in sizes:
        obs = torch.as_tensor(rng.uniform(0.0, 1.0, (batch, observation.OBS_SIZE)).astype(np.float32))
        actions = torch.as_tensor(rng.uniform(-1.0, 1.0, (batch, constants.N_ACTIONS)).astype(np.float32))
        times = []
        with torch.backends.mkldnn.flags(enabled=onednn):
            for k in range(repeats + 3):
                t = time.perf_counter()
                values, log_prob, entropy = policy.evaluate_actions(obs, actions)
                loss = -log_prob.mean() + 0.5 * values.square().mean() - 0.01 * entropy.mean()
                policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), 0.5)
                policy.optimizer.step()
                if k >= 3:
                    times.append(time.perf_counter() - t)
        medians.append(float(np.median(times)))
    return medians


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, nargs="+", default=sorted({1, min(2, os.cpu_count() or 1)}))
    p.add_argument("--update-dtype", nargs="+", choices=["float32", "bfloat16"],
                   default=["float32", "bfloat16"] if native_bfloat16() else ["float32"])
    p.add_argument("--repeats", type=int, default=15, help="timed minibatches per setting (median)")
    p.add_argument("--n-envs", type=int, default=4, help="envs per rollout (the trainings of training/: 4)")
    a = p.parse_args()
    cfg = PPOConfig()
    warnings.filterwarnings("ignore", message="TF32 acceleration on top of oneDNN")  # (torch's, for Intel GPUs)
    steps = a.n_envs * cfg.n_steps
    print(f"{os.cpu_count()} CPU cores ({torch.backends.cpu.get_cpu_capability()}, native bfloat16: "
          f"{'yes' if native_bfloat16() else 'no, emulated'}), torch {torch.__version__}; minibatch {cfg.batch_size}, "
          f"{cfg.n_epochs} epochs over each rollout of {a.n_envs} envs x {cfg.n_steps} steps")
    full, rest = divmod(steps, cfg.batch_size)
    print(f"| update dtype | threads | oneDNN | ms per minibatch of {cfg.batch_size} | ms per minibatch of {rest} "
          "| update s per rollout | ceiling PPO steps/s |")
    print("|---|---|---|---|---|---|---|")
    for dtype in a.update_dtype:
        for threads in a.threads:
            for onednn in (True, False):
                t, t_rest = minibatch_s(dtype, threads, [cfg.batch_size, rest or 1], a.repeats, onednn)
                per_rollout = cfg.n_epochs * (full * t + (t_rest if rest else 0.0))
                print(f"| {dtype} | {threads} | {'on' if onednn else 'off'} | {1e3 * t:.0f} | "
                      f"{1e3 * t_rest if rest else 0:.0f} | {per_rollout:.1f} | {steps / per_rollout:.0f} |",
                      flush=True)


if __name__ == "__main__":
    main()
