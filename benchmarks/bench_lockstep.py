"""Speed of the ROS stack in one process: lockstep rate, and the real-time mode's 12 Hz period jitter.

Runs the simulator, policy ("classical") and waypoint nodes in one executor on
lesson-1 terrain along ``lesson1_straight.yaml`` and prints:

* core only: control steps per wall second of SimCore.advance + observation + actor, no ROS;
* lockstep: control steps per wall second through the three nodes (startup excluded; up to ``--steps`` or
  the state that completes the route, where the loop stops by design), and the ratio to real time (12
  control steps per second); targets >= 240 steps/s, >= 20x;
* realtime: the wall-clock intervals between the simulator's 12 Hz state publications over
  ``--realtime-s`` seconds: jitter = |interval - 1/12 s|, p50 / p99 / max (target p99 < 5 ms);
  and the late commands (periods integrated under the command for the state before: the answer came
  after the period had begun);
* the machine's floor under that figure: the same jitter of a plain Python loop that only waits for
  12 Hz deadlines (``threading.Event.wait``, no ROS, no physics) for as long: what the operating
  system and the virtual machine's scheduling alone give a 12 Hz loop here; and the stack's added
  jitter, its p99 minus the floor's (target <= 2 ms);
* the load average before and after (the machine may be shared).

    python benchmarks/bench_lockstep.py [--steps 600] [--realtime-s 20] [--executor single|events|both]
                                        [--fifo]

``--fifo`` runs the realtime part under SCHED_FIFO priority 10 (needs CAP_SYS_NICE): on a
machine shared with other work it separates the stack's own jitter from the scheduler's.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from xt28_msgs_py import conventions  # noqa: E402
from xt28_policy.actor import load_actor  # noqa: E402
from xt28_policy.policy_node import PolicyNode  # noqa: E402
from xt28_sim import constants  # noqa: E402
from xt28_sim.sim_core import SimConfig, SimCore  # noqa: E402
from xt28_sim.sim_node import SimNode  # noqa: E402
from xt28_waypoints.route import load_route, routes_dir  # noqa: E402
from xt28_waypoints.waypoint_node import WaypointNode  # noqa: E402

ROUTE = routes_dir() / "lesson1_straight.yaml"
CONFIG = SimConfig(start_x=-14.0, target_x=3.0)


def _executor(kind: str, ctx: Context):
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=ctx)
    return SingleThreadedExecutor(context=ctx)


def bench_core(core: SimCore, steps: int) -> float:
    """Control steps per second of the core with observation and actor, no ROS."""
    core.reset()
    actor = load_actor("classical")
    env = core.env
    env.target = load_route(ROUTE).waypoints[0].pose
    t = time.perf_counter()
    for _ in range(steps):
        core.submit(actor(env._observe()))
        core.advance()
    return steps / (time.perf_counter() - t)


def _stack(ctx: Context, core: SimCore, mode: str, rtf: float = 1.0) -> list:
    """The three nodes with the node options of ``xt28-bringup``'s one process."""
    params = [Parameter("mode", value=mode), Parameter("real_time_factor", value=rtf)]
    sim = SimNode(core, context=ctx, **conventions.composed_node_options(params))
    policy = PolicyNode(context=ctx, **conventions.composed_node_options())
    waypoints = WaypointNode(
        context=ctx, **conventions.composed_node_options([Parameter("route_file", value=str(ROUTE))])
    )
    return [sim, policy, waypoints]


def bench_lockstep(core: SimCore, steps: int, executor_kind: str, domain: int) -> tuple[float, int]:
    """Control steps per second through the three nodes, and the number of steps timed."""
    core.reset()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        nodes = _stack(ctx, core, "lockstep")
        tracker = nodes[2].tracker
        ex = _executor(executor_kind, ctx)
        for n in nodes:
            ex.add_node(n)
        first = core.steps
        while core.steps < first + 10:  # discovery and the first commands: not timed
            ex.spin_once(timeout_sec=0.01)
        # timed up to the state that completes the route: there the loop stops by design (docs/ros.md), and
        # only the simulator's heartbeat would move it on
        s0, t0 = core.steps, time.perf_counter()
        while core.steps < s0 + steps and not tracker.complete:
            ex.spin_once(timeout_sec=0.01)
        timed = core.steps - s0
        rate = timed / (time.perf_counter() - t0)
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
        return rate, timed
    finally:
        rclpy.try_shutdown(context=ctx)


