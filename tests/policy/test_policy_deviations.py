"""The documented deviations from the paper, each switchable: action delay, action-rate penalty, return
normalisation, state-dependent exploration, the training reward's shaping, a curriculum on the target criterion,
wheel speed commands (test_policy_wheel_speed.py); and a run with all of them on still resumes exactly."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from xt28_policy import run_state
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
        "--eval-every", "128", "--eval-episodes", "1", "--eval-max-steps", "100", "--threads", "1", "--no-progress-bar",
        "--action-delay", "1", "--action-rate-penalty", "0.1", "--normalise-returns", "--use-sde",
        "--log-std-init", "-2.5",  # (gSDE's weights drawn once per rollout: the saved ones drive the resumed rollout)
        "--reward-k-d-m", "15", "--normalise-observations", "--train-target-tolerance", "2", "30",
        "--train-target-tolerance-steps", "192", "--wheel-actions", "speed"]


def test_run_with_all_deviations_records_them_and_resumes_exactly(tmp_path, monkeypatch):
    from xt28_sim.env import Xt28Env

    whole, parts = tmp_path / "whole", tmp_path / "parts"
    # every target criterion set on an env of this process, with the env's step count then (the training env is
    # the only one in this process, --n-envs 1: any other env would be one evaluating)
    criteria: list = []
    set_tolerance = Xt28Env.set_target_tolerance

    def recorded(env, distance_m, heading_rad):
        criteria.append((id(env), env.steps, distance_m, heading_rad))
        set_tolerance(env, distance_m, heading_rad)

    monkeypatch.setattr(Xt28Env, "set_target_tolerance", recorded)
    # (the whole run evaluates through --eval-workers' path, the exported actor (with one episode in this process;
    # across processes: test_policy_evaluate.py), the interrupted one first through SB3's own: the same run)
    assert main(["--run-dir", str(whole), "--steps-per-lesson", "256", *ARGS, "--eval-workers", "2"]) == 0
    whole_criteria, criteria[:] = list(criteria), []
    assert main(["--run-dir", str(parts), "--steps-per-lesson", "256", "--stop-at-step", "128", *ARGS,
                 "--eval-workers", "1"]) == 0
    stopped = run_state.load(parts)
    assert stopped["model"]["num_timesteps"] == 128 and stopped["return_normaliser"]["count"] > 1
    # (the observation scaler has taken in both rollouts before the checkpoint at step 128: nothing pending)
    assert float(stopped["model"]["policy"]["features_extractor.net.scaler.count"]) == 128.0
    assert main(["--run-dir", str(parts), "--resume", "--no-progress-bar", "--eval-workers", "2"]) == 0
    # the criterion of each rollout (64 steps) set before its first step, the resumed session's first one at its
    # first step: as the uninterrupted run's, shrinking from 2 m and 30 deg to the paper's at step 192
    from xt28_policy.config import RunConfig

    schedule = RunConfig(train_target_tolerance=(2.0, 30.0), train_target_tolerance_steps=192)
    expected = [schedule.target_tolerance(t) for t in (0, 64, 128, 192)]

    def in_effect(calls):  # (the stopped session set step 128's too, at the rollout start it stopped at)
        return [c[2:] for k, c in enumerate(calls) if k == 0 or c[2:] != calls[k - 1][2:]]

    assert in_effect(whole_criteria) == in_effect(criteria) == expected and len(whole_criteria) == 4
    assert criteria[3][1] == whole_criteria[2][1]  # (the resumed env set it at the same step of its episode)
    assert len({c[0] for c in whole_criteria}) == 1 and len({c[0] for c in criteria[:2]}) == 1  # one env each
    info = json.loads((whole / "run.json").read_text())
    assert info["ppo"]["normalise_returns"] is True
    assert info["run"]["action_delay_steps"] == 1 and info["run"]["action_rate_penalty"] == 0.1
    assert info["ppo"]["use_sde"] is True and info["ppo"]["sde_sample_freq"] == -1
    assert info["run"]["reward_k_d_m"] == 15.0 and info["ppo"]["normalise_observations"] is True
    assert info["run"]["train_target_tolerance"] == [2.0, 30.0] and info["run"]["train_target_tolerance_steps"] == 192
    assert stopped["model"]["noise"]["matrices"].shape == (1, 128, 14)  # (gSDE's weights drawn for the rollout)
    assert info["run"]["wheel_actions"] == "speed"
    # its export turns its network's wheel actions, speed commands, into torque actions by the training envs' law
    from xt28_policy.export import load_exported
    from xt28_policy.wheel_speed import torque_actions

    actor = load_exported(whole / "lesson1" / "best_policy.pt")
    obs = np.zeros((2, 634), np.float32)
    obs[:, 34:], obs[:, 3] = 0.5, [0.1, 0.6]
    with torch.no_grad():
        raw = actor.module(torch.from_numpy(obs)).numpy()
    assert actor.metadata["wheel_actions"] == "speed" and np.array_equal(actor(obs), torque_actions(obs, raw))

    def rows(d):
        return read_metrics(d / "metrics.csv", wall=False)

    assert rows(parts) == rows(whole) and len(rows(whole)) == 2
    a, b = run_state.load(whole)["best_policy"]["state_dict"], run_state.load(parts)["best_policy"]["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    # its export (scaled observations) cannot start a run without the scaling: refused when planned, no folder left
    assert main(["--run-dir", str(tmp_path / "unscaled"), "--lessons", "1", "--init",
                 str(whole / "lesson1" / "best_policy.pt"), "--no-progress-bar"]) != 0
    assert not (tmp_path / "unscaled").exists()


def _training_envs_reward(reward) -> list:
    """The reward configs of a vector env of training envs made with ``reward``."""
    from xt28_policy.envs import make_vec_env

    venv = make_vec_env(1, 1, subprocess=False, reward=reward)
    try:
        return venv.get_attr("reward_config")
    finally:
        venv.close()


def test_a_heading_scale_shapes_the_training_reward_only():
    """``--reward-k-d-m``: the training envs' r_head narrows (the same step, a smaller heading term); the
    evaluation's env, made without it, keeps the paper's reward."""
    from xt28_policy.config import RunConfig
    from xt28_policy.envs import make_env
    from xt28_policy.train import _training_reward
    from xt28_sim.reward import PAPER

    assert RunConfig().reward_k_d_m == PAPER.k_d_m == 5.0 and _training_reward(RunConfig()) is PAPER
    wide = _training_reward(RunConfig(reward_k_d_m=15.0))
    assert wide == PAPER.replace(k_d_m=15.0)
    assert _training_envs_reward(wide) == [wide]
    heads = []
    for reward in (None, wide):
        env = make_env(1, 0, reward=reward)
        try:
            env.reset(seed=5)
            heads.append(env.step(np.zeros(14, np.float32))[4]["reward_terms"]["r_head"])
        finally:
            env.close()
    assert heads[1] < heads[0] <= 1.0
    for bad in (0.0, float("nan"), True):
        with pytest.raises(PolicyConfigError, match="reward_k_d_m"):
            RunConfig(reward_k_d_m=bad)


def test_a_target_bonus_shapes_the_training_reward_only(tmp_path):
    """``--reward-target-bonus``: the training envs' target bonus (and the maximum return their episodes are
    normalised by) is that share; the evaluation's env, made without it, keeps the paper's 5 %; the run's label
    in the comparison of runs says so."""
    from xt28_policy.config import RunConfig
    from xt28_policy.envs import make_env
    from xt28_policy.report import _run_label
    from xt28_policy.train import _training_reward
    from xt28_sim.reward import PAPER

    assert RunConfig().reward_target_bonus == PAPER.target_bonus_fraction == 0.05
    big = _training_reward(RunConfig(reward_target_bonus=0.25))
    assert big == PAPER.replace(target_bonus_fraction=0.25)
    both = _training_reward(RunConfig(reward_target_bonus=0.25, reward_k_d_m=15.0))
    assert both == PAPER.replace(target_bonus_fraction=0.25, k_d_m=15.0)
    assert _training_envs_reward(big) == [big]
    shares = []
    for reward in (None, big):
        env = make_env(1, 0, reward=reward)
        try:
            _, info = env.reset(seed=5)
            shares.append(env.unwrapped.k_tar / info["max_return"])
        finally:
            env.close()
    assert shares == [pytest.approx(0.05), pytest.approx(0.25)]
    for bad in (1.0, -0.01, True):
        with pytest.raises(PolicyConfigError, match=r"reward_target_bonus must be a share of the maximum return"):
            RunConfig(reward_target_bonus=bad)
    run_dir = tmp_path / "ab_bonus"
    run_dir.mkdir()
    (run_dir / "run.json").write_text(json.dumps({"ppo": {}, "run": {"reward_target_bonus": 0.25}}))
    assert "target bonus 25 %" in _run_label(run_dir)


def test_residual_env_adds_the_policy_action_to_the_classical_controllers():
    """With zero actions the residual env drives exactly as the classical controller; a correction is added and
    the sum clipped."""
    from xt28_policy.classical import ClassicalController
    from xt28_policy.envs import ResidualOnClassical, make_env

    residual, plain, controller = ResidualOnClassical(make_env(1, 0)), make_env(1, 0), ClassicalController()
    a, _ = residual.reset(seed=3)
    b, _ = plain.reset(seed=3)
    for _ in range(20):
        a, ra, *_ = residual.step(np.zeros(14, np.float32))
        b, rb, *_ = plain.step(controller(b).astype(np.float32))
    assert np.array_equal(a, b) and ra == rb
    recorder = ResidualOnClassical(Recorder())

    class Fixed(ClassicalController):
        def __call__(self, obs):
            return np.full(14, 0.75)

    recorder.controller = Fixed()
    recorder.reset()
    recorder.step(np.full(14, 0.5, np.float32))
    recorder.step(np.full(14, -0.25, np.float32))
    assert np.allclose(recorder.unwrapped.applied[0], 1.0) and np.allclose(recorder.unwrapped.applied[1], 0.5)


def test_residual_channels_correct_only_their_action_groups():
    """--residual-channels wheels: the policy's articulation and piston actions are ignored, the controller's
    applied there; bad selections are refused by name."""
    from xt28_policy.classical import ClassicalController, residual_mask
    from xt28_policy.config import RunConfig
    from xt28_policy.envs import ResidualOnClassical

    class Fixed(ClassicalController):
        def __call__(self, obs):
            return np.full(14, 0.25)

    recorder = ResidualOnClassical(Recorder(), ("wheels",))
    recorder.controller = Fixed()
    recorder.reset()
    recorder.step(np.full(14, 0.5, np.float32))
    assert np.allclose(recorder.unwrapped.applied[0], [0.25] * 8 + [0.75] * 6)  # (2 articulation, 6 pistons)
    assert residual_mask(("articulation", "pistons")).tolist() == [1.0] * 8 + [0.0] * 6
    with pytest.raises(ValueError, match="residual channels must be"):
        ResidualOnClassical(Recorder(), ("steering",))
    assert RunConfig(residual=True, residual_channels=("pistons", "wheels")).residual_channels == ("pistons", "wheels")
    for bad, match in (((), "distinct names"), (("wheels", "wheels"), "distinct names"), (("wheel",), "distinct"),
                       (["wheels"], "distinct names")):
        with pytest.raises(PolicyConfigError, match=match):
            RunConfig(residual=True, residual_channels=bad)
    with pytest.raises(PolicyConfigError, match="needs a residual run"):
        RunConfig(residual_channels=("wheels",))


def test_a_residual_on_the_setpoints_shifts_the_pose_where_one_on_the_actions_integrates():
    """A constant piston correction of 0.1 for 4 s: added to the controller's actions (increments on the measured
    lengths) it drives the pistons most of the way to their end (0.27 -> 0.92 measured); added to its ride-height
    setpoints they settle 0.1 higher (0.35 measured after 4 s). Zero corrections are the controller either way."""
    from xt28_msgs_py import observation
    from xt28_policy.classical import ClassicalController
    from xt28_policy.config import RunConfig
    from xt28_policy.envs import ResidualOnClassical, make_env

    correction = np.zeros(14, np.float32)
    correction[2:8] = 0.1
    pistons = {}
    for on, c in (("none", 0 * correction), ("actions", correction), ("setpoints", correction)):
        env = ResidualOnClassical(make_env(1, 0), ("pistons",), "actions" if on == "none" else on)
        obs, _ = env.reset(seed=3)
        for _ in range(48):
            obs, *_ = env.step(c)
        pistons[on] = float(observation.split(np.asarray(obs, np.float64))["piston"].mean())
        env.close()
    assert pistons["actions"] > pistons["none"] + 0.4, pistons
    assert 0.05 < pistons["setpoints"] - pistons["none"] < 0.11, pistons
    obs = np.random.default_rng(0).uniform(-1, 1, (4, 634))
    obs[:, 34:] = 0.5
    controller = ClassicalController()
    assert np.array_equal(controller.corrected(obs, np.zeros((4, 14)), on="setpoints"),
                          controller(obs).astype(np.float32))
    with pytest.raises(ValueError, match="a residual corrects one of"):
        ResidualOnClassical(Recorder(), None, "targets")
    with pytest.raises(PolicyConfigError, match="needs a residual run"):
        RunConfig(residual_on="setpoints")


def test_residual_run_starts_at_zero_and_exports_an_actor_that_adds_the_controller(tmp_path, capsys):
    from xt28_policy.classical import ClassicalConfig, ClassicalController, config_dict
    from xt28_policy.export import load_exported

    run = tmp_path / "residual"
    assert main(["--run-dir", str(run), "--lessons", "1", "--residual", "--steps-per-lesson", "128",
                 "--n-envs", "1", "--n-steps", "64", "--batch-size", "64", "--n-epochs", "1", "--eval-every", "128",
                 "--eval-episodes", "1", "--eval-max-steps", "100", "--threads", "1", "--no-progress-bar"]) == 0
    recorded = json.loads((run / "run.json").read_text())
    assert recorded["run"]["residual"] is True
    actor = load_exported(run / "lesson1" / "best_policy.pt")
    assert actor.metadata["residual"] == "classical" and actor.base is not None
    # the run recorded the controller it corrects, and its export names that one
    assert recorded["classical_config"] == config_dict(ClassicalConfig()) == actor.metadata["classical_config"]
    obs = np.zeros((3, 634), np.float32)
    obs[:, 34:] = 0.5
    obs[:, 0:2] = [[0.5, 0.1], [0.2, -0.3], [0.9, 0.0]]  # (targets ahead: the controller drives)
    with torch.no_grad():
        correction = actor.module(torch.from_numpy(obs)).numpy()
    expected = np.clip(ClassicalController()(obs) + correction, -1, 1)
    assert np.allclose(actor(obs), expected, atol=1e-6)
    assert np.abs(correction).max() < 0.05  # two small updates from the zeroed head: near the controller still
    # a residual export cannot start a plain run, nor a clone of the controller a residual one
    capsys.readouterr()
    assert main(["--run-dir", str(tmp_path / "plain"), "--lessons", "1", "--init",
                 str(run / "lesson1" / "best_policy.pt"), "--steps-per-lesson", "64", "--n-envs", "2", "--n-steps",
                 "32", "--batch-size", "64", "--threads", "1", "--no-progress-bar"]) != 0
    assert "is a residual actor" in capsys.readouterr().err
    assert not (tmp_path / "plain").exists()  # refused when planned: before any env, and no run folder left behind
    assert main(["--run-dir", str(tmp_path / "clone"), "--residual", "--init", "classical",
                 "--no-progress-bar"]) != 0
    assert "does not fit a residual run" in capsys.readouterr().err
    assert main(["--run-dir", str(tmp_path / "sde"), "--init", "classical", "--use-sde", "--no-progress-bar"]) != 0
    assert "use_sde (gSDE) with a warm start" in capsys.readouterr().err  # (its sigma would mean another thing)
    assert not (tmp_path / "sde").exists()
    assert main(["--run-dir", str(tmp_path / "scaled"), "--init", "classical", "--normalise-observations",
                 "--no-progress-bar"]) != 0
    assert "normalise_observations with a warm start (--init classical)" in capsys.readouterr().err
    assert not (tmp_path / "scaled").exists()
    # published correcting the wheel torques only: the actor ignores the rest of its network's action, and the
    # published evaluation is that actor's, run again on the run's evaluation episodes
    assert main(["--export-best", str(run), "--residual-channels", "wheels", "--publish", str(tmp_path / "pub")]) == 0
    wheels = load_exported(tmp_path / "pub" / "policy.pt")
    assert wheels.channels == ("wheels",) and wheels.name.endswith("+ classical (wheels corrected)")
    meta = wheels.metadata
    assert meta["residual_channels"] == ["wheels"] and meta["residual_channels_trained"] == list(actor.channels)
    assert np.allclose(wheels(obs), np.clip(ClassicalController()(obs) + correction * ([0] * 8 + [1] * 6), -1, 1),
                       atol=1e-6)
    evaluation = json.loads((tmp_path / "pub" / "evaluation.json").read_text())
    assert evaluation["n_episodes"] == 1 and evaluation["lesson"] == 1 and evaluation["timesteps"] == 128
    assert meta["evaluation"]["normalised_return_mean"] == evaluation["normalised_return_mean"]
    assert "published on the wheels only (residual RL" in (tmp_path / "pub" / "evaluation.md").read_text()
    assert meta["residual_on"] == "actions" and wheels.on == "actions"
    # a residual run started from a residual export corrects the controller the export names, to its own exports
    slower = config_dict(ClassicalConfig(cruise_speed_mps=0.5))
    (tmp_path / "pub" / "policy.json").write_text(json.dumps({**meta, "classical_config": slower}))
    follow = tmp_path / "follow"
    assert main(["--run-dir", str(follow), "--lessons", "1", "--residual", "--residual-channels", "wheels", "--init",
                 str(tmp_path / "pub" / "policy.pt"), "--steps-per-lesson", "64", "--n-envs", "1", "--n-steps", "64",
                 "--batch-size", "64", "--n-epochs", "1", "--eval-every", "64", "--eval-episodes", "1",
                 "--eval-max-steps", "50", "--threads", "1", "--no-progress-bar"]) == 0
    assert json.loads((follow / "run.json").read_text())["classical_config"] == slower
    assert load_exported(follow / "lesson1" / "best_policy.pt").base.config == ClassicalConfig(cruise_speed_mps=0.5)
    (tmp_path / "pub" / "policy.json").write_text(json.dumps(meta))
    assert main(["--run-dir", str(tmp_path / "setpoints"), "--lessons", "1", "--residual", "--residual-channels",
                 "wheels", "--residual-on", "setpoints", "--init", str(tmp_path / "pub" / "policy.pt"),
                 "--no-progress-bar"]) != 0
    assert "corrects the controller's actions and this run its setpoints" in capsys.readouterr().err
    assert not (tmp_path / "setpoints").exists()
    # a group it was not trained to correct cannot be published, and its network cannot start a run of others
    assert main(["--run-dir", str(tmp_path / "pistons"), "--lessons", "1", "--residual", "--residual-channels",
                 "pistons", "--init", str(tmp_path / "pub" / "policy.pt"), "--no-progress-bar"]) != 0
    assert "corrects the action groups ['wheels']" in capsys.readouterr().err
    best = run / "lesson1" / "best_policy.json"
    best.write_text(json.dumps({**json.loads(best.read_text()), "residual_channels": ["wheels"]}))
    assert main(["--export-best", str(run), "--residual-channels", "pistons", "--publish", str(tmp_path / "pub")]) != 0
    assert "cannot publish it correcting ['pistons']" in capsys.readouterr().err
    # (refused before anything was written: the policy published before is intact)
    assert load_exported(tmp_path / "pub" / "policy.pt").channels == ("wheels",)
    assert sorted(p.name for p in (tmp_path / "pub").iterdir()) == sorted(
        ["policy.pt", "policy.json", "evaluation.json", "evaluation.md", "metrics.csv", "learning_curve.png"])


def test_a_resumed_residual_run_corrects_the_controller_it_recorded_not_todays_defaults(tmp_path, capsys):
    from xt28_policy import curriculum
    from xt28_policy.classical import ClassicalConfig, config_dict
    from xt28_policy.config import PPOConfig, RunConfig
    from xt28_policy.envs import make_vec_env
    from xt28_policy.errors import CheckpointError
    from xt28_policy.train import _plan_resume

    run = tmp_path / "run"
    run.mkdir()
    info = dict(lessons=[1], n_envs=1, ppo=PPOConfig().to_dict(), run=RunConfig(residual=True).to_dict(), init=None,
                imitation=None)
    curriculum.save_run_info(run, info)
    curriculum.save_state(run, curriculum.CurriculumState(lessons=(1,), steps_per_lesson=64))
    # a run from before the controller was recorded: the one its best policy names, else today's defaults,
    # recorded from now on, and said so
    slower = ClassicalConfig(cruise_speed_mps=0.5)
    (run / "lesson1").mkdir()
    (run / "lesson1" / "best_policy.json").write_text(json.dumps({"classical_config": config_dict(slower)}))
    assert _plan_resume(run, None, {}).classical_config == slower
    assert "the one " + str(run / "lesson1" / "best_policy.json") + " names" in capsys.readouterr().out
    assert curriculum.load_run_info(run)["classical_config"] == config_dict(slower)
    (run / "lesson1" / "best_policy.json").unlink()
    curriculum.save_run_info(run, info)
    assert _plan_resume(run, None, {}).classical_config == ClassicalConfig()
    assert "names no classical controller" in capsys.readouterr().out
    assert curriculum.load_run_info(run)["classical_config"] == config_dict(ClassicalConfig())
    # a run recorded on another controller than today's default goes on correcting that one, in its envs too
    curriculum.save_run_info(run, {**info, "classical_config": config_dict(slower)})
    plan = _plan_resume(run, None, {})
    assert plan.classical_config == slower and "named no" not in capsys.readouterr().out
    venv = make_vec_env(1, 1, subprocess=False, residual=True, classical_config=plan.classical_config)
    try:
        assert venv.venv.envs[0].get_wrapper_attr("controller").config == slower
    finally:
        venv.close()
    # a malformed record is refused before any env is made, naming the run and the field
    curriculum.save_run_info(run, {**info, "classical_config": {"cruise_speed_mps": "fast"}})
    with pytest.raises(CheckpointError, match=r"field 'classical_config': field 'cruise_speed_mps'"):
        _plan_resume(run, None, {})


def test_a_residual_run_on_the_setpoints_exports_an_actor_that_corrects_them(tmp_path):
    from xt28_policy.classical import ClassicalController
    from xt28_policy.export import load_exported

    run = tmp_path / "setpoints"
    assert main(["--run-dir", str(run), "--lessons", "1", "--residual", "--residual-on", "setpoints",
                 "--residual-channels", "pistons", "wheels", "--steps-per-lesson", "64", "--n-envs", "1",
                 "--n-steps", "64", "--batch-size", "64", "--n-epochs", "1", "--eval-every", "64",
                 "--eval-episodes", "1", "--eval-max-steps", "100", "--threads", "1", "--no-progress-bar"]) == 0
    actor = load_exported(run / "lesson1" / "best_policy.pt")
    assert actor.on == "setpoints" and actor.metadata["residual_on"] == "setpoints"
    assert actor.name.endswith("(pistons, wheels corrected) (setpoints)")
    obs = np.zeros((2, 634), np.float32)
    obs[:, 34:] = 0.5
    obs[:, 0:2] = [[0.5, 0.1], [0.2, -0.3]]
    with torch.no_grad():
        correction = actor.module(torch.from_numpy(obs)).numpy()
    correction[:, :2] = 0.0  # (the articulation is not among its groups)
    assert np.allclose(actor(obs), np.clip(ClassicalController()(obs, correction), -1, 1), atol=1e-6)


def test_a_residual_export_says_so_where_its_start_is_described():
    from xt28_policy.report import init_line

    assert "added to the classical controller's" in init_line({"residual": "classical", "init": {"kind": "random"}})
    assert init_line({"init": {"kind": "random"}}) == "a randomly initialised network (the paper's start)"
    assert "controller's, on the pistons and wheels only (residual" in init_line(
        {"residual": "classical", "residual_channels": ["pistons", "wheels"]})


def test_a_target_criterion_curriculum_loosens_the_training_envs_only(tmp_path):
    """``--train-target-tolerance D DEG --train-target-tolerance-steps N``: the training envs count a target
    reached within D m and DEG deg at the lesson's start, shrinking linearly to the paper's 0.3 m and 9 deg over
    N steps, set at each rollout's start (that no other env gets one: the all-deviations run above)."""
    import math

    from xt28_policy.callbacks import TargetToleranceCallback
    from xt28_policy.config import PPOConfig, RunConfig
    from xt28_policy.envs import make_vec_env
    from xt28_policy.model import make_ppo
    from xt28_sim.reward import TARGET_DISTANCE_M, TARGET_HEADING_RAD

    paper = (TARGET_DISTANCE_M, float(TARGET_HEADING_RAD))
    assert not RunConfig().loosens_target and RunConfig().target_tolerance(0) == paper
    run = RunConfig(train_target_tolerance=(2.1, 29.0), train_target_tolerance_steps=200)
    assert run.loosens_target and run.target_tolerance(0) == pytest.approx((2.1, math.radians(29.0)))
    assert run.target_tolerance(100) == pytest.approx((1.2, math.radians(19.0)))
    assert run.target_tolerance(200) == paper and run.target_tolerance(10**6) == paper  # (exactly the paper's)
    fixed = RunConfig(train_target_tolerance=(1.0, 15.0))  # (0 steps: as given for the whole lesson)
    assert fixed.target_tolerance(10**6) == pytest.approx((1.0, math.radians(15.0)))
    for bad in ((0.2, 9.0), (1.0, 8.0), (1.0, 181.0), (float("inf"), 20.0), (1.0,)):
        with pytest.raises(PolicyConfigError, match="train_target_tolerance must be"):
            RunConfig(train_target_tolerance=bad)
    with pytest.raises(PolicyConfigError, match="train_target_tolerance_steps must be"):
        RunConfig(train_target_tolerance_steps=-1)
    with pytest.raises(PolicyConfigError, match="shrinks a loosened criterion"):
        RunConfig(train_target_tolerance_steps=1000)  # (nothing to shrink: refused, not ignored)

    venv = make_vec_env(1, 1, subprocess=False)
    try:
        model = make_ppo(venv, PPOConfig().replace(n_envs=1, n_steps=64, batch_size=64, n_epochs=1), lesson=1)
        callback = TargetToleranceCallback(run, lesson_start_timesteps=-28)  # (the lesson began before this session)
        model.learn(192, callback=callback)
        # rollouts started at steps 0, 64 and 128: the envs have the criterion of the last, 156 into the lesson
        assert venv.get_attr("target_tolerance") == [run.target_tolerance(156)] == [callback.tolerance]
    finally:
        venv.close()
    from xt28_policy.report import _run_label

    (tmp_path / "run.json").write_text(json.dumps({"ppo": {}, "run": run.to_dict()}))
    assert "target within 2.1 m, 29 deg to the paper's over 0.2 k steps" in _run_label(tmp_path)
