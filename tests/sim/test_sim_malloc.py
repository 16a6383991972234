"""glibc's malloc on huge pages for the processes the package starts (xt28_sim.malloc)."""

from __future__ import annotations

import subprocess
import sys

from xt28_sim import malloc


def test_child_processes_get_malloc_on_huge_pages_after_the_tunables_set():
    """with_huge_pages: GLIBC_TUNABLES for the processes the package starts (the caller's mapping unchanged)."""
    assert malloc.with_huge_pages({})["GLIBC_TUNABLES"] == "glibc.malloc.hugetlb=1"
    mine = {"GLIBC_TUNABLES": "glibc.malloc.arena_max=2", "HOME": "/nowhere"}
    assert malloc.with_huge_pages(mine) == {"GLIBC_TUNABLES": "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1",
                                            "HOME": "/nowhere"}
    assert mine["GLIBC_TUNABLES"] == "glibc.malloc.arena_max=2"
    off = {"GLIBC_TUNABLES": "glibc.malloc.hugetlb=0"}  # (a choice of the caller's own is kept)
    assert malloc.with_huge_pages(off) == off


def test_the_bringup_imports_no_physics_for_its_nodes_environment():
    """The bring-up's parent process (its --help, its argument errors) imports neither PyBullet nor torch."""
    probe = "import sys, xt28_policy.bringup; print(sorted({'pybullet', 'torch'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_the_scripts_ask_the_module_for_the_tunables():
    """``python -m xt28_sim.malloc`` (what scripts/test.sh and scripts/demo.sh export): the shell's tunables, with
    malloc on huge pages added once."""
    import os

    for given, expected in (("", "glibc.malloc.hugetlb=1"),
                            ("glibc.malloc.arena_max=2", "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"),
                            ("glibc.malloc.hugetlb=1", "glibc.malloc.hugetlb=1")):
        env = {**os.environ, "GLIBC_TUNABLES": given}
        out = subprocess.run([sys.executable, "-m", "xt28_sim.malloc"], env=env, capture_output=True, text=True,
                             check=True).stdout
        assert out.strip() == expected, given
