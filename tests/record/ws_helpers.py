"""The colcon workspace as ``ros2 run`` sees it: package prefixes, the environment of install/setup.bash."""

from __future__ import annotations

import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("xt28_msgs_py", "xt28_policy", "xt28_sim", "xt28_waypoints")


def installed_env(install) -> dict[str, str]:
    """The environment ``install/setup.bash`` would give: each package's prefix and site-packages first."""
    prefixes = [str(install / p) for p in PACKAGES]
    site = [str(next((install / p / "lib").glob("python3*/site-packages"))) for p in PACKAGES]
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([*prefixes, sys.prefix])
    env["PYTHONPATH"] = os.pathsep.join(site)
    return env


def ros2_run_path(env: dict[str, str], package: str, executable: str):
    """Where ``ros2 run PACKAGE EXECUTABLE`` finds the executable: ``<prefix>/lib/<package>/<exe>`` of the
    first prefix in AMENT_PREFIX_PATH whose ament index lists the package; None if none does."""
    for prefix in env["AMENT_PREFIX_PATH"].split(os.pathsep):
        if (Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / package).is_file():
            exe = Path(prefix) / "lib" / package / executable
            return exe if exe.is_file() and os.access(exe, os.X_OK) else None
    return None
