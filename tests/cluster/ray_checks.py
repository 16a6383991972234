"""Checks that need Ray, run by the tests of tests/cluster in a private network namespace (loopback only).

    python ray_checks.py embedded DIR  # on one embedded Ray: episodes and training (one start for both)
    python ray_checks.py episodes      # on one embedded Ray: equal, kill-worker and niceness
    python ray_checks.py training DIR  # on one embedded Ray: vec-env and train
    python ray_checks.py equal         # episodes: local processes vs embedded Ray, equal results
    python ray_checks.py niceness      # the embedded Ray's workers run at this process's priority
    python ray_checks.py malloc        # the embedded Ray's workers start with glibc's malloc on huge pages
    python ray_checks.py kill-worker   # a Ray worker killed mid-task: its task runs again, nothing lost or doubled
    python ray_checks.py train DIR     # a short training through Ray actors (stopped and resumed) vs subprocesses
    python ray_checks.py vec-env       # RayVecEnv: the same steps by each transport; a dead actor ends it
    python ray_checks.py two-nodes     # a two-node cluster on this machine: episodes and training envs on both

Each prints one JSON line with what it found; the test asserts on it.
"""

from __future__ import annotations

import functools
import inspect
import json
import os
import signal
import sys
import threading
import time

import numpy as np

from xt28_policy import parallel
from xt28_policy.experiments.common import EnvSpec, EpisodeSpec, _task, run_groups
from xt28_sim.episode import Pose2D


def _plane_env() -> EnvSpec:
    """Episodes of 40 steps on an 18 deg plane of 40 m given as a DEM file (a third of a lesson's cells: what is
    checked is Ray), as ``xt28-experiments --terrain`` takes one: the DEM travels with the episodes."""
    import tempfile
    from pathlib import Path

    from cluster_helpers import plane_dem

    from xt28_policy.experiments.common import user_terrain

    with tempfile.TemporaryDirectory() as tmp:
        packed = user_terrain(str(plane_dem(Path(tmp) / "plane18.npz", 18.0, 40.0, 0.1)))
    return EnvSpec(packed.key, max_steps=40, dem=packed.dem)


ENV = _plane_env()
EPISODES = [EpisodeSpec(case="18deg", index=k, seed=k, start=Pose2D(0.0, 0.0, 0.4 * k),
                        target=Pose2D(8.0 * np.cos(0.4 * k), 8.0 * np.sin(0.4 * k), 0.4 * k)) for k in range(4)]


