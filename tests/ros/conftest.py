"""Fixtures of the ROS tests: a shared sim core (the rclpy context and executor: tests/conftest.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from ros_helpers import ROUTE_START_X

from xt28_sim.sim_core import SimConfig, SimCore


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
