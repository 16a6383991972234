"""Fakes and helpers of the ROS tests: a recording peer node, state publication from a SimCore state."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable

import pytest
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import QoSProfile

from xt28_msgs_py import conventions, convert

#: Start of the lesson-1 test route (xt28_waypoints/data/routes/lesson1_straight.yaml): 17 m to the first waypoint.
ROUTE_START_X = -14.0


def spin_until(executor: Executor, predicate: Callable[[], bool], timeout_s: float = 10.0,
               what: str = "condition") -> float:
    """Spin ``executor`` until ``predicate()`` holds; the wall seconds it took. Fails the test on timeout."""
    t0 = time.perf_counter()
    while not predicate():
        if time.perf_counter() - t0 > timeout_s:
            pytest.fail(f"timed out after {timeout_s:.1f} s waiting for {what}")
        executor.spin_once(timeout_sec=0.005)
    return time.perf_counter() - t0


class Peer(Node):
    """A fake peer: records every message of the topics it listens to, publishes what a test asks."""

    def __init__(self, context, name: str = "peer"):
        super().__init__(name, namespace=conventions.NAMESPACE, context=context, start_parameter_services=False)
        self.got: dict[str, list] = defaultdict(list)
        self._pubs: dict[str, object] = {}

    def listen(self, msg_type, topic: str, qos: QoSProfile, key: str | None = None) -> list:
        key = key or topic
        self.create_subscription(msg_type, topic, lambda m: self.got[key].append(m), qos)
        return self.got[key]

    def publisher(self, msg_type, topic: str, qos: QoSProfile):
        if topic not in self._pubs:
            self._pubs[topic] = self.create_publisher(msg_type, topic, qos)
        return self._pubs[topic]


def make_sim_publishers(peer: Peer) -> None:
    """Create the publishers of a fake simulator on ``peer`` (so that discovery can start at once)."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, Imu, JointState

    for msg_type, topic in (
        (JointState, conventions.TOPIC_JOINT_STATES),
        (Imu, conventions.TOPIC_IMU),
        (Odometry, conventions.TOPIC_ODOM),
        (JointState, conventions.TOPIC_WHEEL_CONTACT),
        (Image, conventions.TOPIC_ELEVATION),
    ):
        peer.publisher(msg_type, topic, conventions.SENSOR_QOS)
    peer.publisher(Clock, conventions.TOPIC_CLOCK, conventions.CLOCK_QOS)


def publish_state(peer: Peer, state, with_clock: bool = True) -> None:
    """Publish a SimState as the simulator node does (sensors, then /clock)."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, Imu, JointState

    t = state.stamp_ns
    peer.publisher(JointState, conventions.TOPIC_JOINT_STATES, conventions.SENSOR_QOS).publish(
        convert.joint_state_msg(t, state.q, state.qd, state.tau))
    peer.publisher(Imu, conventions.TOPIC_IMU, conventions.SENSOR_QOS).publish(
        convert.imu_msg(t, state.quaternion, state.angular_velocity, state.linear_acceleration))
    peer.publisher(Odometry, conventions.TOPIC_ODOM, conventions.SENSOR_QOS).publish(
        convert.odometry_msg(t, state.position, state.quaternion, state.linear_velocity, state.angular_velocity))
    peer.publisher(JointState, conventions.TOPIC_WHEEL_CONTACT, conventions.SENSOR_QOS).publish(
        convert.wheel_contact_msg(t, state.slip, state.slip_angle, state.wheel_load))
    peer.publisher(Image, conventions.TOPIC_ELEVATION, conventions.SENSOR_QOS).publish(
        convert.elevation_msg(t, state.heightmap_m)
    )
    if with_clock:
        peer.publisher(Clock, conventions.TOPIC_CLOCK, conventions.CLOCK_QOS).publish(convert.clock_msg(t))


def stamp(msg) -> int:
    return convert.time_to_ns(msg.header.stamp)


def count_warnings(node: Node) -> list[str]:
    """From now on, the text of every warning ``node`` logs is also appended to the list returned (its logger is
    wrapped: the warnings still go to the log)."""
    warned: list[str] = []
    logger = node.get_logger()

    class Counting:
        def warning(self, text, *args, **kwargs):
            warned.append(text)
            return logger.warning(text, *args, **kwargs)

        def __getattr__(self, name):
            return getattr(logger, name)

    counting = Counting()
    node.get_logger = lambda: counting
    return warned