def _same(a, b) -> bool:
    """Two lists of EpisodeResult equal in every field (arrays element by element)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        for k, v in vars(x).items():
            w = getattr(y, k)
            if isinstance(v, np.ndarray) or isinstance(w, np.ndarray):
                if not np.array_equal(np.asarray(v), np.asarray(w)):
                    return False
            elif v != w:
                return False
    return True


@functools.cache
def _local() -> list:
    """The episodes in local processes (computed once: :func:`equal` and :func:`kill_worker` compare with them)."""
    return run_groups("classical", [(ENV, EPISODES)], parallel.Workers(2), chunk=1)


def equal() -> dict:
    remote = run_groups("classical", [(ENV, EPISODES)], parallel.Workers(2, ray=""), chunk=1)
    return {"n": len(remote), "equal": _same(_local(), remote)}


def _kill_first_task_worker(killed: list) -> None:
    """SIGKILL the first Ray worker process seen running ``_task`` (Ray titles it ``ray::_task``)."""
    import psutil

    end = time.monotonic() + 60
    while time.monotonic() < end and not killed:
        for proc in psutil.process_iter(["pid", "cmdline"]):
            if any("ray::_task" in part for part in (proc.info["cmdline"] or [])):
                time.sleep(0.3)  # well into its episodes
                os.kill(proc.info["pid"], signal.SIGKILL)
                killed.append(proc.info["pid"])
                return
        time.sleep(0.02)


def kill_worker() -> dict:
    local = _local()  # (an episode does not depend on how episodes are cut into tasks: test_experiments_parts.py)
    parallel.connect("", 2)
    killed: list[int] = []
    killer = threading.Thread(target=_kill_first_task_worker, args=(killed,), daemon=True)
    killer.start()
    remote = run_groups("classical", [(ENV, EPISODES)], parallel.Workers(2, ray=""), chunk=2)
    killer.join(timeout=5)
    return {"killed": killed, "n": len(remote), "equal": _same(local, remote),
            "indices": [r.index for r in remote]}


def _where(actor_spec, env_spec, episodes):
    import ray

    return ray.get_runtime_context().get_node_id(), _task(actor_spec, env_spec, episodes)


def two_nodes() -> dict:
    from ray.cluster_utils import Cluster

    os.environ.setdefault(parallel.RAY_NICENESS_ENV, parallel.RAY_WORKER_NICENESS)  # (as docker/compose.ray.yaml)
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    try:
        local = run_groups("classical", [(ENV, EPISODES)], parallel.Workers(1), chunk=1)
        args = [("classical", ENV, [ep]) for ep in EPISODES]
        out = parallel.ray_map(_where, args, cluster.address)
        import ray

        nodes = len({n["NodeID"] for n in ray.nodes() if n["Alive"]})
        remote = [r for _, part in out for r in part]
        found = {"nodes": nodes, "used": len({node for node, _ in out}), "equal": _same(local, remote)}
        # training envs in actors on both nodes (one CPU each), and a short training through them
        from xt28_policy.envs import make_vec_env
        from xt28_policy.ray_vec_env import RayVecEnv

        venv = make_vec_env(1, 2, seed=0, ray=cluster.address)
        inner = venv.venv
        assert isinstance(inner, RayVecEnv)
        found["env_nodes"] = len(set(inner.nodes()))
        found["transport"] = inner.transport  # direct connections to the actors on both nodes
        venv.reset()
        for _ in range(5):
            venv.step(np.zeros((2, 14), dtype=np.float32))
        venv.close()
        found["trained_steps"] = _short_training(cluster.address)
        return found
    finally:
        parallel.shutdown()
        cluster.shutdown()


def _metrics(run_dir) -> list[dict]:
    from xt28_policy.report import read_metrics

    return read_metrics(run_dir / "metrics.csv", wall=False)


def _short_training(address: str) -> int:
    """128 steps of one lesson with its two envs in Ray actors at ``address``; the steps taken."""
    import tempfile
    from pathlib import Path

    from xt28_policy.config import PPOConfig, RunConfig
    from xt28_policy.train import Session
    from xt28_policy.train import train as run_training

    ppo = PPOConfig().replace(n_envs=2, n_steps=64, batch_size=64, n_epochs=1)
    run = RunConfig(steps_per_lesson=128, eval_every_steps=128, eval_episodes=1, checkpoint_every_steps=128,
                    eval_max_steps=100, torch_threads=1)
    with tempfile.TemporaryDirectory() as tmp:
        session = Session(progress_bar=False, ray=address)
        model = run_training(Path(tmp) / "run", ppo, run, lessons=(1,), session=session)
    return model.num_timesteps


def train(folder: str) -> dict:
    """One lesson of 256 steps (2 envs x 64-step rollouts) through subprocesses, and through Ray actors (two
    envs in one actor) stopped at step 128 and resumed through Ray: the same metrics and weights."""
    from dataclasses import replace
    from pathlib import Path

    import torch

    from xt28_policy.config import PPOConfig, RunConfig
    from xt28_policy.stop import StopRequest
    from xt28_policy.train import Session
    from xt28_policy.train import train as run_training

    torch.set_num_threads(1)
    ppo = PPOConfig().replace(n_envs=2, n_steps=64, batch_size=64, n_epochs=1)
    run = RunConfig(steps_per_lesson=256, eval_every_steps=256, eval_episodes=1, checkpoint_every_steps=128,
                    eval_max_steps=100, torch_threads=1)
    base, through_ray = Path(folder) / "subprocess", Path(folder) / "ray"
    a = run_training(base, ppo, run, lessons=(1,), session=Session(progress_bar=False))
    through = Session(progress_bar=False, ray="", envs_per_actor=2)
    run_training(through_ray, ppo, run, lessons=(1,), session=replace(through, stop=StopRequest(at_timesteps=128)))
    b = run_training(through_ray, resume=True, session=through)
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    return {"metrics_equal": _metrics(base) == _metrics(through_ray), "rows": len(_metrics(base)),
            "weights_equal": all(torch.equal(sa[k], sb[k]) for k in sa), "steps": [a.num_timesteps, b.num_timesteps]}


def _idle_actor_cores(seconds: float = 1.0) -> tuple[int, float]:
    """The ``EnvHost`` actors' processes (by their title, ``ray_env_host.PROCESS_TITLE``) and the cores they use
    over ``seconds``."""
    import psutil

    from xt28_policy.ray_env_host import PROCESS_TITLE

    procs = [p for p in psutil.process_iter(["cmdline"]) if any(PROCESS_TITLE in part
                                                                for part in (p.info["cmdline"] or []))]

    def used() -> dict[int, float]:
        found = {}
        for proc in procs:
            try:
                found[proc.pid] = sum(proc.cpu_times()[:2])
            except psutil.Error:  # (an actor of the closed venv, exiting)
                pass
        return found

    before, t = used(), time.perf_counter()
    time.sleep(seconds)
    after = used()
    return len(procs), sum(after[pid] - before[pid] for pid in after.keys() & before.keys()) / (time.perf_counter() - t)


def _small_env(seed: int):
    """A lesson-1 env on a 40 m Perlin ground of its own (a third of a lesson's cells: what is checked is Ray)."""
    def make():
        from xt28_sim.env import Xt28Env
        from xt28_sim.terrain import perlin_terrain

        return Xt28Env(lesson=1, terrain=perlin_terrain(np.random.default_rng(seed), 0.3, 8.0, 3, size_m=40.0))

    return make


def vec_env() -> dict:
    """Three lesson-1 envs (in two actors: spread over Ray's 2 CPUs) stepped 20 times through each transport
    (direct connections, the default; ordinary calls; the compiled graph): the same observations and rewards, and
    the same attributes read and methods called; the cores the idle actors use (the compiled graph's busy-poll);
    then one actor killed: a step after its death raises ``ParallelError`` and ``close`` ends the rest without an
    error."""
    import ray

    from xt28_policy.parallel import ParallelError
    from xt28_policy.ray_vec_env import RayVecEnv

    actions = np.random.default_rng(1).uniform(-1, 1, (20, 3, 14)).astype(np.float32)
    runs, found = {}, {}
    found["default"] = inspect.signature(RayVecEnv).parameters["transport"].default
    for transport in ("socket", "calls", "compiled"):
        venv = RayVecEnv([_small_env(i) for i in range(3)], "", transport=transport)
        found[f"transport_{transport}"] = venv.transport
        found["envs_per_actor"] = venv.envs_per_actor  # automatic: 3 envs over 2 CPUs
        venv.seed(0)
        obs, rews = [venv.reset()], []
        for a in actions:
            o, r, _, _ = venv.step(a)
            obs.append(o)
            rews.append(r)
        calls = [venv.get_attr("max_steps"), venv.get_attr("max_steps", [2]), venv.has_attr("max_steps"),
                 venv.has_attr("no_such_attribute"),
                 [a.round(6).tolist() for a in venv.env_method("hold_action", indices=[0, 2])]]
        venv.set_attr("max_steps", 77, [1])
        calls.append(venv.get_attr("max_steps"))
        runs[transport] = (np.array(obs), np.array(rews), calls)
        found[f"idle_actors_{transport}"], found[f"idle_cores_{transport}"] = _idle_actor_cores()
        if transport != "calls":
            # (ray.kill returns before the actor's process is gone: over a direct connection the actor may answer
            # a step or two more; the first step after its death raises)
            ray.kill(venv._actors[1])
            found[f"dead_actor_{transport}"] = "no error"
            end = time.monotonic() + 20
            while time.monotonic() < end:
                try:
                    venv.step(actions[0])
                except ParallelError as e:
                    found[f"dead_actor_{transport}"] = str(e)[:31]
                    break
                time.sleep(0.05)
        venv.close()
        found[f"closed_{transport}"] = venv.closed
    base = runs["socket"]
    found["calls"] = base[2][:4] + base[2][5:]
    found["fallback"] = _fallback(actions[0][:1])
    found["equal"] = all(np.array_equal(base[0], r[0]) and np.array_equal(base[1], r[1]) and base[2] == r[2]
                         for r in runs.values())
    return found


def _fallback(action: np.ndarray) -> str:
    """The transport of a RayVecEnv whose driver cannot connect to its actor (as a Ray Client outside the
    cluster), and whether it steps: "calls, stepped"."""
    from xt28_policy import ray_env_host, ray_vec_env

    def refuse(address, token):
        raise ConnectionRefusedError(f"{address}: refused by the check")

    real, ray_env_host.Channel.connect = ray_env_host.Channel.connect, refuse
    try:
        venv = ray_vec_env.RayVecEnv([_small_env(0)], "")
    finally:
        ray_env_host.Channel.connect = real
    try:
        venv.reset()
        venv.step(action)
        return f"{venv.transport}, stepped"
    finally:
        venv.close()


def _niceness(_) -> int:
    return os.nice(0)


def niceness() -> dict:
    """The niceness of this process and of the embedded Ray's workers (Ray's own default would be 15)."""
    return {"driver": os.nice(0), "workers": sorted(set(parallel.ray_map(_niceness, [(k,) for k in range(4)], "")))}


def _start_tunables(_) -> str | None:
    """glibc's tunables in the environment this process started with (what its malloc read)."""
    from pathlib import Path

    start = dict(v.split("=", 1) for v in Path("/proc/self/environ").read_text().split("\0") if "=" in v)
    return start.get("GLIBC_TUNABLES")


def malloc() -> dict:
    """The tunables the embedded Ray's workers started with, and this process's own afterwards."""
    from xt28_sim.malloc import TUNABLES_ENV

    return {"workers": sorted(set(parallel.ray_map(_start_tunables, [(k,) for k in range(4)], ""))),
            "caller_after": os.environ.get(TUNABLES_ENV)}


def episodes() -> dict:
    """:func:`equal`, :func:`kill_worker`, :func:`niceness` and :func:`malloc` on one embedded Ray (one start),
    started from an environment without glibc's tunables (scripts/test.sh exports them: put back afterwards)."""
    from xt28_sim.malloc import TUNABLES_ENV

    exported = os.environ.pop(TUNABLES_ENV, None)  # (as a caller without them)
    try:
        return {"equal": equal(), "kill-worker": kill_worker(), "niceness": niceness(), "malloc": malloc()}
    finally:
        if exported is not None:
            os.environ[TUNABLES_ENV] = exported


def training(folder: str) -> dict:
    """:func:`vec_env` and :func:`train` on one embedded Ray (one start)."""
    return {"vec-env": vec_env(), "train": train(folder)}


def embedded(folder: str) -> dict:
    """:func:`episodes` and :func:`training` on one embedded Ray (one start: Ray's start-up is seconds of the
    suite's longest chain)."""
    return {"episodes": episodes(), "training": training(folder)}


if __name__ == "__main__":
    checks = {"equal": equal, "kill-worker": kill_worker, "niceness": niceness, "vec-env": vec_env,
              "malloc": malloc,
              "two-nodes": two_nodes, "train": train, "episodes": episodes, "training": training,
              "embedded": embedded}
    try:
        print(json.dumps(checks[sys.argv[1]](*sys.argv[2:])), flush=True)
    finally:
        parallel.shutdown()
