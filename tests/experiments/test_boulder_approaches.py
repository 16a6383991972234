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
    # the target at (10, 0) heading +y: its approach runs from y = 2.2 (7.8 m behind) to y = 12.1, 1.45 m either side
    target = episode.Pose2D(10.0, 10.0, math.pi / 2)
    tall = 1.2
    assert tall > constants.GROUND_CLEARANCE_M
    on_line = _boulder(10.0, 5.0, tall)
    beside = _boulder(12.6, 5.0, tall)  # its edge 1.6 m from the line
    grazing = _boulder(12.3, 5.0, tall)  # its edge 1.3 m from the line: inside
    behind = _boulder(10.0, 0.9, tall)  # its edge 8.1 m behind the target
    low = _boulder(10.0, 5.0, 0.5)  # the frames pass over it
    found = s.blockers(target, [on_line, beside, grazing, behind, low])
    assert found == [on_line, grazing]


def test_it_counts_the_committed_boulders_results_by_approach(capsys, monkeypatch):
    s = _script()
    monkeypatch.chdir(_ROOT)
    if not all(Path(x).is_file() for x in s.DEFAULT_RESULTS):
        pytest.skip("no committed boulders results")
    assert s.main([]) == 0
    out = capsys.readouterr().out
    for summary in (line for line in out.splitlines() if "approaches:" in line):
        kind, rest = summary.strip().split(" approaches: ")
        n, ends = rest.split(" of 40: ")
        assert kind in ("blocked", "clear") and (ends == "none" or sum(int(e.rsplit(" ", 1)[1])
                                                                      for e in ends.split(", ")) == int(n))
    assert out.count("approaches: ") == 4  # (blocked and clear, for the controller and the policy)
