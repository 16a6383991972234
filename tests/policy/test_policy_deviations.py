"""The documented deviations from the paper, each switchable: action delay, action-rate penalty, return
normalisation; and a run with all of them on still resumes exactly."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from xt28_policy import run_state as RS
from xt28_policy.envs import ActionDelay, ActionRatePenalty
from xt28_policy.errors import PolicyConfigError
from xt28_policy.report import read_metrics
from xt28_policy.train import main


class Recorder(gym.Env):
    """A stand-in env that records the actions applied to it (its hold action: 0.5 everywhere)."""

    action_space = gym.spaces.Box(-1.0, 1.0, (14,), np.float32)
    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self):
        self.applied = []

    def hold_action(self):
        return np.full(14, 0.5)

    def reset(self, *, seed=None, options=None):
        self.applied = []
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.applied.append(np.array(action))
        return np.zeros(1, np.float32), 1.0, False, False, {}


def test_action_delay_applies_the_action_of_k_steps_before():
    env = ActionDelay(Recorder(), steps=2)
    env.reset()
    sent = [np.full(14, v, np.float32) for v in (0.1, 0.2, 0.3, 0.4)]
    for a in sent:
        env.step(a)
    applied = env.unwrapped.applied
    assert np.allclose(applied[0], 0.5) and np.allclose(applied[1], 0.5)  # the reset's hold, then the delay
    assert np.allclose(applied[2], sent[0]) and np.allclose(applied[3], sent[1])
    env.reset()
    env.step(sent[3])
    assert np.allclose(env.unwrapped.applied[0], 0.5)  # a new episode does not apply the last one's actions
    with pytest.raises(PolicyConfigError, match="action_delay_steps"):
        ActionDelay(Recorder(), steps=-1)


def test_action_rate_penalty_is_the_weighted_mean_squared_change():
    env = ActionRatePenalty(Recorder(), weight=0.5)
    env.reset()
    _, r0, *_, info0 = env.step(np.zeros(14))
    _, r1, *_, info1 = env.step(np.full(14, 0.2))
    assert r0 == 1.0 and info0["action_rate_penalty"] == 0.0  # nothing to compare the first action with
    assert info1["action_rate_penalty"] == pytest.approx(0.5 * 0.04) and r1 == pytest.approx(1.0 - 0.02)
    with pytest.raises(PolicyConfigError, match="action_rate_penalty"):
        ActionRatePenalty(Recorder(), weight=float("nan"))


ARGS = ["--lessons", "1", "--n-envs", "1", "--n-steps", "64", "--batch-size", "64", "--n-epochs", "1",
        "--eval-every", "128", "--eval-episodes", "1", "--threads", "1", "--no-progress-bar",
        "--action-delay", "1", "--action-rate-penalty", "0.1", "--normalise-returns"]


def test_run_with_all_deviations_records_them_and_resumes_exactly(tmp_path):
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert main(["--run-dir", str(whole), "--steps-per-lesson", "256", *ARGS]) == 0
    assert main(["--run-dir", str(parts), "--steps-per-lesson", "256", "--stop-at-step", "128", *ARGS]) == 0
    stopped = RS.load(parts)
    assert stopped["model"]["num_timesteps"] == 128 and stopped["return_normaliser"]["count"] > 1
    assert main(["--run-dir", str(parts), "--resume", "--no-progress-bar"]) == 0
    info = json.loads((whole / "run.json").read_text())
    assert info["ppo"]["normalise_returns"] is True
    assert info["run"]["action_delay_steps"] == 1 and info["run"]["action_rate_penalty"] == 0.1

    def rows(d):
        return read_metrics(d / "metrics.csv", wall=False)

    assert rows(parts) == rows(whole) and len(rows(whole)) == 2
    a, b = RS.load(whole)["best_policy"]["state_dict"], RS.load(parts)["best_policy"]["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
