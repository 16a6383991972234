"""The recorder node: every topic of the vehicle's namespace and ``/clock`` to MCAP (thin: mapping only).

Subscribes at start to the stack's topics (:data:`STACK_TOPICS`, with the QoS
of :mod:`xt28_msgs_py.conventions`) and, every ``discovery_period_s``, to any
other topic that appears under the node's namespace, by its advertised type
(generic: the class is imported from the type name) with a QoS that matches
its publishers (reliable / transient local only when every publisher offers
it, as rosbag2 does).  Messages are taken serialised (no deserialisation) and
written by :class:`~xt28_msgs_py.mcap_record.Recorder` with the receive time
(system clock) as log time and the publisher's source timestamp as publish
time; each channel carries the publishers' offered QoS.  When a subscription
first has a matched publisher the node logs it (``matched TOPIC, TOPIC``; :attr:`RecorderNode.matched`):
a supervisor can start the node whose messages must all be recorded after it.

The file is finished (summary and footer) on SIGINT, SIGTERM and at
shutdown; a SIGKILL loses at most the chunk being filled (``chunk_size_bytes``).

``ros2 run xt28_msgs_py recorder_node --ros-args -p output:=run.mcap``;
``--help`` lists the parameters.
"""

from __future__ import annotations

import atexit
import dataclasses
import importlib
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from xt28_msgs_py import conventions
from xt28_msgs_py.mcap_record import DEFAULT_CHUNK_SIZE, Recorder, RecordingError, recover_hint
from xt28_msgs_py.params import declare_config, param
from xt28_msgs_py.spin import run_node

NODE_RECORDER = "xt28_recorder"

#: (topic relative to the namespace or absolute, type, QoS its publisher offers)
STACK_TOPICS: tuple[tuple[str, str, QoSProfile], ...] = (
    (conventions.TOPIC_CLOCK, "rosgraph_msgs/msg/Clock", conventions.CLOCK_QOS),
    (conventions.TOPIC_JOINT_STATES, "sensor_msgs/msg/JointState", conventions.SENSOR_QOS),
    (conventions.TOPIC_IMU, "sensor_msgs/msg/Imu", conventions.SENSOR_QOS),
    (conventions.TOPIC_ODOM, "nav_msgs/msg/Odometry", conventions.SENSOR_QOS),
    (conventions.TOPIC_WHEEL_CONTACT, "sensor_msgs/msg/JointState", conventions.SENSOR_QOS),
    (conventions.TOPIC_ELEVATION, "sensor_msgs/msg/Image", conventions.SENSOR_QOS),
    (conventions.TOPIC_COMMAND, "sensor_msgs/msg/JointState", conventions.COMMAND_QOS),
    (conventions.TOPIC_TARGET, "geometry_msgs/msg/PoseStamped", conventions.TARGET_QOS),
    (conventions.TOPIC_ROUTE_PROGRESS, "diagnostic_msgs/msg/DiagnosticArray", conventions.PROGRESS_QOS),
    (conventions.TOPIC_SIM_STATUS, "diagnostic_msgs/msg/DiagnosticArray", conventions.STATUS_QOS),
    (conventions.TOPIC_POLICY_STATUS, "diagnostic_msgs/msg/DiagnosticArray", conventions.STATUS_QOS),
)


class RecorderConfigError(RecordingError, ValueError):
    """A recorder parameter is out of range."""


@dataclass(frozen=True)
class RecorderConfig:
    """Recorder node configuration; one ROS parameter per field."""

    output: str = param("", "MCAP file to write; '' = <directory>/xt28_<UTC date-time>.mcap")
    directory: str = param("recordings", "folder of automatically named recordings (created if missing)")
    chunk_size_bytes: int = param(DEFAULT_CHUNK_SIZE, "uncompressed bytes per chunk: the most a SIGKILL loses")
    queue_depth: int = param(100, "depth of each subscription's queue [messages]")
    discovery_period_s: float = param(0.5, "how often new topics are looked for [s, wall time]")
    fsync: bool = param(False, "fsync after every chunk (survives power loss; one disk flush per chunk)")

    def __post_init__(self) -> None:
        if self.chunk_size_bytes < 1024:
            raise RecorderConfigError(f"chunk_size_bytes must be >= 1024, got {self.chunk_size_bytes}")
        if self.queue_depth < 1:
            raise RecorderConfigError(f"queue_depth must be >= 1, got {self.queue_depth}")
        if not self.discovery_period_s > 0:
            raise RecorderConfigError(f"discovery_period_s must be > 0 s, got {self.discovery_period_s}")

    def output_path(self) -> Path:
        """The file to write: ``output``, or a time-stamped name in ``directory``."""
        if self.output:
            return Path(self.output)
        return Path(self.directory) / time.strftime("xt28_%Y%m%dT%H%M%SZ.mcap", time.gmtime())


