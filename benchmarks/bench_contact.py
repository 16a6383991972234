"""Wheel-ground contact quality, per scenario, under the classical controller.

A model is believed when its physical quantities are right while driving on rough
ground, not only at rest.  For each scenario this drives the classical controller
(or holds still, for ``flat rest``) and prints, over all control steps:

  zero%     share of wheel readings with zero normal load
  slip      |longitudinal slip| of wheels in contact: mean and p95 [%]
            (steps faster than 0.2 m/s, where slip is well conditioned)
  alpha     mean |slip angle| of wheels in contact [deg]
  ld std    per-wheel load std over time (load / weight), mean over the wheels
  max/st    the largest load over the wheel's static load
  sum dev   the largest |sum of loads - 1| over the steps
  r_slip_par, r_slip_perp, r_forces  the reward factors, means over the steps
  env/s     Xt28Env.step rate (control steps per wall second, one core) and
  bare/s    the rate of stepSimulation alone, timed inside the same run (without the compiled sub-step
            loop's own time there: xt28_sim.native)
  episode ends   how the episodes ended

Scenarios: flat rest (10 s, torque 0, pistons held); flat ground at 0.5 and
1.0 m/s; lesson-1 Perlin ground at 0.5 m/s; the 1 m Gaussian bump (the bump
experiment's path); even 18 and 27 deg planes (four headings: up, across
either way, down); lesson 1 with 10 t on the bunk.

    python benchmarks/bench_contact.py [--episodes 3] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, replace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_env import _TimedPyBullet  # noqa: E402  (the same timed stepSimulation as the env benchmark)

from xt28_policy.classical import ClassicalConfig, ClassicalController  # noqa: E402
from xt28_policy.experiments.common import build_terrain  # noqa: E402
from xt28_sim import constants  # noqa: E402
from xt28_sim import vehicle as vehicle_module  # noqa: E402
from xt28_sim.env import Xt28Env  # noqa: E402
from xt28_sim.episode import Pose2D  # noqa: E402

SLIP_MIN_SPEED_MPS = 0.2


@dataclass(frozen=True)
class Scenario:
    """One row: the env to build, how to drive and where."""

    name: str
    terrain: str | None = None  # build_terrain key; None: the lesson's own terrain
    lesson: int = 1
    load_kg: float = 0.0
    speed_mps: float | None = None  # cruise speed of the classical controller; None: hold still
    max_steps: int = 300
    headings: tuple[float, ...] = ()  # start headings; the target is 20 m ahead along each
    start_xy: tuple[float, float] | None = None  # a fixed start; None: the env's own sampling


Y_BUMP = -0.5 * constants.TRACK_WIDTH_M
SCENARIOS = (
    Scenario("flat rest", terrain="plane:0", speed_mps=None, max_steps=120, headings=(0.0,), start_xy=(0.0, 0.0)),
    Scenario("flat 0.5 m/s", terrain="plane:0", speed_mps=0.5, headings=(0.0,), start_xy=(-10.0, 0.0)),
    Scenario("flat 1.0 m/s", terrain="plane:0", speed_mps=1.0, headings=(0.0,), start_xy=(-10.0, 0.0)),
    Scenario("perlin 0.5 m/s", lesson=1, speed_mps=0.5),
    Scenario("bump 1 m", terrain="bump:1", speed_mps=0.76, max_steps=500, headings=(0.0,), start_xy=(-10.0, Y_BUMP)),
    Scenario("plane 18 deg", terrain="plane:18", speed_mps=0.76,
             headings=(0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi), start_xy=(0.0, 0.0)),
    Scenario("plane 27 deg", terrain="plane:27", speed_mps=0.76,
             headings=(0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi), start_xy=(0.0, 0.0)),
    Scenario("perlin 10 t load", lesson=1, load_kg=constants.MAX_BUNK_LOAD_KG, speed_mps=0.5),
)


def _hold_action(env: Xt28Env) -> np.ndarray:
    """The suspension held as it is (its servo references), articulation straight, zero wheel torque."""
    a = env.hold_action()
    a[constants.ACTION_ARTICULATION] = 0.0
    return a


def run(sc: Scenario, episodes: int, seed: int = 0) -> dict:
    terrain = build_terrain(sc.terrain) if sc.terrain else None
    env = Xt28Env(lesson=sc.lesson, terrain=terrain, load_kg=sc.load_kg, max_steps=sc.max_steps, terrain_seed=seed)
    timed = _TimedPyBullet()
    vehicle_module.p = timed
    ctrl = ClassicalController(replace(ClassicalConfig(), cruise_speed_mps=sc.speed_mps or 0.0))
    static = env.vehicle.static_loads if hasattr(env.vehicle, "static_loads") else None
    loads, slips, alphas, speeds, terms = [], [], [], [], []
    step_time = 0.0
    physics = 0.0
    starts = []
    reasons: dict[str, int] = {}
    if sc.start_xy is not None:
        x, y = sc.start_xy
        starts = [(Pose2D(x, y, h), Pose2D(x + 20 * math.cos(h), y + 20 * math.sin(h), h)) for h in sc.headings]
    n_episodes = len(starts) or episodes
    try:
        for k in range(n_episodes):
            options = {"start": starts[k][0], "target": starts[k][1]} if starts else None
            obs, _ = env.reset(seed=seed + k, options=options)
            timed.seconds = 0.0
            ep_loads = []
            hold = _hold_action(env)
            while True:
                action = ctrl(obs) if sc.speed_mps is not None else hold
                before = env.vehicle.compiled_loop_seconds
                t = time.perf_counter()
                obs, _, terminated, truncated, info = env.step(action)
                step_time += time.perf_counter() - t
                timed.seconds -= env.vehicle.compiled_loop_seconds - before  # (the compiled loop: the env's time)
                snap = env.snapshot
                ep_loads.append(snap.wheel_load.copy())
                slips.append(snap.slip.copy())
                alphas.append(snap.slip_angle.copy())
                speeds.append(snap.speed)
                terms.append([info["reward_terms"][n] for n in ("r_slip_par", "r_slip_perp", "r_forces")])
                if terminated or truncated:
                    reasons[info["reason"]] = reasons.get(info["reason"], 0) + 1
                    break
            physics += timed.seconds
            loads.append(np.asarray(ep_loads))
    finally:
        vehicle_module.p = __import__("pybullet")
        env.close()
    steps = len(speeds)
    all_loads = np.concatenate(loads)
    slips, alphas, speeds, terms = np.asarray(slips), np.asarray(alphas), np.asarray(speeds), np.asarray(terms)
    contact = all_loads > 0.0
    moving = (speeds > SLIP_MIN_SPEED_MPS)[:, None] & contact
    slip_c = np.abs(slips[moving]) if moving.any() else np.zeros(1)
    if static is None:  # the level static split of the old model (docs/specification.md §2)
        static = np.array([0.214, 0.214, 0.168, 0.168, 0.117, 0.117])
    return {
        "name": sc.name,
        "steps": steps,
        "zero": 100.0 * float(np.mean(~contact)),
        "slip_mean": 100.0 * float(np.mean(slip_c)),
        "slip_p95": 100.0 * float(np.percentile(slip_c, 95)),
        "alpha": float(np.degrees(np.mean(np.abs(alphas[contact])))) if contact.any() else 0.0,
        "load_std": float(np.mean([ep.std(axis=0).mean() for ep in loads])),
        "max_static": float(np.max(all_loads / np.asarray(static))),
        "sum_dev": float(np.max(np.abs(all_loads.sum(axis=1) - 1.0))),
        "r_slip_par": float(terms[:, 0].mean()),
        "r_slip_perp": float(terms[:, 1].mean()),
        "r_forces": float(terms[:, 2].mean()),
        "env": steps / step_time,
        "bare": steps / physics if physics > 0 else float("nan"),
        "ends": " ".join(f"{k}:{n}" for k, n in sorted(reasons.items())),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3, help="episodes of the scenarios without fixed starts")
    parser.add_argument("--only", nargs="*", default=None, help="run only these scenarios (names as printed)")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    names = [s.name for s in SCENARIOS]
    chosen = SCENARIOS if not args.only else tuple(s for s in SCENARIOS if s.name in args.only)
    if args.only and len(chosen) != len(args.only):
        parser.error(f"--only: unknown scenario among {args.only}; known: {names}")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    head = (f"{'scenario':<17}{'steps':>6}{'zero%':>7}{'slip%':>7}{'p95%':>7}{'alpha':>7}{'ld std':>8}"
            f"{'max/st':>7}{'sumdev':>8}{'r_sl_par':>9}{'r_sl_perp':>10}{'r_forces':>9}{'env/s':>7}{'bare/s':>7}"
            f"{'env/bare':>9}  episode ends")
    print(head)
    for sc in chosen:
        r = run(sc, args.episodes)
        print(f"{r['name']:<17}{r['steps']:>6}{r['zero']:>7.2f}{r['slip_mean']:>7.2f}{r['slip_p95']:>7.2f}"
              f"{r['alpha']:>7.2f}{r['load_std']:>8.4f}{r['max_static']:>7.2f}{r['sum_dev']:>8.4f}"
              f"{r['r_slip_par']:>9.3f}{r['r_slip_perp']:>10.3f}{r['r_forces']:>9.3f}{r['env']:>7.0f}"
              f"{r['bare']:>7.0f}{100 * r['env'] / r['bare'] if r['bare'] else 0:>8.1f}%  {r['ends']}", flush=True)


if __name__ == "__main__":
    main()
