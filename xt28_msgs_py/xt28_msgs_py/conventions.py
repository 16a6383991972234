"""What every node of the Xt28 stack agrees on: names, frames, QoS and orders.

Topic names are relative: the nodes live in the namespace :data:`NAMESPACE`
(``/xt28``), so ``joint_states`` resolves to ``/xt28/joint_states``; remap the
namespace (``--ros-args -r __ns:=/robot2``) to run several vehicles.  ``/clock``
is absolute.  The table of topics with types, rates, QoS, units and frames is
``docs/ros.md``.

Frames (REP-103/105): ``map`` (world-fixed; targets and routes), ``odom``
(the simulator's ground truth, identical to ``map``: the transform
map -> odom is the identity and no tf is published), ``base_link`` (the
paper's reference frame on the front frame, 30 cm behind the cabin, x forward,
y left, z up) and ``base_footprint`` (base_link's origin with the vehicle's
heading only: the local elevation grid's frame).

Joint names and their order, the control period and the command outcomes come
from :mod:`xt28_msgs_py.layout` (ROS-free, so that the simulator's core and the
trainer share them without rclpy); they are never re-typed here.
"""

from __future__ import annotations

from pathlib import Path

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from xt28_msgs_py import layout
from xt28_msgs_py.layout import (  # noqa: F401 - re-exported: part of what every node agrees on
    BRAKE_REQUEST_THRESHOLD,
    CLAMPED,
    CONTROL_PERIOD_NS,
    PHYSICS_PERIOD_NS,
    REJECT_LENGTH,
    REJECT_NAMES,
    REJECT_NONFINITE,
    REJECT_STALE,
)

NAMESPACE = "/xt28"

# ------------------------------------------------------------------ topics
TOPIC_CLOCK = "/clock"
TOPIC_JOINT_STATES = "joint_states"
TOPIC_IMU = "imu"
TOPIC_ODOM = "odom"
TOPIC_WHEEL_CONTACT = "wheel_contact"
TOPIC_ELEVATION = "elevation"
TOPIC_COMMAND = "cmd"
TOPIC_TARGET = "target"
TOPIC_ROUTE_PROGRESS = "route/progress"
TOPIC_SIM_STATUS = "sim/status"
TOPIC_POLICY_STATUS = "policy/status"
SERVICE_RESET = "sim/reset"

NODE_SIM = "xt28_sim"
NODE_POLICY = "xt28_policy"
NODE_WAYPOINTS = "xt28_waypoints"


def resolved(name: str, namespace: str = NAMESPACE) -> str:
    """The absolute name of a relative topic or service in ``namespace`` (absolute names unchanged)."""
    return name if name.startswith("/") else f"{namespace.rstrip('/')}/{name}"


# ------------------------------------------------------------------ frames
FRAME_MAP = "map"
FRAME_ODOM = "odom"
FRAME_BASE = "base_link"
FRAME_FOOTPRINT = "base_footprint"
TARGET_FRAMES = (FRAME_MAP, FRAME_ODOM)  # map == odom in the simulator

# ------------------------------------------------------------------ joints
#: sensor_msgs/JointState order of ``joint_states`` and of the command: 2 articulation, 6 suspension arms, 6 wheels.
JOINT_NAMES: tuple[str, ...] = layout.ACTUATED_JOINTS
#: Order of ``wheel_contact``.
WHEEL_NAMES: tuple[str, ...] = layout.WHEEL_JOINTS

