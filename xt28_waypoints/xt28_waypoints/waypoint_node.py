"""The waypoint node: sequences a route's targets from the vehicle's odometry (thin: mapping only).

Reads the route file (parameter ``route_file``; format in
:mod:`xt28_waypoints.route`) at start and refuses a malformed one with the
file, line and field named.  Publishes the current target on ``target``
(geometry_msgs/PoseStamped in map, reliable + transient local) once at start and
then for every odometry message it has processed, stamped with the odometry's
stamp (so a policy can act on the target that belongs to a state: the policy
node waits for it), advances when it is reached or passed
(:class:`~xt28_waypoints.route.RouteTracker`), logs
each event, and publishes progress on ``route/progress``
(diagnostic_msgs/DiagnosticArray, one status with keys ``index``,
``waypoints``, ``reached``, ``missed``, ``complete``, ``event``,
``distance_m``, ``heading_error_deg``) on every event and at ``progress_hz``
of sim time.  When the route is complete the last target stays published and
the progress says ``complete: true``; no target is published for the state that
completed it or after it (a lockstep loop whose policy waits for the target ends
there, with the route).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter

from xt28_msgs_py import conventions, convert
from xt28_msgs_py.layout import diagnostic_values, param
from xt28_msgs_py.params import declare_config, use_sim_time_by_default
from xt28_msgs_py.spin import run_node
from xt28_waypoints.route import (
    DEFAULT_TIMEOUT_S,
    Event,
    Route,
    RouteFileError,
    RouteTracker,
    Xt28WaypointsError,
    load_route,
)


@dataclass(frozen=True)
class WaypointConfig:
    """Waypoint node configuration; one ROS parameter per field."""

    route_file: str = param("", "path of the route file (.yaml, .json or .csv)")
    progress_hz: float = param(1.0, "rate of the periodic progress message [Hz of sim time]")
    waypoint_timeout_s: float = param(DEFAULT_TIMEOUT_S, "sim time a waypoint may stay current before it counts as "
                                      "missed (timed_out) [s]; default: the route experiment's 400 steps per leg")

    def __post_init__(self) -> None:
        if not self.progress_hz > 0:
            raise Xt28WaypointsError(f"progress_hz must be > 0 Hz, got {self.progress_hz}")
        if not self.waypoint_timeout_s > 0:
            raise Xt28WaypointsError(f"waypoint_timeout_s must be > 0 s, got {self.waypoint_timeout_s}")


class WaypointNode(Node):
    """ROS 2 node sequencing a route; raises :class:`RouteFileError` at construction for a bad route file.

    ``route``: the route of the ``route_file`` parameter, already loaded (a bring-up in one process reads
    the file once); None: the node reads the file.
    """

    def __init__(self, *, node_name: str = conventions.NODE_WAYPOINTS, namespace: str = conventions.NAMESPACE,
                 parameter_overrides: list[Parameter] | None = None, route: Route | None = None, **kwargs):
        super().__init__(node_name, namespace=namespace, parameter_overrides=parameter_overrides, **kwargs)
        use_sim_time_by_default(self)
        self.config: WaypointConfig = declare_config(self, WaypointConfig)
        if not self.config.route_file:
            raise RouteFileError("parameter route_file is empty: give the path of a route file (.yaml/.json/.csv)")
        route = route if route is not None else load_route(self.config.route_file)
        self.tracker = RouteTracker(route, self.config.waypoint_timeout_s)
        quiet = {"event_callbacks": conventions.publisher_events()}
        self._pub_target = self.create_publisher(PoseStamped, conventions.TOPIC_TARGET, conventions.TARGET_QOS, **quiet)
        self._pub_progress = self.create_publisher(
            DiagnosticArray, conventions.TOPIC_ROUTE_PROGRESS, conventions.PROGRESS_QOS, **quiet
        )
        self.create_subscription(Odometry, conventions.TOPIC_ODOM, self._on_odom, conventions.SENSOR_QOS,
                                 event_callbacks=conventions.subscription_events())
        self.create_timer(1.0 / self.config.progress_hz, lambda: self._publish_progress(None))
        self._stamp_ns = 0
        route = self.tracker.route
        self.get_logger().info(f"route '{route.name}': {len(route)} waypoints from {self.config.route_file}")
        self._publish_target(self.get_clock().now().nanoseconds)
        self._publish_progress(None)

    def _publish_target(self, stamp_ns: int) -> None:
        wp = self.tracker.current
        if wp is not None:
            self._pub_target.publish(convert.target_msg(stamp_ns, wp.pose))

    def _on_odom(self, msg: Odometry) -> None:
        if self.tracker.complete:
            return
        position, quaternion, _, _ = convert.odometry_arrays(msg)
        self._stamp_ns = convert.time_to_ns(msg.header.stamp)
        event = self.tracker.update(position[:2], convert.yaw_from_quaternion(quaternion), self._stamp_ns)
        if not self.tracker.complete:
            self._publish_target(self._stamp_ns)  # the target for this state (a new one after an event)
        if event is None:
            return
        n = len(self.tracker.route)
        self.get_logger().info(
            f"waypoint {event.index + 1}/{n} {event.kind} at t={event.stamp_ns * 1e-9:.2f} s "
            f"(distance {event.distance_m:.2f} m, heading error {math.degrees(event.heading_error_rad):.1f} deg)"
        )
        if self.tracker.complete:
            self.get_logger().info(f"route complete: {self.tracker.reached} reached, {self.tracker.missed} missed")
        self._publish_progress(event)

    def _publish_progress(self, event: Event | None) -> None:
        t = self.tracker
        values = {
            "index": str(t.index), "waypoints": str(len(t.route)), "reached": str(t.reached), "missed": str(t.missed),
            "complete": str(t.complete).lower(), "event": f"{event.kind} {event.index}" if event else "",
            "distance_m": f"{t.distance_m:.3f}", "heading_error_deg": f"{math.degrees(t.heading_error_rad):.2f}",
        }
        text = "route complete" if t.complete else f"to waypoint {t.index + 1}/{len(t.route)}"
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if t.missed else DiagnosticStatus.OK, name=f"{self.get_name()}: route",
            message=text, hardware_id="xt28_waypoints", values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = convert.ns_to_time(self._stamp_ns if event else self.get_clock().now().nanoseconds)
        self._pub_progress.publish(msg)


def progress_values(msg: DiagnosticArray) -> dict[str, str]:
    """The key/values of a route progress message."""
    return diagnostic_values(msg)


def main(args: list[str] | None = None) -> None:
    """``ros2 run xt28_waypoints waypoint_node --ros-args -p route_file:=route.yaml``."""
    run_node(WaypointNode, args=args, prog="waypoint_node", fatal=(Xt28WaypointsError,))


if __name__ == "__main__":
    main()
