"""scripts/trajectory_digest.py: equal episodes give equal digests, different ones do not."""

from __future__ import annotations

import numpy as np
from script_helpers import load_script

from xt28_sim.env import Xt28Env


def _load():
    return load_script("trajectory_digest")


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


def test_compare_tolerates_rounding_and_tells_real_changes_and_lengths():
    differs = _load().differs
    rows = np.array([[1.0, 2.0, np.nan], [3.0, 1e6, 0.5]])
    rounded = rows.copy()
    rounded[1, 1] += 1e-4  # 1e-10 of the value: summation-order rounding
    changed = rows.copy()
    changed[1, 2] += 1e-6
    assert differs(rows, rows.copy(), 1e-9) == 0.0  # (NaN padding equal to NaN padding)
    assert differs(rows, rounded, 1e-9) <= 1e-9 < differs(rows, changed, 1e-9)
    assert differs(rows, rows[:1], 1e-9) == float("inf")
    nan_where_a_value_was = rows.copy()
    nan_where_a_value_was[0, 0] = np.nan
    assert differs(rows, nan_where_a_value_was, 1e-9) == float("inf")
