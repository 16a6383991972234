"""scripts/boulder_approaches.py: a tall boulder in the vehicle's straight outline at the target blocks its approach;
one beside the outline, behind it or too low to stop the frames does not; the committed results are counted."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

from xt28_sim import constants, episode
from xt28_sim.terrain import Boulder

_ROOT = Path(__file__).resolve().parents[2]
_SCRIPT = _ROOT / "scripts" / "boulder_approaches.py"


def _script():
    spec = importlib.util.spec_from_file_location("boulder_approaches", _SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _boulder(x: float, y: float, height: float, semi: float = 1.0) -> Boulder:
    return Boulder(x=x, y=y, semi_a=semi, semi_b=semi, height=height, yaw=0.0, base_z=0.0)


def test_a_tall_boulder_in_the_straight_outline_at_the_target_blocks_its_approach():
    s = _script()
    # the target at (10, 10) heading +y: its approach runs from y = 2.2 (7.8 m behind) to y = 12.1, 1.45 m either side
    target = episode.Pose2D(10.0, 10.0, math.pi / 2)
    tall = 1.2  # its section at the 0.78 m clearance: 0.756 of its footprint
    assert tall > constants.GROUND_CLEARANCE_M
    on_line = _boulder(10.0, 5.0, tall)
    beside = _boulder(12.6, 5.0, tall)  # its section's edge 1.84 m from the line
    grazing = _boulder(12.1, 5.0, tall)  # its section's edge 1.34 m from the line: inside
    base_only = _boulder(12.3, 5.0, tall)  # its foot 1.3 m from the line, its section at the clearance 1.54 m
    behind = _boulder(10.0, 0.9, tall)  # its edge 8.1 m behind the target
    low = _boulder(10.0, 5.0, 0.5)  # the frames pass over it
    found = s.blockers(target, [on_line, beside, grazing, base_only, behind, low])
    assert found == [on_line, grazing]


def test_it_counts_the_committed_boulders_results_by_approach(capsys, monkeypatch):
    """The counts the README quotes (update both when the results are made again)."""
    s = _script()
    monkeypatch.chdir(_ROOT)
    if not all(Path(x).is_file() for x in s.DEFAULT_RESULTS):
        pytest.skip("no committed boulders results")
    assert s.main([]) == 0
    summaries = [line.strip() for line in capsys.readouterr().out.splitlines() if "approaches:" in line]
    assert summaries == 2 * ["blocked approaches: 22 of 40: chassis_contact 2, passed_target 8, target_reached 12",
                             "clear approaches: 18 of 40: target_reached 18"]
