"""The simulator node: :class:`~xt28_sim.sim_core.SimCore` behind ROS topics (thin: mapping only).

Publishes ``/clock`` and the sensor streams (joint states, IMU, odometry,
wheel contact, elevation grid; see ``docs/ros.md``), takes commands on
``cmd`` and offers the ``sim/reset`` service (std_srvs/Trigger).  Parameters:
the fields of :class:`~xt28_sim.sim_core.SimConfig`.

Modes:

* ``lockstep``: each command that answers the latest state (its stamp equals
  the state's) advances exactly one control period, then the new state and
  ``/clock`` are published.  An invalid command (NaN/inf, wrong length or
  names) still advances the period but is not applied: the last valid command
  is held and the watchdog keeps counting.  A command with another stamp is
  stale: counted and ignored.  With no command for ``heartbeat_s`` of wall
  time the latest state is published again (late joiners).  With no answer
  for ``policy_lost_s`` of wall time after the first one, the policy is taken
  for gone (a crashed process): the simulation runs on without commands, one
  control period per heartbeat, until its watchdog has braked the vehicle
  (:attr:`SimConfig.periods_to_brake`), every state published; then it waits
  again, and an answer resumes the loop.
* ``realtime``: a steady wall-clock timer at 60 Hz x ``real_time_factor``
  publishes ``/clock`` at every physics step; at the first physics step of
  each control period the core integrates that period's five 60 Hz steps
  under the latest valid command (zero-order hold at 12 Hz, as in training),
  and the resulting state is published when the clock reaches its stamp.  A
  period integrated under a command that answers an older state (the answer to
  the period's own state came after the period had begun) is counted as
  ``late`` in ``sim/status``.

The simulator is the clock source: it runs on wall time (``use_sim_time`` must stay false).
"""

from __future__ import annotations

import math
import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Image, Imu, JointState
from std_srvs.srv import Trigger

from xt28_msgs_py import conventions, convert
from xt28_msgs_py.errors import CommandError
from xt28_msgs_py.layout import SIM_STATUS_COUNTERS
from xt28_msgs_py.params import declare_config
from xt28_msgs_py.spin import run_node
from xt28_sim import constants
from xt28_sim.errors import Xt28SimError
from xt28_sim.sim_core import SimConfig, SimCore, SimState

STATUS_EVERY_STEPS = int(constants.RATES.control_hz)  # 1 Hz of sim time
MAX_CATCH_UP_STEPS = constants.RATES.substeps  # realtime: physics steps run at most per timer callback


#: the log line of a simulator that ran on without commands until its watchdog had braked the vehicle
RAN_ON_LOG = "ran on without commands"
#: the log line of a watchdog that braked the vehicle
WATCHDOG_LOG = "watchdog: no valid command"
#: watchdog trips are logged at most this often [s wall] (each is counted in sim/status): a loop that keeps
#: losing its commands (a flood, an overloaded machine) does not flood the log in turn
WATCHDOG_LOG_EVERY_S = 5.0


class SimNodeError(Xt28SimError):
    """The simulator node is misconfigured."""


