"""``xt28-evaluate --ray`` and ``xt28-experiments run --ray`` on an embedded Ray (in a private network, see
test_cluster_ray.py) write the local runs' numbers."""

from __future__ import annotations

import json
import subprocess
import sys

from cluster_helpers import in_private_network, needs_private_network

pytestmark = needs_private_network


def test_the_clis_take_ray_and_write_the_same_numbers(tmp_path):
    """``xt28-evaluate --ray`` and ``xt28-experiments run --ray`` (embedded) against the local runs."""
    local, remote = tmp_path / "local", tmp_path / "ray"
    evaluate = [sys.executable, "-m", "xt28_policy.evaluate", "classical", "--lessons", "1", "--episodes", "2",
                "--workers", "2"]
    subprocess.run([*evaluate, "--out", str(local)], check=True, capture_output=True, timeout=300)
    in_private_network([*evaluate, "--ray", "--out", str(remote)])
    a, b = (json.loads((d / "evaluation.json").read_text()) for d in (local, remote))
    assert a == b
    experiment = [sys.executable, "-m", "xt28_policy.experiments.cli", "run", "slopes", "--quick", "--workers", "2"]
    subprocess.run([*experiment, "--out", str(local)], check=True, capture_output=True, timeout=300)
    out = in_private_network([*experiment, "--ray", "--out", str(remote)])
    assert "Ray embedded" in (remote / "slopes" / "classical" / "summary.json").read_text(), out
    a, b = (json.loads((d / "slopes" / "classical" / "summary.json").read_text()) for d in (local, remote))
    assert a["metrics"] == b["metrics"] and a["n_episodes"] == b["n_episodes"]
    assert (local / "slopes" / "classical" / "episodes.csv").read_text() == \
        (remote / "slopes" / "classical" / "episodes.csv").read_text()
