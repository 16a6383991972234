"""The waypoint node alone against a fake odometry source: target, advancing, progress, QoS, bad route files."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from ros_helpers import Peer, spin_until
from rosgraph_msgs.msg import Clock

from xt28_msgs_py import conventions, convert
from xt28_waypoints.route import RouteFileError, routes_dir
from xt28_waypoints.waypoint_node import WaypointNode, progress_values

ROUTE = routes_dir() / "lesson1_straight.yaml"  # (3, 0, 0) and (18, 0, 0), 1 m tolerance


def _node(ctx, route=ROUTE, **params) -> WaypointNode:
    overrides = [Parameter("route_file", value=str(route))] + [Parameter(k, value=v) for k, v in params.items()]
    return WaypointNode(context=ctx, parameter_overrides=overrides)


def _odom(peer: Peer, t_ns: int, x: float, y: float, yaw: float) -> None:
    msg = convert.odometry_msg(
        t_ns, np.array([x, y, 0.7]), np.array(convert.quaternion_from_yaw(yaw)), np.zeros(3), np.zeros(3)
    )
    peer.publisher(Odometry, conventions.TOPIC_ODOM, conventions.SENSOR_QOS).publish(msg)
    peer.publisher(Clock, conventions.TOPIC_CLOCK, conventions.CLOCK_QOS).publish(convert.clock_msg(t_ns))


def test_target_progress_arrival_miss_and_completion(ros_context, executor):
    node = _node(ros_context)
    executor.add_node(node)
    peer = Peer(ros_context)  # joins late: the transient-local target and progress still reach it
    targets = peer.listen(PoseStamped, conventions.TOPIC_TARGET, conventions.TARGET_QOS)
    progress = peer.listen(DiagnosticArray, conventions.TOPIC_ROUTE_PROGRESS, conventions.PROGRESS_QOS)
    peer.publisher(Odometry, conventions.TOPIC_ODOM, conventions.SENSOR_QOS)
    executor.add_node(peer)
    spin_until(executor, lambda: targets and progress, what="latched target and progress")
    first = convert.target_pose(targets[-1])
    assert (first.x, first.y, first.heading) == (3.0, 0.0, 0.0) and targets[-1].header.frame_id == "map"
    assert progress_values(progress[-1])["index"] == "0"
    spin_until(executor, lambda: node.count_publishers(conventions.TOPIC_ODOM) == 1, what="odom match")
    P = conventions.CONTROL_PERIOD_NS
    _odom(peer, P, 0.0, 0.0, 0.0)
    spin_until(executor, lambda: len(targets) == 2, what="the target for the first state")
    _odom(peer, 2 * P, 2.2, 0.1, math.radians(3.0))  # 0.8 m short, 3 deg: within the 1 m / 9 deg tolerance
    spin_until(executor, lambda: len(targets) == 3, what="second target")
    # one target for every odometry processed, stamped with it: the first one's, then the next waypoint
    assert [convert.target_pose(m).x for m in targets] == [3.0, 3.0, 18.0]
    assert [convert.time_to_ns(m.header.stamp) for m in targets[1:]] == [P, 2 * P]
    _odom(peer, 3 * P, 19.5, 3.0, 0.0)  # beyond the second waypoint's line by 1.5 m: passed and missed
    spin_until(executor, lambda: progress_values(progress[-1])["complete"] == "true", what="route complete")
    _odom(peer, 4 * P, 19.6, 3.0, 0.0)
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 0.3:
        executor.spin_once(timeout_sec=0.01)
    assert len(targets) == 3  # none for the state that completed the route, none after it
    events = [progress_values(m)["event"] for m in progress if progress_values(m)["event"]]
    assert events == ["reached 0", "missed 1"]
    last = progress_values(progress[-1])
    assert (last["reached"], last["missed"], last["waypoints"]) == ("1", "1", "2")
    assert convert.time_to_ns(progress[-1].header.stamp) == 3 * P
    (pub,) = peer.get_publishers_info_by_topic(conventions.resolved(conventions.TOPIC_TARGET))
    assert pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert pub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_periodic_progress_in_sim_time(ros_context, executor):
    node = _node(ros_context, progress_hz=2.0)
    executor.add_node(node)
    peer = Peer(ros_context)
    progress = peer.listen(DiagnosticArray, conventions.TOPIC_ROUTE_PROGRESS, conventions.PROGRESS_QOS)
    clock = peer.publisher(Clock, conventions.TOPIC_CLOCK, conventions.CLOCK_QOS)
    executor.add_node(peer)
    spin_until(executor, lambda: progress and node.count_publishers("/clock") >= 1, what="start")
    n0 = len(progress)
    for k in range(1, 26):  # 2.08 s of sim time in 1/12 s steps: ticks at 0.5, 1, 1.5, 2 s
        clock.publish(convert.clock_msg(k * conventions.CONTROL_PERIOD_NS))
        spin_until(
            executor, lambda k=k: node.get_clock().now().nanoseconds == k * conventions.CONTROL_PERIOD_NS, what="clock"
        )
    spin_until(executor, lambda: len(progress) - n0 >= 4, what="4 progress messages at 2 Hz in 2 s")
    assert len(progress) - n0 == 4


def test_malformed_route_file_is_refused_at_start_with_line_and_field(ros_context, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("waypoints:\n  - {x: 1.0, y: 0.0, heading_deg: 0.0}\n  - {x: 2.0, heading_deg: 0.0}\n")
    with pytest.raises(RouteFileError, match=r"bad.yaml: line 3 \(waypoint 1\): field 'y' is missing"):
        _node(ros_context, bad)
    with pytest.raises(RouteFileError, match="route_file is empty"):
        WaypointNode(context=ros_context)


def test_console_entry_point_exits_with_the_message(tmp_path, capsys):
    from xt28_waypoints import waypoint_node

    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,heading_deg\n1,2,north\n")
    with pytest.raises(SystemExit) as info:
        waypoint_node.main(["waypoint_node", "--ros-args", "-p", f"route_file:={bad}"])
    assert info.value.code == 2
    assert "line 2 (waypoint 0): field 'heading_deg' must be a number" in capsys.readouterr().err
    import signal

    assert signal.alarm(0) == 0  # the clean-up's time limit (xt28_msgs_py.spin) is not left armed in the caller
