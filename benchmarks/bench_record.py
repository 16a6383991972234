"""Speed and size of MCAP recording at the stack's full rates.

One minute of a real lesson-1 drive (SimCore + the classical actor, no ROS) is
turned into the messages the stack publishes, at its rates (``docs/ros.md``):
``/clock`` at 60 Hz (realtime mode: every physics step), joint states, IMU,
odometry, wheel contact, the 30 x 20 float32 elevation grid and the command at
12 Hz, ``sim/status`` and ``route/progress`` at 1 Hz, the target once.  Then:

* core: serialise + write every message of the minute as fast as possible
  (:class:`~xt28_msgs_py.mcap_record.Recorder`, zstd, default chunks), and write
  the pre-serialised bytes (what the node does): messages/s and MB/s of
  serialised payload; the file size of one minute, and its compression ratio;
* node: ``recorder_node`` as its own process, fed by a publisher in this
  process at the real rates (x ``--rate-factor``) for ``--seconds`` of wall
  time after a 3 s warm-up (discovery), then stopped with SIGINT: messages
  published and recorded per topic (drops), and the recorder's CPU use.

    python benchmarks/bench_record.py [--seconds 10] [--rate-factor 1] [--clock-depth 1] [--out out/bench_record]

A publisher that falls behind (a stalled process on a busy machine) publishes what is due in a
burst; /clock's publisher keeps only the last sample (CLOCK_QOS depth 1), so such a burst loses
/clock samples before they reach any subscriber: ``--clock-depth 10`` shows the difference.
"""

from __future__ import annotations

import argparse
import gc
import io
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from xt28_msgs_py import (
    conventions,  # noqa: E402
    convert,  # noqa: E402
)
from xt28_msgs_py.mcap_record import Recorder  # noqa: E402
from xt28_msgs_py.run_log import iter_messages  # noqa: E402
from xt28_policy.actor import load_actor  # noqa: E402
from xt28_sim import constants  # noqa: E402
from xt28_sim.sim_core import SimConfig, SimCore  # noqa: E402

CONFIG = SimConfig(start_x=-14.0, target_x=3.0)
NS = conventions.NAMESPACE


def _status(stamp_ns: int, name: str, values: dict[str, str]) -> DiagnosticArray:
    msg = DiagnosticArray(status=[DiagnosticStatus(name=name, values=[KeyValue(key=k, value=v)
                                                                       for k, v in values.items()])])
    msg.header.stamp = convert.ns_to_time(stamp_ns)
    return msg


