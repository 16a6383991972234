"""Speed of Xt28Env.step with random actions on one core, against the bare physics of the same model.

For lessons 1 and 3 it runs episodes of random actions and reports
  * env rate: control steps per wall second of ``Xt28Env.step`` (resets excluded),
  * bare physics rate: control steps per second of ``stepSimulation`` alone
    (5 sub-steps per control step), timed inside the same run, on the same
    states, so the ratio is the share of the step that is physics (where the
    compiled sub-step loop runs inside ``stepSimulation``, ``xt28_sim.native``,
    the time it reports spending there counts as the env's, not the physics'),
  * the ratio env / bare (target >= 75 %), and the process's resident memory
    (target < 400 MB),
  * the wall time of making the env (its terrain, height field and vehicle) in
    a new process, of making it again there after the first was closed (its
    world kept for reuse, ``xt28_sim.world.open_world``), and the mean time of
    a reset (a new vehicle body, the episode's boulders, the settling), each in
    seconds.

Each lesson is run ``--repeats`` times over the same episodes (same seeds, so
the same work); the figures are the medians of the runs, since this machine's
scheduling pauses (tens of ms, about twice a second) land at random in the
physics or in the Python around it.  The ratio's range over the runs is
printed beside it.  Each lesson runs in a fresh process on the same core, and
its memory is read after its first run: what one env process holds.

    python benchmarks/bench_env.py [--steps 3000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
import types
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import psutil
import pybullet

from xt28_sim import native
from xt28_sim import vehicle as vehicle_module
from xt28_sim.env import Xt28Env


class _TimedPyBullet(types.SimpleNamespace):
    """pybullet's functions, with stepSimulation timed (installed in the vehicle module only).

    A namespace holding the module's own attributes, so that every other call
    the vehicle makes costs what it costs with the module itself.
    """

    def __init__(self):
        super().__init__(**vars(pybullet))
        self.seconds = 0.0
        step = pybullet.stepSimulation
        clock = time.perf_counter

        def timed_step(**kwargs):
            t = clock()
            step(**kwargs)
            self.seconds += clock() - t

        self.stepSimulation = timed_step


def run(lesson: int, steps: int, seed: int = 0) -> dict:
    t = time.perf_counter()
    env = Xt28Env(lesson=lesson, terrain_seed=seed)
    make_s = time.perf_counter() - t
    timed = _TimedPyBullet()
    vehicle_module.p = timed
    try:
        rng = np.random.default_rng(seed)
        actions = rng.uniform(-1, 1, size=(steps, 14)).astype(np.float32)
        env.reset(seed=seed)
        timed.seconds = 0.0
        step_time = 0.0
        resets, reset_s = 0, 0.0
        in_plugin = 0.0  # the compiled sub-step loop's time inside stepSimulation
        for a in actions:
            before = env.vehicle.compiled_loop_seconds
            t = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(a)
            step_time += time.perf_counter() - t
            in_plugin += env.vehicle.compiled_loop_seconds - before
            if terminated or truncated:
                physics = timed.seconds
                t = time.perf_counter()
                env.reset()
                reset_s += time.perf_counter() - t
                timed.seconds = physics  # settling physics is not part of step()
                resets += 1
        rss_mb = psutil.Process(os.getpid()).memory_info().rss / 2**20
        return {
            "lesson": lesson,
            "env_steps_per_s": steps / step_time,
            "bare_steps_per_s": steps / (timed.seconds - in_plugin),
            "ratio": (timed.seconds - in_plugin) / step_time,
            "episodes": resets,
            "rss_mb": rss_mb,
            "make_s": make_s,
            "reset_s": reset_s / resets if resets else float("nan"),
        }
    finally:
        vehicle_module.p = pybullet
        env.close()


def run_repeated(lesson: int, steps: int, repeats: int) -> list[dict]:
    return [run(lesson, steps) for _ in range(repeats)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="control steps per lesson and run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per lesson (the same episodes each time)")
    args = parser.parse_args()
    if args.steps < 1 or args.repeats < 1:
        parser.error(f"--steps and --repeats must be at least 1; got {args.steps} and {args.repeats}")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    loop = "compiled (xt28_sim.native)" if native.library() is not None else "Python"
    print(f"median of {args.repeats} runs of {args.steps} steps; env/bare range in brackets; the {loop} sub-step loop"
          f" ({native.MODE_ENV}={native.mode()})")
    print(
        f"{'lesson':>6} {'env steps/s':>12} {'bare physics steps/s':>21} {'env/bare':>9} {'(range)':>13} {'RSS MB':>7}"
        f" {'make s':>7} {'again s':>8} {'reset s':>8}"
    )
    for lesson in (1, 3):
        # each lesson in a fresh process (on the same core), so that its memory is one env's
        with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
            runs = pool.submit(run_repeated, lesson, args.steps, args.repeats).result()
        med = {k: float(np.median([r[k] for r in runs]))
               for k in ("env_steps_per_s", "bare_steps_per_s", "ratio", "reset_s")}
        again = float(np.median([r["make_s"] for r in runs[1:]])) if len(runs) > 1 else float("nan")
        lo, hi = min(r["ratio"] for r in runs), max(r["ratio"] for r in runs)
        print(
            f"{lesson:>6} {med['env_steps_per_s']:>12.0f} {med['bare_steps_per_s']:>21.0f} "
            f"{100 * med['ratio']:>8.1f}% {f'({100 * lo:.1f}-{100 * hi:.1f})':>13} "
            f"{runs[0]['rss_mb']:>7.0f}"  # after the lesson's first env: what one env process holds
            f" {runs[0]['make_s']:>7.2f} {again:>8.3f} {med['reset_s']:>8.3f}"
        )


if __name__ == "__main__":
    main()