# ------------------------------------------------------------------ QoS
#: Sensor streams: best effort, keep the last few (a reliable subscriber does not match these publishers).
SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: Commands: reliable, volatile; a deep queue, so that a burst of other messages on the topic (a flood of
#: junk) does not push the policy's command out before the simulator takes it.
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: The current target: reliable and transient local (a late joiner gets the latest target at once).
TARGET_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: Route progress: reliable, transient local, the last 20 (every arrival is delivered).
PROGRESS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: Node status (diagnostics): reliable, volatile.
STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: /clock: reliable publisher; rclpy's time source subscribes best effort, which matches.  Depth 100
#: (1.7 s of the 60 Hz stream): a subscriber with this profile (the recorder) whose executor is held up
#: by other work keeps what arrived meanwhile (with 10, a loaded machine lost whole control periods of
#: clocks on the reader's side: tests/ros/test_ros_sim_node.py).
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


# ------------------------------------------------------------------ QoS events
def publisher_events() -> PublisherEventCallbacks:
    """Event callbacks for every publisher the stack creates: none (rclpy's own, the /parameter_events publisher
    and the time source's /clock subscription, keep theirs).

    rclpy's default incompatible-QoS handlers are waitables that every executor
    wait rebuilds; on the 12 Hz x 6 streams they cost ~10 % of the lockstep
    rate, and the others (command, target, progress, status) add to it.  A
    node from outside the stack with a mismatched QoS still gets the warning
    from its own handler.
    """
    return PublisherEventCallbacks(use_default_callbacks=False)


def subscription_events() -> SubscriptionEventCallbacks:
    """Event callbacks for every subscription the stack creates: none (see :func:`publisher_events`; the
    recorder adapts its QoS to what is offered, and says which topics it matched)."""
    return SubscriptionEventCallbacks(use_default_callbacks=False)


# ------------------------------------------------------------------ composition
def composed_node_options(parameter_overrides=(), *, introspection: bool = False) -> dict:
    """rclpy ``Node`` keyword arguments for a node of the stack composed with the others into one executor
    (``xt28-bringup`` in one process, ``benchmarks/bench_lockstep.py``): its ``parameter_overrides`` and, unless
    ``introspection``, neither the parameter services nor the type-description service.

    Every service is an entity that each wait of a single-threaded executor adds and checks again: 7 per node,
    35 for the bring-up's five nodes, against ~10 subscriptions that carry the loop.  The nodes read their
    parameters once, at construction (``ros2 param set`` could change none but rclpy's ``use_sim_time``), and
    every message type of the stack is a standard one.  ``introspection`` keeps the services, for
    ``ros2 param get|dump`` and the type tools; a node run on its own (``ros2 run``, ``xt28-bringup
    --processes``) always has them.
    """
    from rclpy.parameter import Parameter

    overrides = list(parameter_overrides)
    if introspection:
        return {"parameter_overrides": overrides}
    return {"parameter_overrides": [*overrides, Parameter("start_type_description_service", value=False)],
            "start_parameter_services": False}


# ------------------------------------------------------------------ discovery of node processes
#: the Fast DDS profile of the stack's node processes on one machine (``data/fastdds_discovery.xml`` says why:
#: a joining participant matched within 0.2 s instead of ~2.5 s)
FASTDDS_PROFILE = Path(__file__).resolve().parent / "data" / "fastdds_discovery.xml"
#: the variables that name a Fast DDS profile file: Fast DDS 2 (Jazzy) reads the first, Fast DDS 3 the second
FASTDDS_PROFILE_ENVS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
#: the files Fast DDS 2 and 3 load from the working directory by themselves (with a profile named as above too)
FASTDDS_CWD_PROFILES = ("DEFAULT_FASTRTPS_PROFILES.xml", "DEFAULT_FASTDDS_PROFILES.xml")


def fastdds_env(environ, cwd: Path | str | None = None) -> dict[str, str]:
    """What a supervisor adds to the environment of the node processes it starts (in ``cwd``, default this
    process's): :data:`FASTDDS_PROFILE` under both names, or nothing where the user has a profile of their own
    already (theirs stands): named by ``environ``, or a default file that Fast DDS loads from the working
    directory (:data:`FASTDDS_CWD_PROFILES`)."""
    if any(environ.get(name) for name in FASTDDS_PROFILE_ENVS):
        return {}
    folder = Path.cwd() if cwd is None else Path(cwd)
    if any((folder / name).is_file() for name in FASTDDS_CWD_PROFILES):
        return {}
    return {name: str(FASTDDS_PROFILE) for name in FASTDDS_PROFILE_ENVS}