def one_minute(seconds: float = 60.0) -> list[tuple[int, str, object, object]]:
    """(sim time [ns], topic, message, QoS) of ``seconds`` of a lesson-1 drive at the stack's rates, in order."""
    core = SimCore(CONFIG)
    actor = load_actor("classical")
    out: list[tuple[int, str, object, object]] = []
    try:
        state = core.state
        out.append(
            (
                state.stamp_ns,
                f"{NS}/{conventions.TOPIC_TARGET}",
                convert.target_msg(state.stamp_ns, CONFIG.target),
                conventions.TARGET_QOS,
            )
        )
        for step in range(int(seconds * constants.RATES.control_hz)):
            action = actor(core.env._observe())
            core.submit(action)
            t = state.stamp_ns
            for k in range(1, constants.RATES.substeps):  # realtime mode: /clock at every physics step in between
                out.append(
                    (
                        t - conventions.CONTROL_PERIOD_NS + k * conventions.PHYSICS_PERIOD_NS,
                        conventions.TOPIC_CLOCK,
                        convert.clock_msg(t - conventions.CONTROL_PERIOD_NS + k * conventions.PHYSICS_PERIOD_NS),
                        conventions.CLOCK_QOS,
                    )
                )
            s = state
            out += [
                (
                    t,
                    f"{NS}/{conventions.TOPIC_JOINT_STATES}",
                    convert.joint_state_msg(t, s.q, s.qd, s.tau),
                    conventions.SENSOR_QOS,
                ),
                (
                    t,
                    f"{NS}/{conventions.TOPIC_IMU}",
                    convert.imu_msg(t, s.quaternion, s.angular_velocity, s.linear_acceleration),
                    conventions.SENSOR_QOS,
                ),
                (
                    t,
                    f"{NS}/{conventions.TOPIC_ODOM}",
                    convert.odometry_msg(t, s.position, s.quaternion, s.linear_velocity, s.angular_velocity),
                    conventions.SENSOR_QOS,
                ),
                (
                    t,
                    f"{NS}/{conventions.TOPIC_WHEEL_CONTACT}",
                    convert.wheel_contact_msg(t, s.slip, s.slip_angle, s.wheel_load),
                    conventions.SENSOR_QOS,
                ),
                (
                    t,
                    f"{NS}/{conventions.TOPIC_ELEVATION}",
                    convert.elevation_msg(t, s.heightmap_m),
                    conventions.SENSOR_QOS,
                ),
                (t, conventions.TOPIC_CLOCK, convert.clock_msg(t), conventions.CLOCK_QOS),
                (
                    t,
                    f"{NS}/{conventions.TOPIC_COMMAND}",
                    convert.command_msg(t, np.clip(action, -1, 1)),
                    conventions.COMMAND_QOS,
                ),
            ]
            if step % int(constants.RATES.control_hz) == 0:
                out.append(
                    (
                        t,
                        f"{NS}/{conventions.TOPIC_SIM_STATUS}",
                        _status(t, "sim", {"steps": str(step), "speed_mps": f"{s.speed:.3f}"}),
                        conventions.STATUS_QOS,
                    )
                )
                out.append((t, f"{NS}/{conventions.TOPIC_ROUTE_PROGRESS}",
                            _status(t, "route", {"index": "0", "waypoints": "1", "reached": "0", "missed": "0",
                                                 "complete": "false", "event": ""}), conventions.PROGRESS_QOS))
            state, _ = core.advance()
    finally:
        core.close()
    return out


