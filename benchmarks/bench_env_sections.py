"""Where the time of ``Xt28Env.step`` goes: each part of a step timed on its own, lesson 1, random actions, one core.

``benchmarks/bench_env.py`` gives the env's rate against bare physics; this script splits the rest.  Each
section below is a function or PyBullet call wrapped by a timer for the run (a wrapper adds about 0.3 us a
call, so the sections read a little high and the step a little slower than in bench_env.py); the figures are
microseconds per control step, and the share of the whole step.  Indented sections are parts of the one above
them (the PyBullet calls: of the vehicle's step, and of the env's measuring).  Where the sub-step loop runs
compiled inside ``stepSimulation`` (``xt28_sim.native``; ``XT28_SUBSTEPS=python`` times the Python loop), its
own clock's share is shown under the physics and counted as the env's.

    python benchmarks/bench_env_sections.py [--steps 3000]
"""

from __future__ import annotations

import argparse
import os
import time
import types
from collections import Counter

import numpy as np
import pybullet

from xt28_sim import env as env_module
from xt28_sim import native
from xt28_sim import vehicle as vehicle_module
from xt28_sim.env import Xt28Env

#: the compiled sub-step loop's own time inside stepSimulation (xt28_sim.native; it keeps the sum itself)
PLUGIN = "compiled sub-step loop, inside it"
#: (owner, attribute, label, depth): the sections, in the order printed
SECTIONS = (
    ("vehicle", "Vehicle.step", "vehicle step (the sub-step loop)", 1),
    ("pb", "stepSimulation", "physics (stepSimulation)", 2),
    (None, None, PLUGIN, 3),
    ("vehicle", "Vehicle._sense", "sensing at each sub-step", 2),
    ("pb", "getContactPoints", "getContactPoints", 3),
    ("pb", "getLinkStates", "getLinkStates", 3),
    ("pb", "getJointStates", "getJointStates", 2),
    ("vehicle", "Vehicle._suspension_torques", "suspension law", 2),
    ("pb", "setJointMotorControlArray", "motor commands", 2),
    ("vehicle", "_actuator_power", "actuator power", 2),
    ("vehicle", "Vehicle._end_period", "joint readings kept", 2),
    ("vehicle", "Vehicle.set_action", "action -> targets", 1),
    ("env", "Xt28Env._measure", "measuring (snapshot)", 1),
    ("env", "Terrain.height_at", "height query (641 points)", 2),
    ("vehicle", "Vehicle.base_frame", "base frame", 2),
    ("vehicle", "Vehicle.take_wheel_readings", "wheel readings' means", 2),
    ("env", "sensors.heightmap_points", "height map points", 2),
    ("env", "sensors.is_sidewall", "sidewall test", 2),
    ("env", "Xt28Env._observe", "observation", 1),
    ("env", "rewards.compute", "reward", 1),
    ("env", "Xt28Env._end_reason", "end checks", 1),
)


def _wrap(owner, name: str, label: str, seconds: Counter, calls: Counter) -> None:
    function = getattr(owner, name)
    clock = time.perf_counter

    def timed(*args, **kwargs):
        t = clock()
        try:
            return function(*args, **kwargs)
        finally:
            seconds[label] += clock() - t
            calls[label] += 1

    setattr(owner, name, timed)


def run(steps: int, seed: int = 0) -> tuple[float, Counter, Counter]:
    """Seconds of ``steps`` env steps (resets left out) and the seconds and calls of each section."""
    seconds, calls = Counter(), Counter()
    timed_pybullet = types.SimpleNamespace(**vars(pybullet))  # (installed in the vehicle module only)
    roots = {"pb": timed_pybullet, "vehicle": vehicle_module, "env": env_module}
    for root, path, label, _ in SECTIONS:
        if root is None:  # (not a wrapper: PLUGIN)
            continue
        *owners, name = path.split(".")
        owner = roots[root]
        for attribute in owners:
            owner = getattr(owner, attribute)
        _wrap(owner, name, label, seconds, calls)
    vehicle_module.p = timed_pybullet
    env = Xt28Env(lesson=1, terrain_seed=seed)
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(steps, 14)).astype(np.float32)
    env.reset(seed=seed)
    seconds.clear()
    calls.clear()
    total = 0.0
    for a in actions:
        before = env.vehicle.compiled_loop_seconds
        t = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        total += time.perf_counter() - t
        seconds[PLUGIN] += env.vehicle.compiled_loop_seconds - before
        if terminated or truncated:
            kept, kept_calls = seconds.copy(), calls.copy()
            env.reset()
            seconds.clear(), calls.clear()
            seconds.update(kept), calls.update(kept_calls)
    env.close()
    return total, seconds, calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="control steps")
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps must be at least 1; got {args.steps}")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    total, seconds, calls = run(args.steps)
    step_us = 1e6 * total / args.steps
    loop = "compiled" if native.library() is not None else "Python"
    print(f"lesson 1, the {loop} sub-step loop, {args.steps} steps of random actions: {step_us:.0f} us a step "
          f"({args.steps / total:.0f} steps/s with the timers)")
    print(f"{'section':<44} {'us/step':>8} {'share':>7} {'calls/step':>11}")
    for _, _, label, depth in SECTIONS:
        us = 1e6 * seconds[label] / args.steps
        name = "  " * (depth - 1) + label
        per_step = "-" if label == PLUGIN else f"{calls[label] / args.steps:.1f}"  # (its own clock: no calls counted)
        print(f"{name:<44} {us:>8.1f} {100 * us / step_us:>6.1f}% {per_step:>11}")
    physics = 1e6 * (seconds["physics (stepSimulation)"] - seconds[PLUGIN]) / args.steps  # (the plugin's is the env's)
    vehicle = 1e6 * seconds["vehicle step (the sub-step loop)"] / args.steps
    print(f"the vehicle's step alone against its physics: {100 * physics / vehicle:.1f} %; the whole step: "
          f"{100 * physics / step_us:.1f} % (bench_env.py measures the latter without timers)")


if __name__ == "__main__":
    main()
