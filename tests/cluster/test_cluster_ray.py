"""Episodes as Ray tasks: the same numbers as local processes, a killed worker's task run again.

Ray never binds a loopback address on a machine with a network interface (it takes the primary
interface's), so every Ray check runs in a private network namespace that has only loopback
(``unshare -n``, root), where Ray binds 127.0.0.1 and no traffic leaves the machine.  Ray's files go
to a temporary folder of the test's own.  Without ``unshare`` rights the tests are skipped, saying so.
Training envs in Ray actors are checked on the same embedded Ray (one start): the Ray VecEnv steps alike by each
transport and ends on a dead actor; a training through it takes the subprocess run's steps and resumes.  The other
files here: a two-node cluster, the CLIs with ``--ray``.
"""

from __future__ import annotations

import sys

import pytest
from cluster_helpers import in_private_network, needs_private_network, ray_check

from xt28_policy import loopback

pytestmark = needs_private_network


def test_the_private_network_has_only_loopback():
    probe = "from xt28_policy import loopback; print(loopback.only_loopback())"
    assert in_private_network([sys.executable, "-c", probe]).strip() == "True"


def test_a_ray_script_moves_into_a_private_network_unless_told_here(tmp_path):
    """A script of ``loopback.add_here_option`` re-runs itself where only loopback exists; with ``--here`` it stays."""
    import subprocess

    script = tmp_path / "where.py"
    script.write_text("import argparse, sys\nfrom xt28_policy import loopback\nap = argparse.ArgumentParser()\n"
                      "loopback.add_here_option(ap)\na = ap.parse_args()\nstatus = loopback.rerun_unless_here(ap, a)\n"
                      "if status is not None:\n    sys.exit(status)\nprint(loopback.only_loopback())\n")
    moved, here = (subprocess.run([sys.executable, str(script), *extra], capture_output=True, text=True, check=True,
                                  timeout=60).stdout.strip() for extra in ([], ["--here"]))
    assert moved == "True" and here == str(loopback.only_loopback()), (moved, here)  # (here: as this process sees)


@pytest.fixture(scope="module")
def ray_checks(tmp_path_factory) -> dict:
    """The episode and the training checks on one embedded Ray (one start)."""
    return ray_check("embedded", str(tmp_path_factory.mktemp("ray_training")))


@pytest.fixture(scope="module")
def embedded(ray_checks) -> dict:
    """The episode checks: the same results as local processes, a killed worker, the workers' priority."""
    return ray_checks["episodes"]


def test_ray_tasks_give_the_same_episodes_as_local_processes(embedded):
    assert embedded["equal"] == {"n": 4, "equal": True}


def test_a_worker_killed_mid_task_has_its_task_run_again(embedded):
    found = embedded["kill-worker"]
    assert len(found["killed"]) == 1, found  # a worker was killed while it ran a task
    assert found["n"] == 4 and found["indices"] == [0, 1, 2, 3] and found["equal"], found  # none lost, none twice


def test_ray_workers_run_at_the_callers_priority(embedded):
    """Not at Ray's default nice 15, where every other process on the machine comes first."""
    assert embedded["niceness"]["workers"] == [embedded["niceness"]["driver"]], embedded["niceness"]


def test_ray_workers_start_with_malloc_on_huge_pages_leaving_the_callers_environment(embedded):
    """An embedded Ray's raylet, and so each worker, starts with xt28_sim.malloc's tunable (height fields build in
    half the time); the caller's own environment is as it was."""
    from xt28_sim.malloc import MALLOC_HUGE_PAGES

    found = embedded["malloc"]
    assert found["workers"] == [MALLOC_HUGE_PAGES] and found["caller_after"] is None, found


# ------------------------------------------------------------------ training envs in Ray actors (same Ray)
def test_training_through_ray_actors_takes_the_same_steps_and_resumes(ray_checks):
    found = ray_checks["training"]["train"]
    assert found["metrics_equal"] and found["weights_equal"] and found["rows"] >= 1, found
    assert found["steps"][0] == found["steps"][1] == 256, found


def test_the_ray_vec_env_steps_alike_by_every_transport_and_ends_on_a_dead_actor(ray_checks):
    found = dict(ray_checks["training"]["vec-env"])
    idle = {k: found.pop(k) for k in list(found) if k.startswith(("idle_cores_", "idle_actors_"))}
    died = "a training env's Ray actor died"
    assert found == {"default": "socket", "transport_socket": "socket", "transport_calls": "calls",
                     "transport_compiled": "compiled", "equal": True, "envs_per_actor": 2,
                     "calls": [[400, 400, 400], [400], True, False, [400, 77, 400]],
                     "dead_actor_socket": died, "dead_actor_compiled": died,
                     "closed_socket": True, "closed_calls": True, "closed_compiled": True,
                     "fallback": "calls, stepped"}  # a driver that cannot reach its actors: ordinary calls
    # direct connections and ordinary calls: idle actors wait without a core (a compiled graph's poll may hold one)
    # (each transport's two actors found by their process title, so that the cores are theirs)
    assert all(idle[f"idle_actors_{t}"] == 2 for t in ("socket", "calls", "compiled")), idle
    assert idle["idle_cores_socket"] < 0.2 and idle["idle_cores_calls"] < 0.2, idle
