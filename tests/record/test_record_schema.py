"""Schema texts, type names and QoS metadata of the MCAP recorder, checked against the installed .msg files."""

from __future__ import annotations

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import get_types_from_msg
from sensor_msgs.msg import Imu

from xt28_msgs_py import conventions
from xt28_msgs_py.mcap_schema import (
    DEFINITION_SEPARATOR,
    SchemaError,
    full_type_name,
    message_definition,
    qos_profiles_yaml,
    share_dirs,
    type_hash,
    type_name_of,
)


def _sections(text: str) -> list[str]:
    return [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]


def test_definition_starts_with_the_msg_file_and_appends_each_dependency_once():
    text = message_definition("nav_msgs/msg/Odometry")
    msg_file = next(d / "nav_msgs" / "msg" / "Odometry.msg" for d in share_dirs()
                    if (d / "nav_msgs" / "msg" / "Odometry.msg").is_file())
    assert text.startswith(msg_file.read_text().rstrip("\n"))
    deps = _sections(text)
    assert deps == list(dict.fromkeys(deps)), "a dependency is listed twice"
    assert set(deps) == {"std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/PoseWithCovariance",
                         "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
                         "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist", "geometry_msgs/Vector3"}
    assert text.count(DEFINITION_SEPARATOR + "\nMSG: ") == len(deps)
    assert len(DEFINITION_SEPARATOR) == 80 and set(DEFINITION_SEPARATOR) == {"="}


@pytest.mark.parametrize("type_name", ["sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu", "nav_msgs/msg/Odometry",
                                       "geometry_msgs/msg/PoseStamped", "std_msgs/msg/Float64MultiArray",
                                       "sensor_msgs/msg/Image", "rosgraph_msgs/msg/Clock",
                                       "diagnostic_msgs/msg/DiagnosticArray"])
def test_an_independent_parser_reads_every_definition(type_name: str):
    types = get_types_from_msg(message_definition(type_name), type_name)
    assert type_name in types
    for dep in _sections(message_definition(type_name)):
        pkg, name = dep.split("/")
        assert f"{pkg}/msg/{name}" in types


def test_type_names_are_normalised_and_bad_ones_named():
    assert full_type_name("sensor_msgs/Imu") == "sensor_msgs/msg/Imu"
    assert type_name_of(Imu()) == type_name_of(Imu) == "sensor_msgs/msg/Imu"
    with pytest.raises(SchemaError, match="'imu' is not of the form"):
        full_type_name("imu")
    with pytest.raises(SchemaError, match="no sensor_msgs/msg/NoSuchType.msg under"):
        message_definition("sensor_msgs/msg/NoSuchType")


def test_type_hash_comes_from_the_installed_description():
    assert type_hash("sensor_msgs/msg/JointState").startswith("RIHS01_")
    assert type_hash("sensor_msgs/msg/JointState") != type_hash("sensor_msgs/msg/Imu")


def test_qos_yaml_is_rosbag2_v9_and_parses_back():
    custom = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=7, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
    text = qos_profiles_yaml([conventions.SENSOR_QOS, custom])
    assert "- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: volatile" in text
    parsed = parse_qos(text)
    assert [p.depth for p in parsed] == [5, 7]
    assert [p.reliability.name for p in parsed] == ["BEST_EFFORT", "RELIABLE"]
    assert [p.durability.name for p in parsed] == ["VOLATILE", "TRANSIENT_LOCAL"]
    assert parsed[0].deadline.sec == 0 and parsed[0].deadline.nsec == 0
