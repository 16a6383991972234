"""The colcon workspace: four ament_python packages, executables where ``ros2 run`` looks, and they start."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from ws_helpers import PACKAGES, REPO, installed_env, ros2_run_path


def test_colcon_lists_the_four_packages_as_ament_python(tmp_path: Path):
    colcon = shutil.which("colcon", path=str(Path(sys.prefix) / "bin")) or shutil.which("colcon")
    if colcon is None:
        pytest.skip("colcon is not installed")
    res = subprocess.run([colcon, "--log-base", str(tmp_path / "log"), "list", "--base-paths",
                          str(REPO / "ros2_ws" / "src")], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    rows = {line.split("\t")[0]: line.split("\t")[-1] for line in res.stdout.splitlines() if line.strip()}
    assert rows == dict.fromkeys(PACKAGES, "(ros.ament_python)")


def test_src_holds_relative_symlinks_to_the_packages():
    for pkg in PACKAGES:
        link = REPO / "ros2_ws" / "src" / pkg
        assert link.is_symlink() and not Path(link.readlink()).is_absolute(), f"{link} must be a relative symlink"
        assert (link / "package.xml").is_file()


@pytest.mark.parametrize(("package", "executable"), [
    ("xt28_msgs_py", "recorder_node"), ("xt28_policy", "xt28-report"), ("xt28_msgs_py", "xt28-mcap-recover"),
    ("xt28_sim", "xt28-render"),
])
def test_installed_executable_starts_from_the_install_tree(colcon_install: Path, package: str, executable: str):
    env = installed_env(colcon_install)
    exe = ros2_run_path(env, package, executable)
    assert exe is not None, f"ros2 run {package} {executable}: not in {colcon_install}/{package}/lib/{package}"
    res = subprocess.run([str(exe), "--help"], env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "usage" in res.stdout.lower()


def test_installed_code_is_the_install_tree_not_the_source(colcon_install: Path):
    env = installed_env(colcon_install)
    res = subprocess.run([sys.executable, "-c", "import xt28_msgs_py.recorder_node as m; print(m.__file__)"],
                         env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert Path(res.stdout.strip()).is_relative_to(colcon_install / "xt28_msgs_py")
