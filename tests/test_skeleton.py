"""Each xt28_* folder is a pip-installable Python package and a valid ament_python ROS 2 package."""

from __future__ import annotations

import configparser
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["xt28_sim", "xt28_policy", "xt28_waypoints", "xt28_msgs_py"]


@pytest.mark.parametrize("name", PACKAGES)
def test_ament_python_package(name):
    root = ROOT / name
    pkg = parse_package(str(root / "package.xml"))
    assert pkg.name == name and pkg.package_format == 3
    assert [e.content for e in pkg.exports if e.tagname == "build_type"] == ["ament_python"]
    assert (root / "resource" / name).is_file()
    cfg = configparser.ConfigParser()
    cfg.read(root / "setup.cfg")
    assert cfg["develop"]["script_dir"] == f"$base/lib/{name}"
    assert cfg["install"]["install_scripts"] == f"$base/lib/{name}"
    setup = (root / "setup.py").read_text()
    assert "share/ament_index/resource_index/packages" in setup and "console_scripts" in setup
    assert (root / name / "__init__.py").is_file()


def test_top_level_layout():
    for folder in ["xt28_sim", "xt28_policy", "xt28_waypoints", "xt28_msgs_py", "ros2_ws", "docker", "tests"]:
        assert (ROOT / folder).is_dir(), folder


def test_requirements_are_pinned():
    lines = [ln.split("#")[0].strip() for ln in (ROOT / "requirements.txt").read_text().splitlines()]
    reqs = [ln for ln in lines if ln]
    assert reqs and all("==" in r for r in reqs)
    assert "torch==2.13.0" in reqs
    assert any(r.startswith("ros-jazzy-rclpy==") for r in reqs)