def message_class(type_name: str) -> type:
    """The rclpy message class of ``pkg/msg/Type``; raises :class:`RecordingError` if it cannot be imported."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise RecordingError(f"cannot record type '{type_name}': only messages (pkg/msg/Type) are recorded")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError) as e:
        raise RecordingError(f"message type '{type_name}' is not installed ({e})") from e


def subscription_qos(offered: list[QoSProfile], fallback: QoSProfile, depth: int) -> QoSProfile:
    """A QoS that matches every offered profile (reliable / transient local only if all publishers offer it)."""
    profiles = offered or [fallback]
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    transient = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


class RecorderNode(Node):
    """ROS 2 node recording the stack to MCAP; see the module docstring.

    Args:
        recorder: an existing recorder (tests: one on a BytesIO); default one on the ``output`` parameter.
        **kwargs: passed to ``rclpy.node.Node`` (``context``, ``parameter_overrides``, ...).
    """

    def __init__(self, recorder: Recorder | None = None, *, node_name: str = NODE_RECORDER,
                 namespace: str = conventions.NAMESPACE, **kwargs):
        super().__init__(node_name, namespace=namespace, **kwargs)
        self.config: RecorderConfig = declare_config(self, RecorderConfig)
        if recorder is None:
            path = self.config.output_path()
            recorder = Recorder(path, chunk_size=self.config.chunk_size_bytes, fsync=self.config.fsync,
                                metadata={"node": self.get_fully_qualified_name()})
        self.recorder = recorder
        # a signal can land before main() holds the node (during this constructor): finish the file at exit too
        atexit.register(self.close, True)
        try:
            self._start()
        except BaseException:  # (a SIGINT here raises KeyboardInterrupt before main() holds the node)
            self.close(to_stderr=True)
            raise

    def _start(self) -> None:
        """Subscribe to the stack's topics and start discovery."""
        self.received = 0
        self._fallback: dict[str, tuple[str, QoSProfile]] = {}
        self._recorded_subs: dict[str, object] = {}
        self._unrecordable: set[str] = set()
        self.matched: set[str] = set()  # topics whose subscription has a matched publisher
        for name, type_name, qos in STACK_TOPICS:
            topic = self.resolve_topic_name(name)
            self._fallback[topic] = (type_name, qos)
            self._subscribe(topic, type_name, [])
        self.create_timer(self.config.discovery_period_s, self._discover)
        self.get_logger().info(f"recording {self.get_namespace()}/* and /clock to {self.recorder.path or 'a stream'}")

    # -------------------------------------------------------------- subscriptions
    def _offered(self, topic: str) -> list[QoSProfile]:
        return [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]

    def _subscribe(self, topic: str, type_name: str, offered: list[QoSProfile]) -> None:
        fallback = self._fallback.get(topic, (type_name, conventions.SENSOR_QOS))[1]
        cls = message_class(type_name)
        qos = subscription_qos(offered, fallback, self.config.queue_depth)
        self._recorded_subs[topic] = self.create_subscription(
            cls, topic, lambda data, info, t=topic, n=type_name: self._on_message(t, n, data, info), qos, raw=True,
            event_callbacks=conventions.subscription_events())

    def _in_scope(self, topic: str) -> bool:
        ns = self.get_namespace().rstrip("/")
        return topic == conventions.TOPIC_CLOCK or topic.startswith(ns + "/")

    def _discover(self) -> None:
        new = [t for t, sub in self._recorded_subs.items() if t not in self.matched and sub.get_publisher_count() > 0]
        if new:
            self.matched.update(new)
            self.get_logger().info(f"matched {', '.join(new)}")
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded_subs or topic in self._unrecordable or not self._in_scope(topic):
                continue
            offered = self._offered(topic)
            if not offered:
                continue  # only subscribers so far: nothing to record
            try:
                self._subscribe(topic, types[0], offered)
            except RecordingError as e:
                self._unrecordable.add(topic)
                self.get_logger().warning(f"not recording {topic}: {e}")
            else:
                self.get_logger().info(f"recording {topic} ({types[0]})")

    # -------------------------------------------------------------- messages
    def _on_message(self, topic: str, type_name: str, data: bytes, info: dict) -> None:
        if self.recorder.closed:
            return
        if topic not in self.recorder.topics:
            offered = self._offered(topic) or [self._fallback.get(topic, (type_name, conventions.SENSOR_QOS))[1]]
            self.recorder.add_topic(topic, type_name, offered)
        now = time.time_ns()
        source = int(info.get("source_timestamp", 0) or 0) if isinstance(info, dict) else 0
        self.recorder.write(topic, data, log_time_ns=now, publish_time_ns=source or now)
        self.received += 1

    def close(self, to_stderr: bool = False) -> None:
        """Finish the file (idempotent) and say what was recorded: in the node's log, or on stderr.

        ``to_stderr``: at the end of ``main`` and at exit, where a signal may have shut ROS logging down.
        """
        if self.recorder.closed:
            return
        try:
            self.recorder.close()
        except RecordingError:  # (the summary did not fit on the disk: said below)
            pass
        counts = ", ".join(f"{t} {n}" for t, n in sorted(self.recorder.message_counts.items()))
        where = self.recorder.path or "a stream"
        if self.recorder.failed:
            text = (f"the recording {where} is unfinished ({self.recorder.failed}): {self.recorder.messages_durable} "
                    f"of {self.recorder.messages_written} messages in finished chunks; {recover_hint(where)}")
        else:
            text = f"recorded {self.recorder.messages_written} messages to {where}: {counts or 'none'}"
        if to_stderr or not self.context.ok():
            print(f"[{NODE_RECORDER}] {text}", file=sys.stderr, flush=True)
        else:
            self.get_logger().info(text)

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def _print_help() -> None:
    print("usage: ros2 run xt28_msgs_py recorder_node [--ros-args -p NAME:=VALUE ...]\n")
    print(__doc__.split("\n\n")[0] + "\n\nparameters:")
    for f in dataclasses.fields(RecorderConfig):
        print(f"  {f.name} (default {f.default!r}): {f.metadata.get('doc', '')}")


def main(args: list[str] | None = None) -> None:
    """``ros2 run xt28_msgs_py recorder_node [--ros-args -p output:=run.mcap]``."""
    argv = sys.argv if args is None else args
    plain = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in plain or "--help" in plain:
        _print_help()
        return
    run_node(RecorderNode, args=args, prog="recorder_node", fatal=(RecordingError,),
             on_exit=lambda node: node.close(to_stderr=True))


if __name__ == "__main__":
    main()
