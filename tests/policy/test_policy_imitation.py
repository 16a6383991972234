"""The behaviour-cloning warm start: demonstrations, pretraining, and a run that starts from it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from policy_helpers import QUIET, SMALL

from xt28_policy import curriculum
from xt28_policy.classical import ClassicalController
from xt28_policy.config import PPOConfig, RunConfig
from xt28_policy.errors import PolicyConfigError
from xt28_policy.export import load_exported
from xt28_policy.imitation import Demonstrations, ImitationConfig, collect, discounted_returns, pretrain
from xt28_policy.train import Session, train


def test_discounted_returns_by_hand():
    np.testing.assert_allclose(discounted_returns(np.array([1.0, 2.0, 3.0]), 0.5),
                               [1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 3.0])


def test_config_rejects_bad_values():
    with pytest.raises(PolicyConfigError, match="steps"):
        ImitationConfig(steps=0)
    with pytest.raises(PolicyConfigError, match="noise_std"):
        ImitationConfig(noise_std=-1.0)


@pytest.fixture(scope="module")
def demos():
    return collect(1, ImitationConfig(steps=300, noise_std=0.2), n_envs=1, workers=1, progress=False)


def test_demonstrations_label_the_classical_action(demos):
    assert len(demos) >= 300 and demos.obs.shape == (len(demos), 634) and demos.actions.shape == (len(demos), 14)
    assert demos.episodes >= 1 and np.isfinite(demos.returns).all()
    # labels are the teacher's clean action of the recorded observation, also in the noisy episodes
    teacher = ClassicalController()
    for i in (0, len(demos) // 2, len(demos) - 1):
        np.testing.assert_allclose(demos.actions[i], teacher(demos.obs[i]), atol=1e-6)


def test_demonstrations_for_speed_commands_label_the_commands_that_drive_as_the_teacher(demos):
    """Under --wheel-actions speed the wheel labels are the speed commands the law turns into the teacher's torques,
    and the teacher's clean episode, driven through the law, stays close to the torque one: apart from the start,
    whose torques lie beyond the commands' reach at that speed, the law gives back the teacher's torques."""
    from xt28_policy.wheel_speed import speed_commands

    speed = collect(1, ImitationConfig(steps=300, noise_std=0.2), n_envs=1, workers=1, progress=False,
                    wheel_actions="speed")
    teacher = ClassicalController()
    for i in (0, len(speed) // 2, len(speed) - 1):
        np.testing.assert_allclose(speed.actions[i], speed_commands(speed.obs[i], teacher(speed.obs[i])), atol=1e-6)
    assert np.abs(speed.actions[:, 8:]).max() <= 1.0 and np.ptp(speed.actions[:, 8:]) > 0.1  # (commands, varied)
    apart = np.abs(speed.obs[:60] - demos.obs[:60]).max(axis=1)  # the first episode's first 5 s
    assert apart.max() < 0.2 and np.median(apart) < 0.01, apart  # (0.12 at the start, 0.002-0.01 after it)


def test_pretraining_fits_the_teacher(small_model, demos):
    policy = type(small_model.policy)(**small_model.policy._get_constructor_parameters())
    policy.load_state_dict(small_model.policy.state_dict())
    obs = torch.as_tensor(demos.obs)

    def mse() -> float:
        with torch.no_grad():
            mean = policy.get_distribution(obs).distribution.mean
        return float(torch.mean((mean - torch.as_tensor(demos.actions)) ** 2))

    before = mse()
    cfg = ImitationConfig(epochs=15, batch_size=64)
    losses = pretrain(policy, demos, cfg, progress=False)
    after = mse()
    assert after < 0.5 * before and losses["action_mse"] < before


def test_warm_start_sets_sigma(small_model):
    from types import SimpleNamespace

    from xt28_policy.imitation import warm_start

    policy = type(small_model.policy)(**small_model.policy._get_constructor_parameters())
    policy.load_state_dict(small_model.policy.state_dict())
    cfg = ImitationConfig(steps=100, epochs=1, batch_size=32, log_std=-1.3, dagger_rounds=0)
    record = warm_start(SimpleNamespace(policy=policy), 1, cfg, n_envs=1, workers=1)
    np.testing.assert_allclose(policy.log_std.detach().numpy(), -1.3)
    assert record["dagger"] == [] and record["steps"] >= 100


def test_dagger_round_drives_with_the_clone(small_model, demos):
    from xt28_policy.config import PPOConfig
    from xt28_policy.export import NETWORK_KEYS, actor_state_dict
    from xt28_policy.imitation import _student

    network = {k: getattr(PPOConfig(), k) for k in NETWORK_KEYS}
    spec = (network, actor_state_dict(small_model.policy.state_dict()))
    clone = _student(spec)
    expected = small_model.predict(demos.obs[:1], deterministic=True)[0][0]
    np.testing.assert_allclose(clone(demos.obs[0]), expected, atol=1e-5)
    torch.set_num_threads(2)  # (the clone above set one)
    rng = torch.random.get_rng_state()
    new = collect(1, ImitationConfig(steps=100, noise_std=0.0), n_envs=1, workers=1, progress=False, student=spec)
    # driven in this process, the round leaves it as a worker process would: torch's generator and threads as
    # they were (a run then draws the same numbers whether its demonstrations were driven here or in workers)
    assert torch.get_num_threads() == 2 and torch.equal(torch.random.get_rng_state(), rng)
    teacher = ClassicalController()
    assert len(new) >= 100
    np.testing.assert_allclose(new.actions[-1], teacher(new.obs[-1]), atol=1e-6)  # labels stay the teacher's


def test_pretraining_needs_a_minibatch(small_model):
    tiny = Demonstrations(np.zeros((3, 634), np.float32), np.zeros((3, 14), np.float32), np.zeros(3, np.float32),
                          1, 0.0, 0.0)
    with pytest.raises(PolicyConfigError, match="minibatch"):
        pretrain(small_model.policy, tiny, ImitationConfig(batch_size=64))


@pytest.fixture(scope="module")
def warm_run(tmp_path_factory):
    """A one-lesson run of 128 steps from a warm start (demonstrations + one DAgger round), published to pub/."""
    folder = tmp_path_factory.mktemp("warm")
    run = RunConfig(steps_per_lesson=128, eval_every_steps=128, eval_episodes=1, checkpoint_every_steps=128,
                    eval_max_steps=100, torch_threads=1)
    imitation = ImitationConfig(steps=200, epochs=2, batch_size=64, dagger_rounds=1, dagger_steps=100, dagger_epochs=1)
    train(folder, PPOConfig().replace(**SMALL), run, lessons=(1,), init="classical", imitation=imitation,
          session=Session(progress_bar=False, subprocess=False, publish_dir=folder / "pub"))
    return folder, run


def test_a_warm_start_of_speed_commands_collects_them(tmp_path, monkeypatch):
    """``--init classical --wheel-actions speed``: the run's demonstrations (and DAgger rounds) are collected in
    speed commands (what those are: the test of demonstrations for speed commands above)."""
    from xt28_policy import imitation

    asked = []

    def spy(*args, **kwargs):
        asked.append(kwargs.get("wheel_actions"))
        raise KeyboardInterrupt  # (enough: the run need not go on)

    monkeypatch.setattr(imitation, "collect", spy)
    run = RunConfig(steps_per_lesson=64, torch_threads=1, wheel_actions="speed")
    with pytest.raises(KeyboardInterrupt):
        train(tmp_path / "run", PPOConfig().replace(**{**SMALL, "n_envs": 1}), run, lessons=(1,), init="classical",
              imitation=ImitationConfig(steps=64), session=QUIET)
    assert asked == ["speed"]


def test_run_from_a_warm_start_records_it(warm_run):
    folder, _ = warm_run
    info = json.loads((folder / "run.json").read_text())
    assert info["init"] == "classical" and info["imitation"]["steps"] == 200
    warm = curriculum.load_init(folder)
    assert warm["teacher"] == "classical" and warm["steps"] >= 300  # the demonstrations + one DAgger round
    assert len(warm["dagger"]) == 1 and warm["dagger"][0]["steps"] >= 100
    rows = (folder / "metrics.csv").read_text().splitlines()
    assert rows[1].split(",")[1] == "0"  # the warm-started network is evaluated before the first update
    meta = load_exported(curriculum.lesson_dir(folder, 1) / "best_policy.pt").metadata
    assert meta["init"]["kind"] == "behaviour_cloning" and meta["init"]["teacher"] == "classical"
    assert curriculum.load_state(folder).train_wall_s >= warm["wall_s"]
    assert curriculum.load_state(folder).train_cpu_s >= warm["cpu_s"] > 0  # (the demonstrations' workers' too)
    assert "behaviour cloning of the classical controller" in (folder / "pub" / "evaluation.md").read_text()


def test_unknown_init_is_refused(tmp_path):
    with pytest.raises(PolicyConfigError, match="init"):
        train(tmp_path, PPOConfig().replace(**SMALL), RunConfig(), lessons=(1,), init="expert")


def test_demonstrations_from_several_lessons_the_same_from_worker_processes():
    """Each lesson's terrain is a job of its own, driven alike in this process or in worker processes (so a
    session without subprocesses, as the tests', drives a warm start's demonstrations in its own process)."""
    demos, parallel = (collect((1, 4), ImitationConfig(steps=200, noise_std=0.0), n_envs=1, workers=w,
                               progress=False) for w in (1, 2))
    assert len(demos) >= 200 and demos.episodes >= 2
    for field in ("obs", "actions", "returns"):
        assert np.array_equal(getattr(demos, field), getattr(parallel, field)), field
    with pytest.raises(PolicyConfigError, match="lessons"):
        ImitationConfig(lessons=(5,))


def test_run_from_an_exported_policy_continues_its_network(tmp_path, warm_run):
    first, run = warm_run
    exported = curriculum.lesson_dir(first, 1) / "best_policy.pt"
    second = tmp_path / "second"
    model = train(second, PPOConfig().replace(**SMALL), run.replace(steps_per_lesson=64), lessons=(1,),
                  init=str(exported), imitation=ImitationConfig(log_std=-2.0), session=QUIET)
    warm = curriculum.load_init(second)
    assert warm["exported"] == str(exported) and warm["kind"] == "behaviour_cloning"
    meta = load_exported(curriculum.lesson_dir(second, 1) / "best_policy.pt").metadata
    assert meta["init"]["exported"] == str(exported)
    assert model.num_timesteps >= 64
    # the loaded network acts as the export does, with the new sigma
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.envs import make_env
    from xt28_policy.model import make_ppo
    from xt28_policy.train import _start_from_export

    venv = DummyVecEnv([lambda: make_env(1, 0)])
    try:
        fresh = make_ppo(venv, PPOConfig().replace(**SMALL))
        _start_from_export(fresh, exported, ImitationConfig(log_std=-2.0))
        obs = np.random.default_rng(0).uniform(0.3, 0.7, (4, 634)).astype(np.float32)
        np.testing.assert_allclose(fresh.predict(obs, deterministic=True)[0], load_exported(exported)(obs), atol=1e-5)
        np.testing.assert_allclose(fresh.policy.log_std.detach().numpy(), -2.0)
    finally:
        venv.close()


def test_an_exported_policy_of_another_network_is_refused(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from xt28_policy.envs import make_env
    from xt28_policy.errors import CheckpointError
    from xt28_policy.export import NETWORK_KEYS, save_exported
    from xt28_policy.model import make_ppo

    other = PPOConfig().replace(**SMALL, pi_layers=(32,))  # an export of another network (untrained)
    venv = DummyVecEnv([lambda: make_env(1, 0)])
    try:
        model = make_ppo(venv, other)
        exported = save_exported(tmp_path / "other.pt", model.policy.state_dict(),
                                 {k: getattr(other, k) for k in NETWORK_KEYS}, {"lesson": 1, "num_timesteps": 0})
    finally:
        venv.close()
    run = RunConfig(steps_per_lesson=64, eval_every_steps=64, eval_episodes=1, checkpoint_every_steps=64,
                    eval_max_steps=100, torch_threads=1)
    with pytest.raises((CheckpointError, RuntimeError)):
        train(tmp_path / "second", PPOConfig().replace(**SMALL), run, lessons=(1,), init=str(exported),
              imitation=ImitationConfig(), session=QUIET)
