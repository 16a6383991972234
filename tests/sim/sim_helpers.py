"""Builders shared by the simulation tests."""

from __future__ import annotations

import numpy as np
import pybullet as p

from xt28_msgs_py import pistons
from xt28_sim import constants, sensors, suspension, world
from xt28_sim.terrain import Terrain, flat_terrain
from xt28_sim.vehicle import Vehicle, VehicleParams

MID_PISTON = pistons.PISTON_MID_M


#: the worlds :func:`make_vehicle` opened, by client id, for :func:`disconnect` to hand back to the pool
_opened: dict[int, world.World] = {}


def make_vehicle(terrain: Terrain | None = None, yaw: float = 0.0, xy=(0.0, 0.0), **params) -> tuple[int, Vehicle]:
    """A world with ``terrain`` (flat by default; a kept world of it if this process has one, as an env's) and the
    vehicle dropped, braked, settled at ``xy``."""
    terrain = terrain or flat_terrain(size_m=40.0)
    opened = world.open_world(terrain)
    cid = opened.cid
    _opened[cid] = opened
    v = Vehicle(cid, VehicleParams(**params))
    z = (
        float(terrain.height_at(*xy))
        + constants.WHEEL_RADIUS_M
        + float(suspension.wheel_drop(constants.ARM_ANGLE_MID_RAD))
        + 0.6
    )
    v.reset(np.array([xy[0], xy[1], z]), yaw)
    v.set_brake(True)
    run(v, 3.0)  # the 0.6 m drop and the sprung chassis' bounce on its suspension die out
    return cid, v


def run(v: Vehicle, seconds: float) -> None:
    for _ in range(int(round(seconds * constants.RATES.control_hz))):
        v.step()


def wheel_loads(v: Vehicle) -> np.ndarray:
    loads = np.zeros(constants.N_WHEELS)
    for cp in v.contacts():
        if cp[3] in v.wheel_links:
            loads[v.wheel_links.index(cp[3])] += cp[9]
    return loads


def roll_pitch_yaw(v: Vehicle) -> tuple[float, float, float]:
    return sensors.roll_pitch_yaw(v.base_frame()[1])


def disconnect(cid: int) -> None:
    """Done with the world of :func:`make_vehicle` (kept for the next one of its terrain), or with any other client."""
    opened = _opened.pop(cid, None)
    if opened is not None:
        world.close_world(opened)
    else:
        p.disconnect(cid)
