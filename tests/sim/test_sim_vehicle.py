"""The vehicle model: mass, loads at rest, driving, steering, the wheel-speed clamp, the pistons."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest
from sim_helpers import MID_PISTON, disconnect, make_vehicle, roll_pitch_yaw, run, wheel_loads

from xt28_msgs_py import pistons
from xt28_sim import constants, suspension
from xt28_sim.errors import ConfigError
from xt28_sim.vehicle import Vehicle, VehicleParams


@pytest.fixture
def flat():
    cid, v = make_vehicle()
    yield v
    disconnect(cid)


def test_total_mass_is_16800_kg_and_load_adds_on_top():
    for load in (0.0, 10000.0):
        cid, v = make_vehicle(load_kg=load)
        n = p.getNumJoints(v.body, physicsClientId=cid)
        mass = sum(p.getDynamicsInfo(v.body, j, physicsClientId=cid)[0] for j in range(-1, n))
        assert mass == pytest.approx(16800.0 + load)
        disconnect(cid)


def test_wheel_loads_at_rest_sum_to_weight(flat):
    loads = wheel_loads(flat)
    weight = constants.TOTAL_MASS_KG * constants.GRAVITY_MPS2
    assert loads.sum() == pytest.approx(weight, rel=0.02)
    assert np.all(loads > 0.05 * weight / 6)  # every wheel carries load


def test_equal_forward_torque_drives_straight(flat):
    v = flat
    x0, y0 = v.base_frame()[0][:2]
    _, _, yaw0 = roll_pitch_yaw(v)
    v.set_brake(False)
    a = np.zeros(14)
    a[constants.ACTION_SUSPENSION] = 0.0
    a[constants.ACTION_WHEELS] = 0.4
    v.set_action(a)
    run(v, 8.0)
    x1, y1 = v.base_frame()[0][:2]
    _, _, yaw1 = roll_pitch_yaw(v)
    assert x1 - x0 > 4.0  # it drove forward
    assert abs(y1 - y0) < 0.05 * (x1 - x0)  # and straight
    assert abs(yaw1 - yaw0) < math.radians(2.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_articulation_turns_left_for_positive_angles(flat, sign):
    v = flat
    _, _, yaw0 = roll_pitch_yaw(v)
    v.set_brake(False)
    a = np.zeros(14)
    a[constants.ACTION_ARTICULATION] = sign
    a[constants.ACTION_WHEELS] = 0.4
    v.set_action(a)
    run(v, 5.0)  # (about 100 deg of turn: well short of the half turn where the yaw difference wraps)
    _, _, yaw1 = roll_pitch_yaw(v)
    assert np.allclose(v.q[0:2], sign * constants.ARTICULATION_LIMIT_RAD, atol=0.03)
    turned = (yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi
    assert sign * turned > math.radians(20.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_articulation_end_stop_holds_against_six_times_the_drive_torque(sign):
    """At full lock, a yaw torque of 300 kN m (the drive has 50) on the rear frame, on frictionless
    ground, presses the rear joint against its stop: it holds within a degree."""
    cid, v = make_vehicle(friction=0.0)
    try:
        a = np.zeros(14)
        a[constants.ACTION_ARTICULATION] = sign
        v.set_action(a)
        run(v, 3.0)
        worst = 0.0
        for _ in range(120):  # 2 s of physics steps, the torque applied at each
            p.applyExternalTorque(v.body, v.rear, [0.0, 0.0, -sign * 3.0e5], p.WORLD_FRAME, physicsClientId=cid)
            v.step(substeps=1)
            worst = max(worst, sign * float(v.q[1]))
        assert worst < constants.ARTICULATION_LIMIT_RAD + math.radians(1.0)
    finally:
        disconnect(cid)


def test_wheel_torque_clamp_holds_speed_limit(flat):
    """[P III-B] a wheel faster than 1.5 rad/s in its torque's direction gets no torque, so that it
    accelerates no further: under full torque the wheels reach the limit, and from then on every wheel
    above it is unpowered and none gets faster than the launch left it.  (The launch itself overshoots:
    the compliant suspension squats, which swings the arms back, and the joint speed is the hub
    motor's, relative to its arm; the coasting vehicle has no rolling resistance to slow it.)"""
    v = flat
    v.set_brake(False)
    a = np.zeros(14)
    a[constants.ACTION_WHEELS] = 1.0  # full torque: would accelerate far beyond 1.5 rad/s
    v.set_action(a)
    limit = constants.WHEEL_SPEED_LIMIT_RADPS
    top, late = 0.0, []
    for k in range(int(8 * constants.RATES.control_hz)):
        top = max(top, v.step().max_wheel_speed_radps)
        if k > 2 * constants.RATES.control_hz:
            speeds = v.qd[8:14]
            late.append(float(speeds.max()))
            assert np.all(v.applied_wheel_torque[speeds > limit] == 0.0)  # above the limit: unpowered
    assert top > 0.95 * limit  # it reached the limit ...
    # ... and, unpowered above it, got no faster afterwards (but for the few hundredths of rad/s by which the
    # arms' swing in the suspension moves the hub motor's speed relative to its arm)
    assert max(late) <= late[0] + 0.1
    assert top < 1.6 * limit


def test_piston_reaches_its_target_within_limits(flat):
    v = flat
    for command in (0.5, -0.3, 1.0, -1.0):
        a = np.zeros(14)
        a[constants.ACTION_SUSPENSION] = command
        v.set_action(a)
        run(v, 6.0)
        target = pistons.PISTON_MIN_M + 0.5 * (command + 1.0) * pistons.PISTON_STROKE_M
        lengths = v.piston_lengths
        assert np.all(lengths >= pistons.PISTON_MIN_M - 0.01) and np.all(lengths <= pistons.PISTON_MAX_M + 0.01)
        assert np.allclose(lengths, target, atol=0.02), (command, lengths, target)


def test_suspension_torque_limit_follows_the_lever_arm():
    theta = np.linspace(constants.ARM_ANGLE_MIN_RAD, constants.ARM_ANGLE_MAX_RAD, 7)
    # virtual work: torque = F ds/dtheta, checked against a finite difference
    ds = (pistons.piston_length(theta + 1e-6) - pistons.piston_length(theta - 1e-6)) / 2e-6
    assert np.allclose(suspension.torque_limit(theta), 270e3 * np.abs(ds), rtol=1e-5)
    assert np.allclose(pistons.arm_angle(pistons.piston_length(theta)), theta, atol=1e-4)


def test_geometry_allows_levelling_to_27_5_degrees():
    travel = constants.ARM_LENGTH_M * (math.sin(constants.ARM_ANGLE_MAX_RAD) - math.sin(constants.ARM_ANGLE_MIN_RAD))
    assert math.degrees(math.atan(travel / constants.TRACK_WIDTH_M)) == pytest.approx(27.5, abs=1e-6)
    assert 0.9 < travel < 1.3  # "about 1 m" [P III-A]
    assert MID_PISTON == pytest.approx(0.5 * (pistons.PISTON_MIN_M + pistons.PISTON_MAX_M))


@pytest.mark.parametrize("bad", [dict(friction=-0.1), dict(friction=float("nan")), dict(load_kg=-1.0),
                                 dict(load_kg=20000.0)])
def test_bad_domain_parameters_are_refused_by_name(bad):
    field = next(iter(bad))
    with pytest.raises(ConfigError, match=field):
        VehicleParams(**bad)


def test_vehicle_builds_in_its_own_client():
    cid = p.connect(p.DIRECT)
    v = Vehicle(cid)
    assert len(v.joints) == 14 and len(set(v.joints)) == 14
    names = [p.getJointInfo(v.body, j, physicsClientId=cid)[1].decode() for j in v.joints]
    assert names == [f"joint{k + 1}" for k in range(14)]
    p.disconnect(cid)
