"""Fixtures of the ROS tests: an isolated rclpy context per test, executors, spin-until helpers, a shared sim core.

Every test gets its own ``rclpy.Context`` initialised with its own ROS domain
id (and localhost-only discovery), so tests neither see each other's nodes nor
those of other processes on the machine.  Waiting is always "spin until a
predicate holds, with a timeout", never ``time.sleep``.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from ros_helpers import ROUTE_START_X  # noqa: E402

from xt28_sim.sim_core import SimConfig, SimCore  # noqa: E402

_domains = itertools.count()


def _domain_id() -> int:
    # distinct per test in this process, and unlikely to collide with another process's tests
    return 1 + (os.getpid() * 13 + next(_domains)) % 200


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


@pytest.fixture(scope="session")
def sim_core() -> Iterator[SimCore]:
    """One lesson-1 simulator core for the session (building the terrain costs ~1 s); tests reset it."""
    core = SimCore(SimConfig(start_x=ROUTE_START_X, target_x=3.0))
    try:
        yield core
    finally:
        core.close()


@pytest.fixture
def fresh_core(sim_core: SimCore) -> SimCore:
    """The shared core, reset to its start, with zeroed counters."""
    from xt28_sim.sim_core import CommandCounters

    sim_core.reset()
    sim_core.counters = CommandCounters()
    return sim_core
