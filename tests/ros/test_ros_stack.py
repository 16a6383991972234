"""The three nodes in one executor: equivalence with the Gymnasium env, a two-waypoint route, and the watchdog."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from ros_helpers import ROUTE_START_X, Peer, spin_until

from xt28_msgs_py import conventions
from xt28_policy.actor import load_actor
from xt28_policy.policy_node import PolicyNode
from xt28_sim import constants
from xt28_sim.env import Xt28Env
from xt28_sim.sim_core import PHYSICS_PERIOD_NS
from xt28_sim.sim_node import SimNode
from xt28_waypoints.route import load_route, routes_dir
from xt28_waypoints.waypoint_node import WaypointNode, progress_values

ROUTE = routes_dir() / "lesson1_straight.yaml"
REST_MPS = 0.05


def _stack(ctx, executor, core, **sim_params) -> tuple[SimNode, PolicyNode, WaypointNode]:
    sim = SimNode(core, context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in sim_params.items()])
    policy = PolicyNode(context=ctx)  # the classical actor, by name
    waypoints = WaypointNode(context=ctx, parameter_overrides=[Parameter("route_file", value=str(ROUTE))])
    for node in (sim, policy, waypoints):
        executor.add_node(node)
    return sim, policy, waypoints


def test_lockstep_stack_follows_the_gymnasium_environment(ros_context, executor, fresh_core):
    """Same seed and actor: after 100 control steps the poses agree within 1 mm."""
    cfg = fresh_core.config
    first = load_route(ROUTE).waypoints[0].pose
    assert (cfg.target.x, cfg.target.y, cfg.target.heading) == (first.x, first.y, first.heading)
    env = Xt28Env(lesson=cfg.lesson, start=cfg.start, target=first, terrain_seed=cfg.terrain_seed)
    try:
        actor = load_actor("classical")
        obs, _ = env.reset(seed=cfg.seed)
        gym_poses = []
        for _ in range(100):
            obs, *_ = env.step(actor(obs))
            gym_poses.append((*env.snapshot.ref_xyz, env.snapshot.yaw))
    finally:
        env.close()
    _stack(ros_context, executor, fresh_core)
    ros_poses: dict[int, tuple] = {}

    def record() -> bool:
        s = fresh_core.state
        ros_poses[fresh_core.steps] = (*s.position, s.yaw)
        return fresh_core.steps >= 100

    spin_until(executor, record, timeout_s=30.0, what="100 lockstep steps")
    assert fresh_core.steps == 100 and fresh_core.counters.accepted == 100
    gym_final, ros_final = np.array(gym_poses[-1]), np.array(ros_poses[100])
    assert gym_final[0] - ROUTE_START_X > 2.0  # it did drive
    np.testing.assert_allclose(ros_final[:3], gym_final[:3], rtol=0, atol=1e-3)
    assert ros_final[3] == pytest.approx(gym_final[3], abs=1e-3)


def test_stack_drives_a_two_waypoint_route_and_reports_each_arrival(ros_context, executor, fresh_core):
    _stack(ros_context, executor, fresh_core)
    listener = Peer(ros_context, "route_listener")
    progress = listener.listen(DiagnosticArray, conventions.TOPIC_ROUTE_PROGRESS, conventions.PROGRESS_QOS)
    executor.add_node(listener)
    spin_until(executor, lambda: progress and progress_values(progress[-1])["complete"] == "true", timeout_s=60.0,
               what="the route to complete")
    events = [progress_values(m)["event"] for m in progress if progress_values(m)["event"]]
    assert events == ["reached 0", "reached 1"]
    assert 250 < fresh_core.steps < 700
    assert fresh_core.state.position[0] == pytest.approx(17.0, abs=1.0)
    c = fresh_core.counters
    assert c.rejected == 0 and c.watchdog_trips == 0 and c.stale == 0


@pytest.mark.wallclock
def test_policy_stopped_mid_run_the_watchdog_brings_the_vehicle_to_rest(ros_context, executor, fresh_core):
    """Realtime at 4x: drive, stop the policy node; braked within 0.25 s of sim time, then at rest.

    "At rest" is below 5 cm/s: with the wheel brakes on, PyBullet's velocity motors let the
    vehicle creep at about 2.5 cm/s on this terrain (the brake model of xt28_sim.vehicle).
    """
    sim, policy, _ = _stack(ros_context, executor, fresh_core, mode="realtime", real_time_factor=4.0)
    # Stopped 3 s after the start (past the launch, 0 -> 0.5 m/s in two control steps) at 0.4-0.7 m/s, below the
    # classical controller's 0.76 m/s cruise, under a command that drives (the wheels' torque forward): the last
    # command, this one or the policy's answer to this state still on its way, then holds the vehicle at speed for
    # the watchdog's 0.25 s.  Not at any speed above 0.4 m/s: at 4x realtime on a loaded machine late commands
    # let the speed P controller overshoot to ~1.1 m/s, and its answer brakes (measured beside six busy loops: the
    # trip met at 0.68 m/s after 1.09; a CI run met it at 0.09 m/s)
    start_ns = fresh_core.state.stamp_ns

    def cruising() -> bool:
        s, (action, _) = fresh_core.state, fresh_core.held_command
        return (s.stamp_ns - start_ns > 3 * 10**9 and 0.4 < s.speed < 0.7 and not fresh_core.watchdog_active
                and float(action[constants.ACTION_WHEELS].min()) > 0.0)

    spin_until(executor, cruising, timeout_s=30.0, what="driving at 0.4-0.7 m/s 3 s after the start")
    trips_before = fresh_core.counters.watchdog_trips  # (one at start-up: the sim ran before the first command)
    executor.remove_node(policy)
    policy.destroy_node()
    history = []

    def record() -> bool:
        s = fresh_core.state
        if not history or history[-1].stamp_ns != s.stamp_ns:
            history.append(s)
        return s.watchdog and s.stamp_ns - history[0].stamp_ns > 3 * 10**9  # (the sprung chassis rocks ~1 s)

    spin_until(executor, record, timeout_s=20.0, what="the watchdog and three seconds of braking")
    last_cmd, trip_start = fresh_core.last_command_ns, fresh_core.watchdog_tripped_ns
    # braked at the first 60 Hz physics step 0.25 s after the last valid command
    assert 0 <= trip_start - (last_cmd + 250_000_000) + PHYSICS_PERIOD_NS // 2 <= PHYSICS_PERIOD_NS
    at_trip = next(s for s in reversed(history) if s.stamp_ns <= trip_start)
    rest = next((s for s in history if s.stamp_ns > trip_start and s.speed < REST_MPS), None)
    assert rest is not None, [round(s.speed, 3) for s in history if s.stamp_ns > trip_start]
    braking_s = (rest.stamp_ns - trip_start) * 1e-9
    braking_m = float(np.linalg.norm(rest.position[:2] - at_trip.position[:2]))
    v = at_trip.speed
    # the trip comes 0.25 s after the last command, which drove: 0.57-0.90 m/s at the trip in 20 runs.  The
    # vehicle stops within 0.04-0.19 m; "at rest" (the reference point below 5 cm/s) came 0.22-0.90 s after the
    # trip in those runs and 1.23 s in 2 of 35 more: the sprung chassis rocks at the stop (below)
    assert v > 0.3 and braking_s < 1.5, (v, braking_s)
    assert braking_m < v * v / (2 * 1.0) + 0.05  # decelerating at 1 m/s^2 or more
    # and it stays where it stopped: the sprung chassis rocks back once the brake torque, which reacts on the
    # trailing arms and swings them ~3 deg on their springs, eases at the stop (measured: the reference frame
    # moves ~6 cm and returns, at up to 0.4 m/s), but the vehicle does not creep away
    drift = [float(np.linalg.norm(s.position[:2] - rest.position[:2])) for s in history if s.stamp_ns >= rest.stamp_ns]
    assert max(drift) < 0.1 and drift[-1] < 0.05, np.round(drift, 3)
    assert fresh_core.counters.watchdog_trips == trips_before + 1 and sim.core.state.braked


@pytest.mark.parametrize("introspection", [False, True])
def test_composed_nodes_leave_out_the_introspection_services_unless_asked(ros_context, introspection):
    node = WaypointNode(context=ros_context, **conventions.composed_node_options(
        [Parameter("route_file", value=str(ROUTE))], introspection=introspection))
    try:
        services = {s.srv_name.rsplit("/", 1)[-1] for s in node.services}
        assert ("get_parameters" in services) is introspection
        assert ("get_type_description" in services) is introspection
        assert node.get_parameter("route_file").value == str(ROUTE)  # the overrides are kept either way
    finally:
        node.destroy_node()
