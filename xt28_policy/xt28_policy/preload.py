"""What the package's forkserver imports once, so that each local worker process forked from it starts with these
imported (``xt28_policy.parallel.forkserver``): torch alone is 2-3 CPU-s a process.

A module that fails to import here, whatever the error, is left out with a one-line warning: multiprocessing's
server catches only ImportError, and any other error would end it and with it every pool of the process.
"""

from __future__ import annotations

import importlib
import sys

#: the episode and evaluation workers', the training envs' subprocesses' and the demonstrations' collectors' imports
MODULES = ("torch", "stable_baselines3", "xt28_sim.env", "xt28_policy.envs", "xt28_policy.evaluate",
           "xt28_policy.experiments.common", "xt28_policy.imitation")


def load(modules: tuple[str, ...] = MODULES) -> list[str]:
    """Import ``modules``; those that failed (each said on stderr)."""
    failed = []
    for name in modules:
        try:
            importlib.import_module(name)
        except Exception as e:  # (the workers import it themselves, and meet the error there)
            print(f"xt28 forkserver: {name} not preloaded: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
            failed.append(name)
    return failed


load()
