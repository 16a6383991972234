"""Helpers of the cluster tests: a command in a private network namespace with only loopback, and the checks of
``ray_checks.py`` run there (see test_cluster_ray.py for why)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from xt28_policy import loopback

HERE = Path(__file__).resolve().parent

#: every Ray check needs a private network namespace (its tests are skipped without one, saying so)
needs_private_network = pytest.mark.skipif(not loopback.available(),
                                           reason="needs a private network namespace (unshare -n, as root) for Ray")


def in_private_network(args: list[str], timeout_s: float = 300.0, env: dict | None = None) -> str:
    """Run ``args`` in a new network namespace with only loopback up; its stdout (fails the test on error)."""
    with tempfile.TemporaryDirectory(prefix="xt28ray", dir="/tmp") as ray_tmp:  # (short: Ray's socket paths)
        full_env = {**os.environ, **(env or {}), **loopback.ray_env(ray_tmp)}
        r = subprocess.run(loopback.command(args), capture_output=True, text=True, timeout=timeout_s, env=full_env)
        assert r.returncode == 0, f"{args} exited {r.returncode}:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
        assert not _left_behind(ray_tmp), _left_behind(ray_tmp)  # Ray stopped itself: no process of it remains
    return r.stdout


def _left_behind(ray_tmp: str, wait_s: float = 10.0) -> list[str]:
    """Processes still running with ``ray_tmp`` in their command line (Ray's own carry their session folder)."""
    import psutil

    end = time.monotonic() + wait_s
    while True:
        alive = []
        for proc in psutil.process_iter(["cmdline"]):
            try:
                if any(ray_tmp in part for part in proc.info["cmdline"] or []):
                    alive.append(" ".join(proc.info["cmdline"])[:200])
            except psutil.Error:
                continue
        if not alive or time.monotonic() > end:
            return alive
        time.sleep(0.5)


def ray_check(name: str, *args: str) -> dict:
    """``ray_checks.py NAME ARGS`` in a private network; its JSON result."""
    out = in_private_network([sys.executable, str(HERE / "ray_checks.py"), name, *args])
    return json.loads(out.strip().splitlines()[-1])


def plane_dem(path: Path, incline_deg: float, size_m: float, resolution_m: float) -> Path:
    """A plane as a DEM file (small: what the cluster tests check is Ray, not the ground)."""
    from xt28_sim.dem import Dem, save_dem
    from xt28_sim.terrain import plane_terrain

    plane = plane_terrain(incline_deg, size_m=size_m, resolution_m=resolution_m)
    return save_dem(path, Dem(plane.heights, plane.resolution_m, (0.0, 0.0)))
