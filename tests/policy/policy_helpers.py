"""Helpers of the policy tests (a module of its own: ``from conftest import`` resolves to whichever
test folder's conftest was imported first when several folders run together)."""

from __future__ import annotations

import numpy as np

from xt28_policy.train import Session

#: tiny PPO settings for tests (the paper's are the defaults)
SMALL = dict(n_envs=2, n_steps=64, batch_size=64, n_epochs=1)

#: a training session with its envs in the test's process and no progress bar
QUIET = Session(progress_bar=False, subprocess=False)


def make_obs(n: int, seed: int = 0) -> np.ndarray:
    """(n, 634) float32 plausible observations: small proprioceptive values, height map in [0, 1]."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(0.0, 0.3, (n, 634)).astype(np.float32)
    obs[:, 34:] = rng.uniform(0.3, 0.7, (n, 600))
    return obs
