"""Checks that need Ray, run by tests/cluster/test_cluster_ray.py in a private network namespace (loopback only).

    python ray_checks.py equal        # episodes: local processes vs embedded Ray, equal results
    python ray_checks.py kill-worker  # a Ray worker killed mid-task: its task runs again, nothing lost or doubled
    python ray_checks.py two-nodes    # a two-node cluster on this machine: episodes on both nodes

Each prints one JSON line with what it found; the test asserts on it.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

import numpy as np

from xt28_policy import parallel
from xt28_policy.experiments.common import EnvSpec, EpisodeSpec, _task, run_groups
from xt28_sim.episode import Pose2D

# four short episodes on an 18 deg plane (a plane builds in a fraction of a second)
ENV = EnvSpec("plane:18", max_steps=40)
EPISODES = [EpisodeSpec(case="18deg", index=k, seed=k, start=Pose2D(0.0, 0.0, 0.4 * k),
                        target=Pose2D(8.0 * np.cos(0.4 * k), 8.0 * np.sin(0.4 * k), 0.4 * k)) for k in range(4)]


def _same(a, b) -> bool:
    """Two lists of EpisodeResult equal in every field (arrays element by element)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        for k, v in vars(x).items():
            w = getattr(y, k)
            if isinstance(v, np.ndarray) or isinstance(w, np.ndarray):
                if not np.array_equal(np.asarray(v), np.asarray(w)):
                    return False
            elif v != w:
                return False
    return True


def equal() -> dict:
    local = run_groups("classical", [(ENV, EPISODES)], parallel.Workers(2), chunk=1)
    remote = run_groups("classical", [(ENV, EPISODES)], parallel.Workers(2, ray=""), chunk=1)
    return {"n": len(remote), "equal": _same(local, remote)}


def _kill_first_task_worker(killed: list) -> None:
    """SIGKILL the first Ray worker process seen running ``_task`` (Ray titles it ``ray::_task``)."""
    import psutil

    end = time.monotonic() + 60
    while time.monotonic() < end and not killed:
        for proc in psutil.process_iter(["pid", "cmdline"]):
            if any("ray::_task" in part for part in (proc.info["cmdline"] or [])):
                time.sleep(0.3)  # well into its episodes
                os.kill(proc.info["pid"], signal.SIGKILL)
                killed.append(proc.info["pid"])
                return
        time.sleep(0.02)


def kill_worker() -> dict:
    local = run_groups("classical", [(ENV, EPISODES)], parallel.Workers(1), chunk=2)
    parallel.connect("", 2)
    killed: list[int] = []
    killer = threading.Thread(target=_kill_first_task_worker, args=(killed,), daemon=True)
    killer.start()
    remote = run_groups("classical", [(ENV, EPISODES)], parallel.Workers(2, ray=""), chunk=2)
    killer.join(timeout=5)
    return {"killed": killed, "n": len(remote), "equal": _same(local, remote),
            "indices": [r.index for r in remote]}


def _where(actor_spec, env_spec, episodes):
    import ray

    return ray.get_runtime_context().get_node_id(), _task(actor_spec, env_spec, episodes)


def two_nodes() -> dict:
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    try:
        local = run_groups("classical", [(ENV, EPISODES)], parallel.Workers(1), chunk=1)
        args = [("classical", ENV, [ep]) for ep in EPISODES]
        out = parallel.ray_map(_where, args, cluster.address)
        import ray

        nodes = len({n["NodeID"] for n in ray.nodes() if n["Alive"]})
        remote = [r for _, part in out for r in part]
        return {"nodes": nodes, "used": len({node for node, _ in out}), "equal": _same(local, remote)}
    finally:
        parallel.shutdown()
        cluster.shutdown()


if __name__ == "__main__":
    check = {"equal": equal, "kill-worker": kill_worker, "two-nodes": two_nodes}[sys.argv[1]]
    try:
        print(json.dumps(check()), flush=True)
    finally:
        parallel.shutdown()
