"""What a lesson's height field costs to build, with glibc's malloc on 4 kB pages and on huge pages.

PyBullet builds a height field's collision shape in one call; for a lesson's 700 x 700 grid it touches about 1 GB of
fresh memory on the way (its edge table, grown by doubling).  Each way runs in a fresh process (glibc reads
``GLIBC_TUNABLES`` when a process starts): without the tunable, and with ``xt28_sim.malloc.MALLOC_HUGE_PAGES``.  For
each it prints, per build of a lesson-1 terrain (seeds 0..N-1, each in a new client), the wall time, the process's
user and system CPU time, its minor page faults, and the process's peak resident memory.

    python benchmarks/bench_heightfield.py [--builds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = r"""
import json, resource, sys, time
import pybullet as p
from xt28_sim import world
from xt28_sim.lessons import get_lesson

terrains = [get_lesson(1).seeded_terrain(k) for k in range(int(sys.argv[1]))]
r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
for terrain in terrains:
    cid = world.connect()
    world.build_heightfield(cid, terrain)
    p.disconnect(cid)
r1, t1 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
print(json.dumps({"wall": t1 - t0, "user": r1.ru_utime - r0.ru_utime, "sys": r1.ru_stime - r0.ru_stime,
                  "faults": r1.ru_minflt - r0.ru_minflt, "peak_mb": r1.ru_maxrss / 1024, "shape": terrains[0].shape}))
"""


def _run(builds: int, tunables: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "GLIBC_TUNABLES"}
    if tunables:
        env["GLIBC_TUNABLES"] = tunables
    out = subprocess.run([sys.executable, "-c", CHILD, str(builds)], env=env, capture_output=True, text=True,
                         check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--builds", type=int, default=3, help="lesson-1 height fields built per way (default 3)")
    a = ap.parse_args(argv)
    if a.builds < 1:
        ap.error(f"--builds must be at least 1, got {a.builds}")
    from xt28_sim.malloc import MALLOC_HUGE_PAGES

    try:
        thp = open("/sys/kernel/mm/transparent_hugepage/enabled").read().strip()
    except OSError:
        thp = "unknown"
    print(f"transparent huge pages: {thp}; {a.builds} builds per way, each way in a fresh process")
    print(f"{'malloc':36s} {'shape':>9s} {'wall/build':>11s} {'user':>7s} {'sys':>7s} {'faults':>9s} {'peak RSS':>9s}")
    ways = (("4 kB pages (no tunable)", None), (f"huge pages ({MALLOC_HUGE_PAGES})", MALLOC_HUGE_PAGES))
    for label, tunables in ways:
        r = _run(a.builds, tunables)
        n = a.builds
        print(f"{label:36s} {'x'.join(map(str, r['shape'])):>9s} {r['wall'] / n:10.2f}s {r['user'] / n:6.2f}s "
              f"{r['sys'] / n:6.2f}s {r['faults'] / n:9.0f} {r['peak_mb']:7.0f}MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
