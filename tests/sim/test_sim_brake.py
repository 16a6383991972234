"""A brake that holds: after a safe stop the loaded Xt28 stays put, on flat ground and on an 18 deg slope.

The stop is the simulator's watchdog (no command for 0.25 s: wheels braked, articulation and pistons held),
after driving or rolling; the sprung chassis rocks for about 2 s after it, then must not move: < 1 cm in 10 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from xt28_sim import constants
from xt28_sim.dem import Dem, save_dem
from xt28_sim.sim_core import SimConfig, SimCore
from xt28_sim.terrain import flat_terrain, plane_terrain

HZ = int(constants.RATES.control_hz)


def _core(tmp_path, deg: float, heading: float) -> SimCore:
    terrain = flat_terrain(size_m=60.0) if deg == 0 else plane_terrain(deg, size_m=60.0)  # rising towards +x
    dem = save_dem(tmp_path / f"plane{deg}.npz", Dem(terrain.heights, terrain.resolution_m, (0.0, 0.0)))
    return SimCore(SimConfig(terrain=str(dem), load_kg=constants.MAX_BUNK_LOAD_KG, start_heading=heading,
                             target_x=20 * math.cos(heading), target_y=20 * math.sin(heading), target_heading=heading))


@pytest.mark.parametrize("deg, heading_deg, drive", [
    (0, 0, 0.3),  # driving at ~1 m/s, then the stop
    (18, 0, 0.0),  # nose up: rolling back until the watchdog brakes
    (18, 180, 0.0),  # nose down
    (18, 90, 0.0),  # across the slope
])
def test_parked_vehicle_stays_put(tmp_path, deg, heading_deg, drive):
    core = _core(tmp_path, deg, math.radians(heading_deg))
    try:
        action = core._hold_action()
        action[constants.ACTION_WHEELS] = drive
        for _ in range(2 * HZ if drive else 1):
            core.submit(action)
            core.advance()
        assert core.state.speed > 0.25  # moving when the commands stop
        states = [core.advance()[0] for _ in range(13 * HZ)]
        assert all(s.braked and s.watchdog for s in states[HZ:])
        settled, end = states[3 * HZ].position, states[-1].position
        assert np.linalg.norm(end - settled) < 0.01, f"moved {100 * np.linalg.norm(end - settled):.2f} cm in 10 s"
        wheels = np.abs([s.qd[constants.ACTION_WHEELS] for s in states[3 * HZ:]])  # [rad/s]
        assert wheels.mean() < 0.005 and wheels.max() < 0.05  # held (a wheel may twitch as the chassis settles)
        assert states[-1].speed < 0.005
    finally:
        core.close()


def test_parking_brake_releases_to_torque_control(tmp_path):
    """A valid command after the stop releases the brake and its anchors: the vehicle drives off again."""
    core = _core(tmp_path, 0, 0.0)
    try:
        for _ in range(2 * HZ):
            core.advance()
        assert core.env.vehicle.parked
        action = core._hold_action()
        action[constants.ACTION_WHEELS] = 0.3
        for _ in range(2 * HZ):
            core.submit(action)
            core.advance()
        assert not core.env.vehicle.braked and not core.env.vehicle.parked and core.state.speed > 0.3
    finally:
        core.close()
