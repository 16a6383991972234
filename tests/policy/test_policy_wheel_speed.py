"""Wheel actions as speed commands (our deviation, ``--wheel-actions speed``): the law, the vehicle holding the
commanded speed while it drives on rough ground (where a torque action gives the speed limit or nothing), and
what refuses to mix with it.  A run with it, its evaluation by both paths and its export: test_policy_deviations.py."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from xt28_msgs_py import observation
from xt28_policy.classical import slope_torque_action
from xt28_policy.config import RunConfig
from xt28_policy.envs import ActionDelay, WheelSpeedCommands, make_env
from xt28_policy.errors import ExportError, PolicyConfigError
from xt28_policy.train import main
from xt28_policy.wheel_speed import GAIN_PER_MPS, SPEED_LIMIT_MPS, speed_commands, torque_actions
from xt28_sim import constants, sensors

WHEELS = constants.ACTION_WHEELS


def _level_obs(n: int, speeds_mps, grade: float = 0.0) -> np.ndarray:
    """(n, 634) observations on a plane of slope ``grade`` (dh/dx along the heading) at forward ``speeds_mps``."""
    x, _ = np.meshgrid(sensors.HEIGHTMAP_X_M, sensors.HEIGHTMAP_Y_M, indexing="ij")
    obs = np.zeros((n, 634), np.float32)
    obs[:, 34:] = ((grade * x / observation.HEIGHTMAP_RANGE_M + 1.0) / 2.0).ravel()
    obs[:, 3] = speeds_mps
    return obs


def test_the_law_turns_speed_commands_into_torque_actions_on_the_wheels_only():
    assert SPEED_LIMIT_MPS == pytest.approx(0.975)  # (1.5 rad/s at the 0.65 m rim)
    rng = np.random.default_rng(0)
    action = rng.uniform(-1, 1, (4, 14)).astype(np.float32)
    action[:, WHEELS] = [[0.5] * 6, [0.2, 0.4, 0.6, 0.8, 1.0, 0.0], [-1.0] * 6, [3.0] * 6]
    obs = _level_obs(4, [0.0, 0.5, 1.2, 0.0])
    out = torque_actions(obs, action)
    assert out.dtype == np.float32 and out.shape == (4, 14)
    assert np.array_equal(out[:, :8], action[:, :8])  # articulation and pistons as the policy sent them
    command = np.clip(action[:, WHEELS], -1, 1) * SPEED_LIMIT_MPS  # (a command beyond 1 is the limit's)
    expected = np.clip(GAIN_PER_MPS * (command - obs[:, 3:4]), -1, 1)
    assert np.allclose(out[:, WHEELS], expected, atol=1e-6)
    assert np.allclose(out[3, WHEELS], GAIN_PER_MPS * SPEED_LIMIT_MPS)  # (3.0 asks for the limit, as 1.0 does)
    assert np.array_equal(torque_actions(obs[1], action[1]), out[1])  # one observation as a row of a batch
    # on 18 deg uphill, a vehicle at its commanded speed gets the torque that holds it there: its weight's share
    slope = math.tan(math.radians(18.0))
    uphill = torque_actions(_level_obs(1, [0.5], slope), np.full((1, 14), 0.5 / SPEED_LIMIT_MPS, np.float32))
    hold = math.sin(math.radians(18.0)) * constants.TOTAL_MASS_KG * constants.GRAVITY_MPS2 * \
        constants.WHEEL_RADIUS_M / constants.N_WHEELS / constants.WHEEL_TORQUE_LIMIT_NM
    assert hold == pytest.approx(0.276, abs=1e-3) and float(slope_torque_action(slope)) == pytest.approx(hold)
    assert np.allclose(uphill[0, WHEELS], hold, atol=1e-4)


def test_the_inverse_law_gives_the_commands_of_given_torques():
    rng = np.random.default_rng(1)
    obs = _level_obs(50, rng.uniform(-0.2, 0.9, 50), math.tan(math.radians(10.0)))
    torque = rng.uniform(-0.4, 0.6, (50, 14)).astype(np.float32)
    command = speed_commands(obs, torque)
    assert np.array_equal(command[:, :8], torque[:, :8])
    inside = np.abs(command[:, WHEELS]) < 1.0
    assert 0.3 < inside.mean() < 1.0  # (both kinds among them)
    again = torque_actions(obs, command)[:, WHEELS]
    assert np.allclose(again[inside], torque[:, WHEELS][inside], atol=1e-6)
    assert np.allclose(np.abs(command[:, WHEELS][~inside]), 1.0)  # the rest at the range's end, the torque beyond


def _drive(env, wheel_action: float, steps: int = 96) -> tuple[np.ndarray, np.ndarray]:
    """A constant action for ``steps`` control steps (pose held, every wheel at ``wheel_action``): the vehicle's
    positions in the simulator (not the observation the law reads) (steps, 2) [m] and observed forward speeds."""
    env.reset(seed=0)
    vehicle = env.unwrapped.vehicle
    action = env.unwrapped.hold_action().astype(np.float32)
    action[WHEELS] = wheel_action
    path, forward = [], []
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated), info
        path.append(vehicle.base_frame()[0][:2].copy())
        forward.append(float(obs[3]))
    return np.array(path), np.array(forward)


def _path_speed(env, wheel_action: float, steps: int = 96, settle: int = 36) -> float:
    """The vehicle's mean speed along its path [m/s] after ``settle`` steps of :func:`_drive`."""
    path = _drive(env, wheel_action, steps)[0][settle:]
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum() / ((steps - settle - 1) *
                                                                        constants.RATES.control_dt_s))


