"""Fixtures of the bring-up tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from ros_domains import ros_domain


@pytest.fixture
def domain(monkeypatch, request):
    """A ROS domain of the test's own (from its name) and the ament prefix the bring-up's processes need."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain(100 + abs(hash(request.node.name)) % 100)))
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.environ.get("AMENT_PREFIX_PATH", "") or str(Path(os.sys.prefix)))
