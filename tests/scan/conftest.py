"""Fixtures of the scan tests: the real scans in ``../shared/scans`` (skipped cleanly when absent)."""

from __future__ import annotations

import pytest
from scan_helpers import scan_path


@pytest.fixture(scope="session")
def chablais3():
    """The chablais3 PointCloud (92 k points, 8 k ground, 82 x 83 m)."""
    from xt28_sim.scan.io import read_cloud

    return read_cloud(scan_path("chablais3"))


@pytest.fixture(scope="session")
def bcts_4():
    """The bcts_4 PointCloud (0.6 M points, 28 k ground, 200 x 219 m)."""
    from xt28_sim.scan.io import read_cloud

    return read_cloud(scan_path("bcts_4"))