class SimNode(Node):
    """ROS 2 node around a :class:`SimCore`; see the module docstring.

    Args:
        core: an existing core (tests, benchmarks); its environment and start are used, while the node's
            parameters still choose mode, pacing and heartbeat.  Default: one built from the parameters.
        **kwargs: passed to ``rclpy.node.Node`` (``context``, ``parameter_overrides``, ...).
    """

    def __init__(self, core: SimCore | None = None, *, node_name: str = conventions.NODE_SIM,
                 namespace: str = conventions.NAMESPACE, **kwargs):
        super().__init__(node_name, namespace=namespace, **kwargs)
        self.config: SimConfig = declare_config(self, SimConfig, core.config if core is not None else None)
        if self.get_parameter("use_sim_time").value:
            raise SimNodeError("the simulator publishes /clock: run it with use_sim_time:=false")
        self.core = core if core is not None else SimCore(self.config)
        self.lockstep = self.config.mode == "lockstep"
        quiet = {"event_callbacks": conventions.publisher_events()}
        self._pub_clock = self.create_publisher(ClockMsg, conventions.TOPIC_CLOCK, conventions.CLOCK_QOS, **quiet)
        self._pub_joints = self.create_publisher(
            JointState, conventions.TOPIC_JOINT_STATES, conventions.SENSOR_QOS, **quiet
        )
        self._pub_imu = self.create_publisher(Imu, conventions.TOPIC_IMU, conventions.SENSOR_QOS, **quiet)
        self._pub_odom = self.create_publisher(Odometry, conventions.TOPIC_ODOM, conventions.SENSOR_QOS, **quiet)
        self._pub_wheels = self.create_publisher(
            JointState, conventions.TOPIC_WHEEL_CONTACT, conventions.SENSOR_QOS, **quiet
        )
        self._pub_elevation = self.create_publisher(Image, conventions.TOPIC_ELEVATION, conventions.SENSOR_QOS, **quiet)
        self._pub_status = self.create_publisher(
            DiagnosticArray, conventions.TOPIC_SIM_STATUS, conventions.STATUS_QOS, **quiet
        )
        self.create_subscription(JointState, conventions.TOPIC_COMMAND, self._on_command, conventions.COMMAND_QOS,
                                 event_callbacks=conventions.subscription_events())
        self.create_service(Trigger, conventions.SERVICE_RESET, self._on_reset)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._logged_rejects: set[str] = set()
        self._time_up_logged = False
        self._last_publish_wall = 0.0
        self._last_status_wall = 0.0
        self._last_answer_wall: float | None = None  # (lockstep: the latest command that advanced the loop)
        self._ran_on = 0  # control periods run on without a command since the policy was taken for gone
        self._watchdog_logged_wall = -math.inf  # (watchdog trips: reported at most every WATCHDOG_LOG_EVERY_S)
        self._trips_unlogged = 0
        #: wall times [s, perf_counter] of the latest state publications (realtime jitter measurements)
        self.publish_wall_times: deque[float] = deque(maxlen=10_000)
        if self.lockstep:
            self.create_timer(self.config.heartbeat_s, self._on_heartbeat, clock=self._steady)
        else:
            self._phase = 0  # physics steps since the last published state (0-4)
            self._ticks = 0
            self._wall0 = time.perf_counter()
            period = constants.RATES.physics_dt_s / self.config.real_time_factor
            self.create_timer(period, self._on_realtime_tick, clock=self._steady)
        # sim/status once a second of wall time as well, also while the simulation waits (a stalled or
        # flooded lockstep loop, the time limit): 1 Hz of sim time alone stops when sim time does
        self.create_timer(1.0, self._on_status_timer, clock=self._steady)
        self._publish_state(self.core.state)
        self.get_logger().info(
            f"xt28 simulator: {self.config.mode}, lesson {self.core.env.lesson.number}, "
            f"terrain '{self.core.env.base_terrain.name}', mu={self.core.env.params.friction}, "
            f"load {self.core.env.params.load_kg:.0f} kg"
        )

    # ------------------------------------------------------------------ time
    @property
    def clock_ns(self) -> int:
        """The sim time last published on /clock [ns]."""
        if self.lockstep:
            return self.core.time_ns
        base = self.core.time_ns - (conventions.CONTROL_PERIOD_NS if self._phase > 0 else 0)
        return base + self._phase * conventions.PHYSICS_PERIOD_NS

    # ------------------------------------------------------------------ commands
    def _on_command(self, msg: JointState) -> None:
        core = self.core
        stamp = convert.time_to_ns(msg.header.stamp)
        if self.lockstep and stamp != core.time_ns:
            core.count_rejected(conventions.REJECT_STALE)
            self._log_reject(
                conventions.REJECT_STALE, f"stamp {stamp} ns does not answer the state at {core.time_ns} ns"
            )
            return
        try:
            action, brake = convert.command_arrays(msg)
        except CommandError as e:
            core.count_rejected(e.reason)
            self._log_reject(e.reason, str(e))
        else:
            outcome = core.submit(action, brake=brake, received_ns=None if self.lockstep else self.clock_ns,
                                  stamp_ns=stamp)
            if outcome == conventions.CLAMPED:
                self._log_reject(conventions.CLAMPED, "command values outside [-1, 1] were clamped")
        if self.lockstep and not self._stopped_at_limit():
            self._last_answer_wall, self._ran_on = time.perf_counter(), 0
            self._step_and_publish()

    def _stopped_at_limit(self) -> bool:
        """True once ``max_sim_s`` is reached: then nothing advances any more (logged once, in sim/status)."""
        if not self.core.time_up:
            return False
        if not self._time_up_logged:
            self._time_up_logged = True
            self.get_logger().info(f"sim time limit reached: {self.core.steps} control steps "
                                   f"({self.config.max_sim_s:g} s simulated); the simulation stops here")
            self._publish_status()
        return True

    def _log_reject(self, reason: str, text: str) -> None:
        if reason not in self._logged_rejects:  # once per kind; the counters say how often
            self._logged_rejects.add(reason)
            self.get_logger().warning(f"command {reason}: {text} (counted in sim/status; logged once)")

    # ------------------------------------------------------------------ stepping
    def _step_and_publish(self) -> None:
        self._advance()
        self._publish_state(self.core.state)

    def _advance(self) -> None:
        _, event = self.core.advance()
        if event == "watchdog_tripped":
            self._trips_unlogged += 1
            now = time.perf_counter()
            if now - self._watchdog_logged_wall >= WATCHDOG_LOG_EVERY_S:  # (trips and releases: counted in status)
                again = f" ({self._trips_unlogged} trips since the last report)" if self._trips_unlogged > 1 else ""
                self.get_logger().warning(
                    f"{WATCHDOG_LOG} for {self.config.watchdog_timeout_s:.2f} s of sim time: "
                    f"wheels braked, articulation and suspensions held{again}"
                )
                self._watchdog_logged_wall, self._trips_unlogged = now, 0
            self._publish_status()
        elif event == "watchdog_released" and self._trips_unlogged == 0:  # (the release of a trip reported)
            self.get_logger().info("watchdog released: valid commands again")
        if self.core.steps % STATUS_EVERY_STEPS == 0:
            self._publish_status()

    def _on_status_timer(self) -> None:
        if time.perf_counter() - self._last_status_wall >= 0.9:
            self._publish_status()

    def run_on_without_command(self) -> None:
        """One control period without a command (the policy gone): the last valid command is held until the
        watchdog brakes the vehicle.  After ``config.periods_to_brake`` of them, says so in the log
        (:data:`RAN_ON_LOG`) and in sim/status."""
        if self._ran_on == 0:
            self.get_logger().warning("no command answers the state: the simulation runs on without commands "
                                      "until its watchdog has braked the vehicle")
        self._ran_on += 1
        self._step_and_publish()
        if self._ran_on == self.config.periods_to_brake:
            self.get_logger().warning(f"{RAN_ON_LOG} for {self._ran_on} control periods: the vehicle is braked, "
                                      "waiting for commands")
            self._publish_status()

    def _on_heartbeat(self) -> None:
        now = time.perf_counter()
        lost = self.config.policy_lost_s
        if (lost > 0 and self._last_answer_wall is not None and now - self._last_answer_wall >= lost
                and self._ran_on < self.config.periods_to_brake and not self._stopped_at_limit()):
            self.run_on_without_command()
        elif now - self._last_publish_wall >= self.config.heartbeat_s:
            self._publish_state(self.core.state)

    def _on_realtime_tick(self) -> None:
        if self._phase == 0 and self._stopped_at_limit():
            return
        # physics steps due by now (a callback within half a step of its slot counts for it)
        due = round((time.perf_counter() - self._wall0) * self.config.real_time_factor * constants.RATES.physics_hz)
        for _ in range(min(due - self._ticks, MAX_CATCH_UP_STEPS)):
            self._ticks += 1
            self._phase += 1
            if self._phase == 1:
                self._advance()  # integrate this control period under the latest valid command
            if self._phase == constants.RATES.substeps:
                self._phase = 0
                self._publish_state(self.core.state)
            else:
                self._pub_clock.publish(convert.clock_msg(self.clock_ns))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        state = self.core.reset()
        if self.lockstep:
            self._publish_state(state)
        cfg = self.core.config
        response.success = True
        response.message = (f"reset to start ({cfg.start_x:.2f}, {cfg.start_y:.2f}, {cfg.start_heading:.3f} rad), "
                            f"seed {cfg.seed}, sim time {state.stamp_ns * 1e-9:.3f} s")
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ publishing
    def _publish_state(self, s: SimState) -> None:
        """Sensor streams first, then /clock, all stamped ``s.stamp_ns``."""
        t = s.stamp_ns
        self._pub_joints.publish(convert.joint_state_msg(t, s.q, s.qd, s.tau))
        self._pub_imu.publish(convert.imu_msg(t, s.quaternion, s.angular_velocity, s.linear_acceleration))
        self._pub_odom.publish(convert.odometry_msg(t, s.position, s.quaternion, s.linear_velocity, s.angular_velocity))
        self._pub_wheels.publish(convert.wheel_contact_msg(t, s.slip, s.slip_angle, s.wheel_load))
        self._pub_elevation.publish(convert.elevation_msg(t, s.heightmap_m))
        self._pub_clock.publish(convert.clock_msg(t))
        self._last_publish_wall = time.perf_counter()
        self.publish_wall_times.append(self._last_publish_wall)

    def _publish_status(self) -> None:
        s, c = self.core.state, self.core.counters
        values = {
            "mode": self.config.mode, "sim_time_s": f"{s.stamp_ns * 1e-9:.3f}", "steps": str(self.core.steps),
            **{name: str(getattr(c, name)) for name in SIM_STATUS_COUNTERS},
            "watchdog": str(s.watchdog),
            "braked": str(s.braked), "speed_mps": f"{s.speed:.3f}", "roll_rad": f"{s.roll:.4f}",
            "time_up": str(self.core.time_up),
        }
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if s.watchdog else DiagnosticStatus.OK, name=f"{self.get_name()}: simulator",
            message="watchdog: vehicle held" if s.watchdog else "running", hardware_id="xt28_sim",
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = convert.ns_to_time(s.stamp_ns)
        self._pub_status.publish(msg)
        self._last_status_wall = time.perf_counter()


def main(args: list[str] | None = None) -> None:
    """``ros2 run xt28_sim sim_node [--ros-args -p mode:=realtime -p terrain:=forest_route ...]``."""
    run_node(SimNode, args=args, prog="sim_node", fatal=(Xt28SimError,), on_exit=lambda node: node.core.close())


if __name__ == "__main__":
    main()
