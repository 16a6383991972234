"""Cost of Ray on one machine: episodes per second through local processes and through Ray tasks.

Runs the same group of episodes (the classical controller on the 18 deg plane, as the slopes
experiment does) with ``--workers`` local processes and as Ray tasks on an embedded Ray with as many
CPUs, and prints episodes/s both ways, Ray's overhead (target <= 15 %) and Ray's start-up time
(paid once per run, reported apart).  The results of both ways are checked to be equal.

    python benchmarks/bench_ray.py [--episodes 16] [--steps 200] [--workers 2]

Ray binds the machine's network address unless it runs where only loopback exists: the script
re-runs itself in a private network namespace (``unshare -n``, root) when it can, so that no Ray
traffic leaves the machine (``--here`` runs it as it is).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np


def _in_private_network() -> bool:
    return sorted(os.listdir("/sys/class/net")) == ["lo"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--steps", type=int, default=200, help="control steps per episode at most")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--here", action="store_true", help="do not move into a private network namespace")
    a = ap.parse_args()
    if not a.here and not _in_private_network():
        if shutil.which("unshare") is None:
            ap.error("needs unshare (or --here to let Ray bind the machine's address)")
        with tempfile.TemporaryDirectory(prefix="xt28ray", dir="/tmp") as tmp:
            env = {**os.environ, "XT28_RAY_TMPDIR": tmp, "RAY_USAGE_STATS_ENABLED": "0"}
            return subprocess.call(["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh",
                                    sys.executable, *sys.argv], env=env)

    from xt28_policy import parallel
    from xt28_policy.experiments.common import EnvSpec, EpisodeSpec, run_groups
    from xt28_sim.episode import Pose2D

    env = EnvSpec("plane:18", max_steps=a.steps)
    episodes = [EpisodeSpec("18deg", k, k, Pose2D(0.0, 0.0, 2 * np.pi * k / a.episodes),
                            Pose2D(15 * np.cos(2 * np.pi * k / a.episodes), 15 * np.sin(2 * np.pi * k / a.episodes),
                                   2 * np.pi * k / a.episodes)) for k in range(a.episodes)]
    chunk = max(1, a.episodes // (2 * a.workers))  # two tasks per CPU
    print(f"{a.episodes} episodes of <= {a.steps} steps on the 18 deg plane, classical controller, "
          f"{chunk} episodes per task, {a.workers} CPUs of {os.cpu_count()}; load average {os.getloadavg()[0]:.2f}")
    t = time.perf_counter()
    local = run_groups("classical", [(env, episodes)], parallel.Workers(a.workers), chunk=chunk)
    local_s = time.perf_counter() - t
    t = time.perf_counter()
    parallel.connect("", a.workers)
    start_s = time.perf_counter() - t
    t = time.perf_counter()
    remote = run_groups("classical", [(env, episodes)], parallel.Workers(a.workers, ray=""), chunk=chunk)
    ray_s = time.perf_counter() - t
    parallel.shutdown()
    same = [r.normalised_return for r in local] == [r.normalised_return for r in remote]
    steps = sum(r.steps for r in local)
    print(f"local processes: {a.episodes / local_s:6.2f} episodes/s ({steps / local_s:7.1f} env steps/s)")
    print(f"Ray tasks:       {a.episodes / ray_s:6.2f} episodes/s ({steps / ray_s:7.1f} env steps/s); "
          f"overhead {100 * (ray_s / local_s - 1):+.1f} % (target <= 15 %); Ray start-up {start_s:.1f} s apart")
    print(f"results equal: {same}; load average after {os.getloadavg()[0]:.2f}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
