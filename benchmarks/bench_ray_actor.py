"""What one training env costs as a Ray actor: its process's resident memory, its CPU time, and how long the Ray
VecEnv takes to be made, with a lesson's env in each actor (``xt28-train --ray``'s own env factory).

An embedded Ray is started first (its own start-up is not counted); then ``--actors`` actors of one env each are
made and stepped ``--steps`` times with zero actions. Printed per actor: resident memory after the steps, the CPU
seconds its process used (Ray's worker start, its imports, the env's terrain and height field, the steps), and
whether torch is mapped into it (an actor has no use for it: ``xt28_policy/ray_env_host.py``).

    python benchmarks/bench_ray_actor.py [--lesson 1] [--actors 2] [--steps 20]

As ``benchmarks/bench_ray.py``, the script re-runs itself in a private network namespace (``unshare -n``, root)
when it can, so that no Ray traffic leaves the machine (``--here`` runs it as it is).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from xt28_policy import loopback


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lesson", type=int, default=1)
    ap.add_argument("--actors", type=int, default=2, help="actors of one env each")
    ap.add_argument("--steps", type=int, default=20, help="VecEnv steps after the reset")
    loopback.add_here_option(ap)
    a = ap.parse_args()
    status = loopback.rerun_unless_here(ap, a)
    if status is not None:
        return status

    import psutil

    from xt28_policy import parallel
    from xt28_policy.envs import _env_fn
    from xt28_policy.ray_env_host import PROCESS_TITLE
    from xt28_policy.ray_vec_env import RayVecEnv
    from xt28_sim.constants import N_ACTIONS

    parallel.connect("", a.actors)
    try:
        t = time.perf_counter()
        venv = RayVecEnv([_env_fn(a.lesson, seed, False) for seed in range(a.actors)], "", envs_per_actor=1)
        made_s = time.perf_counter() - t
        venv.reset()
        for _ in range(a.steps):
            venv.step(np.zeros((a.actors, N_ACTIONS), dtype=np.float32))
        actors = [p for p in psutil.process_iter(["cmdline"])
                  if any(PROCESS_TITLE in part for part in (p.info["cmdline"] or []))]
        print(f"lesson {a.lesson}: {a.actors} actors of one env each, made in {made_s:.1f} s, "
              f"{a.steps} steps after the reset")
        for proc in actors:
            cpu = proc.cpu_times()
            torch = "torch" in Path(f"/proc/{proc.pid}/maps").read_text()
            print(f"  actor {proc.pid}: resident {proc.memory_info().rss / 1e6:.0f} MB, "
                  f"CPU {cpu.user + cpu.system:.1f} s, torch {'mapped' if torch else 'not mapped'}")
        venv.close()
    finally:
        parallel.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
