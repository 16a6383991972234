"""The simulator node alone against a fake peer: topics, types, QoS, lockstep, commands, reset, parameters, realtime."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import Peer, count_warnings, spin_until, stamp
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, Imu, JointState
from std_srvs.srv import Trigger

from xt28_msgs_py import conventions, convert
from xt28_msgs_py.layout import diagnostic_values
from xt28_sim.sim_core import SimConfig
from xt28_sim.sim_node import SimNode

DRIVE = np.r_[0.0, 0.0, np.zeros(6), np.full(6, 0.5)]
STREAMS = {
    conventions.TOPIC_JOINT_STATES: JointState, conventions.TOPIC_IMU: Imu, conventions.TOPIC_ODOM: Odometry,
    conventions.TOPIC_WHEEL_CONTACT: JointState, conventions.TOPIC_ELEVATION: Image,
}


def _sim(ctx, core, **params) -> SimNode:
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return SimNode(core, context=ctx, parameter_overrides=overrides)


def _peer(ctx, executor) -> Peer:
    peer = Peer(ctx)
    for topic, t in STREAMS.items():
        peer.listen(t, topic, conventions.SENSOR_QOS)
    peer.listen(Clock, conventions.TOPIC_CLOCK, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    peer.listen(DiagnosticArray, conventions.TOPIC_SIM_STATUS, conventions.STATUS_QOS)
    executor.add_node(peer)
    return peer


def test_topics_types_and_qos(ros_context, executor, fresh_core):
    sim = _sim(ros_context, fresh_core)
    executor.add_node(sim)
    peer = _peer(ros_context, executor)
    reliable = peer.listen(
        Imu, conventions.TOPIC_IMU, QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE), "reliable"
    )
    spin_until(
        executor, lambda: all(peer.got[t] for t in STREAMS) and peer.got[conventions.TOPIC_CLOCK], what="the streams"
    )
    types = dict(peer.get_topic_names_and_types())
    expected = {conventions.resolved(t): f"{c.__module__.split('.')[0]}/msg/{c.__name__}" for t, c in STREAMS.items()}
    expected.update({"/clock": "rosgraph_msgs/msg/Clock", "/xt28/cmd": "sensor_msgs/msg/JointState",
                     "/xt28/sim/status": "diagnostic_msgs/msg/DiagnosticArray"})
    for topic, type_name in expected.items():
        assert types[topic] == [type_name], topic
    for topic in STREAMS:
        (info,) = peer.get_publishers_info_by_topic(conventions.resolved(topic))
        assert info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT, topic
    (cmd_sub,) = peer.get_subscriptions_info_by_topic("/xt28/cmd")
    assert cmd_sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert reliable == []  # a reliable subscriber does not match the best-effort sensor publishers
    js = peer.got[conventions.TOPIC_JOINT_STATES][-1]
    assert (
        list(js.name) == list(conventions.JOINT_NAMES) and len(js.position) == len(js.velocity) == len(js.effort) == 14
    )
    img = peer.got[conventions.TOPIC_ELEVATION][-1]
    assert (img.height, img.width, img.encoding, img.header.frame_id) == (30, 20, "32FC1", "base_footprint")
    assert peer.got[conventions.TOPIC_ODOM][-1].header.frame_id == "odom"
    for topic in STREAMS:  # every stream is stamped with the same sim time
        assert stamp(peer.got[topic][-1]) == fresh_core.time_ns


def test_lockstep_advances_one_control_period_per_command(ros_context, executor, fresh_core):
    sim = _sim(ros_context, fresh_core)
    executor.add_node(sim)
    peer = _peer(ros_context, executor)
    cmd = peer.publisher(JointState, conventions.TOPIC_COMMAND, conventions.COMMAND_QOS)
    joints, clocks = peer.got[conventions.TOPIC_JOINT_STATES], peer.got[conventions.TOPIC_CLOCK]
    spin_until(
        executor, lambda: joints and sim.count_publishers(conventions.TOPIC_COMMAND) == 1, what="state and match"
    )
    t0 = fresh_core.time_ns
    for k in range(1, 6):
        cmd.publish(convert.command_msg(fresh_core.time_ns, DRIVE))
        spin_until(executor, lambda k=k: stamp(joints[-1]) == t0 + k * conventions.CONTROL_PERIOD_NS, what=f"state {k}")
    assert fresh_core.steps == 5
    spin_until(
        executor, lambda: convert.time_to_ns(clocks[-1].clock) == t0 + 5 * conventions.CONTROL_PERIOD_NS, what="/clock"
    )
    # a command that does not answer the latest state is stale: counted, no step
    cmd.publish(convert.command_msg(t0, DRIVE))
    spin_until(executor, lambda: fresh_core.counters.stale == 1, what="stale count")
    assert fresh_core.steps == 5 and fresh_core.counters.accepted == 5


def _spin_for(executor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)


def test_lockstep_runs_on_until_braked_when_its_policy_is_gone(ros_context, executor, fresh_core):
    """Lockstep: after policy_lost_s of wall time without an answer (once there was one: a crashed policy), the
    simulation runs on without commands until its watchdog has braked the vehicle, every state published, then
    waits; an answer resumes the loop."""
    from xt28_sim.sim_node import RAN_ON_LOG

    sim = _sim(ros_context, fresh_core, policy_lost_s=0.3)
    warned = count_warnings(sim)
    executor.add_node(sim)
    peer = _peer(ros_context, executor)
    cmd = peer.publisher(JointState, conventions.TOPIC_COMMAND, conventions.COMMAND_QOS)
    joints, status = peer.got[conventions.TOPIC_JOINT_STATES], peer.got[conventions.TOPIC_SIM_STATUS]
    spin_until(executor, lambda: joints and sim.count_publishers(conventions.TOPIC_COMMAND) == 1, what="match")
    _spin_for(executor, 0.6)
    assert fresh_core.steps == 0  # no policy yet (still starting): the loop waits, however long
    for k in range(1, 4):
        cmd.publish(convert.command_msg(fresh_core.time_ns, DRIVE))
        spin_until(executor, lambda k=k: fresh_core.steps == k, what=f"step {k}")
    moving = fresh_core.state.linear_velocity.copy()
    # the policy is gone: no more answers
    ran_on = 3 + sim.config.periods_to_brake
    spin_until(executor, lambda: fresh_core.steps == ran_on, timeout_s=15.0, what="the run-on")
    spin_until(executor, lambda: stamp(joints[-1]) == fresh_core.time_ns, what="the last state published")
    def last_status() -> dict:
        return diagnostic_values(status[-1]) if status else {}

    spin_until(executor, lambda: last_status().get("steps") == str(ran_on), what="the status after the run-on")
    assert last_status()["watchdog"] == "True" and last_status()["braked"] == "True"
    # every state of the run-on published, and said in the log (the --processes bring-up waits for that line)
    stamps = {stamp(m) for m in joints}
    period = conventions.CONTROL_PERIOD_NS
    assert all(fresh_core.time_ns - k * period in stamps for k in range(sim.config.periods_to_brake))
    assert sum(w.startswith(RAN_ON_LOG) for w in warned) == 1
    assert np.linalg.norm(moving) > 0.05  # (it was driving when its policy went)
    _spin_for(executor, 0.8)
    assert fresh_core.steps == ran_on  # braked: the loop waits again
    cmd.publish(convert.command_msg(fresh_core.time_ns, DRIVE))  # an answer resumes it
    spin_until(executor, lambda: fresh_core.steps == ran_on + 1, what="the answer's step")


def test_status_keeps_one_hertz_while_the_loop_waits(ros_context, executor, fresh_core):
    """A lockstep simulator that gets no command (no policy, or a stalled one) does not advance sim time, yet its
    sim/status goes on at about 1 Hz of wall time (the issue: it was published only when the simulation stepped)."""
    sim = _sim(ros_context, fresh_core)
    executor.add_node(sim)
    peer = _peer(ros_context, executor)
    arrivals: list[float] = []
    peer.create_subscription(DiagnosticArray, conventions.TOPIC_SIM_STATUS, lambda _: arrivals.append(time.monotonic()),
                             conventions.STATUS_QOS)
    spin_until(executor, lambda: arrivals, what="the first status")
    _spin_for(executor, 3.2)
    assert fresh_core.steps == 0  # waiting all along
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:], strict=False)]
    assert len(arrivals) >= 3 and max(gaps) < 1.6, gaps


def test_invalid_commands_are_rejected_counted_and_reported(ros_context, executor, fresh_core):
    sim = _sim(ros_context, fresh_core)
    executor.add_node(sim)
    peer = _peer(ros_context, executor)
    cmd = peer.publisher(JointState, conventions.TOPIC_COMMAND, conventions.COMMAND_QOS)
    spin_until(executor, lambda: sim.count_publishers(conventions.TOPIC_COMMAND) == 1, what="command match")
    bad = [
        JointState(name=list(conventions.JOINT_NAMES), position=[0.0] * 13 + [float("nan")]),
        JointState(position=[0.5] * 13),
        JointState(name=["x"] * 14, position=[0.0] * 14),
    ]
    for k, msg in enumerate(bad, start=1):
        msg.header.stamp = convert.ns_to_time(fresh_core.time_ns)
        cmd.publish(msg)
        spin_until(executor, lambda k=k: fresh_core.steps == k, what=f"step {k}")
    c = fresh_core.counters
    assert (c.rejected_non_finite, c.rejected_length, c.rejected_names, c.accepted) == (1, 1, 1, 0)
    assert not np.any(np.isnan(fresh_core.env.vehicle.action))
    # the status stream carries the counts
    for _ in range(12 - fresh_core.steps % 12):
        cmd.publish(convert.command_msg(fresh_core.time_ns, DRIVE))
        n = fresh_core.steps
        spin_until(executor, lambda n=n: fresh_core.steps == n + 1, what="step")
    status = peer.got[conventions.TOPIC_SIM_STATUS]
    spin_until(executor, lambda: status, what="status")
    values = diagnostic_values(status[-1])
    assert (values["rejected_non_finite"], values["rejected_length"], values["rejected_names"]) == ("1", "1", "1")


def test_watchdog_trips_are_counted_each_and_logged_at_most_every_five_seconds(ros_context, executor, fresh_core,
                                                                               monkeypatch):
    """A loop that keeps losing its commands trips the watchdog again and again: every trip counted (sim/status),
    the log told once in WATCHDOG_LOG_EVERY_S, not once per trip; the next report says how many trips it covers."""
    from xt28_sim import sim_node
    from xt28_sim.sim_node import WATCHDOG_LOG

    sim = _sim(ros_context, fresh_core)
    warned = count_warnings(sim)
    executor.add_node(sim)
    peer = _peer(ros_context, executor)
    cmd = peer.publisher(JointState, conventions.TOPIC_COMMAND, conventions.COMMAND_QOS)
    spin_until(executor, lambda: sim.count_publishers(conventions.TOPIC_COMMAND) == 1, what="command match")
    invalid = np.r_[DRIVE[:13], np.nan]

    def trip() -> None:  # a valid command, then invalid ones until the watchdog trips
        for action in [DRIVE] + [invalid] * 4:
            n = fresh_core.steps
            cmd.publish(convert.command_msg(fresh_core.time_ns, action))
            spin_until(executor, lambda n=n: fresh_core.steps == n + 1, what="a step")

    for _ in range(3):
        trip()
    assert fresh_core.counters.watchdog_trips == 3
    reports = [w for w in warned if w.startswith(WATCHDOG_LOG)]
    assert len(reports) == 1 and "since the last report" not in reports[0]
    monkeypatch.setattr(sim_node, "WATCHDOG_LOG_EVERY_S", 0.0)  # (as if 5 s had passed)
    trip()
    reports = [w for w in warned if w.startswith(WATCHDOG_LOG)]
    assert len(reports) == 2 and reports[1].endswith("(3 trips since the last report)"), reports


def test_reset_service_restarts_the_episode(ros_context, executor, fresh_core):
    sim = _sim(ros_context, fresh_core)
    executor.add_node(sim)
    peer = _peer(ros_context, executor)
    for _ in range(3):
        fresh_core.submit(DRIVE)
        fresh_core.advance()
    client = peer.create_client(Trigger, conventions.SERVICE_RESET)
    spin_until(executor, client.service_is_ready, what="reset service")
    future = client.call_async(Trigger.Request())
    spin_until(executor, future.done, what="reset reply")
    assert future.result().success and "seed 0" in future.result().message
    assert fresh_core.steps == 0
    np.testing.assert_allclose(fresh_core.state.position[:2], [fresh_core.config.start_x, 0.0], atol=0.1)


def test_parameters_are_declared_from_the_config(ros_context, executor, fresh_core):
    sim = _sim(ros_context, fresh_core, heartbeat_s=0.5)
    for f in dataclasses.fields(SimConfig):
        assert sim.has_parameter(f.name), f.name
        assert sim.describe_parameter(f.name).description == f.metadata["doc"]
    assert sim.get_parameter("heartbeat_s").value == 0.5 and sim.config.heartbeat_s == 0.5
    assert sim.get_parameter("start_x").value == fresh_core.config.start_x
    with pytest.raises(Exception, match="mode must be one of"):
        _sim(ros_context, fresh_core, mode="warp")
    with pytest.raises(Exception, match="use_sim_time"):
        _sim(ros_context, fresh_core, use_sim_time=True)


def test_parameters_build_the_simulation(ros_context):
    sim = SimNode(context=ros_context, parameter_overrides=[
        Parameter("friction", value=0.5), Parameter("load_kg", value=2000.0), Parameter("terrain_seed", value=3),
        Parameter("start_heading", value=1.0)])
    try:
        assert sim.core.env.params.friction == 0.5 and sim.core.env.params.load_kg == 2000.0
        assert sim.core.state.yaw == pytest.approx(1.0, abs=0.05)
    finally:
        sim.core.close()
        sim.destroy_node()


@pytest.mark.wallclock
def test_realtime_mode_rates_in_sim_time_and_watchdog(ros_context, executor, fresh_core):
    """Realtime at 4x: /clock at every 60 Hz physics step, sensors at 12 Hz; no command -> braked, logged once."""
    sim = _sim(ros_context, fresh_core, mode="realtime", real_time_factor=4.0)
    executor.add_node(sim)
    peer = _peer(ros_context, executor)
    clocks, joints = peer.got[conventions.TOPIC_CLOCK], peer.got[conventions.TOPIC_JOINT_STATES]
    # (the peer keeps 1000 clocks: with 100, a loaded machine's single executor, busy with the physics, let its
    # reader history overflow: 45 of 75 clocks seen on a fresh clone, gaps of whole control periods; measured
    # with four busy loops beside it, none are lost with 1000, so the catch-up drops nothing)
    spin_until(executor, lambda: len(joints) >= 15 and len(clocks) >= 75, timeout_s=30.0,
               what="15 control periods on the sensor streams and 75 physics steps on /clock")
    clock_ns = np.array([convert.time_to_ns(c.clock) for c in clocks])
    assert np.all(np.diff(clock_ns) > 0)
    gaps = [(i, int(d)) for i, d in enumerate(np.diff(clock_ns)) if d > conventions.PHYSICS_PERIOD_NS + 10]
    assert not gaps  # 75 consecutive physics steps: none skipped by the catch-up, none lost
    # 60 Hz of sim time: every physics step of a control period shows on /clock
    phases = set(((clock_ns % conventions.CONTROL_PERIOD_NS) // conventions.PHYSICS_PERIOD_NS).tolist())
    assert phases == {0, 1, 2, 3, 4}
    state_steps = np.diff([stamp(m) for m in joints])
    assert (
        np.all(state_steps % conventions.CONTROL_PERIOD_NS == 0)
        and np.median(state_steps) == conventions.CONTROL_PERIOD_NS
    )
    assert fresh_core.watchdog_active and fresh_core.state.braked and fresh_core.counters.watchdog_trips == 1


@pytest.mark.wallclock
@pytest.mark.parametrize("lag", [False, True])
def test_realtime_counts_the_periods_driven_by_a_late_command(ros_context, executor, fresh_core, lag):
    """A peer that answers each state only when the next one is out: every period runs under the command for
    the state before it, and each such period is counted as late (in sim/status too); a prompt peer: few."""
    sim = _sim(ros_context, fresh_core, mode="realtime")
    executor.add_node(sim)
    peer = _peer(ros_context, executor)
    pub = peer.publisher(JointState, conventions.TOPIC_COMMAND, conventions.COMMAND_QOS)
    spin_until(executor, lambda: sim.count_publishers(conventions.TOPIC_COMMAND) == 1, what="cmd match")
    answered: list[int] = []

    def answer(msg: JointState) -> None:
        stamps = [stamp(m) for m in peer.got[conventions.TOPIC_JOINT_STATES]]
        due = stamps[-2] if lag and len(stamps) >= 2 else stamps[-1]
        if not answered or due > answered[-1]:
            answered.append(due)
            pub.publish(convert.command_msg(due, DRIVE))

    peer.create_subscription(JointState, conventions.TOPIC_JOINT_STATES, answer, conventions.SENSOR_QOS)
    c = fresh_core.counters
    spin_until(executor, lambda: c.accepted >= 2, what="the first commands")
    late0, accepted0 = c.late, c.accepted
    spin_until(executor, lambda: c.accepted >= accepted0 + 24, timeout_s=30.0, what="two seconds of commands")
    late, periods = c.late - late0, c.accepted - accepted0
    if lag:
        assert late >= periods - 2 and c.watchdog_trips == 0, (late, periods)  # (a lag of one period: < 0.25 s)
        status = peer.got[conventions.TOPIC_SIM_STATUS]
        spin_until(executor, lambda: int(diagnostic_values(status[-1])["late"]) >= late, timeout_s=5.0, what="status")
    else:
        assert late <= periods // 2, (late, periods)  # (an answer within a physics step: 16 ms on a loaded machine)
