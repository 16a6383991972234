"""Fingerprints of fixed episodes: the check that a speed-up changed nothing.

Drives four fixed episodes (random actions and the classical controller, on
lessons 1 and 3, up to 150 control steps each) and prints a SHA-256 of each
episode's observations, rewards and reward terms, and one of all four.  Run it
before and after a change that should only make the code faster: the digests
must be equal.  Compare on one machine only; numpy's vectorised maths and
PyBullet builds differ between CPUs in the last bit.

    python scripts/trajectory_digest.py [--steps 150]
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from xt28_policy.classical import ClassicalController
from xt28_sim.env import Xt28Env


def episode_digest(env: Xt28Env, driver: str, seed: int, steps: int) -> tuple[str, int]:
    """SHA-256 of one episode's observations, rewards and reward terms, and its length in steps."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    controller = ClassicalController()
    h = hashlib.sha256(obs.tobytes())
    n = 0
    for n in range(1, steps + 1):  # noqa: B007 - n is the episode's length afterwards
        action = rng.uniform(-1.0, 1.0, 14).astype(np.float32) if driver == "random" else controller(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        h.update(obs.tobytes())
        h.update(np.array([reward, *info["reward_terms"].values()], dtype=np.float64).tobytes())
        if terminated or truncated:
            break
    return h.hexdigest(), n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=150, help="control steps per episode at most")
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps must be at least 1; got {args.steps}")
    total = hashlib.sha256()
    for lesson in (1, 3):
        env = Xt28Env(lesson=lesson, terrain_seed=0)
        try:
            for seed, driver in enumerate(("random", "classical")):
                digest, n = episode_digest(env, driver, seed, args.steps)
                total.update(digest.encode())
                print(f"lesson {lesson} {driver:9s} seed {seed}: {n:3d} steps  {digest}")
        finally:
            env.close()
    print(f"all episodes: {total.hexdigest()}")


if __name__ == "__main__":
    main()
