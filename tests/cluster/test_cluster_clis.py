"""``xt28-evaluate --ray`` and ``xt28-experiments run --ray`` on an embedded Ray (in a private network, see
test_cluster_ray.py) write the local runs' numbers, on a terrain given as a DEM file that the episodes carry."""

from __future__ import annotations

import json
import subprocess
import sys

from cluster_helpers import in_private_network, needs_private_network, plane_dem

pytestmark = needs_private_network


def test_the_clis_take_ray_and_write_the_same_numbers(tmp_path):
    """``xt28-evaluate --ray`` and ``xt28-experiments run --ray`` (embedded) against the local runs."""
    local, remote = tmp_path / "local", tmp_path / "ray"
    dem = str(plane_dem(tmp_path / "plane5.npz", 5.0, 50.0, 0.2))  # (a twentieth of a lesson's cells)
    # (the local runs in their own process: the numbers do not depend on the workers, test_experiments_suite.py)
    evaluate = [sys.executable, "-m", "xt28_policy.evaluate", "classical", "--lessons", "1", "--episodes", "2",
                "--terrain", dem]
    subprocess.run([*evaluate, "--workers", "1", "--out", str(local)], check=True, capture_output=True, timeout=300)
    in_private_network([*evaluate, "--workers", "2", "--ray", "--out", str(remote)])
    a, b = (json.loads((d / "evaluation.json").read_text()) for d in (local, remote))
    assert a == b and a["lessons"][0]["terrain"] == dem
    experiment = [sys.executable, "-m", "xt28_policy.experiments.cli", "run", "domain", "--quick", "--terrain", dem]
    subprocess.run([*experiment, "--workers", "1", "--out", str(local)], check=True, capture_output=True, timeout=300)
    out = in_private_network([*experiment, "--workers", "2", "--ray", "--out", str(remote)])
    summary = (remote / "domain" / "classical" / "summary.json").read_text()
    assert "Ray embedded" in summary and "dem:plane5-" in summary, out
    a, b = (json.loads((d / "domain" / "classical" / "summary.json").read_text()) for d in (local, remote))
    assert a["metrics"] == b["metrics"] and a["n_episodes"] == b["n_episodes"] == 8
    assert (local / "domain" / "classical" / "episodes.csv").read_text() == \
        (remote / "domain" / "classical" / "episodes.csv").read_text()