def bench_core(msgs, out_dir: Path) -> Path:
    payload = sum(len(serialize_message(m)) for _, _, m, _ in msgs)
    path = out_dir / "one_minute.mcap"
    t0 = time.perf_counter()
    with Recorder(path) as rec:
        for t, topic, msg, qos in msgs:
            rec.write(topic, msg, qos=qos, log_time_ns=t)
    dt = time.perf_counter() - t0
    size = path.stat().st_size
    print(
        f"one minute at full rates: {len(msgs)} messages, {payload / 1e6:.2f} MB serialised, "
        f"file {size / 1e6:.3f} MB (zstd ratio {payload / size:.1f}x), "
        f"{rec.message_counts[conventions.TOPIC_CLOCK]} /clock"
    )
    print(f"core, serialise + write: {len(msgs) / dt:9.0f} messages/s, {payload / dt / 1e6:6.1f} MB/s "
          f"({dt / 60 * 100:.2f} % of one core for real time)")
    raw = [(t, topic, serialize_message(m), type(m), qos) for t, topic, m, qos in msgs]
    t0 = time.perf_counter()
    with Recorder(io.BytesIO()) as rec:
        for t, topic, data, cls, qos in raw:
            rec.write(topic, data, type_name=f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}", qos=qos,
                      log_time_ns=t)
    dt = time.perf_counter() - t0
    print(f"core, write serialised: {len(msgs) / dt:9.0f} messages/s, {payload / dt / 1e6:6.1f} MB/s")
    return path


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _stamp_ns(msg) -> int:
    stamp = msg.clock if hasattr(msg, "clock") else msg.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def bench_node(msgs, seconds: float, factor: float, out_dir: Path, warmup_s: float = 3.0) -> None:
    """Publish ``warmup_s`` + ``seconds`` of ``msgs`` (wall time, x ``factor``); count those after the warm-up.

    The warm-up lets discovery finish both ways (a publisher sees its subscriber matched before the
    subscriber has matched the publisher: messages of that moment never arrive, which is no drop).
    """
    gc.collect()
    gc.freeze()  # the minute's ~8 000 message objects: keep the collector from pausing the publisher on them
    domain = 232  # the top of Fast DDS's range: apart from the tests' domains (1-231)
    path = out_dir / "node.mcap"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen([sys.executable, "-m", "xt28_msgs_py.recorder_node", "--ros-args", "-p",
                             f"output:={path}"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node("bench_publisher", namespace=NS, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pubs = {topic: node.create_publisher(type(m), topic, qos) for _, topic, m, qos in msgs}
    t0 = time.perf_counter()
    while not all(p.get_subscription_count() for p in pubs.values()) and time.perf_counter() - t0 < 30:
        ex.spin_once(timeout_sec=0.01)
    published = Counter()
    start_ns = msgs[0][0] + int(warmup_s * factor * 1e9)
    late: list[float] = []

    def paced(batch, measure: bool) -> None:
        wall0, sim0 = time.perf_counter(), batch[0][0]
        for t, topic, msg, _ in batch:
            due = wall0 + (t - sim0) * 1e-9 / factor
            if (wait := due - time.perf_counter()) > 0:
                time.sleep(wait)  # (not spin_once: it was seen to block for ~3 s at times here)
            pubs[topic].publish(msg)
            if measure:
                published[topic] += 1
                late.append(time.perf_counter() - due)

    end_ns = start_ns + int(seconds * factor * 1e9)
    paced([m for m in msgs if m[0] < start_ns], measure=False)  # a stall here (start-up) is not measured
    cpu0, wall1 = _cpu_s(proc.pid), time.perf_counter()
    paced([m for m in msgs if start_ns <= m[0] < end_ns], measure=True)
    wall = time.perf_counter() - wall1
    cpu = _cpu_s(proc.pid) - cpu0
    ex.spin_once(timeout_sec=0.5)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    recorded = Counter(m.topic for m in iter_messages(path) if _stamp_ns(m.msg) >= start_ns and m.topic in published)
    total_p, total_r = sum(published.values()), sum(recorded.values())
    print(f"node, {factor:g}x full rates for {wall:.1f} s (after {warmup_s:g} s warm-up): {total_p} published, "
          f"{total_r} recorded ({total_p - total_r} dropped), {total_p / wall:.0f} messages/s; "
          f"recorder CPU {cpu / wall * 100:.1f} % of one core")
    print(f"  publisher lateness (this process, a shared machine): p99 {np.percentile(late, 99) * 1e3:.1f} ms, "
          f"max {max(late) * 1e3:.0f} ms; load average {os.getloadavg()[0]:.1f}")
    for topic in sorted(published):
        if published[topic] != recorded[topic]:
            print(f"  {topic}: published {published[topic]}, recorded {recorded[topic]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall seconds of the node benchmark")
    parser.add_argument("--rate-factor", type=float, default=1.0, help="publish at this multiple of the real rates")
    parser.add_argument("--out", type=Path, default=Path("out/bench_record"), help="folder of the files written")
    parser.add_argument("--clock-depth", type=int, default=conventions.CLOCK_QOS.depth,
                        help="history depth of the /clock publisher (the stack's CLOCK_QOS: %(default)s)")
    args = parser.parse_args()
    warmup_s = 3.0
    seconds = min(args.seconds, 60.0 / args.rate_factor - warmup_s)
    if seconds <= 0:
        parser.error(f"--rate-factor {args.rate_factor} leaves no time after the {warmup_s} s warm-up in one minute")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    msgs = one_minute()
    if args.clock_depth != conventions.CLOCK_QOS.depth:
        clock_qos = QoSProfile(depth=args.clock_depth, reliability=conventions.CLOCK_QOS.reliability,
                               durability=conventions.CLOCK_QOS.durability)
        msgs = [(t, topic, m, clock_qos if topic == conventions.TOPIC_CLOCK else q) for t, topic, m, q in msgs]
    print(f"generated one minute of a lesson-1 drive in {time.perf_counter() - t0:.1f} s; load {os.getloadavg()}")
    path = bench_core(msgs, args.out)
    bench_node(msgs, seconds, args.rate_factor, args.out, warmup_s)
    print(f"files in {args.out} (report: xt28-report {path})")


if __name__ == "__main__":
    main()
