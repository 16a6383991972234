"""xt28_msgs_py: conventions, numpy <-> message round trips, command checks, and the observation assembler."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from xt28_msgs_py import conventions, convert
from xt28_msgs_py.errors import CommandError, MessageError
from xt28_policy.ros_observation import ObservationInputs, assemble_from_messages
from xt28_sim import constants
from xt28_sim.episode import Pose2D
from xt28_sim.sensors import HEIGHTMAP_SHAPE

RNG = np.random.default_rng(7)
STAMP = 12 * conventions.CONTROL_PERIOD_NS


def _messages(state, target: Pose2D) -> ObservationInputs:
    t = state.stamp_ns
    return ObservationInputs(
        joint_states=convert.joint_state_msg(t, state.q, state.qd, state.tau),
        imu=convert.imu_msg(t, state.quaternion, state.angular_velocity, state.linear_acceleration),
        odom=convert.odometry_msg(t, state.position, state.quaternion, state.linear_velocity, state.angular_velocity),
        wheel_contact=convert.wheel_contact_msg(t, state.slip, state.slip_angle, state.wheel_load),
        elevation=convert.elevation_msg(t, state.heightmap_m),
        target=convert.target_msg(t, target),
    )


def _roundtrip(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def test_joint_names_and_qos_are_the_documented_ones():
    assert conventions.JOINT_NAMES == constants.ACTUATED_JOINTS and len(conventions.JOINT_NAMES) == 14
    assert conventions.WHEEL_NAMES == constants.WHEEL_JOINTS
    assert conventions.SENSOR_QOS.reliability == ReliabilityPolicy.BEST_EFFORT
    assert conventions.COMMAND_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert conventions.TARGET_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert (
        conventions.CONTROL_PERIOD_NS == 83_333_333
        and conventions.PHYSICS_PERIOD_NS * 5 <= conventions.CONTROL_PERIOD_NS
    )
    assert (
        conventions.resolved(conventions.TOPIC_JOINT_STATES) == "/xt28/joint_states"
        and conventions.resolved(conventions.TOPIC_CLOCK) == "/clock"
    )


def test_time_conversion_round_trips():
    for ns in (0, 1, conventions.CONTROL_PERIOD_NS, 10**12 + 5):
        assert convert.time_to_ns(convert.ns_to_time(ns)) == ns


def test_joint_state_round_trip_fills_every_array_and_serialises():
    q, qd, tau = RNG.normal(size=(3, 14))
    msg = _roundtrip(convert.joint_state_msg(STAMP, q, qd, tau))
    assert list(msg.name) == list(constants.ACTUATED_JOINTS)
    assert convert.time_to_ns(msg.header.stamp) == STAMP and msg.header.frame_id == conventions.FRAME_BASE
    for a, b in zip(convert.joint_state_arrays(msg), (q, qd, tau), strict=True):
        np.testing.assert_array_equal(a, b)


def test_joint_state_reorders_by_name_and_refuses_unknown_names():
    q = np.arange(14.0)
    msg = convert.joint_state_msg(STAMP, q, q, q)
    msg.name, msg.position = list(reversed(msg.name)), list(reversed(q.tolist()))
    msg.velocity = msg.effort = msg.position
    np.testing.assert_array_equal(convert.joint_state_arrays(msg)[0], q)
    msg.name = msg.name[:-1] + ["bogus"]
    with pytest.raises(MessageError, match="joint names"):
        convert.joint_state_arrays(msg)
    msg = convert.joint_state_msg(STAMP, q, q, q)
    msg.effort = []
    with pytest.raises(MessageError, match="effort"):
        convert.joint_state_arrays(msg)


def test_imu_odometry_wheel_contact_round_trip():
    quat = RNG.normal(size=4)
    quat /= np.linalg.norm(quat)
    w, a, p, v = RNG.normal(size=(4, 3))
    q2, w2, a2 = convert.imu_arrays(_roundtrip(convert.imu_msg(STAMP, quat, w, a)))
    np.testing.assert_array_equal(q2, quat), np.testing.assert_array_equal(w2, w), np.testing.assert_array_equal(a2, a)
    odom = _roundtrip(convert.odometry_msg(STAMP, p, quat, v, w))
    assert (odom.header.frame_id, odom.child_frame_id) == (conventions.FRAME_ODOM, conventions.FRAME_BASE)
    for got, want in zip(convert.odometry_arrays(odom), (p, quat, v, w), strict=True):
        np.testing.assert_array_equal(got, want)
    slip, angle, load = RNG.uniform(-1, 1, size=(3, 6))
    contact = _roundtrip(convert.wheel_contact_msg(STAMP, slip, angle, load))
    assert list(contact.name) == list(constants.WHEEL_JOINTS)
    for got, want in zip(convert.wheel_contact_arrays(contact), (slip, angle, load), strict=True):
        np.testing.assert_array_equal(got, want)


def test_rotation_helpers_agree():
    yaw = 2.5
    R = convert.matrix_from_quaternion(np.array(convert.quaternion_from_yaw(yaw)))
    np.testing.assert_allclose(R, [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]],
                               atol=1e-15)
    assert convert.yaw_from_quaternion(convert.quaternion_from_yaw(yaw)) == pytest.approx(yaw)


def test_elevation_image_keeps_geometry_and_float32_values():
    h = RNG.normal(size=HEIGHTMAP_SHAPE)
    msg = _roundtrip(convert.elevation_msg(STAMP, h))
    assert (msg.height, msg.width, msg.encoding, msg.step) == (30, 20, "32FC1", 80)
    assert msg.header.frame_id == conventions.FRAME_FOOTPRINT
    np.testing.assert_array_equal(convert.elevation_array(msg), h.astype(np.float32))
    msg.encoding = "mono8"
    with pytest.raises(MessageError, match="32FC1"):
        convert.elevation_array(msg)


def test_target_round_trip_in_map():
    pose = Pose2D(3.0, -4.0, -2.0)
    msg = _roundtrip(convert.target_msg(STAMP, pose))
    assert msg.header.frame_id == "map"
    got = convert.target_pose(msg)
    assert (got.x, got.y) == (3.0, -4.0) and got.heading == pytest.approx(-2.0)
    msg.header.frame_id = "base_link"
    with pytest.raises(MessageError, match="frame_id"):
        convert.target_pose(msg)


def test_command_round_trip_brake_request_and_name_order():
    a = RNG.uniform(-1, 1, 14)
    msg = _roundtrip(convert.command_msg(STAMP, a))
    got, brake = convert.command_arrays(msg)
    np.testing.assert_array_equal(got, a)
    assert not brake and list(msg.name) == list(constants.ACTUATED_JOINTS) and len(msg.effort) == 14
    assert convert.command_arrays(convert.command_msg(STAMP, a, brake=True))[1]
    shuffled = JointState(name=list(reversed(constants.ACTUATED_JOINTS)), position=list(reversed(a.tolist())))
    np.testing.assert_array_equal(convert.command_arrays(shuffled)[0], a)


@pytest.mark.parametrize(
    ("positions", "names", "reason"),
    [
        ([0.0] * 13, None, conventions.REJECT_LENGTH),
        ([0.0] * 15, None, conventions.REJECT_LENGTH),
        ([0.0] * 13 + [math.nan], None, conventions.REJECT_NONFINITE),
        ([math.inf] + [0.0] * 13, None, conventions.REJECT_NONFINITE),
        ([0.0] * 14, ["a"] * 14, conventions.REJECT_NAMES),
    ],
)
def test_malformed_commands_are_refused_with_a_reason(positions, names, reason):
    msg = JointState(name=names or [], position=positions)
    with pytest.raises(CommandError) as info:
        convert.command_arrays(msg)
    assert info.value.reason == reason


def test_assembled_observation_equals_the_environment_observation(fresh_core):
    """Equivalence: the same state through the ROS messages gives the env's 634 values (within 1e-5)."""
    core, env = fresh_core, fresh_core.env
    target = Pose2D(3.0, 1.5, 0.3)
    env.target = target
    for step in range(25):
        if step % 5 == 0:
            obs_env = env._observe()
            obs_ros = assemble_from_messages(_messages(core.state, target))
            assert obs_ros.shape == (634,) and obs_ros.dtype == np.float32
            np.testing.assert_allclose(obs_ros, obs_env, rtol=0, atol=1e-5)
        core.submit(np.r_[0.3, 0.3, RNG.uniform(-0.2, 0.2, 6), np.full(6, 0.5)])
        core.advance()


