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
    assert set(names) <= set(parallel.FORKSERVER_PRELOAD)
