"""Fixtures shared by every test folder: an isolated rclpy context per test and its executor.

Every ROS test gets its own ``rclpy.Context`` on its own domain id with
localhost-only discovery, so tests neither see each other's nodes nor those of
other processes on the machine; waiting is "spin until a predicate holds, with
a timeout", never ``time.sleep``.
"""

from __future__ import annotations

import itertools
import os
import sys
from collections.abc import Iterator

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
# the suite's processes come back to the terrains they left (a lesson's, the slopes' planes): keep their worlds
# (xt28_sim.world, ~300 MB each, at most XT28_POOL_WORLDS); five of the files that build most fields, one after
# another in one process, beside a training at nice 19: 150 -> 131 CPU-s, 184 -> 161 s (one A/B pair)
os.environ.setdefault("XT28_POOL_EVICTION", "oldest")

import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from ros_domains import ros_domain  # noqa: E402

_domains = itertools.count()


def _domain_id() -> int:
    # distinct per test in this process, and unlikely to collide with another process's tests
    return ros_domain(os.getpid() * 13 + next(_domains))


@pytest.fixture
def ros_context() -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=_domain_id())
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def executor(ros_context: Context) -> Iterator[SingleThreadedExecutor]:
    ex = SingleThreadedExecutor(context=ros_context)
    try:
        yield ex
    finally:
        for node in list(ex.get_nodes()):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()


#: the test files that take longest (most of a minute or more, measured), in that order: collected first, so that
#: pytest-xdist starts them first and the short files fill the processes around them (longest first)
SLOWEST_FIRST = ("policy/test_policy_train.py", "cluster/test_cluster_ray.py", "bringup/test_bringup_supervision.py",
                 "bringup/test_bringup.py", "policy/test_policy_imitation.py", "cluster/test_cluster_two_nodes.py",
                 "experiments/test_experiments_suite.py", "policy/test_policy_deviations.py",
                 "cluster/test_cluster_clis.py", "sim/test_sim_env.py", "sim/test_sim_contact.py")


#: test folders whose files run one after another in one process (with ``--dist loadfile``): each Ray check starts
#: a Ray of 2 CPUs; tests/cluster alone took 229 s in three processes against 156 s in one (Ray's workers then at
#: nice 15), and the suite's first phase 441 s against 470 s (at the caller's priority, one A/B pair)
ONE_PROCESS = ("cluster/",)


@pytest.hookimpl(optionalhook=True)  # (pytest-xdist's hook: unknown where it is not loaded, -p no:xdist)
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadfile``, with the files of each folder in ONE_PROCESS as one unit of work (in one process)."""
    if config.getvalue("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class FilesAndFolders(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            path = super()._split_scope(nodeid)
            folder = next((f for f in ONE_PROCESS if path.startswith("tests/" + f)), None)
            return "tests/" + folder if folder else path

    return FilesAndFolders(config, log)


def pytest_collection_modifyitems(items: list) -> None:
    def rank(item) -> int:
        path = item.nodeid.split("::")[0].removeprefix("tests/")
        return SLOWEST_FIRST.index(path) if path in SLOWEST_FIRST else len(SLOWEST_FIRST)

    items.sort(key=rank)  # (stable: each file's tests keep their order)
    # scripts/test.sh runs the wallclock tests of the files whose text names pytest.mark.wallclock: a test marked
    # another way would be left out there, so it is refused here
    for item in items:
        if item.get_closest_marker("wallclock") is not None and "mark.wallclock" not in item.path.read_text():
            raise pytest.UsageError(f"{item.nodeid}: mark wallclock tests with pytest.mark.wallclock in their file")