def test_speed_commands_hold_their_speed_on_rough_ground_where_torque_actions_give_the_limit():
    # a lesson-1 terrain: any torque action much above 0.008 runs the vehicle at its wheels' limit
    env = make_env(1, 1)
    try:
        assert _path_speed(env, 0.05) > 0.9 and _path_speed(env, 0.3) > 0.9
        assert abs(_path_speed(WheelSpeedCommands(env), 0.6) - 0.6 * SPEED_LIMIT_MPS) < 0.05  # (0.575 measured)
        # a command two control steps late (--action-delay 2, or a slow command path) still settles: the law's gain
        # is low enough for it (with gain 1 it oscillated between 0.10 and 1.00 m/s)
        forward = _drive(WheelSpeedCommands(ActionDelay(env, 2)), 0.6)[1]
        assert forward.max() < 0.9 and np.abs(forward[-24:] - 0.6 * SPEED_LIMIT_MPS).max() < 0.08, forward
    finally:
        env.close()
    # a scanned lesson-4 terrain, 18 deg up and rough: each command its own speed, a little below it (0.17, 0.47,
    # 0.64 m/s measured for 0.29, 0.585, 0.88: the P law's share of the climb, and at the top the wheels' slip
    # under their 1.5 rad/s), where a torque action either stalls or runs away downhill
    env = WheelSpeedCommands(make_env(4, 0))
    try:
        found = [_path_speed(env, a) for a in (0.3, 0.6, 0.9)]
    finally:
        env.close()
    assert all(-0.3 < v - a * SPEED_LIMIT_MPS < 0.05 for v, a in zip(found, (0.3, 0.6, 0.9), strict=True)), found
    assert 0.1 < found[0] and found[0] + 0.15 < found[1] < found[2] - 0.1, found


def test_the_training_envs_take_speed_commands_only_when_asked():
    from xt28_policy.envs import make_vec_env

    for mode, wrapped in (("speed", True), ("torque", False)):
        venv = make_vec_env(1, 1, subprocess=False, wheel_actions=mode)
        try:
            assert venv.env_is_wrapped(WheelSpeedCommands) == [wrapped]
        finally:
            venv.close()


def test_speed_commands_refuse_what_would_mean_another_thing():
    with pytest.raises(PolicyConfigError, match="wheel_actions must be one of"):
        RunConfig(wheel_actions="fast")
    with pytest.raises(PolicyConfigError, match="with a residual run"):
        RunConfig(residual=True, wheel_actions="speed")


def test_an_export_names_its_wheel_actions_or_is_refused(tmp_path, small_model, capsys):
    from xt28_policy.config import PPOConfig
    from xt28_policy.export import NETWORK_KEYS, load_exported, save_exported

    network = {k: getattr(PPOConfig(), k) for k in NETWORK_KEYS}
    path = save_exported(tmp_path / "speed.pt", small_model.policy.state_dict(), network,
                         {"lesson": 1, "wheel_actions": "speed"})
    actor = load_exported(path)
    assert actor.wheel_actions == "speed" and actor.name.endswith("(wheel speed commands)")
    obs = _level_obs(2, [0.2, 0.7])
    import torch

    with torch.no_grad():
        raw = actor.module(torch.from_numpy(obs)).numpy()
    assert np.array_equal(actor(obs), torque_actions(obs, raw))
    # its network cannot start a run of torque actions, nor a torque export one of speed commands: refused when
    # the run is planned, no folder left
    torque = save_exported(tmp_path / "torque.pt", small_model.policy.state_dict(), network, {"lesson": 1})
    for init, mode, said in ((path, "torque", "trained with speed wheel actions and this run's are torque"),
                             (torque, "speed", "trained with torque wheel actions and this run's are speed")):
        capsys.readouterr()
        assert main(["--run-dir", str(tmp_path / mode), "--lessons", "1", "--init", str(init), "--wheel-actions",
                     mode, "--no-progress-bar"]) != 0
        assert said in capsys.readouterr().err
        assert not (tmp_path / mode).exists()
    meta = json.loads(path.with_suffix(".json").read_text())
    for bad in ({"wheel_actions": "fast"}, {"wheel_actions": 1}, {"wheel_actions": "speed", "residual": "classical"}):
        path.with_suffix(".json").write_text(json.dumps({**meta, **bad}))
        with pytest.raises(ExportError, match="field 'wheel_actions'"):
            load_exported(path)
