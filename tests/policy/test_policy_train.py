"""A short curriculum run end to end (logs, checkpoints, export, publish) and resume."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import SMALL, make_obs

from xt28_policy import curriculum as K
from xt28_policy.config import PPOConfig, RunConfig
from xt28_policy.errors import CheckpointError
from xt28_policy.export import load_exported
from xt28_policy.train import main, train

STEPS = 256


def _run(**overrides) -> RunConfig:
    base = dict(steps_per_lesson=STEPS, eval_every_steps=128, eval_episodes=1, checkpoint_every_steps=128,
                torch_threads=1)
    return RunConfig(**{**base, **overrides})


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A two-lesson run of 256 steps each, 2 in-process envs, published to pub/."""
    run_dir = tmp_path_factory.mktemp("run")
    model = train(run_dir, PPOConfig().replace(**SMALL), _run(), lessons=(1, 2), publish_dir=run_dir / "pub",
                  progress_bar=False, subprocess=False)
    return run_dir, model


def test_run_writes_logs_checkpoints_and_exports(trained):
    run_dir, model = trained
    assert model.num_timesteps >= 2 * STEPS
    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))
    assert [int(r["lesson"]) for r in rows][0] == 1 and {int(r["lesson"]) for r in rows} == {1, 2}
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in rows)
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))
    assert (run_dir / "logs" / "session_0" / "progress.csv").stat().st_size > 0
    for lesson in (1, 2):
        d = K.lesson_dir(run_dir, lesson)
        assert K.latest_checkpoint(run_dir, lesson) is not None
        assert (d / "best.zip").is_file() and (d / "final.zip").is_file() and (d / "best_policy.pt").is_file()
    state = K.load_state(run_dir)
    assert state.finished and set(state.best) == {"1", "2"}
    assert state.lesson_start_timesteps == model.num_timesteps  # lesson 2 continued lesson 1's step count


def test_published_artefacts(trained):
    run_dir, _ = trained
    pub = run_dir / "pub"
    for name in ("policy.pt", "policy.json", "metrics.csv", "learning_curve.png", "evaluation.json", "evaluation.md"):
        assert (pub / name).is_file(), name
    actor = load_exported(pub / "policy.pt")
    assert actor.metadata["lesson"] == 2 and actor.metadata["layout_version"] == 1
    assert actor(make_obs(2)).shape == (2, 14)
    assert json.loads((pub / "evaluation.json").read_text())["lesson"] == 2


def test_best_export_equals_best_checkpoint(trained):
    from stable_baselines3 import PPO

    run_dir, _ = trained
    d = K.lesson_dir(run_dir, 1)
    best = PPO.load(d / "best.zip", device="cpu")
    obs = make_obs(16)
    np.testing.assert_allclose(load_exported(d / "best_policy.pt")(obs), best.predict(obs, deterministic=True)[0],
                               atol=1e-5)


def test_resume_continues_step_count_and_lesson(trained, tmp_path):
    import shutil

    src, _ = trained
    run_dir = tmp_path / "run"
    shutil.copytree(src, run_dir)
    # as if killed in lesson 2 with half of a 2 x 256-step budget done: the state still in lesson 2
    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))
    lesson2_start = next(int(r["timesteps"]) - int(r["lesson_timesteps"]) for r in rows if r["lesson"] == "2")
    K.save_state(run_dir, K.load_state(run_dir).with_(index=1, lesson_start_timesteps=lesson2_start,
                                                      steps_per_lesson=2 * STEPS))
    latest = max(t for t, _ in K.checkpoints(run_dir, 2))
    model = train(run_dir, resume=True, progress_bar=False, subprocess=False, target_kl=0.05)
    assert K.load_state(run_dir).finished
    assert model.target_kl == 0.05 and json.loads((run_dir / "run.json").read_text())["ppo"]["target_kl"] == 0.05
    assert model.num_timesteps >= lesson2_start + 2 * STEPS > latest  # continued from the checkpoint, not from 0
    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))
    steps = [int(r["timesteps"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] == model.num_timesteps
    assert int(rows[-1]["lesson"]) == 2 and int(rows[-1]["lesson_timesteps"]) >= 2 * STEPS
    assert (run_dir / "logs" / "session_2").is_dir()  # a new SB3 log per session, the old ones kept


def test_new_run_refuses_existing_and_resume_needs_run(trained, tmp_path):
    run_dir, _ = trained
    with pytest.raises(CheckpointError, match="--resume"):
        train(run_dir, lessons=(1,), progress_bar=False, subprocess=False)
    with pytest.raises(CheckpointError, match="not a training run directory"):
        train(tmp_path / "empty", resume=True, progress_bar=False, subprocess=False)


def test_export_best_cli(trained, tmp_path):
    run_dir, _ = trained
    assert main(["--export-best", str(run_dir), "--publish", str(tmp_path / "out")]) == 0
    assert load_exported(tmp_path / "out" / "policy.pt").metadata["lesson"] == 2


def test_critic_warmup_freezes_the_actor_and_the_cnn():
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.callbacks import CriticWarmupCallback
    from xt28_policy.envs import make_env
    from xt28_policy.model import make_ppo

    venv = DummyVecEnv([lambda: make_env(1, 0)])
    try:
        model = make_ppo(venv, PPOConfig().replace(**{**SMALL, "n_envs": 1}), seed=0)
        before = {k: v.clone() for k, v in model.policy.state_dict().items()}
        warmup = CriticWarmupCallback(until_timesteps=10_000)
        clip_vf = model.clip_range_vf
        seen = []
        model.train = (lambda train: lambda: (seen.append(model.clip_range_vf), train())[1])(model.train)
        model.learn(128, callback=warmup)  # two updates, both inside the warm-up
        assert seen == [None, None] and model.clip_range_vf is clip_vf  # value clip off in the warm-up only
        after = model.policy.state_dict()
        frozen = [k for k in before if k.startswith(("features_extractor.", "mlp_extractor.policy_net.", "action_net.",
                                                     "log_std"))]
        learnt = [k for k in before if k.startswith(("mlp_extractor.value_net.", "value_net."))]
        assert frozen and learnt
        assert all(torch.equal(before[k], after[k]) for k in frozen)
        assert any(not torch.equal(before[k], after[k]) for k in learnt)
        assert all(p.requires_grad for p in model.policy.parameters())  # released at the end of training
    finally:
        venv.close()


def test_learning_rates_and_warmup_change_on_resume(trained, tmp_path):
    import shutil

    src, _ = trained
    run_dir = tmp_path / "run"
    shutil.copytree(src, run_dir)
    K.save_state(run_dir, K.load_state(run_dir).with_(index=1, steps_per_lesson=2 * STEPS))
    train(run_dir, resume=True, progress_bar=False, subprocess=False, learning_rates=(1e-5, 2e-5, 3e-5, 4e-5),
          critic_warmup_steps=64)
    ppo = json.loads((run_dir / "run.json").read_text())["ppo"]
    assert ppo["learning_rates"] == [1e-5, 2e-5, 3e-5, 4e-5] and ppo["critic_warmup_steps"] == 64
