"""The recorder node: rclpy publishers -> RecorderNode in one executor, and the node as a process under signals."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from record_helpers import NS, TOPIC_EXTRA, make_array_msg, spin_until, stack_messages
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from xt28_msgs_py import conventions, convert
from xt28_msgs_py.mcap_record import Recorder
from xt28_msgs_py.recorder_node import RecorderConfig, RecorderConfigError, RecorderNode
from xt28_msgs_py.run_log import iter_messages

ROUNDS = 12


def _peer(ctx) -> tuple[Node, dict]:
    peer = Node("peer", namespace=NS, context=ctx, start_parameter_services=False)
    pubs = {topic: peer.create_publisher(type(msg), topic, qos) for topic, msg, qos in stack_messages(0)}
    return peer, pubs


def test_every_published_message_is_recorded_and_read_back(ros_context, executor, tmp_path: Path):
    path = tmp_path / "node.mcap"
    node = RecorderNode(Recorder(path, chunk_size=4096), context=ros_context,
                        parameter_overrides=[Parameter("discovery_period_s", Parameter.Type.DOUBLE, 0.05)])
    peer, pubs = _peer(ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    spin_until(executor, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 15.0,
               "the recorder to subscribe to every topic (the extra one by discovery)")
    for i in range(ROUNDS):
        for topic, msg, _ in stack_messages(i):
            pubs[topic].publish(msg)
        spin_until(executor, lambda i=i: node.received == (i + 1) * len(pubs), 10.0, f"round {i} to be recorded")
    spin_until(executor, lambda: node.matched == set(pubs), 5.0, "every topic's publisher matched (and logged)")
    node.close()
    expected = Counter(dict.fromkeys(pubs, ROUNDS))

    assert Counter(m.channel.topic for m in read_ros2_messages(str(path))) == expected
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        got = Counter(conn.topic for conn, _, _ in reader.messages())
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
    assert got == expected
    assert types[TOPIC_EXTRA] == "std_msgs/msg/Float64MultiArray"
    # the channels carry what the publishers offered (rmw-resolved: liveliness automatic)
    assert qos[f"{NS}/{conventions.TOPIC_TARGET}"][0].durability.name == "TRANSIENT_LOCAL"
    assert qos[f"{NS}/{conventions.TOPIC_ELEVATION}"][0].reliability.name == "BEST_EFFORT"
    assert qos[conventions.TOPIC_CLOCK][0].reliability.name == "RELIABLE"
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == ROUNDS * len(pubs)
    assert all(m.publish_time_ns > 0 for m in read_ros2_messages(str(path)))  # the DDS source timestamps


def test_recorder_config_is_validated():
    with pytest.raises(RecorderConfigError, match="chunk_size_bytes must be >= 1024, got 10"):
        RecorderConfig(chunk_size_bytes=10)
    assert RecorderConfig(directory="rec").output_path().parent == Path("rec")
    assert RecorderConfig(output="a.mcap").output_path() == Path("a.mcap")


def _file_count(path: Path) -> int:
    try:
        return sum(1 for _ in iter_messages(path))
    except Exception:  # not even a header yet
        return 0


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_recorder_process_finishes_its_file_on_a_signal(ros_context, executor, tmp_path: Path, signum: int):
    path = tmp_path / "proc.mcap"
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()))
    proc = subprocess.Popen([sys.executable, "-m", "xt28_msgs_py.recorder_node", "--ros-args",
                             "-p", f"output:={path}", "-p", "chunk_size_bytes:=1024"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        peer = Node("peer", namespace=NS, context=ros_context, start_parameter_services=False)
        executor.add_node(peer)
        cmd = peer.create_publisher(JointState, conventions.TOPIC_COMMAND, conventions.COMMAND_QOS)
        extra = peer.create_publisher(type(make_array_msg(0)), TOPIC_EXTRA, conventions.SENSOR_QOS)
        spin_until(executor, lambda: cmd.get_subscription_count() > 0, 30.0, "the recorder process to subscribe")
        n = 20
        cmd.publish(convert.command_msg(0, [0.0] * 14))
        assert cmd.wait_for_all_acked(Duration(seconds=10))  # matched both ways (a burst during matching may drop)
        for i in range(1, n):
            cmd.publish(convert.command_msg(i * conventions.CONTROL_PERIOD_NS, [0.0] * 14))
            executor.spin_once(timeout_sec=0.005)
        spin_until(executor, lambda: _file_count(path) >= n - 3, 15.0, "finished chunks in the file")
        durable = _file_count(path)
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    with open(path, "rb") as f:  # the normal (seeking) reader needs the footer and summary
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = Counter(ch.topic for _, ch, _ in reader.iter_messages())
    assert summary is not None and summary.statistics.message_count == counts[f"{NS}/{conventions.TOPIC_COMMAND}"]
    assert durable <= counts[f"{NS}/{conventions.TOPIC_COMMAND}"] <= n
    assert "recorded" in out
    extra.destroy()
