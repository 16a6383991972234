"""How the classical controller's episodes end, for a variant of its configuration: the counts behind
``docs/design_notes.md``, "Classical controller" (``lookahead_min_m``, ``approach_lookahead_m``,
``blocked_speed_mps``, ``avoid_range_m``).

Drives seeds 0..N-1 of one lesson, on its evaluation terrain (as ``xt28-evaluate`` does) or on a training
terrain (``--terrain-seed``), in two processes, and prints the episode ends and, for the episodes that did
not reach their target, how close they came (distance, lateral offset and heading error at the closest).
``--boulders 0,1,2`` drives the boulders experiment's 40 starts and targets instead, on the experiment's
terrain built with each of those seeds (the experiment's own is seed 3: tune on others).

    python scripts/classical_episodes.py --lesson 4 --episodes 60 [--approach-lookahead 2.0] [--lookahead-min 3.0]
                                         [--approach-distance 4.0] [--terrain-seed N] [--workers 2]
    python scripts/classical_episodes.py --boulders 0,1,2,4,5,6 [--set blocked_speed_mps=0.3 ...]

``--set FIELD=VALUE`` (repeatable) sets any ``ClassicalConfig`` field, VALUE as JSON (``avoid_range_m=[0,7.25]``).
"""

from __future__ import annotations

import argparse
import json
import math
from collections import Counter
from concurrent.futures import ProcessPoolExecutor


def _episodes(lesson: int, terrain_seed: int | None, config: dict, seeds: list[int],
              boulders: int | None = None) -> list[tuple]:
    from xt28_policy.classical import ClassicalController, config_from_dict
    from xt28_policy.envs import eval_terrain_seed, make_env
    from xt28_sim import episode

    if boulders is not None:
        from xt28_policy.experiments import common, obstacles

        spec, poses = obstacles.episodes("boulders", f"boulders:{boulders}")
        env = common.make_env(spec)
    else:
        env = (make_env(lesson, eval_terrain_seed(lesson), eval_patch=True) if terrain_seed is None
               else make_env(lesson, terrain_seed))
    controller = ClassicalController(config_from_dict(config, "--set"))
    out = []
    try:
        for seed in seeds:
            closest = [math.inf, 0.0, 0.0]

            def track(env, info, closest=closest) -> None:
                u = env.unwrapped
                local, psi, d = episode.target_in_frame(u.target, u.snapshot.ref_xyz[:2], u.snapshot.yaw)
                if d < closest[0]:
                    closest[:] = (d, float(local[1]), math.degrees(psi))

            if boulders is not None:  # as the experiment drives them (a start past a limit turned, etc.)
                reason = common.rollout(env, controller, poses[seed], track).reason
            else:
                obs, _ = env.reset(seed=seed)
                done = False
                while not done:
                    obs, _, terminated, truncated, info = env.step(controller(obs))
                    done = terminated or truncated
                    track(env, info)
                reason = info["reason"]
            out.append((boulders, seed, reason, *closest))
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
    ap.add_argument("--boulders", type=_seed_list, default=None, metavar="SEEDS",
                    help="comma-separated seeds of the boulders experiment's terrain: its 40 episodes on each")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a ClassicalConfig field, VALUE as JSON (repeatable)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    if args.episodes < 1 or args.workers < 1:
        ap.error(f"--episodes and --workers must be at least 1; got {args.episodes} and {args.workers}")
    from xt28_policy.classical import config_dict, config_from_dict

    given = (("lookahead_min_m", args.lookahead_min), ("approach_lookahead_m", args.approach_lookahead),
             ("approach_distance_m", args.approach_distance))
    config = {k: v for k, v in given if v is not None}
    for item in args.set:
        field, eq, value = item.partition("=")
        if not eq:
            ap.error(f"--set {item!r:.80}: expected FIELD=VALUE")
        try:
            config[field] = json.loads(value)
        except json.JSONDecodeError:
            ap.error(f"--set {item!r:.80}: VALUE must be JSON (a number, true/false or a list), e.g. {field}=0.3")
    try:
        full = config_dict(config_from_dict(config, "--set"))
    except ValueError as exc:
        ap.error(str(exc))
    if args.boulders is not None:
        from xt28_policy.experiments.obstacles import FULL

        jobs = [(b, list(range(FULL.n_episodes))[k::args.workers]) for b in args.boulders for k in range(args.workers)]
    else:
        jobs = [(None, list(range(args.episodes))[k::args.workers]) for k in range(args.workers)]
    jobs = [(b, part) for b, part in jobs if part]
    with ProcessPoolExecutor(min(args.workers, len(jobs))) as pool:
        results = sorted(sum(pool.map(_episodes, [args.lesson] * len(jobs), [args.terrain_seed] * len(jobs),
                                      [config] * len(jobs), [part for _, part in jobs], [b for b, _ in jobs]), []),
                         key=lambda r: (r[0] or 0, r[1]))
    changed = {k: v for k, v in full.items() if k in config}
    if args.boulders is not None:
        print(f"boulders experiment, terrain seeds {','.join(map(str, args.boulders))}, "
              f"{len(results)} episodes; config {changed or 'defaults'}")
        print("reached per terrain: " + ", ".join(
            f"{b}: {sum(r[2] == 'target_reached' for r in results if r[0] == b)}" for b in args.boulders))
    else:
        terrain = "evaluation terrain" if args.terrain_seed is None else f"terrain seed {args.terrain_seed}"
        print(f"lesson {args.lesson}, {terrain}, seeds 0-{args.episodes - 1}; "
              f"look-ahead min {full['lookahead_min_m']:g} m, "
              f"approach {full['approach_lookahead_m']:g} m within {full['approach_distance_m']:g} m; "
              f"config {changed or 'defaults'}")
    ends = Counter(r[2] for r in results)
    reached = ends.get("target_reached", 0)
    print(f"reached {reached} of {len(results)} ({100.0 * reached / len(results):.1f} %); ends: "
          + ", ".join(f"{k} {v}" for k, v in ends.most_common()))
    for boulders, seed, reason, d, lateral, heading in results:
        if reason != "target_reached":
            where = "seed" if boulders is None else f"terrain {boulders} episode"
            print(f"  {where} {seed:>3}: {reason:<15} closest {d:.2f} m "
                  f"(lateral {lateral:+.2f} m, heading {heading:+.1f} deg)")


def _seed_list(text: str) -> list[int]:
    try:
        seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integer seeds (0,1,2); got {text!r:.60}") from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"expected seeds >= 0; got {text!r:.60}")
    return seeds


if __name__ == "__main__":
    main()
