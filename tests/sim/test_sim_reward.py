"""Reward terms and slip definitions against hand-worked values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from xt28_sim import reward as rewards
from xt28_sim import sensors

EVEN = np.full(6, 1.0 / 6.0)


def _inputs(**overrides) -> rewards.RewardInputs:
    base = dict(
        d_prev_m=10.0, d_m=9.95, heading_error_rad=0.0, reached=False, roll_rad=0.0, speed_mps=0.6,
        wheel_loads=EVEN, slip=np.zeros(6), slip_angle=np.zeros(6), work_j=0.0, work_max_j=1000.0,
        n_sidewall=0, k_tar=12.6,
    )
    base.update(overrides)
    return rewards.RewardInputs(**base)


def test_progress_is_distance_gained_times_control_rate():
    assert rewards.r_prog(_inputs()) == pytest.approx(0.05 * 12.0)


def test_heading_term_tightens_near_the_target():
    # Psi = 0.2 rad at d = 5 m: exp(-0.5 (0.2 / 1)^2); at d = 1 m: exp(-0.5 (0.2 / 0.2)^2)
    assert rewards.r_head(_inputs(heading_error_rad=0.2, d_m=5.0)) == pytest.approx(math.exp(-0.02))
    assert rewards.r_head(_inputs(heading_error_rad=0.2, d_m=1.0)) == pytest.approx(math.exp(-0.5))


def test_roll_term_is_one_below_5_degrees_then_gaussian():
    assert rewards.r_roll(_inputs(roll_rad=math.radians(4.9))) == 1.0
    phi = math.radians(10.0)
    assert rewards.r_roll(_inputs(roll_rad=-phi)) == pytest.approx(math.exp(-0.5 * (phi / (math.pi / 16)) ** 2))


def test_speed_term_decays_above_the_limit():
    assert rewards.r_speed(_inputs(speed_mps=0.5)) == 1.0
    assert rewards.r_speed(_inputs(speed_mps=1.0)) == pytest.approx(math.exp(2 * (0.8 - 1.0)))


def test_forces_term_from_the_std_of_normalised_loads():
    assert rewards.r_forces(_inputs()) == pytest.approx(1.0)
    loads = np.array([0.3, 0.3, 0.1, 0.1, 0.1, 0.1])  # std = 0.0942809
    expected = math.exp(-0.5 * (0.0942809 / 0.1) ** 2)
    assert rewards.r_forces(_inputs(wheel_loads=loads)) == pytest.approx(expected, rel=1e-5)


def test_slip_terms_are_products_over_wheels():
    slip = np.array([0.3, 0, 0, 0, 0, -0.3])
    assert rewards.r_slip_par(_inputs(slip=slip)) == pytest.approx(math.exp(-0.5) ** 2)
    alpha = np.array([math.pi / 12, 0, 0, 0, 0, 1.0])  # 15 deg -> 0.5; 1 rad is clipped to pi/6 -> 0
    assert rewards.r_slip_perp(_inputs(slip_angle=alpha)) == pytest.approx(0.0, abs=1e-12)
    alpha[-1] = 0.0
    assert rewards.r_slip_perp(_inputs(slip_angle=alpha)) == pytest.approx(0.5 * math.cos(math.pi / 2) + 0.5)


def test_energy_and_sidewall_penalties():
    assert rewards.r_energy(_inputs(work_j=250.0)) == pytest.approx(-0.25)
    assert rewards.r_side(_inputs(n_sidewall=3)) == pytest.approx(-0.6)


def test_target_bonus_and_composition():
    i = _inputs(reached=True, heading_error_rad=0.1, d_m=0.2, d_prev_m=0.25, roll_rad=math.radians(8),
                speed_mps=0.9, work_j=100.0, n_sidewall=1)
    total, t = rewards.compute(i)
    expected = (
        12.6
        + t["r_prog"] * t["r_roll"] * t["r_speed"] * t["r_forces"]
        * (t["r_head"] + t["r_slip_par"] + t["r_slip_perp"]) / 3
        - 0.1
        - 0.2
    )
    assert t["r_tar"] == 12.6
    assert total == pytest.approx(expected)
    assert set(t) == {"r_tar", "r_prog", "r_head", "r_roll", "r_speed", "r_forces", "r_slip_par", "r_slip_perp",
                      "r_energy", "r_side"}


def test_max_return_and_target_bonus():
    # d0 = 20 m: d0 f = 240; k_tar = 0.05 / 0.95 * 240; max = 240 + k_tar
    assert rewards.target_bonus(20.0) == pytest.approx(0.05 / 0.95 * 240.0)
    assert rewards.max_return(20.0) == pytest.approx(240.0 + 0.05 / 0.95 * 240.0)
    assert rewards.target_bonus(20.0) / rewards.max_return(20.0) == pytest.approx(0.05)
    # another share (a training deviation): k_tar = 0.25 / 0.75 * 240, and still that share of the maximum
    assert rewards.target_bonus(20.0, 0.25) == pytest.approx(80.0)
    assert rewards.max_return(20.0, 0.25) == pytest.approx(320.0)
    assert rewards.target_bonus(20.0, 0.0) == 0.0 and rewards.max_return(20.0, 0.0) == pytest.approx(240.0)


def test_target_reached_needs_distance_and_heading():
    assert rewards.target_reached(0.29, math.radians(8.9))
    assert not rewards.target_reached(0.31, 0.0)
    assert not rewards.target_reached(0.1, math.radians(9.1))


UP = (0.0, 0.0, 1.0)


def _wheel(v_fwd: float, v_lat: float, omega: float):
    """One wheel (and five copies) with its axle along +y on level ground, moving (v_fwd, v_lat), spinning
    omega; returns (velocities, axles, angular velocities, contact normals)."""
    vel = np.tile([v_fwd, v_lat, 0.0], (6, 1))
    axles = np.tile([0.0, 1.0, 0.0], (6, 1))
    ang = np.tile([0.0, omega, 0.0], (6, 1))
    return vel, axles, ang, [UP] * 6


def test_longitudinal_slip_definition():
    r = 0.65
    # driving 1 m/s with the tyre surface at 1.1 m/s: (1 - 1.1) / 1 = -0.1
    slip, angle = sensors.wheel_slip(*_wheel(1.0, 0.0, 1.1 / r), radius_m=r)
    assert slip[0] == pytest.approx(-0.1)
    assert angle[0] == pytest.approx(0.0)
    # locked wheel sliding: (1 - 0) / 1 = 1
    assert sensors.wheel_slip(*_wheel(1.0, 0.0, 0.0), radius_m=r)[0][0] == pytest.approx(1.0)
    # standstill, wheel spinning: guarded denominator, clipped to -1
    assert sensors.wheel_slip(*_wheel(0.0, 0.0, 2.0), radius_m=r)[0][0] == pytest.approx(-1.0)
    # standstill at rest: no slip
    assert sensors.wheel_slip(*_wheel(0.0, 0.0, 0.0), radius_m=r)[0][0] == 0.0


def test_slip_angle_definition():
    slip, angle = sensors.wheel_slip(*_wheel(1.0, 0.2, 1.0 / 0.65))
    assert angle[0] == pytest.approx(math.atan2(0.2, 1.0))
    assert slip[0] == pytest.approx(0.0, abs=1e-12)
    # reversing: the angle is measured against the wheel's line, not its forward direction
    assert sensors.wheel_slip(*_wheel(-1.0, 0.2, -1.0 / 0.65))[1][0] == pytest.approx(math.atan2(0.2, 1.0))


def test_sidewall_rule_is_60_degrees_from_the_axle():
    centres = np.zeros((3, 3))
    axles = np.tile([0.0, 1.0, 0.0], (3, 1))
    bottom = [0.0, 0.0, -0.65]
    at_59 = [0.0, 0.65 * math.cos(math.radians(59)), -0.65 * math.sin(math.radians(59))]
    at_61 = [0.0, 0.65 * math.cos(math.radians(61)), -0.65 * math.sin(math.radians(61))]
    flags = sensors.is_sidewall(np.array([bottom, at_59, at_61]), centres, axles)
    assert flags.tolist() == [False, True, False]


def test_slip_on_an_incline_is_along_the_slope_and_zero_when_rolling():
    """On an 18 deg plane the wheel rolls along the slope: its 3-D velocity, not the horizontal part,
    is the forward speed (the horizontal reading gave 1 - 1/cos 18 deg = -5.1 % without any slip)."""
    t = math.radians(18.0)
    r = 0.65
    n = (-math.sin(t), 0.0, math.cos(t))  # the plane rises towards +x
    v = 1.0 * np.array([math.cos(t), 0.0, math.sin(t)])  # 1 m/s up the slope
    slip, angle = sensors.wheel_slip([v], [(0.0, 1.0, 0.0)], [(0.0, 1.0 / r, 0.0)], [n], radius_m=r)
    assert slip[0] == pytest.approx(0.0, abs=1e-12) and angle[0] == pytest.approx(0.0, abs=1e-12)
    # the same wheel with its tread 10 % slower than the ground: +10 % slip
    slip, _ = sensors.wheel_slip([v], [(0.0, 1.0, 0.0)], [(0.0, 0.9 / r, 0.0)], [n], radius_m=r)
    assert slip[0] == pytest.approx(0.1)


def test_a_sphere_touching_off_its_equator_rolls_on_the_smaller_circle():
    """A rolling sphere wheel whose contact is 20 deg off the tread's middle plane (a side slope under a
    level axle) travels omega R cos 20 deg per second: that is no slip."""
    b, r = math.radians(20.0), 0.65
    n = (0.0, math.sin(b), math.cos(b))  # normal tilted towards the axle
    v = (2.0 * r * math.cos(b), 0.0, 0.0)
    slip, _ = sensors.wheel_slip([v], [(0.0, 1.0, 0.0)], [(0.0, 2.0, 0.0)], [n], radius_m=r)
    assert slip[0] == pytest.approx(0.0, abs=1e-12)


def test_a_wheel_without_contact_has_no_slip():
    """An airborne driven wheel spins freely: no slip and no slip angle (its zero load says it is in the air)."""
    vel, axles, ang, normals = _wheel(0.5, 0.3, 1.5)
    normals[2] = None
    slip, angle = sensors.wheel_slip(vel, axles, ang, normals)
    assert slip[2] == 0.0 and angle[2] == 0.0
    assert slip[0] != 0.0 and angle[0] != 0.0


def test_sensors_take_arrays_or_row_lists_alike():
    """The per-wheel loops accept (n, 3) arrays or lists of (x, y, z) rows, with the same values."""
    rng = np.random.default_rng(3)
    vel, ang = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    axles = rng.normal(size=(6, 3))
    axles /= np.linalg.norm(axles, axis=1, keepdims=True)
    normals = rng.normal(size=(6, 3)) + [0.0, 0.0, 3.0]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    a_slip, a_angle = sensors.wheel_slip(vel, axles, ang, normals)
    l_slip, l_angle = sensors.wheel_slip(vel.tolist(), [tuple(r) for r in axles.tolist()], ang.tolist(),
                                         [tuple(r) for r in normals.tolist()])
    assert np.array_equal(a_slip, l_slip) and np.array_equal(a_angle, l_angle)
    points, centres = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    assert np.array_equal(
        sensors.is_sidewall(points, centres, axles[:4]),
        sensors.is_sidewall(points.tolist(), centres.tolist(), axles[:4].tolist()),
    )
    with pytest.raises(ValueError):  # one centre short
        sensors.is_sidewall(points, centres[:3], axles[:4])


def test_heightmap_points_into_given_arrays_equal_the_allocating_call():
    x, y = sensors.heightmap_points(np.array([3.0, -2.0]), 0.7)
    out = (np.empty(sensors.HEIGHTMAP_SHAPE), np.empty(sensors.HEIGHTMAP_SHAPE))
    got = sensors.heightmap_points(np.array([3.0, -2.0]), 0.7, out=out)
    assert got[0] is out[0] and np.array_equal(got[0], x) and np.array_equal(got[1], y)
    # the cell 7.25 m ahead and 4.75 m to the left, heading 0.7 rad
    c, s = math.cos(0.7), math.sin(0.7)
    assert x[0, 0] == pytest.approx(3.0 + c * 7.25 - s * 4.75)
    assert y[0, 0] == pytest.approx(-2.0 + s * 7.25 + c * 4.75)


def test_reward_config_defaults_are_the_papers_and_a_change_reaches_only_its_term():
    assert rewards.PAPER == rewards.RewardConfig()
    cfg = rewards.PAPER
    assert (cfg.k_d_m, cfg.k_roll_rad, cfg.v_lim_mps, cfg.k_speed) == (5.0, math.pi / 16, 0.8, 2.0)
    assert (cfg.k_forces, cfg.k_slip, cfg.k_alpha) == (0.1, 0.3, 6.0)
    assert (cfg.k_energy, cfg.k_sidewall) == (-1.0, -0.2)
    i = _inputs(slip=np.full(6, 0.2))
    _, paper = rewards.compute(i)
    _, soft = rewards.compute(i, rewards.PAPER.replace(k_slip=0.6))
    assert soft["r_slip_par"] > paper["r_slip_par"]
    assert {k: v for k, v in soft.items() if k != "r_slip_par"} == {k: v for k, v in paper.items() if k != "r_slip_par"}
    with pytest.raises(ValueError, match="k_slip"):
        rewards.RewardConfig(k_slip=0.0)
    assert cfg.target_bonus_fraction == 0.05
    for bad in (1.0, -0.1, float("nan"), True):
        with pytest.raises(ValueError, match=r"target_bonus_fraction must be a share of the return in \[0, 1\)"):
            rewards.RewardConfig(target_bonus_fraction=bad)


def test_env_computes_its_reward_with_its_config():
    from xt28_sim import constants
    from xt28_sim.env import Xt28Env

    drive = np.zeros(14, dtype=np.float32)
    drive[constants.ACTION_WHEELS] = 0.5
    terms = []
    for config in (rewards.PAPER, rewards.PAPER.replace(k_energy=0.0)):
        env = Xt28Env(lesson=1, reward=config)
        env.reset(seed=0)
        terms.append(env.step(drive)[4]["reward_terms"])
        env.close()
    assert terms[0]["r_energy"] < 0 and terms[1]["r_energy"] == 0.0
    assert terms[0]["r_prog"] == terms[1]["r_prog"]  # the same physics, only the weight differs


def test_env_takes_its_target_bonus_and_maximum_return_from_its_config():
    """A larger target bonus: the episode's k_tar (what r_tar pays for a target reached) and the maximum return
    its return is normalised by both follow the config's share."""
    from xt28_sim.env import Xt28Env

    found = []
    for config in (rewards.PAPER, rewards.PAPER.replace(target_bonus_fraction=0.25)):
        env = Xt28Env(lesson=1, reward=config)
        _, info = env.reset(seed=0)
        found.append((env.k_tar, info["max_return"], env.d0))
        env.close()
    (k_paper, max_paper, d0), (k_big, max_big, d0_big) = found
    assert d0 == d0_big  # (the same episode)
    assert k_paper == pytest.approx(0.05 * max_paper) and max_paper == pytest.approx(rewards.max_return(d0))
    assert k_big == pytest.approx(0.25 * max_big) and max_big == pytest.approx(d0 * 12.0 / 0.75)


