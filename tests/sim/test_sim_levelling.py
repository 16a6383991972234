"""Side slopes: the suspensions level the chassis up to the 27.5 deg limit and not beyond."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sim_helpers import MID_PISTON, disconnect, make_vehicle, roll_pitch_yaw

from xt28_msgs_py import pistons
from xt28_sim import constants
from xt28_sim.terrain import plane_terrain

LEFT = np.array([1.0 if w.endswith("left") else -1.0 for w in constants.WHEEL_POSITIONS])


def level_on_side_slope(incline_deg: float, seconds: float = 10.0) -> float:
    """Stand across a slope rising to the left, level with the suspensions, return |roll| [deg]."""
    terrain = plane_terrain(incline_deg, uphill_heading_rad=math.pi / 2, size_m=30.0)
    cid, v = make_vehicle(terrain, yaw=0.0, friction=1.0)
    offset = 0.0
    for _ in range(int(seconds * constants.RATES.control_hz)):
        roll, _, _ = roll_pitch_yaw(v)
        # an integrator on roll; a gain of 0.5 per step made the sprung chassis (about 2 Hz) oscillate +-5 deg
        offset = float(
            np.clip(offset + 0.2 * roll, -0.5 * pistons.PISTON_STROKE_M, 0.5 * pistons.PISTON_STROKE_M)
        )
        v.set_targets(np.zeros(2), MID_PISTON - offset * LEFT, np.zeros(constants.N_WHEELS))
        v.step()
    roll = abs(roll_pitch_yaw(v)[0])
    disconnect(cid)
    return math.degrees(roll)


def test_levels_a_20_degree_side_slope_to_under_1_degree():
    assert level_on_side_slope(20.0) < 1.0


def test_cannot_level_beyond_the_27_5_degree_limit():
    roll = level_on_side_slope(32.0)
    assert roll > 3.0  # about 32 - 27.5 deg remains
    assert roll == pytest.approx(32.0 - constants.LEVELLING_LIMIT_DEG, abs=1.5)
