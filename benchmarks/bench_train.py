"""Training throughput of PPO on the Xt28 env: env steps per wall second, split into simulation and update.

For each ``--n-envs`` value it trains lesson 1 with the paper's hyperparameters
(horizon 1280 per env, minibatch 800, 10 epochs) for ``--iterations`` rollouts
and reports
  * throughput: control steps per wall second, rollout collection + PPO updates (target >= 400;
    the paper: ~49 steps per CPU-second over 28 cores),
  * the share of wall time in rollout collection (simulation in the subprocesses + policy
    inference) and in PPO updates,
  * the ceiling the updates alone set: steps per second of update time (what the throughput would be
    if the simulation took no time).

With ``--vec-env`` it also trains through the Ray VecEnv on an embedded Ray (``ray``: direct connections to
the actors, the default of ``xt28-train --ray``; ``ray-calls``: ordinary actor calls; ``ray-compiled``: its
compiled graph, whose idle readers busy-poll, also while the update runs), the script then re-running itself
in a private network namespace (``unshare -n``, root) so that no Ray traffic leaves the machine.

    python benchmarks/bench_train.py [--n-envs 2 3 4] [--iterations 2] [--n-steps 1280]
                                     [--vec-env subprocess ray ray-calls ray-compiled]
"""

from __future__ import annotations

import argparse
import os
import time

import torch
from stable_baselines3.common.callbacks import BaseCallback

from xt28_policy import loopback
from xt28_policy.callbacks import TorchThreadsCallback
from xt28_policy.config import PPOConfig
from xt28_policy.envs import make_vec_env
from xt28_policy.model import make_ppo, native_bfloat16


class _Timer(BaseCallback):
    """Wall time of rollout collection (rollout start -> end) and of updates (rollout end -> next start)."""

    def __init__(self):
        super().__init__()
        self.rollout_s = self.update_s = 0.0
        self._t = None
        self._end = None

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if self._end is not None:
            self.update_s += now - self._end
        self._t = now

    def _on_rollout_end(self) -> None:
        self._end = time.perf_counter()
        self.rollout_s += self._end - self._t

    def _on_training_end(self) -> None:
        self.update_s += time.perf_counter() - self._end

    def _on_step(self) -> bool:
        return True


def run(n_envs: int, iterations: int, n_steps: int, threads: int, update_dtype: str = "float32",
        vec_env: str = "subprocess") -> dict:
    torch.set_num_threads(threads)
    cfg = PPOConfig(n_envs=n_envs, n_steps=n_steps, update_dtype=update_dtype)
    ray = None if vec_env == "subprocess" else ""
    transport = {"ray": "socket", "ray-calls": "calls", "ray-compiled": "compiled"}.get(vec_env, "socket")
    venv = make_vec_env(1, n_envs, seed=0, ray=ray, ray_transport=transport)
    try:
        model = make_ppo(venv, cfg, lesson=1, seed=0)
        timer = _Timer()
        steps = iterations * n_steps * n_envs
        t0 = time.perf_counter()
        model.learn(steps, callback=[TorchThreadsCallback(threads), timer])
        wall = time.perf_counter() - t0
    finally:
        venv.close()
    return dict(n_envs=n_envs, update_dtype=update_dtype, vec_env=vec_env, steps=model.num_timesteps, wall_s=wall,
                steps_per_s=model.num_timesteps / wall,
                rollout_share=timer.rollout_s / wall, update_share=timer.update_s / wall,
                sim_steps_per_s=model.num_timesteps / timer.rollout_s,
                update_ceiling=model.num_timesteps / max(timer.update_s, 1e-9))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n-envs", type=int, nargs="+", default=[2, 3, 4])
    p.add_argument("--iterations", type=int, default=2, help="rollouts (+ updates) per setting")
    p.add_argument("--n-steps", type=int, default=PPOConfig.n_steps)
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1), help="torch threads of the update")
    p.add_argument("--update-dtype", nargs="+", default=["float32", "bfloat16"], choices=["float32", "bfloat16"],
                   help="precision of the CNN in the update (PPOConfig.update_dtype)")
    p.add_argument("--vec-env", nargs="+", default=["subprocess"],
                   choices=["subprocess", "ray", "ray-calls", "ray-compiled"],
                   help="the training envs: SB3's SubprocVecEnv, or the Ray VecEnv on an embedded Ray")
    a = p.parse_args()
    if set(a.vec_env) - {"subprocess"}:
        status = loopback.rerun_here_in_private_network(
            p.error, "--vec-env ray needs unshare -n (root) and ip, so that Ray binds only loopback")
        if status is not None:
            raise SystemExit(status)
    print(f"{os.cpu_count()} CPU cores ({torch.backends.cpu.get_cpu_capability()}, native bfloat16: "
          f"{'yes' if native_bfloat16() else 'no, emulated'}), torch {torch.__version__} ({a.threads} update "
          f"threads), horizon {a.n_steps}/env, minibatch {PPOConfig.batch_size}, {PPOConfig.n_epochs} epochs")
    print("| n_envs | update dtype | envs | steps | wall [s] | steps/s | rollout-only steps/s | rollout share "
          "| update share | update-only ceiling steps/s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in a.n_envs:
        for dtype in a.update_dtype:
            for vec_env in a.vec_env:
                r = run(n, a.iterations, a.n_steps, a.threads, dtype, vec_env)
                print(f"| {r['n_envs']} | {dtype} | {vec_env} | {r['steps']} | {r['wall_s']:.1f} | "
                      f"{r['steps_per_s']:.0f} | {r['sim_steps_per_s']:.0f} | {100 * r['rollout_share']:.0f} % | "
                      f"{100 * r['update_share']:.0f} % | {r['update_ceiling']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