def test_a_looser_target_criterion_counts_a_pose_the_papers_does_not():
    """``Xt28Env.set_target_tolerance`` (a training curriculum's criterion): the same step 1 m short of the target
    is running under the paper's 0.3 m and 9 deg, and reached within 1.5 m and 20 deg; looser only."""
    from xt28_sim.env import Xt28Env
    from xt28_sim.episode import Pose2D
    from xt28_sim.errors import ConfigError

    assert rewards.target_reached(1.2, math.radians(15.0), 1.5, math.radians(20.0))
    assert not rewards.target_reached(1.2, math.radians(21.0), 1.5, math.radians(20.0))
    ends = []
    for tolerance in (None, (1.5, math.radians(20.0))):
        env = Xt28Env(lesson=1, start=Pose2D(0.0, 0.0, 0.0), target=Pose2D(1.0, 0.0, 0.0))
        try:
            assert env.target_tolerance == (rewards.TARGET_DISTANCE_M, float(rewards.TARGET_HEADING_RAD))
            env.reset(seed=0)
            if tolerance is not None:
                env.set_target_tolerance(*tolerance)
                assert env.target_tolerance == tolerance
            _, _, terminated, _, info = env.step(env.hold_action())
            assert 0.5 < info["distance_m"] < 1.5 and abs(info["heading_error_rad"]) < math.radians(9.0), info
            ends.append((info["reason"], terminated, info["reward_terms"]["r_tar"] > 0))
            env.reset(seed=1)  # (a training env's next episodes keep it: it is set once a rollout)
            assert env.target_tolerance == (tolerance or env.target_tolerance)
            for bad in ((0.29, 1.0), (1.0, math.radians(8.9)), (float("nan"), 1.0), (1.0, 4.0), (True, 1.0)):
                with pytest.raises(ConfigError, match="set_target_tolerance"):
                    env.set_target_tolerance(*bad)
        finally:
            env.close()
    assert ends == [("running", False, False), ("target_reached", True, True)]
