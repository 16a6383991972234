"""A short curriculum run end to end (logs, run state, export, publish) and resume, exact to the metrics."""

from __future__ import annotations

import csv
import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from policy_helpers import QUIET, SMALL, make_obs

from xt28_policy import curriculum, run_state
from xt28_policy.config import PPOConfig, RunConfig
from xt28_policy.errors import CheckpointError, PolicyConfigError
from xt28_policy.export import load_exported
from xt28_policy.report import read_metrics
from xt28_policy.stop import StopRequest
from xt28_policy.train import main, train

STEPS = 256  # per lesson: 2 rollouts of 2 envs x 64 steps


def _published(run_dir: Path, stop: StopRequest | None = None):
    """A quiet session in this process that publishes to run_dir/pub (and stops at ``stop``)."""
    return replace(QUIET, publish_dir=run_dir / "pub", stop=stop)


def _run(**overrides) -> RunConfig:
    base = dict(steps_per_lesson=STEPS, eval_every_steps=128, eval_episodes=1, checkpoint_every_steps=128,
                eval_max_steps=100, torch_threads=1)
    return RunConfig(**{**base, **overrides})


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A two-lesson run of 256 steps each, 2 in-process envs, published to pub/."""
    run_dir = tmp_path_factory.mktemp("run")
    model = train(run_dir, PPOConfig().replace(**SMALL), _run(), lessons=(1, 2), session=_published(run_dir))
    return run_dir, model


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """The same run in three sessions: stopped at step 128 (lesson 1), at 384 (lesson 2), then to its end.

    Returns the finished run's folder, its last model and copies of the folder after each stop.
    """
    run_dir = tmp_path_factory.mktemp("interrupted") / "run"
    copies = {}
    first = train(run_dir, PPOConfig().replace(**SMALL), _run(), lessons=(1, 2),
                  session=_published(run_dir, stop=StopRequest(at_timesteps=128)))
    assert first.num_timesteps < 2 * 128  # stopped (SB3 had taken one more step, not saved)
    copies[128] = run_dir.with_name("at128")
    shutil.copytree(run_dir, copies[128])
    train(run_dir, resume=True, session=_published(run_dir, stop=StopRequest(at_timesteps=384)))
    copies[384] = run_dir.with_name("at384")
    shutil.copytree(run_dir, copies[384])
    model = train(run_dir, resume=True, session=_published(run_dir))
    return run_dir, model, copies


def _metrics(run_dir) -> list[dict]:
    return read_metrics(run_dir / "metrics.csv", wall=False)


def test_resumed_run_equals_uninterrupted_run(trained, interrupted):
    """Stopped twice (once in each lesson, episodes in progress) and resumed: the same run, to the metrics."""
    run_dir, model = trained
    resumed_dir, resumed, copies = interrupted
    assert curriculum.load_state(copies[128]).index == 0 and curriculum.load_state(copies[384]).index == 1
    assert run_state.load(copies[128])["model"]["num_timesteps"] == 128
    assert all(len(e["actions"]) == 64 for e in run_state.load(copies[128])["envs"])  # the episodes were in progress
    assert _metrics(resumed_dir) == _metrics(run_dir)
    assert resumed.num_timesteps == model.num_timesteps
    ours, theirs = resumed.policy.state_dict(), model.policy.state_dict()
    assert all(torch_equal(ours[k], theirs[k]) for k in theirs)
    assert [r["train_episode_return_mean"] for r in _metrics(resumed_dir)] == \
        [r["train_episode_return_mean"] for r in _metrics(run_dir)]
    # an SB3 log per lesson and session: (1), (1, 2), (2)
    assert sorted(p.name for p in (resumed_dir / "logs").iterdir()) == [f"session_{k}" for k in range(4)]


def torch_equal(a, b) -> bool:
    import torch

    return torch.equal(a, b)


def _copy_at_384(interrupted, tmp_path) -> Path:
    """A copy of the interrupted run as it was after its second stop (step 384, lesson 2), to resume."""
    run_dir = tmp_path / "run"
    shutil.copytree(interrupted[2][384], run_dir)
    return run_dir


def test_run_state_is_one_compact_file(interrupted):
    _, _, copies = interrupted
    payload = run_state.load(copies[384])
    assert payload["curriculum"]["index"] == 1 and payload["info"]["lessons"] == [1, 2]
    assert payload["best_policy"]["lesson"] == 2 or payload["best_policy"]["lesson"] == 1
    assert {"torch", "numpy", "python"} <= set(payload["rng"]) and len(payload["envs"]) == SMALL["n_envs"]
    assert set(payload["model"]) >= {"policy", "optimizer", "num_timesteps", "n_updates", "ep_info_buffer"}
    assert run_state.path(copies[384]).stat().st_size < 25e6
    assert not list(copies[384].rglob("*.zip"))  # nothing else is kept per checkpoint


def test_resume_with_other_n_envs_starts_fresh_episodes(interrupted, tmp_path, capsys):
    run_dir = _copy_at_384(interrupted, tmp_path)
    model = train(run_dir, resume=True, session=replace(QUIET, n_envs=1))
    assert curriculum.load_state(run_dir).finished and model.num_timesteps >= 2 * STEPS
    assert "episodes start anew" in capsys.readouterr().out


def test_a_run_from_before_cpu_time_was_counted_counts_it_from_its_resume(interrupted, tmp_path, capsys):
    """A run whose state and metrics.csv are of a version that counted no CPU time: resumed, it counts from the
    step it resumes at, says so, and its metrics take the new column (empty in the rows before)."""
    run_dir = _copy_at_384(interrupted, tmp_path)
    payload = run_state.load(run_dir)
    for key in ("train_cpu_s", "cpu_from_timesteps"):
        del payload["curriculum"][key]
    run_state.save(run_dir, payload)
    state = json.loads((run_dir / "state.json").read_text())
    (run_dir / "state.json").write_text(json.dumps({k: v for k, v in state.items() if not k.startswith(("train_cpu",
                                                                                                        "cpu_"))}))
    rows = _metrics(run_dir)
    with open(run_dir / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[k for k in rows[0] if k != "train_cpu_s"], extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    train(run_dir, resume=True, session=QUIET)
    assert "its CPU time counts from step 384" in capsys.readouterr().out
    done = curriculum.load_state(run_dir)
    assert done.finished and done.cpu_from_timesteps == 384 and done.train_cpu_s > 0
    cpu = [r["train_cpu_s"] for r in read_metrics(run_dir / "metrics.csv")]
    assert len(cpu) > len(rows) and cpu[:len(rows)] == [""] * len(rows) and all(float(c) > 0 for c in cpu[len(rows):])


def test_broken_run_state_is_one_clear_error(interrupted, tmp_path):
    run_dir = _copy_at_384(interrupted, tmp_path)
    run_state.path(run_dir).write_bytes(run_state.path(run_dir).read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="run_state.pt' is not a readable run state"):
        train(run_dir, resume=True, session=QUIET)


def test_domain_randomisation_switch_reaches_the_training_envs():
    from xt28_policy.envs import make_vec_env

    for randomise in (False, True):
        venv = make_vec_env(1, 2, seed=3, subprocess=False, randomise=randomise)
        try:
            venv.reset()
            drawn = [(info["friction"], info["load_kg"]) for info in venv.venv.reset_infos]  # (under the VecMonitor)
        finally:
            venv.close()
        if randomise:
            assert len(set(drawn)) == 2 and all(0.4 <= mu <= 1.1 and 0 <= kg <= 1e4 for mu, kg in drawn)
        else:
            assert drawn == [(0.7, 0.0)] * 2


def test_stop_request_on_signal_and_time():
    import os
    import signal
    import time

    stop = StopRequest(after_s=0.05)
    assert stop.reason(0) is None
    time.sleep(0.06)
    assert "session time" in stop.reason(0)
    stop = StopRequest()
    with stop.on_signals():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)
        assert stop.reason(0) == "SIGTERM received"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_run_writes_logs_checkpoints_and_exports(trained):
    run_dir, model = trained
    assert model.num_timesteps >= 2 * STEPS
    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))
    assert [int(r["lesson"]) for r in rows][0] == 1 and {int(r["lesson"]) for r in rows} == {1, 2}
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in rows)
    assert all(0 < float(r["mean_steps"]) <= 100 for r in rows)  # evaluation episodes end at eval_max_steps
    assert (run_dir / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # redrawn at each evaluation
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))
    assert (run_dir / "logs" / "session_0" / "progress.csv").stat().st_size > 0
    for lesson in (1, 2):
        assert (curriculum.lesson_dir(run_dir, lesson) / "best_policy.pt").is_file()
    state = curriculum.load_state(run_dir)
    assert state.finished and set(state.best) == {"1", "2"}
    payload = run_state.load(run_dir)  # between lessons (here: after the last): no model, the best policy kept
    assert payload["model"] is None and payload["best_policy"]["lesson"] == 2
    assert curriculum.state_from_dict(payload["curriculum"]) == state
    assert state.lesson_start_timesteps == model.num_timesteps  # lesson 2 continued lesson 1's step count
    # CPU time, counted from the run's first step: at least that of this process's training, which ran on 1 thread
    cpu = [float(r["train_cpu_s"]) for r in rows]
    assert state.cpu_from_timesteps == 0 and 0 < cpu[0] <= cpu[-1] <= state.train_cpu_s
    assert state.train_cpu_s <= state.train_wall_s * (os.cpu_count() or 1)
    best = load_exported(curriculum.lesson_dir(run_dir, 2) / "best_policy.pt").metadata
    assert 0 < best["train_cpu_s"] <= state.train_cpu_s and best["cpu_from_timesteps"] == 0


def test_published_artefacts(trained):
    run_dir, _ = trained
    pub = run_dir / "pub"
    for name in ("policy.pt", "policy.json", "metrics.csv", "learning_curve.png", "evaluation.json", "evaluation.md"):
        assert (pub / name).is_file(), name
    actor = load_exported(pub / "policy.pt")
    assert actor.metadata["lesson"] == 2 and actor.metadata["layout_version"] == 1
    assert actor(make_obs(2)).shape == (2, 14)
    assert json.loads((pub / "evaluation.json").read_text())["lesson"] == 2
    assert " h training wall time, " in (md := (pub / "evaluation.md").read_text()) and " CPU-hours, " in md


def test_best_export_equals_best_policy_of_the_run_state(trained):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.envs import make_env
    from xt28_policy.model import make_ppo

    run_dir, _ = trained
    venv = DummyVecEnv([lambda: make_env(2, 0)])
    try:
        best = make_ppo(venv, PPOConfig().replace(**{**SMALL, "n_envs": 1}), seed=0)
        best.policy.load_state_dict(run_state.load(run_dir)["best_policy"]["state_dict"])
        obs = make_obs(16)
        np.testing.assert_allclose(load_exported(curriculum.lesson_dir(run_dir, 2) / "best_policy.pt")(obs),
                                   best.predict(obs, deterministic=True)[0], atol=1e-5)
    finally:
        venv.close()


def test_resume_changes_target_kl_and_continues_the_lesson(interrupted, tmp_path):
    run_dir = _copy_at_384(interrupted, tmp_path)
    model = train(run_dir, resume=True, session=QUIET, changes={"target_kl": 0.05})
    assert curriculum.load_state(run_dir).finished
    assert model.target_kl == 0.05 and json.loads((run_dir / "run.json").read_text())["ppo"]["target_kl"] == 0.05
    assert model.num_timesteps == 2 * STEPS  # continued from step 384, not from 0
    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))
    steps = [int(r["timesteps"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] == model.num_timesteps
    assert int(rows[-1]["lesson"]) == 2 and int(rows[-1]["lesson_timesteps"]) == STEPS
    assert (run_dir / "logs" / "session_3").is_dir()  # a new SB3 log per session, the old ones kept


def test_new_run_refuses_existing_and_resume_needs_run(trained, tmp_path):
    run_dir, _ = trained
    with pytest.raises(CheckpointError, match="--resume"):
        train(run_dir, lessons=(1,), session=QUIET)
    with pytest.raises(CheckpointError, match="not a training run directory"):
        train(tmp_path / "empty", resume=True, session=QUIET)


def test_changes_are_only_what_a_resumed_run_may_change(trained, tmp_path):
    run_dir, _ = trained
    with pytest.raises(PolicyConfigError, match=r"changes \['gamma'\] cannot change on resume; these can: target_kl"):
        train(run_dir, resume=True, session=QUIET, changes={"gamma": 0.9})
    with pytest.raises(PolicyConfigError, match="a new run takes them in its PPOConfig and RunConfig"):
        train(tmp_path / "new", session=QUIET, changes={"target_kl": 0.02})
    assert not (tmp_path / "new").exists()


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


def test_learning_rates_and_warmup_change_on_resume(interrupted, tmp_path):
    run_dir = _copy_at_384(interrupted, tmp_path)
    train(run_dir, resume=True, session=QUIET,
          changes={"learning_rates": (1e-5, 2e-5, 3e-5, 4e-5), "critic_warmup_steps": 64})
    ppo = json.loads((run_dir / "run.json").read_text())["ppo"]
    assert ppo["learning_rates"] == [1e-5, 2e-5, 3e-5, 4e-5] and ppo["critic_warmup_steps"] == 64


def test_resuming_a_finished_run_says_so_and_trains_nothing(trained, capsys):
    run_dir, _ = trained
    before = (run_dir / "metrics.csv").read_text()
    assert train(run_dir, resume=True, session=QUIET) is None
    assert "has finished its lessons (1, 2): nothing to train" in capsys.readouterr().out
    assert (run_dir / "metrics.csv").read_text() == before
