"""How the classical controller's episodes end, for a variant of its configuration: the counts behind
``docs/design_notes.md``, "Classical controller" (``lookahead_min_m``, ``approach_lookahead_m``).

Drives seeds 0..N-1 of one lesson, on its evaluation terrain (as ``xt28-evaluate`` does) or on a training
terrain (``--terrain-seed``), in two processes, and prints the episode ends and, for the episodes that did
not reach their target, how close they came (distance, lateral offset and heading error at the closest).

    python scripts/classical_episodes.py --lesson 4 --episodes 60 [--approach-lookahead 2.0] [--lookahead-min 3.0]
                                         [--approach-distance 4.0] [--terrain-seed N] [--workers 2]
"""

from __future__ import annotations

import argparse
import math
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict


def _episodes(lesson: int, terrain_seed: int | None, config: dict, seeds: list[int]) -> list[tuple]:
    from xt28_policy.classical import ClassicalConfig, ClassicalController
    from xt28_policy.envs import eval_terrain_seed, make_env
    from xt28_sim import episode as E

    env = (make_env(lesson, eval_terrain_seed(lesson), eval_patch=True) if terrain_seed is None
           else make_env(lesson, terrain_seed))
    controller = ClassicalController(ClassicalConfig(**config))
    out = []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            closest = (math.inf, 0.0, 0.0)
            done = False
            while not done:
                obs, _, terminated, truncated, info = env.step(controller(obs))
                done = terminated or truncated
                u = env.unwrapped
                local, psi, d = E.target_in_frame(u.target, u.snapshot.ref_xyz[:2], u.snapshot.yaw)
                if d < closest[0]:
                    closest = (d, float(local[1]), math.degrees(psi))
            out.append((seed, info["reason"], *closest))
    finally:
        env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lesson", type=int, choices=(1, 2, 3, 4), default=4)
    ap.add_argument("--episodes", type=int, default=20, help="seeds 0..N-1")
    ap.add_argument("--terrain-seed", type=int, default=None, help="a training terrain (default: the evaluation one)")
    ap.add_argument("--lookahead-min", type=float, default=None, help="ClassicalConfig.lookahead_min_m [m]")
    ap.add_argument("--approach-lookahead", type=float, default=None, help="ClassicalConfig.approach_lookahead_m [m]")
    ap.add_argument("--approach-distance", type=float, default=None, help="ClassicalConfig.approach_distance_m [m]")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    if args.episodes < 1 or args.workers < 1:
        ap.error(f"--episodes and --workers must be at least 1; got {args.episodes} and {args.workers}")
    from xt28_policy.classical import ClassicalConfig

    given = (("lookahead_min_m", args.lookahead_min), ("approach_lookahead_m", args.approach_lookahead),
             ("approach_distance_m", args.approach_distance))
    config = {k: v for k, v in given if v is not None}
    full = asdict(ClassicalConfig(**config))
    seeds = list(range(args.episodes))
    parts = [seeds[k::args.workers] for k in range(args.workers) if seeds[k::args.workers]]
    with ProcessPoolExecutor(len(parts)) as pool:
        results = sorted(sum(pool.map(_episodes, [args.lesson] * len(parts), [args.terrain_seed] * len(parts),
                                      [config] * len(parts), parts), []))
    terrain = "evaluation terrain" if args.terrain_seed is None else f"terrain seed {args.terrain_seed}"
    print(f"lesson {args.lesson}, {terrain}, seeds 0-{args.episodes - 1}; "
          f"look-ahead min {full['lookahead_min_m']:g} m, "
          f"approach {full['approach_lookahead_m']:g} m within {full['approach_distance_m']:g} m")
    ends = Counter(r[1] for r in results)
    print("ends: " + ", ".join(f"{k} {v}" for k, v in ends.most_common()))
    for seed, reason, d, lateral, heading in results:
        if reason != "target_reached":
            print(f"  seed {seed:>3}: {reason:<15} closest {d:.2f} m "
                  f"(lateral {lateral:+.2f} m, heading {heading:+.1f} deg)")


if __name__ == "__main__":
    main()
