"""ROS domain ids for the tests: distinct between pytest-xdist workers, so that tests running at once never
see each other's nodes (each test's own context, see conftest.py, keeps it from the others on its worker)."""

from __future__ import annotations

import os

#: ROS domain ids the tests use (Linux allows 0-232; 229-232 are left to tests/record's compose check)
_DOMAINS = 228


def ros_domain(key: int) -> int:
    """A ROS domain id in 1-228 for ``key``: the ids of pytest-xdist workers never meet (worker w of n takes
    the ids of residue w mod n), so tests running at once on several workers never see each other's nodes."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    workers = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    per_worker = _DOMAINS // workers
    return 1 + (key % per_worker) * workers + worker % workers
