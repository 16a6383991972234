"""Fixtures of the recording tests: isolated rclpy contexts, executors, spin-until, message builders.

Every ROS test gets its own ``rclpy.Context`` on its own domain id with
localhost-only discovery; waiting is "spin until a predicate holds, with a
timeout", never ``time.sleep``.
"""

from __future__ import annotations

import itertools
import os
import sys
from collections.abc import Iterator

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from ws_helpers import REPO  # noqa: E402

_domains = itertools.count()


def _domain_id() -> int:
    # distinct per test in this process, unlikely to collide with other processes' tests (tests/ros uses 1-200)
    return 201 + (os.getpid() * 7 + next(_domains)) % 30


@pytest.fixture
def ros_context() -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=_domain_id())
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def executor(ros_context: Context) -> Iterator[SingleThreadedExecutor]:
    ex = SingleThreadedExecutor(context=ros_context)
    try:
        yield ex
    finally:
        for node in list(ex.get_nodes()):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()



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
