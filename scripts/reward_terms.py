"""Where an actor's return goes: for each actor, the mean of every reward term over its steps, its mean speed and
its mean wheel action, and how much its actions change from step to step (the root mean square change per step of
the articulation, piston and wheel actions: a learnt policy's bang-bang actions show there), on a lesson's
evaluation terrain (as ``xt28-evaluate`` drives it), one episode per seed.

The paper's reward multiplies progress by the speed, force and slip factors (docs/specification.md §7), so a policy
that reaches no fewer targets than another can still earn far less: this table says which factor costs it.

    python scripts/reward_terms.py ACTOR [ACTOR ...] [--lesson 1] [--episodes 3]

ACTOR: ``classical``, ``shipped`` or an exported actor (``.pt``), as ``xt28-evaluate`` takes them.
"""

from __future__ import annotations

import argparse

import numpy as np

from xt28_msgs_py.layout import ACTION_ARTICULATION, ACTION_SUSPENSION, ACTION_WHEELS

#: the action's channel groups whose step-to-step change is reported
GROUPS = {"articulation": ACTION_ARTICULATION, "pistons": ACTION_SUSPENSION, "wheels": ACTION_WHEELS}


def actor_terms(spec, lesson: int, seeds: list[int]) -> dict:
    """Means over every step of the episodes ``seeds`` of ``spec`` (a name or path as ``xt28-evaluate`` takes it,
    or an actor: a callable of the observation): each reward term, the speed [m/s] and the wheel action; the root
    mean square change of each group's actions per step (:data:`GROUPS`; over the steps after an episode's first);
    and how each episode ended (reason, normalised return)."""
    from xt28_msgs_py import observation
    from xt28_policy.actor import load_actor
    from xt28_policy.envs import eval_terrain_seed, make_env
    from xt28_sim import constants

    actor = load_actor(spec) if isinstance(spec, str) else spec
    env = make_env(lesson, eval_terrain_seed(lesson), eval_patch=True)
    terms: dict[str, list[float]] = {}
    speed, wheels, ends = [], [], []
    changes = {name: [] for name in GROUPS}
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            done, previous = False, None
            while not done:
                action = np.asarray(actor(obs), dtype=np.float32).reshape(-1)
                wheels.append(float(np.mean(action[constants.ACTION_WHEELS])))
                if previous is not None:
                    for name, where in GROUPS.items():
                        changes[name].extend(((action[where] - previous[where]).astype(float) ** 2).tolist())
                previous = action
                obs, _, terminated, truncated, info = env.step(action)
                speed.append(float(np.linalg.norm(observation.split(obs)["linear_velocity"][:2])))
                for name, value in info["reward_terms"].items():
                    terms.setdefault(name, []).append(float(value))
                done = terminated or truncated
            ends.append((info["reason"], float(info["normalised_return"])))
    finally:
        env.close()
    return dict(terms={k: float(np.mean(v)) for k, v in terms.items()}, speed_mps=float(np.mean(speed)),
                wheel_action=float(np.mean(wheels)), ends=ends,
                action_change={k: float(np.sqrt(np.mean(v))) if v else 0.0 for k, v in changes.items()})


def table(results: dict[str, dict]) -> str:
    """A markdown table: one row per actor."""
    names = list(next(iter(results.values()))["terms"])
    moves = [f"change {g}" for g in GROUPS]
    lines = ["| actor | episodes (end, return) | speed m/s | wheel action | " + " | ".join(names + moves) + " |",
             "|---" * (4 + len(names) + len(moves)) + "|"]
    for spec, r in results.items():
        ends = ", ".join(f"{reason} {ret:.3f}" for reason, ret in r["ends"])
        lines.append(f"| {spec} | {ends} | {r['speed_mps']:.2f} | {r['wheel_action']:.3f} | "
                     + " | ".join([f"{r['terms'][k]:.3f}" for k in names]
                                  + [f"{r['action_change'][g]:.3f}" for g in GROUPS]) + " |")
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
