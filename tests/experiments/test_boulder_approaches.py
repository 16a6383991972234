"""scripts/boulder_approaches.py: a tall boulder in the vehicle's straight outline at the target blocks its approach;
one beside the outline, behind it or too low to stop the frames does not; where the vehicle can stand bent at a
blocked target; the committed results are counted."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from script_helpers import load_script

from xt28_sim import constants, episode
from xt28_sim.terrain import Boulder

_ROOT = Path(__file__).resolve().parents[2]


def _script():
    return load_script("boulder_approaches")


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


def test_where_the_vehicle_can_stand_bent_at_a_target_among_boulders():
    """With no boulder it stands at every bend; a tall one under the front frame leaves it nowhere (not within the
    target criterion either); one on the line behind the target blocks the straight vehicle, not every bend."""
    s = _script()
    target = episode.Pose2D(10.0, 10.0, math.pi / 2)  # (heading +y: behind the target is -y)
    n_bends = len(s._angles(2.0)) ** 2
    assert len(s.standing_bends(target, [])) == n_bends == 31 * 31
    under_the_cabin = _boulder(10.0, 10.5, 1.2)
    assert s.standing_bends(target, [under_the_cabin]) == [] and s.standing_poses(target, [under_the_cabin]) == 0
    assert s.standing_bends(target, [_boulder(10.0, 10.5, 0.5)]) != []  # (low: the frames pass over it)
    behind = _boulder(10.0, 3.5, 1.2, semi=0.5)  # 6.5 m behind: under the rear frame when straight
    bends = s.standing_bends(target, [behind])
    assert s.blockers(target, [behind]) == [behind] and (0.0, 0.0) not in bends and 0 < len(bends) < n_bends
    assert s.standing_poses(target, [behind], first=True) == 1


def test_it_counts_the_committed_boulders_results_by_approach(capsys, monkeypatch):
    """The counts the README quotes (update both when the results are made again)."""
    s = _script()
    monkeypatch.chdir(_ROOT)
    if not all(Path(x).is_file() for x in s.DEFAULT_RESULTS):
        pytest.skip("no committed boulders results")
    assert s.main([]) == 0
    summaries = [line.strip() for line in capsys.readouterr().out.splitlines()
                 if "approaches:" in line or "of the blocked" in line]
    assert summaries == 2 * [
        "blocked approaches: 22 of 40: chassis_contact 2, passed_target 8, target_reached 12",
        "clear approaches: 18 of 40: target_reached 18",
        "of the blocked, the vehicle can stand bent at the target: 18 of 40: chassis_contact 2, passed_target 4, "
        "target_reached 12",
        "of the blocked, it can stand nowhere at the target: 4 of 40: passed_target 4"]
