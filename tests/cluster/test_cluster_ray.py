"""Episodes as Ray tasks: the same numbers as local processes, a killed worker's task run again, two nodes.

Ray never binds a loopback address on a machine with a network interface (it takes the primary
interface's), so every Ray check runs in a private network namespace that has only loopback
(``unshare -n``, root), where Ray binds 127.0.0.1 and no traffic leaves the machine.  Ray's files go
to a temporary folder of the test's own.  Without ``unshare`` rights the tests are skipped, saying so.
"""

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


pytestmark = pytest.mark.skipif(not loopback.available(),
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


def _check(name: str, *args: str) -> dict:
    out = in_private_network([sys.executable, str(HERE / "ray_checks.py"), name, *args])
    return json.loads(out.strip().splitlines()[-1])


def test_the_private_network_has_only_loopback():
    probe = "from xt28_policy import loopback; print(loopback.only_loopback())"
    assert in_private_network([sys.executable, "-c", probe]).strip() == "True"


@pytest.fixture(scope="module")
def embedded(tmp_path_factory) -> dict:
    """The checks on one embedded Ray (one start): episodes, a killed worker, a training through actors."""
    return _check("embedded", str(tmp_path_factory.mktemp("ray_training")))


def test_ray_tasks_give_the_same_episodes_as_local_processes(embedded):
    assert embedded["equal"] == {"n": 4, "equal": True}


def test_a_worker_killed_mid_task_has_its_task_run_again(embedded):
    found = embedded["kill-worker"]
    assert len(found["killed"]) == 1, found  # a worker was killed while it ran a task
    assert found["n"] == 4 and found["indices"] == [0, 1, 2, 3] and found["equal"], found  # none lost, none twice


def test_training_through_ray_actors_takes_the_same_steps_and_resumes(embedded):
    found = embedded["train"]
    assert found["metrics_equal"] and found["weights_equal"] and found["rows"] >= 1, found
    assert found["steps"][0] == found["steps"][1] == 256, found


def test_the_ray_vec_env_steps_alike_compiled_or_not_and_ends_on_a_dead_actor(embedded):
    found = dict(embedded["vec-env"])
    idle = {k: found.pop(k) for k in ("idle_cores_True", "idle_cores_False")}
    assert found == {"default_compiled": False, "compiled_True": True, "compiled_False": False, "equal": True,
                     "envs_per_actor": 2, "dead_actor": "a training env's Ray actor died", "closed_True": True,
                     "closed_False": True}
    # the default, ordinary calls: idle actors wait without a core (a compiled graph's poll holds one per actor)
    assert idle["idle_cores_False"] < 0.2, idle


def test_a_two_node_cluster_runs_episodes_and_training_envs_on_both_nodes():
    found = _check("two-nodes")
    assert found == {"nodes": 2, "used": 2, "equal": True, "env_nodes": 2, "compiled": True, "trained_steps": 128}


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