def test_the_discovery_profile_of_node_processes_is_fast_dds_s_and_a_users_own_stands():
    """The Fast DDS profile xt28-bringup --processes gives its nodes: Fast DDS reads it without an error (a broken
    one says XMLPARSER Error and is ignored), it announces every 0.3 s; and a profile the user named stands."""
    import os
    import subprocess
    import sys
    import xml.etree.ElementTree as ET

    from xt28_msgs_py import conventions

    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    announce = ET.parse(conventions.FASTDDS_PROFILE).find(".//d:leaseAnnouncement", ns)
    assert (int(announce.find("d:sec", ns).text), int(announce.find("d:nanosec", ns).text)) == (0, 300_000_000)
    env = {**os.environ, **conventions.fastdds_env({})}
    assert {env[name] for name in conventions.FASTDDS_PROFILE_ENVS} == {str(conventions.FASTDDS_PROFILE)}
    probe = "import rclpy; rclpy.init(); rclpy.create_node('probe'); print('up')"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=60)
    assert r.stdout.strip() == "up" and "XMLPARSER" not in r.stdout + r.stderr, r.stderr
    for name in conventions.FASTDDS_PROFILE_ENVS:
        assert conventions.fastdds_env({name: "/users/own.xml"}) == {}
    assert conventions.fastdds_env({"FASTRTPS_DEFAULT_PROFILES_FILE": ""}) != {}  # (empty names no file)


def test_a_default_profile_file_in_the_working_directory_stands_too(tmp_path):
    """Fast DDS loads DEFAULT_FASTRTPS_PROFILES.xml (2) / DEFAULT_FASTDDS_PROFILES.xml (3) from the working
    directory by itself: a user who keeps one there gets no profile of ours beside it."""
    from xt28_msgs_py import conventions

    assert conventions.fastdds_env({}, cwd=tmp_path) != {}
    for name in conventions.FASTDDS_CWD_PROFILES:
        (tmp_path / name).write_text("<dds/>")
        assert conventions.fastdds_env({}, cwd=tmp_path) == {}
        (tmp_path / name).unlink()
