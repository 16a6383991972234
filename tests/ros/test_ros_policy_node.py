"""The policy node alone against a fake simulator: sim-time rate, stamps, observation, safe stop, QoS, parameters."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from ros_helpers import Peer, make_sim_publishers, publish_state, spin_until, stamp
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from xt28_msgs_py import conventions, convert
from xt28_policy.actor import Actor
from xt28_policy.policy_core import PolicyConfig
from xt28_policy.policy_node import PolicyNode
from xt28_sim import constants
from xt28_sim.episode import Pose2D

TARGET = Pose2D(3.0, 0.0, 0.0)
P = conventions.CONTROL_PERIOD_NS


class FakeActor:
    """Implements the actor interface; records what it saw and returns a fixed action."""

    name = "fake"

    def __init__(self, action: np.ndarray | None = None):
        self.seen: list[np.ndarray] = []
        self.action = np.full(14, 0.25) if action is None else action

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.seen.append(np.array(obs))
        return self.action


def _setup(ctx, executor, actor=None, target=True, **params):
    peer = Peer(ctx, "fake_sim")
    commands = peer.listen(JointState, conventions.TOPIC_COMMAND, conventions.COMMAND_QOS)
    status = peer.listen(DiagnosticArray, conventions.TOPIC_POLICY_STATUS, conventions.STATUS_QOS)
    make_sim_publishers(peer)
    if target:  # published before the policy exists: transient local delivers it anyway
        peer.publisher(PoseStamped, conventions.TOPIC_TARGET, conventions.TARGET_QOS).publish(
            convert.target_msg(0, TARGET)
        )
    policy = PolicyNode(actor if actor is not None else FakeActor(), context=ctx,
                        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    executor.add_node(peer)
    executor.add_node(policy)
    spin_until(
        executor,
        lambda: (
            all(
                policy.count_publishers(t) == 1
                for t in (
                    conventions.TOPIC_JOINT_STATES,
                    conventions.TOPIC_IMU,
                    conventions.TOPIC_ODOM,
                    conventions.TOPIC_WHEEL_CONTACT,
                    conventions.TOPIC_ELEVATION,
                )
            )
            and peer.count_publishers(conventions.TOPIC_COMMAND) == 1
        ),
        what="discovery",
    )
    return peer, policy, commands, status


def _tick(executor, peer, state, k: int, commands: list, expect_command: bool = True) -> None:
    n = len(commands)
    publish_state(peer, dataclasses.replace(state, stamp_ns=k * P))
    if expect_command:
        spin_until(executor, lambda: len(commands) > n, what=f"command at tick {k}")


def test_commands_at_12_hz_of_sim_time_stamped_with_the_state(ros_context, executor, fresh_core):
    actor = FakeActor()
    peer, policy, commands, _ = _setup(ros_context, executor, actor)
    clock = peer.publisher(Clock, conventions.TOPIC_CLOCK, conventions.CLOCK_QOS)
    for k in range(1, 7):
        _tick(executor, peer, fresh_core.state, k, commands)
        for j in range(1, 5):  # the 60 Hz clock in between must not trigger commands
            clock.publish(convert.clock_msg(k * P + j * conventions.PHYSICS_PERIOD_NS))
        last = k * P + 4 * conventions.PHYSICS_PERIOD_NS
        spin_until(executor, lambda last=last: policy.get_clock().now().nanoseconds == last, what="clock")
    assert len(commands) == 6
    assert [stamp(c) for c in commands] == [k * P for k in range(1, 7)]
    for c in commands:
        action, brake = convert.command_arrays(c)
        assert not brake and list(c.name) == list(conventions.JOINT_NAMES)
        np.testing.assert_array_equal(action, actor.action)
    # the actor saw the environment's observation of that state
    env = fresh_core.env
    env.target = TARGET
    np.testing.assert_allclose(actor.seen[-1], env._observe(), atol=1e-5)


def test_stale_inputs_give_a_safe_stop_that_says_why(ros_context, executor, fresh_core):
    peer, policy, commands, status = _setup(ros_context, executor)
    _tick(executor, peer, fresh_core.state, 1, commands)
    clock = peer.publisher(Clock, conventions.TOPIC_CLOCK, conventions.CLOCK_QOS)
    for k in range(2, 6):  # time goes on, the sensors stay silent
        clock.publish(convert.clock_msg(k * P))
        spin_until(executor, lambda k=k: policy.get_clock().now().nanoseconds == k * P, what=f"clock {k}")
    spin_until(executor, lambda: convert.command_arrays(commands[-1])[1], what="safe stop")
    # ticks 2-4 acted on the state of tick 1 (at most three periods old); tick 5 (four periods) stopped
    assert [convert.command_arrays(c)[1] for c in commands] == [False, False, False, False, True]
    action, brake = convert.command_arrays(commands[-1])
    assert np.all(action[constants.ACTION_WHEELS] == 0.0) and np.isfinite(action).all()
    q = fresh_core.state.q
    assert action[0] == pytest.approx(q[0] / constants.ARTICULATION_LIMIT_RAD)
    assert stamp(commands[-1]) == P  # it answers the last state it has
    spin_until(executor, lambda: any("older than 3 control periods" in s.status[0].message for s in status),
               what="the reason")
    assert policy.core.safe_stops >= 1


def test_a_nan_from_the_actor_never_reaches_the_command(ros_context, executor, fresh_core):
    peer, policy, commands, status = _setup(ros_context, executor, FakeActor(np.full(14, np.nan)))
    _tick(executor, peer, fresh_core.state, 1, commands)
    action, brake = convert.command_arrays(commands[-1])  # would raise on NaN
    assert brake and np.isfinite(action).all()
    spin_until(executor, lambda: any("non-finite" in s.status[0].message for s in status), what="the reason")


def _spin_for(executor, seconds: float) -> None:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        executor.spin_once(timeout_sec=0.01)


def test_a_following_target_is_waited_for_until_the_state_comes_again(ros_context, executor, fresh_core):
    """A target stamped for every state (the waypoint node's) is waited for like a sensor, so the command
    answering a state uses the target that belongs to it; a re-published state ends the wait."""
    actor = FakeActor()
    peer, policy, commands, _ = _setup(ros_context, executor, actor)
    targets = peer.publisher(PoseStamped, conventions.TOPIC_TARGET, conventions.TARGET_QOS)
    _tick(executor, peer, fresh_core.state, 1, commands)  # the target of stamp 0: latched, no wait
    targets.publish(convert.target_msg(P, TARGET))  # the source now follows the state
    _tick(executor, peer, fresh_core.state, 2, commands, expect_command=False)
    _spin_for(executor, 0.3)
    assert len(commands) == 1  # the state of tick 2 is there, its target is not: waiting
    switched = Pose2D(18.0, 2.0, 0.5)
    targets.publish(convert.target_msg(2 * P, switched))  # (a waypoint switch at this state)
    spin_until(executor, lambda: len(commands) == 2, what="the command once the tick's target is there")
    env = fresh_core.env
    env.target = switched
    np.testing.assert_allclose(actor.seen[-1], env._observe(), atol=1e-5)  # it acted on the new target
    # no target for tick 3 (the route is complete, or the waypoint node is gone): the command waits until the
    # simulator sends the state again, then answers it with the latched target
    _tick(executor, peer, fresh_core.state, 3, commands, expect_command=False)
    _spin_for(executor, 0.3)
    assert len(commands) == 2
    _tick(executor, peer, fresh_core.state, 3, commands)
    assert [stamp(c) for c in commands] == [P, 2 * P, 3 * P]


def test_no_command_before_a_target(ros_context, executor, fresh_core):
    peer, policy, commands, status = _setup(ros_context, executor, target=False)
    _tick(executor, peer, fresh_core.state, 1, commands, expect_command=False)
    spin_until(executor, lambda: any("waiting for a target" in s.status[0].message for s in status), what="status")
    assert commands == []
    peer.publisher(PoseStamped, conventions.TOPIC_TARGET, conventions.TARGET_QOS).publish(convert.target_msg(P, TARGET))
    spin_until(executor, lambda: len(commands) == 1, what="the command once the target is there")


def test_qos_and_parameters(ros_context, executor, fresh_core):
    peer, policy, _, _ = _setup(ros_context, executor, stale_periods=2.0)
    (sub,) = peer.get_subscriptions_info_by_topic(conventions.resolved(conventions.TOPIC_IMU))
    assert sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    (target_sub,) = peer.get_subscriptions_info_by_topic(conventions.resolved(conventions.TOPIC_TARGET))
    assert target_sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    (cmd_pub,) = peer.get_publishers_info_by_topic(conventions.resolved(conventions.TOPIC_COMMAND))
    assert cmd_pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert policy.get_parameter("use_sim_time").value is True
    assert policy.config.stale_periods == 2.0 and policy.get_parameter("actor").value == "classical"
    for f in dataclasses.fields(PolicyConfig):
        assert policy.has_parameter(f.name)


def test_the_classical_actor_loads_by_name_and_wall_time_can_be_chosen(ros_context):
    policy = PolicyNode(context=ros_context, parameter_overrides=[Parameter("use_sim_time", value=False)])
    try:
        assert isinstance(policy.core.actor, Actor) and "classical" in policy.core.actor.name
        assert policy.get_parameter("use_sim_time").value is False  # an explicit choice wins over the default
    finally:
        policy.destroy_node()
