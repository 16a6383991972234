"""Fingerprints of fixed episodes: the check that a speed-up changed nothing.

Drives four fixed episodes (random actions and the classical controller, on
lessons 1 and 3, up to 150 control steps each) and prints a SHA-256 of each
episode's observations, rewards and reward terms, and one of all four.  Run it
before and after a change that should only make the code faster: the digests
must be equal.  Compare on one machine only; numpy's vectorised maths and
PyBullet builds differ between CPUs in the last bit.

A change that reorders floating-point sums (plain numpy instead of a loop that
copies its summation order) changes the digests without changing the
behaviour: ``--save FILE.npz`` keeps the trajectories themselves, and
``--compare FILE.npz`` drives the episodes again and checks every value against
them within ``--tolerance`` (1e-9 relative to the value's size, at least
absolute); exit status 1 when an episode differs by more or in length.

    python scripts/trajectory_digest.py [--steps 150] [--save BEFORE.npz | --compare BEFORE.npz]
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import numpy as np

from xt28_policy.classical import ClassicalController
from xt28_sim.env import Xt28Env


def episode_digest(env: Xt28Env, driver: str, seed: int, steps: int) -> tuple[str, int]:
    """SHA-256 of one episode's observations, rewards and reward terms, and its length in steps."""
    digest, n, _ = episode_trajectory(env, driver, seed, steps)
    return digest, n


def episode_trajectory(env: Xt28Env, driver: str, seed: int, steps: int) -> tuple[str, int, np.ndarray]:
    """(SHA-256, length in steps, the values digested: one float64 row per step, the reset's first)."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    controller = ClassicalController()
    h = hashlib.sha256(obs.tobytes())
    rows = [np.r_[obs.astype(np.float64), np.full(1 + 10, np.nan)]]
    n = 0
    for n in range(1, steps + 1):  # noqa: B007 - n is the episode's length afterwards
        action = rng.uniform(-1.0, 1.0, 14).astype(np.float32) if driver == "random" else controller(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        terms = np.array([reward, *info["reward_terms"].values()], dtype=np.float64)
        h.update(obs.tobytes())
        h.update(terms.tobytes())
        rows.append(np.r_[obs.astype(np.float64), terms, np.full(11 - terms.size, np.nan)])
        if terminated or truncated:
            break
    return h.hexdigest(), n, np.array(rows)


def differs(a: np.ndarray, b: np.ndarray, tolerance: float) -> float:
    """The largest difference of two trajectories relative to max(1, |value|) (inf: other lengths)."""
    if a.shape != b.shape:
        return float("inf")
    both_nan = np.isnan(a) & np.isnan(b)
    d = np.where(both_nan, 0.0, np.abs(a - b) / np.maximum(1.0, np.abs(a)))
    return float(np.nanmax(np.where(np.isnan(d), np.inf, d)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=150, help="control steps per episode at most")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--save", type=Path, help="keep the trajectories in this .npz file")
    group.add_argument("--compare", type=Path, help="compare with the trajectories of a --save file")
    parser.add_argument("--tolerance", type=float, default=1e-9, help="--compare: the largest relative difference")
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps must be at least 1; got {args.steps}")
    before = None
    if args.compare is not None:
        try:
            before = dict(np.load(args.compare))
        except (OSError, ValueError) as e:
            parser.error(f"--compare {args.compare}: not a trajectory file written by --save ({e})")
    total, kept, worst = hashlib.sha256(), {}, 0.0
    for lesson in (1, 3):
        env = Xt28Env(lesson=lesson, terrain_seed=0)
        try:
            for seed, driver in enumerate(("random", "classical")):
                digest, n, rows = episode_trajectory(env, driver, seed, args.steps)
                total.update(digest.encode())
                key = f"lesson{lesson}_{driver}_seed{seed}"
                kept[key] = rows
                line = f"lesson {lesson} {driver:9s} seed {seed}: {n:3d} steps  {digest}"
                if before is not None:
                    d = differs(before[key], rows, args.tolerance) if key in before else float("inf")
                    worst = max(worst, d)
                    line += f"  max rel. difference {d:.1e}"
                print(line)
        finally:
            env.close()
    print(f"all episodes: {total.hexdigest()}")
    if args.save is not None:
        np.savez_compressed(args.save, **kept)
        print(f"trajectories kept in {args.save}")
    if before is not None:
        ok = worst <= args.tolerance
        print(f"{'equal' if ok else 'DIFFERENT'} within {args.tolerance:g} (largest relative difference {worst:.1e})")
        sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
