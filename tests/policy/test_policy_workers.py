"""Local worker processes start from a forkserver that has imported the heavy modules once (parallel.forkserver).

(This module imports nothing but the standard library at its top: a worker that unpickles ``_imported`` imports
this module, and must not import torch by doing so.)"""

from __future__ import annotations

import sys


def _imported(name: str) -> bool:
    return name in sys.modules


def test_worker_processes_start_with_torch_and_the_env_imported():
    from xt28_policy import parallel

    names = ("torch", "stable_baselines3", "xt28_sim.env", "xt28_policy.evaluate")
    assert parallel.Workers(2).map(_imported, [(n,) for n in names]) == [True] * len(names)


def test_the_forkserver_starts_with_malloc_on_huge_pages_leaving_the_callers_environment(monkeypatch):
    """glibc reads GLIBC_TUNABLES when a process starts: the server (whose forks are the workers) starts with
    xt28_sim.world.MALLOC_HUGE_PAGES added; this process's environment is as it was."""
    import os

    from xt28_policy import parallel

    seen = []
    monkeypatch.setattr(parallel.mp_forkserver, "ensure_running", lambda: seen.append(os.environ.get("GLIBC_TUNABLES")))
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.arena_max=2")
    parallel.forkserver()
    assert seen == ["glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"]
    assert os.environ["GLIBC_TUNABLES"] == "glibc.malloc.arena_max=2"
    monkeypatch.delenv("GLIBC_TUNABLES")
    parallel.forkserver()
    assert seen[-1] == "glibc.malloc.hugetlb=1" and "GLIBC_TUNABLES" not in os.environ


def test_a_module_that_fails_to_import_is_left_out_with_a_warning(tmp_path, monkeypatch, capsys):
    """Not the forkserver's end (its own preload catches only ImportError): the others are imported, and the
    warning names the module and its error."""
    from xt28_policy import preload

    (tmp_path / "broken_for_preload.py").write_text("raise RuntimeError('half edited')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "colorsys", raising=False)
    assert preload.load(("broken_for_preload", "colorsys")) == ["broken_for_preload"]
    assert "colorsys" in sys.modules
    assert "xt28 forkserver: broken_for_preload not preloaded: RuntimeError: half edited" in capsys.readouterr().err
