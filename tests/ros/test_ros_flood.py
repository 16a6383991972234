"""A flood of junk on the command topic: the loop keeps driving, recovers by itself, status keeps 1 Hz.

An attacker process publishes malformed commands (3 values instead of 14, stamped 0) at 1 kHz for 3 s
while the three nodes drive in one executor, as in the one-process bring-up; the simulator counts them
(lockstep: stale, their stamp answers no state; realtime: the wrong length), warns once per kind, and
must go on taking the policy's commands: >= 95 % of them accepted, in both modes, and in realtime no
period long enough without one to trip the watchdog.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections import Counter

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from ros_helpers import Peer, count_warnings, spin_until

from xt28_msgs_py import conventions
from xt28_policy.policy_node import PolicyNode
from xt28_sim.sim_node import SimNode
from xt28_waypoints.route import routes_dir
from xt28_waypoints.waypoint_node import WaypointNode

FLOOD_S = 3.0
FLOODER = """
import sys, time
import rclpy
from sensor_msgs.msg import JointState
from xt28_msgs_py import conventions
rclpy.init()
node = rclpy.create_node("attacker", namespace=conventions.NAMESPACE)
pub = node.create_publisher(JointState, conventions.TOPIC_COMMAND, conventions.COMMAND_QOS)
time.sleep(1.0)  # discovery
junk = JointState(name=["a", "b", "c"], position=[1.0, 2.0, 3.0])
sent, t0 = 0, time.perf_counter()
while time.perf_counter() - t0 < float(sys.argv[1]):
    pub.publish(junk)
    sent += 1
    time.sleep(max(0.0, t0 + sent / 1000.0 - time.perf_counter()))  # 1 kHz
print(sent, flush=True)
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.wallclock
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_flood_of_junk_commands_does_not_stall_the_loop(ros_context, executor, fresh_core, mode):
    sim = SimNode(fresh_core, context=ros_context, parameter_overrides=[Parameter("mode", value=mode)])
    policy = PolicyNode(context=ros_context)
    waypoints = WaypointNode(context=ros_context, parameter_overrides=[
        Parameter("route_file", value=str(routes_dir() / "lesson1_straight.yaml"))])
    listener = Peer(ros_context, "status_listener")
    status_wall: list[float] = []
    listener.create_subscription(
        DiagnosticArray,
        conventions.TOPIC_SIM_STATUS,
        lambda _: status_wall.append(time.monotonic()),
        conventions.STATUS_QOS,
    )
    warnings = count_warnings(sim)
    for node in (sim, policy, waypoints, listener):
        executor.add_node(node)
    spin_until(executor, lambda: fresh_core.steps >= 24, timeout_s=30.0, what="driving")
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_context.get_domain_id()),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    attacker = subprocess.Popen([sys.executable, "-c", FLOODER, str(FLOOD_S)], stdout=subprocess.PIPE, text=True,
                                env=env)
    c = fresh_core.counters
    spin_until(executor, lambda: c.stale + c.rejected_length > 0, timeout_s=20.0, what="the flood to arrive")
    t0, steps0, accepted0, trips0, late0 = time.monotonic(), fresh_core.steps, c.accepted, c.watchdog_trips, c.late
    answers0, resent0 = policy.commands_sent, policy.commands_resent
    spin_until(executor, lambda: attacker.poll() is not None, timeout_s=30.0, what="the flood to end")
    flood_s = time.monotonic() - t0
    junk = int(attacker.stdout.read().split()[0])
    steps_flood, accepted = fresh_core.steps - steps0, c.accepted - accepted0
    answers, resent = policy.commands_sent - answers0, policy.commands_resent - resent0
    # recovery: it goes on driving once the flood is over
    steps1 = fresh_core.steps
    spin_until(executor, lambda: fresh_core.steps >= steps1 + 24, timeout_s=10.0, what="driving after the flood")
    if mode == "realtime":
        # never 0.25 s of sim time without a valid command, unless the machine itself fell behind the 12 Hz (the
        # sim counts commands that came after their period: seen with the suite's three processes and a training
        # on the 2 cores, 8 late and one trip), which the flood must not cause on its own
        assert c.watchdog_trips == trips0 or c.late > late0, c
    # a flood it was, and it arrived: >= 200 junk commands a second at the simulator (the command queue sheds
    # what the simulator does not take in time: 45 % arrived in CI, 28-100 % on the development machine)
    assert junk > 0.7 * 1000 * FLOOD_S and c.stale + c.rejected_length > 0.2 * junk, (junk, c)
    assert steps_flood > 2 * flood_s * 12 / 4  # it kept driving during the flood (>= a quarter of real time)
    # >= 95 % of the policy's answers got through, at the first try or (lockstep) when the state came again and
    # the policy sent the same command again: a repeat whose first copy was taken after all is stale and not
    # counted (CI, lockstep: 27 of 27 answers accepted, the 5 repeats of a command late in the queue rejected)
    assert accepted >= 0.95 * answers, (accepted, answers, resent)
    # ... and of the loop's own periods: each advance of the loop (lockstep) or period of the clock (realtime)
    # had a valid command, so a policy starved of states cannot pass by sending less
    assert accepted >= 0.95 * steps_flood, (accepted, steps_flood)
    gaps = [b - a for a, b in zip(status_wall, status_wall[1:], strict=False) if b > t0]
    assert gaps and max(gaps) < 1.6, max(gaps)  # sim/status at least about once a second throughout
    # warned about once per kind, not per junk command
    kinds = Counter(w.split(":")[0] for w in warnings if w.startswith("command "))  # "command <reason>: ..."
    assert kinds and set(kinds.values()) == {1}, warnings
    assert sim._logged_rejects <= {conventions.REJECT_STALE, conventions.REJECT_LENGTH}
