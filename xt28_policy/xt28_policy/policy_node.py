"""The policy node: the actor at 12 Hz on sim time, from the latest messages to a command (thin: mapping only).

Subscribes to the simulator's streams (joint states, IMU, odometry, wheel
contact, elevation grid; best effort) and the current target (reliable,
transient local); a 12 Hz timer on sim time (``use_sim_time`` is true unless
overridden) assembles the 634-value observation with
:func:`xt28_policy.ros_observation.assemble_from_messages` and publishes the
command on ``cmd``, stamped with the stamp of the state it answers.

With ``sync_inputs`` (default) a tick at sim time t acts as soon as every
sensor stream has a message stamped >= t (the simulator publishes its state
just before the /clock that triggers the tick, but delivery order is not
guaranteed); a tick whose inputs never all arrive is acted on at the next tick,
with what there is.  The target is waited for in the same way while its source
follows the state (the waypoint node stamps a target for every odometry it has
processed: a target stamped at or after the previous tick), so that the command
answering a state uses the target that belongs to it, also across a waypoint
switch, until the simulator re-publishes the state (lockstep: it waits for a
command); a target published once is latched.  No command goes out before
``command_subscribers`` are matched on ``cmd`` (a lockstep loop starts when
they are: the bring-up waits for the recorder too).  Freshness and the safe stop:
:mod:`xt28_policy.policy_core`.
Parameters: the fields of :class:`~xt28_policy.policy_core.PolicyConfig`.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, Imu, JointState

from xt28_msgs_py import conventions, convert
from xt28_msgs_py.errors import Xt28MsgsError
from xt28_msgs_py.params import declare_config, use_sim_time_by_default
from xt28_msgs_py.spin import run_node
from xt28_policy.actor import Actor
from xt28_policy.errors import Xt28PolicyError
from xt28_policy.policy_core import Decision, PolicyConfig, PolicyCore
from xt28_policy.ros_observation import ObservationInputs, assemble_from_messages
from xt28_sim import constants
from xt28_sim.errors import Xt28SimError

SENSORS = {
    "joint_states": (JointState, conventions.TOPIC_JOINT_STATES),
    "imu": (Imu, conventions.TOPIC_IMU),
    "odom": (Odometry, conventions.TOPIC_ODOM),
    "wheel_contact": (JointState, conventions.TOPIC_WHEEL_CONTACT),
    "elevation": (Image, conventions.TOPIC_ELEVATION),
}


class PolicyNode(Node):
    """ROS 2 node running an actor; see the module docstring.

    Args:
        actor: an actor object (tests: a fake implementing the interface); default ``load_actor(actor param)``.
        **kwargs: passed to ``rclpy.node.Node``; ``use_sim_time`` defaults to true.
    """

    def __init__(self, actor: Actor | None = None, *, node_name: str = conventions.NODE_POLICY,
                 namespace: str = conventions.NAMESPACE, parameter_overrides: list[Parameter] | None = None, **kwargs):
        super().__init__(node_name, namespace=namespace, parameter_overrides=parameter_overrides, **kwargs)
        use_sim_time_by_default(self)
        self.config: PolicyConfig = declare_config(self, PolicyConfig)
        self.core = PolicyCore(self.config, actor)
        self._latest: dict[str, object] = {k: None for k in SENSORS}
        self._target: PoseStamped | None = None
        for key, (msg_type, topic) in SENSORS.items():
            self.create_subscription(msg_type, topic, lambda m, k=key: self._on_input(k, m), conventions.SENSOR_QOS,
                                     event_callbacks=conventions.subscription_events())
        self.create_subscription(PoseStamped, conventions.TOPIC_TARGET, self._on_target, conventions.TARGET_QOS,
                                 event_callbacks=conventions.subscription_events())
        quiet = {"event_callbacks": conventions.publisher_events()}
        self._pub_cmd = self.create_publisher(JointState, conventions.TOPIC_COMMAND, conventions.COMMAND_QOS, **quiet)
        self._pub_status = self.create_publisher(
            DiagnosticArray, conventions.TOPIC_POLICY_STATUS, conventions.STATUS_QOS, **quiet
        )
        self._pending: int | None = None  # tick [ns] not acted on yet
        self._acted_tick: int | None = None  # the tick [ns] the latest command answered
        self._subscribers_matched = False  # command_subscribers were matched on cmd (checked until they are)
        self._last_command: JointState | None = None  # the latest command sent, for a state sent again
        self.commands_resent = 0
        self._last_reason = ""
        self.commands_sent = 0
        self.timer = self.create_timer(constants.RATES.control_dt_s, self._on_tick)
        self.get_logger().info(f"xt28 policy: actor '{self.core.actor.name}' at {constants.RATES.control_hz:g} Hz on "
                               f"{'sim' if self.get_parameter('use_sim_time').value else 'wall'} time")

    # ------------------------------------------------------------------ inputs
    def _on_input(self, key: str, msg) -> None:
        # the same state again: a lockstep simulator re-publishes its state when no command for it came
        repeated = key == "joint_states" and self._is_repeat(msg)
        if repeated and self._answered_already(msg):
            # the command was lost (e.g. pushed out of the command queue by a flood): answer it again, or the
            # loop stalls
            self._pub_cmd.publish(self._last_command)
            self.commands_resent += 1
        self._latest[key] = msg
        if self._pending is not None:
            # a state sent again: the simulator waits for a command; stop waiting for a following target
            self._try_act(force=False, latched_target=repeated)

    def _is_repeat(self, msg: JointState) -> bool:
        previous = self._latest["joint_states"]
        return previous is not None and convert.time_to_ns(msg.header.stamp) == convert.time_to_ns(
            previous.header.stamp
        )

    def _on_target(self, msg: PoseStamped) -> None:
        self._target = msg
        if self._pending is not None:
            self._try_act(force=False)

    def _answered_already(self, msg: JointState) -> bool:
        """``msg`` repeats the joint state the latest command answered (same stamp, arriving again)."""
        last = self._last_command
        if last is None or self._pending is not None:
            return False
        return convert.time_to_ns(msg.header.stamp) == convert.time_to_ns(last.header.stamp)

    def _stamps(self) -> dict[str, int | None]:
        return {k: None if m is None else convert.time_to_ns(m.header.stamp) for k, m in self._latest.items()}

    def _target_stamp_to_wait_for(self) -> int | None:
        """The target's stamp when its source follows the state (stamped at or after the previous tick), else None."""
        if self._target is None or self._acted_tick is None:
            return None
        stamp = convert.time_to_ns(self._target.header.stamp)
        return stamp if stamp >= self._acted_tick else None

    # ------------------------------------------------------------------ control
    def _on_tick(self) -> None:
        if self._pending is not None:  # the previous tick's inputs never all arrived: act on what there is
            self._try_act(force=True)
        self._pending = self.get_clock().now().nanoseconds
        self._try_act(force=False)

    def _try_act(self, force: bool, latched_target: bool = False) -> None:
        """Act on the pending tick if its inputs are there; ``force``: with what there is (a tick missing an
        input is dropped); ``latched_target``: with the target there is (not waiting for the tick's target)."""
        tick = self._pending
        stamps = self._stamps()
        kind, why = self.core.input_problem(tick, stamps)  # the target is latched: it has no age
        if kind == "" and self._target is None:
            kind, why = "wait", "waiting for a target"
        if kind == "" and not self._subscribers_matched:
            n = self._pub_cmd.get_subscription_count()
            self._subscribers_matched = n >= self.config.command_subscribers  # (once: then no query per input)
            if not self._subscribers_matched:
                kind, why = "wait", f"waiting for {self.config.command_subscribers} subscribers of cmd ({n} so far)"
        if kind == "wait":
            self._report("waiting", why, DiagnosticStatus.OK)
            if force:
                self._pending = None
            return
        q = None
        if self._latest["joint_states"] is not None:
            try:
                q = convert.joint_state_arrays(self._latest["joint_states"])[0]
            except Xt28MsgsError:
                q = None
        if kind == "stale":
            self._publish(self.core.safe_stop(q, why), max(stamps.values()))
            return
        if self.config.sync_inputs and not force:
            target = None if latched_target else self._target_stamp_to_wait_for()
            if min(stamps.values()) < tick or (target is not None and target < tick):
                return  # this tick's state (or its target) is still on its way
        try:
            obs = assemble_from_messages(ObservationInputs(target=self._target, **self._latest))
        except (Xt28MsgsError, Xt28SimError) as e:
            decision = self.core.safe_stop(q, f"observation not assembled: {e}")
        else:
            decision = self.core.act(obs, q)
        self._publish(decision, stamps["joint_states"])

    def _publish(self, decision: Decision, stamp_ns: int) -> None:
        self._acted_tick = self._pending
        self._pending = None
        self._last_command = convert.command_msg(stamp_ns, decision.action, brake=decision.brake)
        self._pub_cmd.publish(self._last_command)
        self.commands_sent += 1
        if decision.brake:
            self._report("safe stop", decision.reason, DiagnosticStatus.WARN)
        else:
            self._report("driving", "", DiagnosticStatus.OK)

    def _report(self, state: str, why: str, level: int) -> None:
        """Log and publish a status when what the node does, or why, changes."""
        text = f"{state}: {why}" if why else state
        if text == self._last_reason:
            return
        self._last_reason = text
        if level == DiagnosticStatus.OK:  # (rclpy: one severity per call site)
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: policy", message=text,
                                  hardware_id="xt28_policy",
                                  values=[KeyValue(key="safe_stops", value=str(self.core.safe_stops)),
                                          KeyValue(key="commands", value=str(self.commands_sent))])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._pub_status.publish(msg)


def main(args: list[str] | None = None) -> None:
    """``ros2 run xt28_policy policy_node [--ros-args -p actor:=shipped|classical|classical:FILE.json|FILE.pt]``."""
    run_node(PolicyNode, args=args, prog="policy_node", fatal=(Xt28PolicyError, Xt28SimError))


if __name__ == "__main__":
    main()
