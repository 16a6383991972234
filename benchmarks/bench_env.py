"""Speed of Xt28Env.step with random actions on one core, against the bare physics of the same model.

For lessons 1 and 3 it runs episodes of random actions and reports
  * env rate: control steps per wall second of ``Xt28Env.step`` (resets excluded),
  * bare physics rate: control steps per second of ``stepSimulation`` alone
    (5 sub-steps per control step), timed inside the same run, on the same
    states, so the ratio is the share of the step that is physics,
  * the ratio env / bare (target >= 75 %), and the process's resident memory
    (target < 400 MB).

    python benchmarks/bench_env.py [--steps 3000]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import psutil
import pybullet

from xt28_sim import vehicle as vehicle_module
from xt28_sim.env import Xt28Env


class _TimedPyBullet:
    """pybullet, with stepSimulation timed (installed in the vehicle module only)."""

    def __init__(self):
        self.seconds = 0.0

    def stepSimulation(self, **kwargs):  # noqa: N802 - pybullet's name
        t = time.perf_counter()
        pybullet.stepSimulation(**kwargs)
        self.seconds += time.perf_counter() - t

    def __getattr__(self, name):
        return getattr(pybullet, name)


def run(lesson: int, steps: int, seed: int = 0) -> dict:
    env = Xt28Env(lesson=lesson, terrain_seed=seed)
    timed = _TimedPyBullet()
    vehicle_module.p = timed
    try:
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-1, 1, size=(steps, 14)).astype(np.float32)
        env.reset(seed=seed)
        timed.seconds = 0.0
        step_time = 0.0
        resets = 0
        for a in actions:
            t = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(a)
            step_time += time.perf_counter() - t
            if terminated or truncated:
                physics = timed.seconds
                env.reset()
                timed.seconds = physics  # settling physics is not part of step()
                resets += 1
        rss_mb = psutil.Process(os.getpid()).memory_info().rss / 2**20
        return {
            "lesson": lesson,
            "env_steps_per_s": steps / step_time,
            "bare_steps_per_s": steps / timed.seconds,
            "ratio": timed.seconds / step_time,
            "episodes": resets,
            "rss_mb": rss_mb,
        }
    finally:
        vehicle_module.p = pybullet
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="control steps per lesson")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    print(f"{'lesson':>6} {'env steps/s':>12} {'bare physics steps/s':>21} {'env/bare':>9} {'RSS MB':>7}")
    for lesson in (1, 3):
        r = run(lesson, args.steps)
        print(
            f"{r['lesson']:>6} {r['env_steps_per_s']:>12.0f} {r['bare_steps_per_s']:>21.0f} "
            f"{100 * r['ratio']:>8.0f}% {r['rss_mb']:>7.0f}"
        )


if __name__ == "__main__":
    main()
