"""Fixtures of the policy tests: one small SB3 PPO on a single in-process env (no subprocesses), torch on 1 thread.

The tests keep CPU use modest (other work shares the 2 cores): one thread, small
horizons and minibatches through config overrides.
"""

from __future__ import annotations

import pytest
import torch

torch.set_num_threads(1)

from policy_helpers import SMALL  # noqa: E402  (the helpers live in a module of their own)


@pytest.fixture(scope="session")
def small_model():
    """A freshly initialised PPO (paper network, tiny horizon) on one lesson-1 env, trained one update."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.config import PPOConfig
    from xt28_policy.envs import make_env
    from xt28_policy.model import make_ppo

    venv = DummyVecEnv([lambda: make_env(1, 0)])
    model = make_ppo(venv, PPOConfig().replace(**SMALL), lesson=1, seed=0)
    model.learn(64)
    yield model
    venv.close()
