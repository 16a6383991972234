"""Episodes as Ray tasks: the same numbers as local processes, a killed worker's task run again.

Ray never binds a loopback address on a machine with a network interface (it takes the primary
interface's), so every Ray check runs in a private network namespace that has only loopback
(``unshare -n``, root), where Ray binds 127.0.0.1 and no traffic leaves the machine.  Ray's files go
to a temporary folder of the test's own.  Without ``unshare`` rights the tests are skipped, saying so.
The other files here: training envs in Ray actors, a two-node cluster, the CLIs with ``--ray``.
"""

from __future__ import annotations

import sys

import pytest
from cluster_helpers import in_private_network, needs_private_network, ray_check

pytestmark = needs_private_network


def test_the_private_network_has_only_loopback():
    probe = "from xt28_policy import loopback; print(loopback.only_loopback())"
    assert in_private_network([sys.executable, "-c", probe]).strip() == "True"


@pytest.fixture(scope="module")
def embedded() -> dict:
    """The episode checks on one embedded Ray (one start): the same results as local processes, a killed worker."""
    return ray_check("episodes")


def test_ray_tasks_give_the_same_episodes_as_local_processes(embedded):
    assert embedded["equal"] == {"n": 4, "equal": True}


def test_a_worker_killed_mid_task_has_its_task_run_again(embedded):
    found = embedded["kill-worker"]
    assert len(found["killed"]) == 1, found  # a worker was killed while it ran a task
    assert found["n"] == 4 and found["indices"] == [0, 1, 2, 3] and found["equal"], found  # none lost, none twice


def test_ray_workers_run_at_the_callers_priority(embedded):
    """Not at Ray's default nice 15, where every other process on the machine comes first."""
    assert embedded["niceness"]["workers"] == [embedded["niceness"]["driver"]], embedded["niceness"]
