"""Cost of Ray on one machine: episodes/s through local processes vs Ray tasks, env steps/s through the
subprocess VecEnv vs the Ray VecEnv.

1. Episodes: the same group of episodes (the classical controller on the 18 deg plane, as the slopes
   experiment does) with ``--workers`` local processes and as Ray tasks on an embedded Ray with as many
   CPUs; the results of both ways are checked to be equal.
2. Training envs: ``--envs`` lesson-1 training environments (default the PPO default, the paper's 10)
   stepped with random actions for ``--vec-steps`` steps each, in SB3's ``SubprocVecEnv`` and in
   :class:`RayVecEnv` (``--envs-per-actor``, default as ``xt28-train --ray`` groups them: spread evenly over
   the CPUs, an actor per CPU; and one env per actor), the driver talking to the actors over direct
   connections (``socket``, the default), by ordinary actor calls (``calls``: about 1 ms of Ray's bookkeeping
   each, so their share falls with the envs each call steps) and through a compiled graph (``compiled``).
   The subprocess, socket and ordinary-call VecEnvs are built first and stepped in turn for ``--rounds``
   rounds (medians), so that a drift of the machine's speed meets each alike (their idle processes wait
   without a core). A compiled graph's readers busy-poll, so it is measured alone afterwards, the others
   closed. The cores the process tree used while stepping are shown beside each rate.
Each prints the rates and Ray's overhead (target <= 15 %); Ray's start-up is paid once and shown apart.

    python benchmarks/bench_ray.py [--episodes 16] [--steps 200] [--workers 2] [--envs 10] [--envs-per-actor K]
                                   [--vec-steps 300] [--rounds 5]

Ray binds the machine's network address unless it runs where only loopback exists: the script
re-runs itself in a private network namespace (``unshare -n``, root) when it can, so that no Ray
traffic leaves the machine (``--here`` runs it as it is).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from xt28_policy import loopback
from xt28_policy.config import PPOConfig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--steps", type=int, default=200, help="control steps per episode at most")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--envs", type=int, default=PPOConfig().n_envs,
                    help="training envs of the VecEnv part (default the PPO default, the paper's)")
    ap.add_argument("--vec-steps", type=int, default=300, help="VecEnv steps (each steps every env)")
    ap.add_argument("--envs-per-actor", type=int, default=None,
                    help="envs per Ray actor (default as xt28-train --ray: spread evenly over the CPUs)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds of the VecEnv part")
    loopback.add_here_option(ap)
    a = ap.parse_args()
    status = loopback.rerun_unless_here(ap, a)
    if status is not None:
        return status

    from xt28_policy import parallel
    from xt28_policy.experiments.common import EnvSpec, EpisodeSpec, run_groups
    from xt28_sim.episode import Pose2D

    env = EnvSpec("plane:18", max_steps=a.steps)
    episodes = [EpisodeSpec("18deg", k, k, Pose2D(0.0, 0.0, 2 * np.pi * k / a.episodes),
                            Pose2D(15 * np.cos(2 * np.pi * k / a.episodes), 15 * np.sin(2 * np.pi * k / a.episodes),
                                   2 * np.pi * k / a.episodes)) for k in range(a.episodes)]
    chunk = max(1, a.episodes // (2 * a.workers))  # two tasks per CPU
    print(f"{a.episodes} episodes of <= {a.steps} steps on the 18 deg plane, classical controller, "
          f"{chunk} episodes per task, {a.workers} CPUs of {os.cpu_count()}; load average {os.getloadavg()[0]:.2f}")
    t = time.perf_counter()
    local = run_groups("classical", [(env, episodes)], parallel.Workers(a.workers), chunk=chunk)
    local_s = time.perf_counter() - t
    t = time.perf_counter()
    parallel.connect("", a.workers)
    start_s = time.perf_counter() - t
    t = time.perf_counter()
    remote = run_groups("classical", [(env, episodes)], parallel.Workers(a.workers, ray=""), chunk=chunk)
    ray_s = time.perf_counter() - t
    same = [r.normalised_return for r in local] == [r.normalised_return for r in remote]
    steps = sum(r.steps for r in local)
    print(f"local processes: {a.episodes / local_s:6.2f} episodes/s ({steps / local_s:7.1f} env steps/s)")
    print(f"Ray tasks:       {a.episodes / ray_s:6.2f} episodes/s ({steps / ray_s:7.1f} env steps/s); "
          f"overhead {100 * (ray_s / local_s - 1):+.1f} % (target <= 15 %); Ray start-up {start_s:.1f} s apart")
    print(f"results equal: {same}")
    from xt28_policy.ray_vec_env import default_envs_per_actor

    grouping = a.envs_per_actor or default_envs_per_actor(a.envs, a.workers)
    configs = {f"SubprocVecEnv, {a.envs} envs": dict(subprocess=True)}
    for k, transport in ((grouping, "socket"), (grouping, "calls"), (1, "socket"), (grouping, "compiled")):
        configs.setdefault(f"RayVecEnv, {a.envs} envs, {k} per actor, {transport}",
                           dict(ray="", envs_per_actor=k, ray_transport=transport))
    together = {name: b for name, b in configs.items() if b.get("ray_transport") != "compiled"}
    rates = _vec_rates(together, a)
    for name, backend in configs.items():
        if name not in together:
            rates.update(_vec_rates({name: backend}, a))
    baseline = next(iter(configs))
    base = rates[baseline][0]
    print(f"training envs, {a.rounds} rounds of {a.vec_steps // a.rounds} steps each (median; the compiled "
          f"graphs each alone, the others interleaved):")
    for name in configs:
        rate, cores = rates[name]
        extra = "" if name == baseline else f"; overhead {100 * (base / rate - 1):+.1f} % (target <= 15 %)"
        print(f"  {name + ':':<44} {rate:7.1f} env steps/s, {cores:4.2f} cores busy{extra}")
    parallel.shutdown()
    print(f"load average after {os.getloadavg()[0]:.2f}")
    return 0 if same else 1


def _vec_rates(configs: dict[str, dict], a) -> dict[str, tuple[float, float]]:
    """Median env steps/s and the cores busy meanwhile of each VecEnv of ``configs`` (``--envs`` lesson-1
    training envs, random actions).

    All of them are built first and then stepped in turn, ``--rounds`` times ``--vec-steps / --rounds`` steps
    each, so that a drift of the machine's speed meets every one alike; construction and 10 warm-up steps are
    excluded.  Cores: CPU time of this process and all its descendants (the env processes; embedded Ray's
    raylet, workers and actors) over the wall time of the rounds.
    """
    from xt28_policy import parallel
    from xt28_policy.envs import make_vec_env

    # every VecEnv's actors exist at once (one logical CPU each): Ray anew with as many
    parallel.shutdown()
    n_actors = sum(-(-a.envs // b.get("envs_per_actor", 1)) for b in configs.values() if "ray" in b)
    if n_actors:
        parallel.connect("", n_actors)
    venvs = {}
    for name, backend in configs.items():
        venvs[name] = make_vec_env(1, a.envs, seed=0, **backend)
    try:
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1, 1, (10 + a.vec_steps, a.envs, 14)).astype(np.float32)
        for venv in venvs.values():
            venv.reset()
            for k in range(10):  # warm-up (first contacts, caches)
                venv.step(actions[k])
        per_round = max(1, a.vec_steps // a.rounds)
        found: dict[str, list[float]] = {name: [] for name in venvs}
        busy: dict[str, list[float]] = {name: [] for name in venvs}
        for r in range(a.rounds):
            for name, venv in venvs.items():
                cpu, t = _tree_cpu_s(), time.perf_counter()
                for k in range(per_round):
                    venv.step(actions[10 + (r * per_round + k) % a.vec_steps])
                wall = time.perf_counter() - t
                after = _tree_cpu_s()
                found[name].append(per_round * a.envs / wall)
                busy[name].append(sum(after[pid] - cpu[pid] for pid in after.keys() & cpu.keys()) / wall)
        return {name: (float(np.median(found[name])), float(np.median(busy[name]))) for name in venvs}
    finally:
        for venv in venvs.values():
            venv.close()


def _tree_cpu_s() -> dict[int, float]:
    """CPU seconds (user + system) so far of this process and of each live descendant, by pid."""
    import psutil

    me = psutil.Process()
    found = {}
    for proc in [me, *me.children(recursive=True)]:
        try:
            found[proc.pid] = sum(proc.cpu_times()[:2])
        except psutil.Error:
            pass
    return found


if __name__ == "__main__":
    raise SystemExit(main())
