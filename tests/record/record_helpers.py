"""Builders of every message type the stack records (all arrays filled), a synthetic run, spin-until."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from xt28_msgs_py import conventions, convert
from xt28_msgs_py.mcap_record import Recorder
from xt28_sim.episode import Pose2D

NS = conventions.NAMESPACE
DT_NS = conventions.CONTROL_PERIOD_NS
TOPIC_EXTRA = f"{NS}/extra_array"  # not one of the stack's topics: exercises discovery by type


def spin_until(executor, predicate: Callable[[], bool], timeout_s: float = 10.0, what: str = "condition") -> None:
    """Spin ``executor`` until ``predicate()`` holds; fails the test on timeout."""
    t0 = time.perf_counter()
    while not predicate():
        if time.perf_counter() - t0 > timeout_s:
            pytest.fail(f"timed out after {timeout_s:.1f} s waiting for {what}")
        executor.spin_once(timeout_sec=0.005)


def make_array_msg(i: int) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="value", size=3, stride=3)]
    msg.data = [float(i), 2.0 * i, -1.5]
    return msg


def make_progress_msg(stamp_ns: int, reached: int, missed: int, n: int, event: str = "",
                      extra: dict[str, str] | None = None) -> DiagnosticArray:
    values = {"index": str(reached + missed), "waypoints": str(n), "reached": str(reached), "missed": str(missed),
              "complete": str(reached + missed == n).lower(), "event": event, **(extra or {})}
    msg = DiagnosticArray(status=[DiagnosticStatus(name="route", values=[KeyValue(key=k, value=v)
                                                                          for k, v in values.items()])])
    msg.header.stamp = convert.ns_to_time(stamp_ns)
    return msg


def stack_messages(i: int, speed_mps: float = 1.0) -> list[tuple[str, object, object]]:
    """(topic, message, offered QoS) of control step ``i`` of a synthetic run driving along +x at ``speed_mps``.

    Joint i's velocity is 1 rad/s and effort 100 N m (positive power 1.4 kW); wheel slip 0.1, load 1/6;
    roll = 0.05 rad.  Types: JointState, Imu, Odometry, Image 32FC1, PoseStamped, Clock, Float64MultiArray.
    """
    t = i * DT_NS
    x = speed_mps * t * 1e-9
    roll = 0.05
    q = np.array([math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2)])
    heights = np.linspace(0.0, 1.0, 600, dtype=np.float32).reshape(30, 20) + np.float32(i)
    out = [
        (
            f"{NS}/{conventions.TOPIC_JOINT_STATES}",
            convert.joint_state_msg(t, np.full(14, 0.1 * i), np.ones(14), np.full(14, 100.0)),
            conventions.SENSOR_QOS,
        ),
        (
            f"{NS}/{conventions.TOPIC_IMU}",
            convert.imu_msg(t, q, np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 9.81])),
            conventions.SENSOR_QOS,
        ),
        (
            f"{NS}/{conventions.TOPIC_ODOM}",
            convert.odometry_msg(t, np.array([x, 0.0, 1.0]), q, np.array([speed_mps, 0.0, 0.0]), np.zeros(3)),
            conventions.SENSOR_QOS,
        ),
        (
            f"{NS}/{conventions.TOPIC_WHEEL_CONTACT}",
            convert.wheel_contact_msg(t, np.full(6, 0.1), np.zeros(6), np.full(6, 1 / 6)),
            conventions.SENSOR_QOS,
        ),
        (f"{NS}/{conventions.TOPIC_ELEVATION}", convert.elevation_msg(t, heights), conventions.SENSOR_QOS),
        (
            f"{NS}/{conventions.TOPIC_COMMAND}",
            convert.command_msg(t, np.zeros(14), brake=i % 4 == 0),
            conventions.COMMAND_QOS,
        ),
        (f"{NS}/{conventions.TOPIC_TARGET}", convert.target_msg(t, Pose2D(10.0, 0.0, 0.0)), conventions.TARGET_QOS),
        (conventions.TOPIC_CLOCK, convert.clock_msg(t), conventions.CLOCK_QOS),
        (TOPIC_EXTRA, make_array_msg(i), conventions.SENSOR_QOS),
    ]
    return out


def write_synthetic_run(path: Path, steps: int = 121, **recorder_kwargs) -> dict[str, int]:
    """A 10 s (121 steps at 12 Hz) synthetic run at 1 m/s with route progress; the messages written per topic."""
    with Recorder(path, **recorder_kwargs) as rec:
        for i in range(steps):
            for topic, msg, qos in stack_messages(i):
                rec.write(topic, msg, qos=qos, log_time_ns=1_000_000_000 + i * DT_NS)
            if i in (60, steps - 1):
                done = 1 if i == 60 else 2
                rec.write(f"{NS}/{conventions.TOPIC_ROUTE_PROGRESS}",
                          make_progress_msg(i * DT_NS, reached=done, missed=0, n=3, event=f"reached {done - 1}"),
                          qos=conventions.PROGRESS_QOS, log_time_ns=1_000_000_000 + i * DT_NS)
        rec.write(f"{NS}/{conventions.TOPIC_POLICY_STATUS}",
                  make_progress_msg((steps - 1) * DT_NS, 0, 0, 0, extra={"normalised_return": "0.42"}),
                  qos=conventions.STATUS_QOS, log_time_ns=1_000_000_000 + steps * DT_NS)
        return dict(rec.message_counts)
