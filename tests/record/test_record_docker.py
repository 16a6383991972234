"""docker/: the compose services run executables colcon installed, share ROS settings, record to a volume;
the Dockerfile builds on ros:jazzy; the entrypoint and the Fast DDS profile work (exercised here, no engine)."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from ws_helpers import REPO, installed_env, ros2_run_path

from xt28_msgs_py.recorder_node import RecorderConfig

DOCKER = REPO / "docker"
SERVICES = ("sim", "policy", "waypoints", "recorder")
IMAGE_DIR = "/opt/xt28"


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def _ros2_run(command: list[str]) -> tuple[str, str, list[str]]:
    assert command[:2] == ["ros2", "run"], f"service command must be 'ros2 run PKG EXE ...', got {command}"
    return command[2], command[3], command[4:]


def _params(args: list[str]) -> dict[str, str]:
    assert args[0] == "--ros-args"
    pairs = [args[i + 1] for i in range(1, len(args) - 1) if args[i] == "-p"]
    return dict(p.split(":=", 1) for p in pairs)


def _config_class(package: str):
    if package == "xt28_sim":
        from xt28_sim.sim_core import SimConfig
        return SimConfig
    if package == "xt28_policy":
        from xt28_policy.policy_core import PolicyConfig
        return PolicyConfig
    if package == "xt28_waypoints":
        from xt28_waypoints.waypoint_node import WaypointConfig
        return WaypointConfig
    return RecorderConfig


def test_one_service_per_node_each_running_an_installed_executable(compose: dict, colcon_install: Path):
    assert set(SERVICES) <= set(compose["services"])
    env = installed_env(colcon_install)
    for name in SERVICES:
        package, executable, args = _ros2_run(compose["services"][name]["command"])
        assert ros2_run_path(env, package, executable) is not None, f"service {name}: ros2 run {package} {executable}"
        fields = {f.name for f in dataclasses.fields(_config_class(package))}
        unknown = set(_params(args)) - fields
        assert not unknown, f"service {name}: parameters {unknown} are not fields of {package}'s config"


def test_services_share_domain_rmw_and_the_udp_only_profile(compose: dict):
    envs = [compose["services"][s]["environment"] for s in SERVICES]
    shared = ("ROS_DOMAIN_ID", "RMW_IMPLEMENTATION", "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_AUTOMATIC_DISCOVERY_RANGE")
    for key in shared:
        assert len({e[key] for e in envs}) == 1, f"{key} differs between services"
    assert envs[0]["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert envs[0]["ROS_AUTOMATIC_DISCOVERY_RANGE"] != "LOCALHOST"  # it would override the profile's transports
    for s in SERVICES:
        mounts = compose["services"][s]["volumes"]
        assert f"./fastdds.xml:{envs[0]['FASTRTPS_DEFAULT_PROFILES_FILE']}:ro" in mounts


def test_recorder_writes_into_the_recordings_volume(compose: dict):
    assert "recordings" in compose["volumes"]
    rec = compose["services"]["recorder"]
    target = next(v.split(":")[1] for v in rec["volumes"] if v.startswith("recordings:"))
    assert _params(_ros2_run(rec["command"])[2])["directory"] == target


def test_waypoint_route_is_copied_into_the_image(compose: dict):
    route = _params(_ros2_run(compose["services"]["waypoints"]["command"])[2])["route_file"]
    dockerfile = (DOCKER / "Dockerfile").read_text()
    assert f"COPY xt28_waypoints/xt28_waypoints/data/routes {IMAGE_DIR}/routes" in dockerfile
    assert (REPO / "xt28_waypoints/xt28_waypoints/data/routes" / Path(route).name).is_file()


def test_simulator_starts_where_the_route_says(compose: dict):
    from xt28_waypoints.route import load_route

    route_file = _params(_ros2_run(compose["services"]["waypoints"]["command"])[2])["route_file"]
    route = load_route(REPO / "xt28_waypoints/xt28_waypoints/data/routes" / Path(route_file).name)
    sim = _params(_ros2_run(compose["services"]["sim"]["command"])[2])
    if route.start is not None:
        assert float(sim["start_x"]) == pytest.approx(route.start.x)
        assert float(sim["start_y"]) == pytest.approx(route.start.y)
        assert float(sim["start_heading"]) == pytest.approx(route.start.heading, abs=1e-6)


def test_dockerfile_builds_on_ros_jazzy_and_copies_what_exists():
    lines = [line.strip() for line in (DOCKER / "Dockerfile").read_text().splitlines()]
    assert [line for line in lines if line.startswith("FROM ")] == ["FROM ros:jazzy"]
    assert any("venv --system-site-packages" in line for line in lines)
    assert any("colcon build" in line for line in lines)
    ignore = (DOCKER / "Dockerfile.dockerignore").read_text().splitlines()
    for line in lines:
        if line.startswith("COPY "):
            for src in line.split()[1:-1]:
                assert (REPO / src).exists(), f"COPY source {src} is missing"
                top = src.split("/")[0]
                assert any(i.startswith(f"!{top}") or i.startswith(f"!{src}") for i in ignore), \
                    f"{src} is excluded from the build context by Dockerfile.dockerignore"


def test_fastdds_profile_replaces_builtin_transports_with_udpv4():
    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(DOCKER / "fastdds.xml").getroot()
    kinds = [t.text for t in root.findall(".//d:transport_descriptor/d:type", ns)]
    assert kinds == ["UDPv4"]
    participant = root.find(".//d:participant", ns)
    assert participant.get("is_default_profile") == "true"
    assert participant.find(".//d:useBuiltinTransports", ns).text == "false"
    # discovery announced as the bring-up's node processes announce it (xt28_msgs_py/data/fastdds_discovery.xml)
    from xt28_msgs_py.conventions import FASTDDS_PROFILE

    def announcement(root) -> list[tuple[str, str]]:
        return [(e.tag, e.text) for e in root.find(".//d:leaseAnnouncement", ns)]

    assert announcement(participant) == announcement(ET.parse(FASTDDS_PROFILE).getroot())


def _pid_of(fragment: str) -> int | None:
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if fragment in cmd and "recorder_node" in cmd:
                return int(d.name)
    return None


def test_entrypoint_stops_the_recorder_cleanly_with_the_container_settings(compose: dict, colcon_install: Path,
                                                                          tmp_path: Path):
    """As in the container: entrypoint -> ros2 run -> recorder_node, UDP-only Fast DDS; SIGTERM finishes the file."""
    service = compose["services"]["recorder"]
    env = installed_env(colcon_install)
    env.update({k: str(v) for k, v in service["environment"].items() if not k.startswith("FAST")})
    env["ROS_DOMAIN_ID"] = "231"  # outside the ids of the in-process tests (1-228: tests/ros_domains.py)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(DOCKER / "fastdds.xml")
    env["XT28_SETUP"] = ""
    env["PYTHONPATH"] += os.pathsep + str(Path(__file__).parent)
    out_file = tmp_path / "container.mcap"
    _, _, args = _ros2_run(service["command"])
    args = [a.replace("directory:=/recordings", f"output:={out_file}") for a in args]
    cmd = [str(DOCKER / "entrypoint.sh"), sys.executable, str(Path(__file__).parent / "fake_ros2.py"), "run",
           "xt28_msgs_py", "recorder_node", *args]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out = ""
        pid = None
        for line in proc.stdout:  # wait for the node to be up (it logs once its recorder is open)
            out += line
            if "recording" in line:
                pid = _pid_of(str(out_file))
                break
        assert pid is not None, out
        maps = Path(f"/proc/{pid}/maps").read_text()
        assert "/dev/shm/fastrtps_" not in maps, "the Fast DDS profile did not switch shared memory off"
        proc.send_signal(signal.SIGTERM)
        rest, _ = proc.communicate(timeout=30)
        out += rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with open(out_file, "rb") as f:
        assert make_reader(f).get_summary() is not None, out  # finished: footer and summary
    assert proc.returncode == 0, out
    assert "recorded 0 messages" in out
