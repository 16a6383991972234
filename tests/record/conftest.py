"""Fixtures of the recording tests: the colcon workspace built once (the rclpy context and executor:
tests/conftest.py)."""

from __future__ import annotations

import sys

import pytest
from ws_helpers import REPO


# ------------------------------------------------------------------ the colcon workspace, built once
@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory):
    """``colcon build`` of ros2_ws/src with build, install and log bases in a temp folder; the install base."""
    import shutil
    import subprocess
    from pathlib import Path

    colcon = shutil.which("colcon", path=str(Path(sys.prefix) / "bin")) or shutil.which("colcon")
    if colcon is None:
        pytest.skip("colcon is not installed (pip install colcon-common-extensions)")
    base = tmp_path_factory.mktemp("colcon")
    cmd = [colcon, "--log-base", str(base / "log"), "build", "--base-paths", str(REPO / "ros2_ws" / "src"),
           "--build-base", str(base / "build"), "--install-base", str(base / "install"), "--executor", "sequential"]
    res = subprocess.run(cmd, cwd=base, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return base / "install"
