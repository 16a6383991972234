"""``xt28-evaluate --ray`` and ``xt28-experiments run --ray`` on an embedded Ray (in a private network, see
test_cluster_ray.py) write the local runs' numbers, on a terrain given as a DEM file that the episodes carry."""

from __future__ import annotations

import json
import subprocess
import sys

from cluster_helpers import in_private_network, needs_private_network

pytestmark = needs_private_network


def _plane_dem(path):
    """A 5-degree plane of 50 m at 0.2 m as a DEM file (a twentieth of a lesson's cells: what is checked is Ray)."""
    from xt28_sim.dem import Dem, save_dem
    from xt28_sim.terrain import plane_terrain

    plane = plane_terrain(5.0, size_m=50.0, resolution_m=0.2)
    return save_dem(path, Dem(plane.heights, plane.resolution_m, (0.0, 0.0)))


def test_the_clis_take_ray_and_write_the_same_numbers(tmp_path):
    """``xt28-evaluate --ray`` and ``xt28-experiments run --ray`` (embedded) against the local runs."""
    local, remote = tmp_path / "local", tmp_path / "ray"
    dem = str(_plane_dem(tmp_path / "plane5.npz"))
    evaluate = [sys.executable, "-m", "xt28_policy.evaluate", "classical", "--lessons", "1", "--episodes", "2",
                "--workers", "2", "--terrain", dem]
    subprocess.run([*evaluate, "--out", str(local)], check=True, capture_output=True, timeout=300)
    in_private_network([*evaluate, "--ray", "--out", str(remote)])
    a, b = (json.loads((d / "evaluation.json").read_text()) for d in (local, remote))
    assert a == b and a["lessons"][0]["terrain"] == dem
    experiment = [sys.executable, "-m", "xt28_policy.experiments.cli", "run", "domain", "--quick", "--workers", "2",
                  "--terrain", dem]
    subprocess.run([*experiment, "--out", str(local)], check=True, capture_output=True, timeout=300)
    out = in_private_network([*experiment, "--ray", "--out", str(remote)])
    summary = (remote / "domain" / "classical" / "summary.json").read_text()
    assert "Ray embedded" in summary and "dem:plane5-" in summary, out
    a, b = (json.loads((d / "domain" / "classical" / "summary.json").read_text()) for d in (local, remote))
    assert a["metrics"] == b["metrics"] and a["n_episodes"] == b["n_episodes"] == 8
    assert (local / "domain" / "classical" / "episodes.csv").read_text() == \
        (remote / "domain" / "classical" / "episodes.csv").read_text()
