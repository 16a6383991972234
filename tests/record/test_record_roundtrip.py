"""Pure-core recording round trips: Recorder -> MCAP (BytesIO or file) -> three independent readers."""

from __future__ import annotations

import io
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from record_helpers import NS, TOPIC_EXTRA, stack_messages
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from xt28_msgs_py import conventions
from xt28_msgs_py.mcap_record import Recorder, RecordingError

STEPS = 24
TYPES = {
    f"{NS}/{conventions.TOPIC_JOINT_STATES}": "sensor_msgs/msg/JointState",
    f"{NS}/{conventions.TOPIC_IMU}": "sensor_msgs/msg/Imu",
    f"{NS}/{conventions.TOPIC_ODOM}": "nav_msgs/msg/Odometry",
    f"{NS}/{conventions.TOPIC_WHEEL_CONTACT}": "sensor_msgs/msg/JointState",
    f"{NS}/{conventions.TOPIC_ELEVATION}": "sensor_msgs/msg/Image",
    f"{NS}/{conventions.TOPIC_COMMAND}": "sensor_msgs/msg/JointState",
    f"{NS}/{conventions.TOPIC_TARGET}": "geometry_msgs/msg/PoseStamped",
    conventions.TOPIC_CLOCK: "rosgraph_msgs/msg/Clock",
    TOPIC_EXTRA: "std_msgs/msg/Float64MultiArray",
}


def _record(output, steps: int = STEPS, **kwargs) -> Recorder:
    rec = Recorder(output, **kwargs)
    for i in range(steps):
        for topic, msg, qos in stack_messages(i):
            rec.write(topic, msg, qos=qos, log_time_ns=10_000 + i)
    rec.close()
    return rec


def _rosbags_read(path: Path) -> tuple[Counter, dict]:
    """Counts per topic and the last message per topic, decoded by rosbags from the file's own schemas."""
    counts: Counter = Counter()
    last: dict = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] += 1
            last[conn.topic] = reader.deserialize(raw, conn.msgtype)
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    return counts, last | {"__qos__": qos}


def test_bytesio_round_trip_every_type_read_by_mcap_ros2():
    buf = io.BytesIO()
    rec = _record(buf, chunk_size=4096)
    assert rec.message_counts == dict.fromkeys(TYPES, STEPS)
    buf.seek(0)
    counts: Counter = Counter()
    for m in read_ros2_messages(buf):
        counts[m.channel.topic] += 1
        assert m.schema.name == TYPES[m.channel.topic]
        if m.channel.topic.endswith(conventions.TOPIC_ELEVATION):
            h = np.frombuffer(bytes(m.ros_msg.data), dtype="<f4").reshape(30, 20)
            assert m.ros_msg.encoding == "32FC1" and h[0, 0] == pytest.approx(m.log_time_ns - 10_000)
        if m.channel.topic.endswith(conventions.TOPIC_JOINT_STATES):
            assert len(m.ros_msg.name) == len(m.ros_msg.position) == len(m.ros_msg.effort) == 14
    assert counts == Counter(dict.fromkeys(TYPES, STEPS))


def test_file_round_trip_read_by_rosbags_with_qos_and_values(tmp_path: Path):
    path = tmp_path / "run.mcap"
    _record(path)
    counts, last = _rosbags_read(path)
    assert counts == Counter(dict.fromkeys(TYPES, STEPS))
    odom = last[f"{NS}/{conventions.TOPIC_ODOM}"]
    assert odom.twist.twist.linear.x == pytest.approx(1.0)
    assert odom.header.frame_id == conventions.FRAME_ODOM
    assert last[conventions.TOPIC_CLOCK].clock.nanosec == ((STEPS - 1) * conventions.CONTROL_PERIOD_NS) % 1_000_000_000
    assert list(last[TOPIC_EXTRA].data) == [STEPS - 1.0, 2.0 * (STEPS - 1), -1.5]
    qos = last["__qos__"]
    assert qos[conventions.TOPIC_CLOCK][0].reliability.name == "RELIABLE"
    assert qos[f"{NS}/{conventions.TOPIC_TARGET}"][0].durability.name == "TRANSIENT_LOCAL"
    assert qos[f"{NS}/{conventions.TOPIC_IMU}"][0].reliability.name == "BEST_EFFORT"


def test_file_is_ros2_profile_cdr_zstd_small_chunks_with_summary(tmp_path: Path):
    path = tmp_path / "run.mcap"
    _record(path, chunk_size=8192)
    with open(path, "rb") as f:
        reader = make_reader(f)
        header, summary = reader.get_header(), reader.get_summary()
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert all("offered_qos_profiles" in c.metadata for c in summary.channels.values())
    assert all(c.metadata.get("topic_type_hash", "").startswith("RIHS01_") for c in summary.channels.values())
    assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
    assert len(summary.chunk_indexes) > 5
    assert max(ci.uncompressed_size for ci in summary.chunk_indexes) < 8192 + 4096
    assert summary.statistics.message_count == STEPS * len(TYPES)


def test_recorder_errors_name_the_bad_input():
    rec = Recorder(io.BytesIO())
    topic, msg, qos = stack_messages(0)[0]
    rec.write(topic, msg, qos=qos)
    with pytest.raises(RecordingError, match=f"'{topic}' is recorded as sensor_msgs/msg/JointState"):
        rec.add_topic(topic, "sensor_msgs/msg/Imu")
    with pytest.raises(RecordingError, match="'/xt28/raw': serialized bytes .* need type_name"):
        rec.write("/xt28/raw", b"\x00\x01\x00\x00")
    with pytest.raises(RecordingError, match="chunk_size must be a positive"):
        Recorder(io.BytesIO(), chunk_size=0)
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(RecordingError, match="is closed"):
        rec.write(topic, msg)


def test_serialized_bytes_are_recorded_as_given(tmp_path: Path):
    from rclpy.serialization import serialize_message

    topic, msg, qos = stack_messages(3)[1]  # Imu
    path = tmp_path / "raw.mcap"
    with Recorder(path) as rec:
        rec.write(topic, serialize_message(msg), type_name="sensor_msgs/msg/Imu", qos=qos, log_time_ns=5)
    (m,) = list(read_ros2_messages(str(path)))
    assert m.ros_msg.angular_velocity.z == pytest.approx(0.1) and m.log_time_ns == 5
