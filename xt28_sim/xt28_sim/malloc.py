"""glibc's malloc settings for the processes the package starts (no import of PyBullet or torch here: the bring-up's
parent process takes them too).

    export GLIBC_TUNABLES="$(python -m xt28_sim.malloc)"   # this shell's tunables with malloc on huge pages added
"""

from __future__ import annotations

import os
from collections.abc import Mapping

#: glibc's tunable that has malloc back its large blocks with transparent huge pages (glibc >= 2.35, THP
#: "madvise" or "always"; read when a process starts, a no-op elsewhere).  While PyBullet builds a lesson's height
#: field it touches about 1 GB of fresh memory (its edge table grown by doubling); with 4 kB pages the kernel's page
#: faults were two thirds of the build's time, with 2 MB pages the build takes half the time at the same memory
#: (``benchmarks/bench_heightfield.py``; ``docs/design_notes.md``, "Height fields and huge pages")
MALLOC_HUGE_PAGES = "glibc.malloc.hugetlb=1"
TUNABLES_ENV = "GLIBC_TUNABLES"


def with_huge_pages(environ: Mapping[str, str]) -> dict[str, str]:
    """A copy of the environment ``environ`` with :data:`MALLOC_HUGE_PAGES` added to its ``GLIBC_TUNABLES`` (after
    the tunables set there; one that sets ``glibc.malloc.hugetlb`` already is left as it is), for the processes
    this one starts: the package's worker processes and nodes get it so (the calling process keeps its own)."""
    env = dict(environ)
    tunables = env.get(TUNABLES_ENV, "")
    if "glibc.malloc.hugetlb=" not in tunables:
        env[TUNABLES_ENV] = f"{tunables}:{MALLOC_HUGE_PAGES}" if tunables else MALLOC_HUGE_PAGES
    return env


def main() -> None:
    """``python -m xt28_sim.malloc``: print this environment's ``GLIBC_TUNABLES`` with :data:`MALLOC_HUGE_PAGES`
    added (the scripts export it for every process they start)."""
    print(with_huge_pages(os.environ)[TUNABLES_ENV])


if __name__ == "__main__":
    main()
