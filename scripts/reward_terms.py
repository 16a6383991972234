"""Where an actor's return goes: for each actor, the mean of every reward term over its steps, its mean speed and
its mean wheel action, on a lesson's evaluation terrain (as ``xt28-evaluate`` drives it), one episode per seed.

The paper's reward multiplies progress by the speed, force and slip factors (docs/specification.md §7), so a policy
that reaches no fewer targets than another can still earn far less: this table says which factor costs it.

    python scripts/reward_terms.py ACTOR [ACTOR ...] [--lesson 1] [--episodes 3]

ACTOR: ``classical``, ``shipped`` or an exported actor (``.pt``), as ``xt28-evaluate`` takes them.
"""

from __future__ import annotations

import argparse

import numpy as np


def actor_terms(spec: str, lesson: int, seeds: list[int]) -> dict:
    """Means over every step of the episodes ``seeds`` of ``spec``: each reward term, the speed [m/s] and the wheel
    action; and how each episode ended (reason, normalised return)."""
    from xt28_msgs_py import observation
    from xt28_policy.actor import load_actor
    from xt28_policy.envs import eval_terrain_seed, make_env
    from xt28_sim import constants

    actor = load_actor(spec)
    env = make_env(lesson, eval_terrain_seed(lesson), eval_patch=True)
    terms: dict[str, list[float]] = {}
    speed, wheels, ends = [], [], []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            done = False
            while not done:
                action = np.asarray(actor(obs), dtype=np.float32).reshape(-1)
                wheels.append(float(np.mean(action[constants.ACTION_WHEELS])))
                obs, _, terminated, truncated, info = env.step(action)
                speed.append(float(np.linalg.norm(observation.split(obs)["linear_velocity"][:2])))
                for name, value in info["reward_terms"].items():
                    terms.setdefault(name, []).append(float(value))
                done = terminated or truncated
            ends.append((info["reason"], float(info["normalised_return"])))
    finally:
        env.close()
    return dict(terms={k: float(np.mean(v)) for k, v in terms.items()}, speed_mps=float(np.mean(speed)),
                wheel_action=float(np.mean(wheels)), ends=ends)


def table(results: dict[str, dict]) -> str:
    """A markdown table: one row per actor."""
    names = list(next(iter(results.values()))["terms"])
    lines = ["| actor | episodes (end, return) | speed m/s | wheel action | " + " | ".join(names) + " |",
             "|---" * (4 + len(names)) + "|"]
    for spec, r in results.items():
        ends = ", ".join(f"{reason} {ret:.3f}" for reason, ret in r["ends"])
        lines.append(f"| {spec} | {ends} | {r['speed_mps']:.2f} | {r['wheel_action']:.3f} | "
                     + " | ".join(f"{r['terms'][k]:.3f}" for k in names) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("actors", nargs="+", help="classical, shipped or an exported actor (.pt)")
    p.add_argument("--lesson", type=int, default=1, choices=(1, 2, 3, 4))
    p.add_argument("--episodes", type=int, default=3, help="seeds 0..N-1 (default 3)")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error(f"--episodes must be >= 1, got {a.episodes}")
    seeds = list(range(a.episodes))
    print(table({spec: actor_terms(spec, a.lesson, seeds) for spec in a.actors}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