def bench_realtime(core: SimCore, seconds: float, executor_kind: str, domain: int) -> tuple[np.ndarray, int, int]:
    """Jitter [s] of the 12 Hz state publications in realtime mode; late periods and commands (SimCore counters)."""
    core.reset()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        nodes = _stack(ctx, core, "realtime")
        sim = nodes[0]
        ex = _executor(executor_kind, ctx)
        for n in nodes:
            ex.add_node(n)
        t_end = time.perf_counter() + seconds + 1.0
        while time.perf_counter() < t_end:
            ex.spin_once(timeout_sec=0.01)
        times = np.array(sim.publish_wall_times)
        times = times[times > times[0] + 1.0]  # skip the first second (discovery)
        late, accepted = core.counters.late, core.counters.accepted
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()
        return np.abs(np.diff(times) - constants.RATES.control_dt_s), late, accepted
    finally:
        rclpy.try_shutdown(context=ctx)


def bench_wait_loop(seconds: float) -> np.ndarray:
    """Jitter [s] of a plain loop waiting for 12 Hz deadlines (the scheduler's floor; no ROS, no work)."""
    import threading

    period, ev = constants.RATES.control_dt_s, threading.Event()
    t0 = time.perf_counter()
    times = []
    for k in range(1, int(seconds / period) + 1):
        ev.wait(max(0.0, t0 + k * period - time.perf_counter()))
        times.append(time.perf_counter())
    return np.abs(np.diff(times) - period)


def _jitter_line(jitter: np.ndarray) -> str:
    return (f"{jitter.size} control periods, jitter p50 {np.percentile(jitter, 50) * 1e3:.2f} ms, "
            f"p99 {np.percentile(jitter, 99) * 1e3:.2f} ms, max {jitter.max() * 1e3:.2f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600,
                    help="control steps of the core alone, and at most as many of the lockstep loop (which ends at "
                         "the state that completes the route)")
    ap.add_argument("--realtime-s", type=float, default=20.0, help="seconds of realtime mode to time (0: skip)")
    ap.add_argument("--executor", choices=("single", "events", "both"), default="both")
    ap.add_argument("--fifo", action="store_true", help="realtime part under SCHED_FIFO priority 10")
    args = ap.parse_args()
    load0 = os.getloadavg()
    print(f"load average before: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} on {os.cpu_count()} CPUs")
    core = SimCore(CONFIG)
    domain = 1 + os.getpid() % 200
    rate = bench_core(core, args.steps)
    print(f"core only (advance + observation + actor, no ROS): {rate:7.1f} control steps/s")
    kinds = ("single", "events") if args.executor == "both" else (args.executor,)
    for kind in kinds:
        rate, timed = bench_lockstep(core, args.steps, kind, domain)
        print(
            f"lockstep, 3 nodes, {kind:6s} executor: {rate:7.1f} control steps/s = "
            f"{rate / constants.RATES.control_hz:5.1f}x real time over {timed} steps (targets: >= 240 steps/s, >= 20x)"
        )
    if args.realtime_s > 0:
        if args.fifo:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            print("realtime part under SCHED_FIFO 10")
        p99 = {}
        for kind in kinds:
            late0, accepted0 = core.counters.late, core.counters.accepted
            jitter, late, accepted = bench_realtime(core, args.realtime_s, kind, domain)
            p99[kind] = np.percentile(jitter, 99)
            print(f"realtime, {kind:6s} executor: {_jitter_line(jitter)}; late commands: {late - late0} of "
                  f"{accepted - accepted0} periods ran under the command for the state before")
        floor = bench_wait_loop(args.realtime_s)
        print(f"machine floor, plain 12 Hz wait loop: {_jitter_line(floor)}")
        for kind, value in p99.items():
            print(f"added jitter, {kind:6s} executor: p99 {value * 1e3:.2f} ms - floor p99 "
                  f"{np.percentile(floor, 99) * 1e3:.2f} ms = {(value - np.percentile(floor, 99)) * 1e3:+.2f} ms "
                  f"(target <= +2 ms)")
    load1 = os.getloadavg()
    print(f"load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    core.close()


if __name__ == "__main__":
    main()
