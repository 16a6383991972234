"""scripts/trajectory_digest.py: equal episodes give equal digests, different ones do not."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from xt28_sim.env import Xt28Env

_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "trajectory_digest.py"


def _load():
    spec = importlib.util.spec_from_file_location("trajectory_digest", _SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_digest_is_reproducible_and_tells_episodes_apart():
    digest = _load().episode_digest
    env = Xt28Env(lesson=1, terrain_seed=0)
    try:
        first, n = digest(env, "random", 0, 8)
        again, _ = digest(env, "random", 0, 8)
        other_seed, _ = digest(env, "random", 1, 8)
        classical, _ = digest(env, "classical", 0, 8)
    finally:
        env.close()
    assert n == 8 and len(first) == 64
    assert first == again
    assert len({first, other_seed, classical}) == 3
