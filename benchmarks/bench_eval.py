"""Wall time of a training run's evaluation: the lesson's evaluation episodes in the trainer's process against
split over worker processes (``xt28-train --eval-workers``), with the same episodes either way.

The network is the shipped policy's (a residual on the classical controller, so its episodes are full-length
drives to the target, as a trained network's are); the episodes are those of
``xt28_policy.evaluate.network_episodes``, each worker process started anew, as in training.  It prints the
wall time of each way, the speed-up, and whether the episodes were equal.  A worker count given twice
(``--workers 1 2 2``) times a training's later evaluations: the first pool also starts the forkserver, which
imports torch and the env once (``xt28_policy.parallel.forkserver``); the later pools' workers are forked from it.

    python benchmarks/bench_eval.py [--lesson 1] [--episodes 20] [--workers 1 2]
"""

from __future__ import annotations

import argparse
import time

import torch

from xt28_policy.actor import SHIPPED_POLICY
from xt28_policy.envs import eval_terrain_seed
from xt28_policy.evaluate import network_episodes
from xt28_policy.export import NETWORK_KEYS, load_exported


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--lesson", type=int, default=1, choices=(1, 2, 3, 4))
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    a = p.parse_args()
    torch.set_num_threads(1)
    shipped = load_exported(SHIPPED_POLICY)
    network = {k: tuple(v) if isinstance(v, list) else v for k, v in shipped.metadata["network"].items()
               if k in NETWORK_KEYS}
    state = shipped.module.state_dict()
    residual = {k: shipped.metadata.get(k) for k in ("residual", "residual_channels", "residual_on",
                                                      "classical_config")}
    ts, seeds = eval_terrain_seed(a.lesson), list(range(a.episodes))
    first, timings = None, []
    for n in a.workers:
        t = time.perf_counter()
        episodes = network_episodes(network, state, a.lesson, ts, seeds, n, residual=residual)
        wall = time.perf_counter() - t
        steps = sum(e.steps for e in episodes)
        first = episodes if first is None else first
        timings.append(wall)
        print(f"lesson {a.lesson}, {a.episodes} episodes ({steps} control steps), {n} worker"
              f"{'s' if n > 1 else ''}: {wall:.1f} s ({steps / wall:.0f} steps/s); "
              f"the same episodes as the first: {episodes == first}", flush=True)
    if len(timings) > 1:
        print(f"speed-up of {a.workers[-1]} workers against {a.workers[0]}: {timings[0] / timings[-1]:.2f}x")


if __name__ == "__main__":
    main()
